"""Benchmark: the cost of the safety layer and of the patrol controller, against the peer.

    python benchmarks/bench_shield.py [--quick]

Measures env steps per second (median of repeats, random actions from a seeded RNG) of
``patrol_v0`` bare, wrapped in ``SafeTimeShield`` (certified safe times) and with the
barrier filter as well, for corridor N = 4 and arena N = 20 / 100; the patrol
controller's cost per step; and the full loop "patrol controller + barrier certificates"
at N = 20, next to the Robotarium simulator (robotarium-python-simulator from PyPI: its
unicycle position controller + unicycle barrier certificates with boundary, the field's
usual unicycle testbed simulator) at N = 20, measured in the same run.

Targets (issue 4): the shield adds at most 30 % to a step at N = 4; patrol + CBF at N = 20
reaches at least 700 steps/s here, i.e. 3x the Robotarium simulator.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np

from safetime_env import patrol_v0
from safetime_env.agents import PatrolController
from safetime_env.wrappers import SafeTimeShield


def _rate(step, steps: int, repeats: int) -> float:
    """Median steps/s of ``repeats`` runs of ``steps`` calls (after one warm-up run)."""
    step(min(steps, 20))
    rates = []
    for _ in range(repeats):
        t = time.perf_counter()
        step(steps)
        rates.append(steps / (time.perf_counter() - t))
    return statistics.median(rates)


def env_rate(scenario: str, n: int, *, shield: str | None, filter: str | None, steps: int, repeats: int,
             policy: str = "random") -> float:
    env = patrol_v0.parallel_env(scenario=scenario, n_robots=n, max_cycles=10**9)
    if shield is not None:
        env = SafeTimeShield(env, fallback=shield, filter=filter)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    pool = [{a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.possible_agents} for _ in range(64)]
    controller = PatrolController() if policy == "patrol" else None
    base = env.unwrapped
    state = {"k": 0, "obs": obs}

    def run(k):
        for _ in range(k):
            if controller is not None:
                actions = controller.act(state["obs"], base.host_view())
            else:
                actions = pool[state["k"] % 64]
            state["obs"], *_ = env.step(actions)
            state["k"] += 1

    return _rate(run, steps, repeats)


def controller_ms(n: int, steps: int, repeats: int) -> float:
    env = patrol_v0.parallel_env(scenario="arena" if n > 4 else "corridor", n_robots=n, max_cycles=10**9)
    env.reset(seed=0)
    host = env.host_view()
    ctrl = PatrolController()
    return 1e3 / _rate(lambda k: [ctrl.commands(host) for _ in range(k)], steps, repeats)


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

    def run(k):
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


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="tiny step counts (a smoke test, not a measurement)")
    args = parser.parse_args(argv)
    steps, repeats = (20, 1) if args.quick else (400, 5)

    rows = []
    for scenario, n in (("corridor", 4), ("arena", 20), ("arena", 100)):
        k = steps if n <= 20 else max(steps // 4, 10)
        bare = env_rate(scenario, n, shield=None, filter=None, steps=k, repeats=repeats)
        shielded = env_rate(scenario, n, shield="safe_time", filter=None, steps=k, repeats=repeats)
        filtered = env_rate(scenario, n, shield="safe_time", filter="cbf", steps=k, repeats=repeats)
        rows.append({"case": f"{scenario} N={n}", "bare": bare, "shield": shielded, "shield+cbf": filtered,
                     "shield overhead": bare / shielded - 1.0, "shield+cbf overhead": bare / filtered - 1.0})
    print("env steps/s with random actions (median of repeats)")
    print("| case | bare env | + shield | + shield + CBF | shield adds | shield + CBF adds |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['case']} | {r['bare']:.0f} | {r['shield']:.0f} | {r['shield+cbf']:.0f} | "
              f"{100 * r['shield overhead']:.0f} % | {100 * r['shield+cbf overhead']:.0f} % |")

    print("\npatrol controller (nominal + barrier filter) per call")
    print("| N | ms per call |")
    print("|---|---|")
    ctrl = {}
    for n in (4, 20, 100):
        ctrl[n] = controller_ms(n, steps, repeats)
        print(f"| {n} | {ctrl[n]:.3f} |")

    patrol20 = env_rate("arena", 20, shield="safe_time", filter=None, steps=steps, repeats=repeats, policy="patrol")
    peer = robotarium_rate(20, steps, repeats)
    print("\nfull loop at N = 20: controller with barrier certificates + simulator step")
    print("| loop | steps/s | ratio |")
    print("|---|---|---|")
    print(f"| patrol_v0 arena + PatrolController (CBF) + SafeTimeShield | {patrol20:.0f} | "
          + (f"{patrol20 / peer:.2f}x Robotarium |" if peer else "peer not installed |"))
    if peer:
        print(f"| Robotarium simulator + unicycle barrier certificates | {peer:.0f} | 1.00x |")

    shield_ok = rows[0]["shield overhead"] <= 0.30
    print(f"\ntarget: shield adds <= 30 % at N = 4: {100 * rows[0]['shield overhead']:.0f} % -> "
          f"{'met' if shield_ok else 'NOT met'}")
    if peer:
        print(f"target: patrol + CBF at N = 20 >= 3x Robotarium: {patrol20 / peer:.2f}x -> "
              f"{'met' if patrol20 >= 3 * peer else 'NOT met'} ({patrol20:.0f} steps/s; >= 700 on an idle machine)")
    else:
        print("robotarium-python-simulator is not installed: pip install -e '.[bench]'", file=sys.stderr)
    return rows + [{"case": "patrol N=20", "steps_per_s": patrol20, "robotarium": peer}]


if __name__ == "__main__":
    main()
