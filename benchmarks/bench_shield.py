"""Benchmark: the cost of the safety layer and of the patrol controller, against the peer.

    python benchmarks/bench_shield.py [--quick]

Measures env steps per second (median of repeats, random actions from a seeded RNG) of
``patrol_v0`` bare, wrapped in ``SafeTimeShield`` (certified safe times) and with the
barrier filter as well, for corridor N = 4 and arena N = 20 / 100; the patrol
controller's cost per step; the barrier filter's cost on the states of a patrol run,
compiled (numba) and in NumPy with either QP solver (exact active set, OSQP); and the full
loop "patrol controller + barrier certificates" at N = 20, next to the Robotarium
simulator (robotarium-python-simulator from PyPI: its unicycle position controller +
unicycle barrier certificates with boundary, the field's usual unicycle testbed simulator)
at N = 20, measured in the same run.

Two overheads are printed: end to end (bare steps/s over shielded steps/s; the shielded
robots also keep moving through outages, which costs the simulator a little) and the
wrapper's own time (outside the inner env's step(), over the time inside it, same run).
The safe-time kernel and the barrier QP run compiled when numba (the ``fast`` extra) is
installed; the table's header names the backend.

Targets (issue 4): the shield adds at most 30 % to a step at N = 4; patrol + CBF at N = 20
reaches at least 700 steps/s here, i.e. 3x the Robotarium simulator.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from safetime_env import patrol_v0
from safetime_env.agents import PatrolController
from safetime_env.report import markdown_table
from safetime_env.safetime import default_backend
from safetime_env.wrappers import SafeTimeShield


def _rate(step: Callable[[int], object], steps: int, repeats: int) -> float:
    """Median steps/s of ``repeats`` runs of ``steps`` calls (after one warm-up run)."""
    step(min(steps, 20))
    rates = []
    for _ in range(repeats):
        t = time.perf_counter()
        step(steps)
        rates.append(steps / (time.perf_counter() - t))
    return statistics.median(rates)


def env_rate(scenario: str, n: int, *, shield: str | None, filter: str | None, steps: int, repeats: int,
             policy: str = "random") -> tuple[float, float]:
    """(steps/s, share of the step spent in the wrapper itself): the second is the time
    outside the wrapped env's own step() over the time inside it (0 without a shield)."""
    env = patrol_v0.parallel_env(scenario=scenario, n_robots=n, max_cycles=10**9)
    inner_step = env.step
    inner = [0.0]

    def timed_step(actions: dict[str, np.ndarray]) -> Any:
        t = time.perf_counter()
        out = inner_step(actions)
        inner[0] += time.perf_counter() - t
        return out

    if shield is not None:
        env.step = timed_step  # type: ignore[method-assign]  # instance attribute: the wrapper calls it
        env = SafeTimeShield(env, fallback=shield, filter=filter)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    pool = [{a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.possible_agents} for _ in range(64)]
    controller = PatrolController() if policy == "patrol" else None
    base = env.unwrapped
    state: dict[str, Any] = {"k": 0, "obs": obs}
    own: list[float] = []

    def run(k: int) -> None:
        inner[0] = 0.0
        t = time.perf_counter()
        for _ in range(k):
            if controller is not None:
                actions = controller.act(state["obs"], base.host_view())
            else:
                actions = pool[state["k"] % 64]
            state["obs"], *_ = env.step(actions)
            state["k"] += 1
        if shield is not None and controller is None:
            own.append((time.perf_counter() - t - inner[0]) / inner[0])

    rate = _rate(run, steps, repeats)
    return rate, (statistics.median(own) if own else 0.0)


def controller_ms(n: int, steps: int, repeats: int) -> float:
    env = patrol_v0.parallel_env(scenario="arena" if n > 4 else "corridor", n_robots=n, max_cycles=10**9)
    env.reset(seed=0)
    host = env.host_view()
    ctrl = PatrolController()
    return 1e3 / _rate(lambda k: [ctrl.commands(host) for _ in range(k)], steps, repeats)


def filter_solver_ms(n: int, steps: int, repeats: int) -> dict[str, float]:
    """barrier_filter ms per call on the states of a patrol run (arena, N robots): compiled
    (numba: assembly and exact active set in one pass), NumPy assembly + the active set in
    NumPy, NumPy assembly + OSQP."""
    import dataclasses

    from safetime_env.wrappers import cbf

    env = SafeTimeShield(patrol_v0.parallel_env(scenario="arena", n_robots=n, max_cycles=10**9))
    obs, _ = env.reset(seed=0)
    ctrl = PatrolController()
    states = []
    for k in range(max(steps, 40)):
        host = env.unwrapped.host_view()
        if k >= 20:
            states.append((host, ctrl.nominal(host), ctrl.filter_params(host)))
        obs, *_ = env.step(ctrl.act(obs, host))
    out = {}
    for name, solver, compiled in (("compiled (numba), active set", "active_set", True),
                                   ("NumPy, active set", "active_set", False),
                                   ("NumPy, OSQP", "osqp", True)):
        if compiled and solver == "active_set" and cbf._compiled_filter() is None:
            continue
        saved = cbf._JIT_FILTER
        if not compiled:
            cbf._JIT_FILTER = False
        try:
            def run(k: int, solver: str = solver) -> None:
                for i in range(k):
                    host, nominal, params = states[i % len(states)]
                    cbf.barrier_filter(host.poses, nominal, radii=host.radii, walls=host.walls,
                                       v_max=host.v_max, w_max=host.w_max, dt=host.dt,
                                       params=dataclasses.replace(params, solver=solver))

            out[name] = 1e3 / _rate(run, max(steps // 4, 10), repeats)
        finally:
            cbf._JIT_FILTER = saved
    return out


def robotarium_rate(n: int, steps: int, repeats: int) -> float | None:
    try:
        import rps.robotarium as robotarium
        from rps.utilities.barrier_certificates import create_unicycle_barrier_certificate_with_boundary
        from rps.utilities.controllers import create_clf_unicycle_position_controller
    except ImportError:
        return None
    rng = np.random.default_rng(0)
    r = robotarium.Robotarium(number_of_robots=n, show_figure=False, sim_in_real_time=False)
    barrier = create_unicycle_barrier_certificate_with_boundary()
    controller = create_clf_unicycle_position_controller()
    goals = np.vstack((rng.uniform(-1.4, 1.4, n), rng.uniform(-0.8, 0.8, n)))

    def run(k: int) -> None:
        for _ in range(k):
            x = r.get_poses()
            dxu = controller(x, goals)
            dxu = barrier(dxu, x)
            r.set_velocities(np.arange(n), dxu)
            r.step()

    import contextlib
    import io

    with contextlib.redirect_stdout(io.StringIO()):  # it prints per-step warnings
        return _rate(run, steps, repeats)


def main(argv: Sequence[str] | None = None) -> list[dict[str, Any]]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="tiny step counts (a smoke test, not a measurement)")
    args = parser.parse_args(argv)
    steps, repeats = (20, 1) if args.quick else (400, 5)

    rows: list[dict[str, Any]] = []
    for scenario, n in (("corridor", 4), ("arena", 20), ("arena", 100)):
        k = steps if n <= 20 else max(steps // 4, 10)
        bare, _ = env_rate(scenario, n, shield=None, filter=None, steps=k, repeats=repeats)
        shielded, own = env_rate(scenario, n, shield="safe_time", filter=None, steps=k, repeats=repeats)
        filtered, own_cbf = env_rate(scenario, n, shield="safe_time", filter="cbf", steps=k, repeats=repeats)
        rows.append({"case": f"{scenario} N={n}", "bare": bare, "shield": shielded, "shield+cbf": filtered,
                     "shield overhead": bare / shielded - 1.0, "shield+cbf overhead": bare / filtered - 1.0,
                     "shield own": own, "shield+cbf own": own_cbf})
    print(f"env steps/s with random actions (median of {repeats} runs of {steps} steps; "
          f"safe-time kernel backend: {default_backend()})")
    print(markdown_table(
        ["case", "bare env", "+ shield", "+ shield + CBF", "shield adds", "shield + CBF adds",
         "shield's own time / inner step", "shield + CBF own time / inner step"],
        [[r["case"], f"{r['bare']:.0f}", f"{r['shield']:.0f}", f"{r['shield+cbf']:.0f}",
          f"{100 * r['shield overhead']:.0f} %", f"{100 * r['shield+cbf overhead']:.0f} %",
          f"{100 * r['shield own']:.0f} %", f"{100 * r['shield+cbf own']:.0f} %"] for r in rows]))
    print("shield adds = bare steps/s over shielded steps/s - 1 (end to end: shielded robots also move "
          "on through outages, which costs the simulator a little); own time = time in the wrapper "
          "outside the env's step() over the time inside it")

    print("\npatrol controller (nominal + barrier filter) per call, at the start state")
    ctrl = {n: controller_ms(n, steps, repeats) for n in (4, 20, 100)}
    print(markdown_table(["N", "ms per call"], [[str(n), f"{ms:.3f}"] for n, ms in ctrl.items()]))

    solvers = filter_solver_ms(20, steps, repeats)
    print("\nbarrier filter per call on patrol states, arena N = 20, by implementation and QP solver")
    print(markdown_table(["implementation, solver", "ms per call", "vs OSQP"],
                         [[name, f"{ms:.3f}", f"{solvers['NumPy, OSQP'] / ms:.2f}x"] for name, ms in solvers.items()]))

    patrol20, _ = env_rate("arena", 20, shield="safe_time", filter=None, steps=steps, repeats=repeats,
                           policy="patrol")
    peer = robotarium_rate(20, steps, repeats)
    print("\nfull loop at N = 20: controller with barrier certificates + simulator step")
    loops = [["patrol_v0 arena + PatrolController (CBF) + SafeTimeShield", f"{patrol20:.0f}",
              f"{patrol20 / peer:.2f}x Robotarium" if peer else "peer not installed"]]
    if peer:
        loops.append(["Robotarium simulator + unicycle barrier certificates", f"{peer:.0f}", "1.00x"])
    print(markdown_table(["loop", "steps/s", "ratio"], loops))

    shield_ok = rows[0]["shield overhead"] <= 0.30
    print(f"\ntarget: shield adds <= 30 % at N = 4: {100 * rows[0]['shield overhead']:.0f} % end to end, "
          f"{100 * rows[0]['shield own']:.0f} % own time -> {'met' if shield_ok else 'NOT met'}")
    if peer:
        print(f"target: patrol + CBF at N = 20 >= 3x Robotarium: {patrol20 / peer:.2f}x -> "
              f"{'met' if patrol20 >= 3 * peer else 'NOT met'}; >= 700 steps/s: {patrol20:.0f} -> "
              f"{'met' if patrol20 >= 700 else 'NOT met'}")
    else:
        print("robotarium-python-simulator is not installed: pip install -e '.[bench]'", file=sys.stderr)
    return rows + [{"case": "patrol N=20", "steps_per_s": patrol20, "robotarium": peer, "solvers": solvers}]


if __name__ == "__main__":
    main()
