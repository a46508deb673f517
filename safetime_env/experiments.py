"""Episodes and their metrics: the API behind ``safetime demo``, ``ablate`` and ``evaluate``.

A cell of an
ablation is (fallback, filter, channel, policy, seed); :func:`run_episode` plays one
episode of it and returns :class:`EpisodeMetrics`, computed from the env's infos (which
may hold the channel's truth: metrics are allowed to read it, decisions are not, E7).

=============================  ==========================================================
metric                         meaning
=============================  ==========================================================
``collisions``                 robot-robot contacts (pairs, begin events)
``wall_collisions``            robot-wall contacts
``collisions_open_loop``       contacts in which a robot ran open-loop (Theorem 3: 0)
``waypoints_per_robot_minute`` patrol progress
``stops_per_robot_minute``     stop-and-go events: the firmware halted a moving robot
``moving_outage_fraction``     of the time a robot had no link, the fraction it moved
``open_loop_fraction``         fraction of robot-time spent open-loop
``mean_safe_time``             mean safe time sent (s; ``inf`` for ``hold``)
``shield_limited``             fraction of packets whose safe time was below L
``filter_interventions``       fraction of commands the barrier filter changed
``filter_failures``            number of commands where the QP failed (stop fallback)
``filter_recovering``          fraction of commands filtered from outside the barrier's safe
                               set (some ``h < 0``: after open-loop runs, starts, noise)
``longest_standstill``         longest stretch (s) any robot's true speed stayed below 5 %
                               of ``v_max`` (whatever the reason: outages included)
``longest_filter_hold``        longest stretch (s) any robot, receiving its packets, was held
                               below 5 % of ``v_max`` by a barrier filter (the shield's, or
                               the policy's own: its ``last_report``) that changed its command,
                               with no robot stopped by an outage (mode ``stopped``) within
                               ``2 r + 0.3`` m of it (queueing behind one is not the filter's
                               doing)
``loss_rate``                  fraction of packets lost (channel truth)
=============================  ==========================================================

=========================  ===============================================================
name                       what
=========================  ===============================================================
:func:`make_env`           ``patrol_v0`` parallel env, in :class:`SafeTimeShield` unless
                           ``fallback=None``
:func:`make_policy`        ``patrol``, ``random`` or ``model`` (a trained policy's path)
:func:`run_episode`        one episode -> :class:`EpisodeMetrics`
:func:`channel_model`      the channel model a ``channel=`` argument stands for
:func:`torch_threads`      context manager: torch intra-op threads (training, evaluation)
:func:`patrol_env`         the :class:`PatrolEnv` inside a (wrapped) env
=========================  ===============================================================

Face layer (the package's top: it may import everything below, and nothing below imports
it). Within the face this is the bottom: it imports no other face module, and grid,
ablation, evaluation, training, rllib, video and cli import it.

Version history: v0 (initial); v1: :func:`channel_model`, :func:`patrol_env`, typed;
``make_policy("model")`` loads through :func:`safetime_env.agents.load_policy`;
``EpisodeMetrics.total_collisions`` (unused) removed.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass
from typing import Any, TypeAlias, cast

import numpy as np

from . import comms
from .agents import PatrolController, Policy, RandomPolicy, load_policy
from .patrol_v0 import PatrolEnv, parallel_env
from .wrappers import SafeTimeShield
from .wrappers.fallbacks import CertifiedFallback
from .wrappers.safety import FALLBACKS

__all__ = ["EpisodeMetrics", "ChannelSpec", "Env", "POLICIES", "PLAN_FALLBACK", "PLAN_HORIZON", "SENT_FALLBACK",
           "SENT_HORIZON", "SHIELD_SETTINGS",
           "DELAY_UNAWARE",
           "channel_model", "make_env", "make_policy", "patrol_env", "run_episode", "torch_threads"]

#: The policies :func:`make_policy` builds by name (``"model"`` loads one from a path).
POLICIES = ("patrol", "random")
#: The shield with plans in its packets: ``safe_time`` whose packets carry the route ahead
#: (:meth:`PatrolController.plan`) for L = :data:`PLAN_HORIZON` seconds (issue 15).
PLAN_FALLBACK = "safe_time+plan"
#: L (s) of ``safe_time+plan`` unless the env's ``horizon`` is given: the reachability
#: horizon and the plan's length. In the corridor's ablation (4 robots, 10 seeds) plans
#: gain from L = 2 to 4 s and are flat beyond (long outages: 14.2, 14.7, 14.75, 14.65
#: waypoints/robot-min at L = 3, 4, 5, 6 s), while single commands gain nothing from it.
PLAN_HORIZON = 4.0
#: ``safe_time+plan`` whose safe times are certified against the plans the host sent the
#: other robots (their commitments, :mod:`safetime_env.commitments`), not their reachable
#: sets, with ``horizon`` :data:`SENT_HORIZON` unless given.
SENT_FALLBACK = "safe_time+plan+sent"
#: L (s) of ``safe_time+plan+sent``. Against commitments a longer plan pays: in the
#: corridor's long outages (4 robots, 10 seeds of 30 s) L = 3, 4, 5, 6, 8 s give 14.45,
#: 15.25, 15.75, 16.15, 16.7 waypoints/robot-min (``benchmarks/bench_plans.py``).
SENT_HORIZON = 8.0
#: ``safe_time`` certified as if every packet took effect at its stamp and robots stopped at
#: once (``CertifiedFallback(delay_aware=False)``): the control for delay and inertia (E11, E12).
DELAY_UNAWARE = "safe_time_delay_unaware"
#: Every shield setting an experiment can name: the fallbacks, the plans, the control.
SHIELD_SETTINGS = (*FALLBACKS, PLAN_FALLBACK, SENT_FALLBACK, DELAY_UNAWARE)

#: What a ``channel=`` argument takes (:data:`safetime_env.comms.ChannelSpec`): ``None`` (a
#: perfect link), ``"default"`` (the env's default dropout, ``comms.DEFAULT_CHANNEL``), a spec
#: dict of :func:`safetime_env.comms.make_channel` or a channel model.
ChannelSpec: TypeAlias = comms.ChannelSpec
#: The envs of :func:`make_env`: the bare env or the shielded one.
Env: TypeAlias = "PatrolEnv | SafeTimeShield"


@dataclass(frozen=True)
class EpisodeMetrics:
    steps: int
    robots: int
    seconds: float
    collisions: int
    wall_collisions: int
    collisions_open_loop: int
    waypoints_per_robot_minute: float
    stops_per_robot_minute: float
    moving_outage_fraction: float
    open_loop_fraction: float
    mean_safe_time: float
    shield_limited: float
    filter_interventions: float
    filter_failures: int
    filter_recovering: float
    longest_standstill: float
    longest_filter_hold: float
    loss_rate: float
    mean_reward: float

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def channel_model(channel: ChannelSpec) -> comms.ChannelModel:
    """The channel model that ``patrol_v0.parallel_env(channel=channel)`` builds, for the
    face's records and checks: :func:`safetime_env.comms.make_channel`, where ``None`` and
    ``"default"`` are resolved."""
    return comms.make_channel(channel)


def make_env(scenario: str = "corridor", *, fallback: str | float | None = "safe_time", filter: str | None = None,
             margin: float | None = None, render_mode: str | None = None, **env_kwargs: Any) -> Env:
    """A ``patrol_v0`` parallel env, wrapped in :class:`SafeTimeShield` unless ``fallback`` is
    None; ``fallback="safe_time+plan"`` (:data:`PLAN_FALLBACK`): ``safe_time`` with packets
    that carry the route ahead, with ``horizon`` :data:`PLAN_HORIZON` unless given;
    ``fallback="safe_time+plan+sent"`` (:data:`SENT_FALLBACK`): the same plans certified
    against what the host sent the other robots, with ``horizon`` :data:`SENT_HORIZON`
    unless given; ``fallback="safe_time_delay_unaware"`` (:data:`DELAY_UNAWARE`): the
    control for delay and inertia."""
    if fallback == PLAN_FALLBACK:
        env_kwargs.setdefault("horizon", PLAN_HORIZON)
    elif fallback == SENT_FALLBACK:
        env_kwargs.setdefault("horizon", SENT_HORIZON)
    env = parallel_env(scenario=scenario, render_mode=render_mode, **env_kwargs)
    if fallback is None:
        if filter is not None:
            raise ValueError("filter needs the shield: pass a fallback (e.g. 'stop') to use filter='cbf'")
        return env
    if fallback == PLAN_FALLBACK:
        return SafeTimeShield(env, fallback="safe_time", filter=filter, margin=margin,
                              plan_horizon=env.scenario.horizon, planner=PatrolController().plan)
    if fallback == SENT_FALLBACK:
        return SafeTimeShield(env, fallback="safe_time", filter=filter, margin=margin,
                              plan_horizon=env.scenario.horizon, planner=PatrolController().plan, neighbours="sent")
    if fallback == DELAY_UNAWARE:
        return SafeTimeShield(env, fallback=CertifiedFallback(delay_aware=False), filter=filter, margin=margin)
    return SafeTimeShield(env, fallback=fallback, filter=filter, margin=margin)


def patrol_env(env: Env) -> PatrolEnv:
    """The :class:`PatrolEnv` under ``env``'s wrappers (``env.unwrapped``, typed)."""
    return cast(PatrolEnv, env.unwrapped)


def make_policy(name: str, seed: int | None = None, model_path: str | None = None) -> Policy:
    """``patrol`` (:class:`PatrolController`), ``random`` (smoothed :class:`RandomPolicy`),
    or ``model`` (an SB3 ``model.zip`` or an RLlib checkpoint at ``model_path``: Ray is
    imported only for the latter)."""
    if name == "patrol":
        return PatrolController()
    if name == "random":
        return RandomPolicy(seed=seed, smooth=0.8)
    if name == "model":
        if model_path is None:
            raise ValueError("policy 'model' needs model_path")
        return load_policy(model_path)
    raise ValueError(f"unknown policy {name!r}; known: {POLICIES + ('model',)}")


def run_episode(env: Env, policy: Policy, seed: int, steps: int | None = None,
                on_step: Callable[[Env], object] | None = None) -> EpisodeMetrics:
    """Play one episode (until truncation, or ``steps`` steps) and summarize it.

    ``policy`` follows :class:`safetime_env.agents.Policy`: ``act(observations, host)``.
    ``on_step(env)`` is called after every step (e.g. to render frames).
    """
    base = patrol_env(env)
    policy.reset(seed)
    observations, infos = env.reset(seed=seed)
    sc = base.scenario
    n = sc.n_robots
    horizon = sc.horizon
    safe_sum = 0.0
    limited = 0
    filtered = 0
    failures = 0
    lost = 0
    recovering = 0
    reward_sum = 0.0
    k = 0
    slow = 0.05 * sc.v_max
    still = np.zeros(n)  # consecutive steps below `slow`, per robot
    held = np.zeros(n)  # ... held there by a filter while connected
    longest_still = longest_held = 0.0
    agents = base.possible_agents
    while env.agents and (steps is None or k < steps):
        actions = policy.act(observations, base.host_view())
        observations, rewards, _, _, infos = env.step(actions)
        k += 1
        st = np.array([infos[a]["safe_time"] for a in agents])
        safe_sum += float(np.sum(st))
        limited += int(np.sum(st < horizon))
        active = np.array([bool(infos[a].get("filter_active", False)) for a in agents])
        filtered += int(active.sum())
        failures += sum(bool(infos[a].get("filter_failed", False)) for a in agents)
        recovering += sum(bool(infos[a].get("filter_recovering", False)) for a in agents)
        link = np.array([infos[a]["link"] for a in agents])
        lost += int((~link).sum())
        own = getattr(policy, "last_report", None)  # a controller's own barrier filter
        if own is not None and len(own.active) == n:
            active = active | own.active | own.failed
            recovering += int(own.recovering.sum())
        host = base.host_view()
        # the true speed (metrics may read the truth; the host's estimate is noisy)
        still = np.where(np.abs(base.state().reshape(n, 8)[:, 4]) < 0.05, still + 1, 0)
        stopped = np.array([infos[a]["mode"] == "stopped" for a in agents])
        if stopped.any():  # robots next to one stopped by its outage queue, not held
            gap = host.poses[:, None, :2] - host.poses[stopped][None, :, :2]
            near = np.hypot(gap[..., 0], gap[..., 1]) < 2.0 * host.radii.max() + 0.3
            active = active & ~(near.any(axis=1) & ~stopped)
        held = np.where(link & active & (np.abs(host.last_commands[:, 0]) < slow), held + 1, 0)
        longest_still = max(longest_still, float(still.max(initial=0)))
        longest_held = max(longest_held, float(held.max(initial=0)))
        reward_sum += float(sum(rewards.values()))
        if on_step is not None:
            on_step(env)
    final = infos

    def get(key: str) -> np.ndarray:
        return np.array([final[a][key] for a in base.possible_agents], dtype=float)

    seconds = k * sc.dt
    robot_minutes = max(n * seconds / 60.0, 1e-12)
    outage = get("outage_time").sum()
    packets = max(k * n, 1)
    return EpisodeMetrics(
        steps=k,
        robots=n,
        seconds=seconds,
        collisions=int(round(get("collisions").sum() / 2)),  # each contact is counted for both robots
        wall_collisions=int(get("wall_collisions").sum()),
        collisions_open_loop=int(get("collisions_open_loop").sum()),
        waypoints_per_robot_minute=float(get("waypoints").sum() / robot_minutes),
        stops_per_robot_minute=float(get("stops").sum() / robot_minutes),
        moving_outage_fraction=float(get("moving_outage_time").sum() / outage) if outage > 0 else float("nan"),
        open_loop_fraction=float(get("open_loop_time").sum() / max(n * seconds, 1e-12)),
        mean_safe_time=safe_sum / packets,
        shield_limited=limited / packets,
        filter_interventions=filtered / packets,
        filter_failures=int(failures),
        filter_recovering=recovering / packets,
        longest_standstill=longest_still * sc.dt,
        longest_filter_hold=longest_held * sc.dt,
        loss_rate=lost / packets,
        mean_reward=reward_sum / packets,
    )


@contextlib.contextmanager
def torch_threads(n: int | None) -> Iterator[None]:
    """Run with ``n`` torch intra-op threads (``None``: leave as is), then restore. Imports
    torch only when ``n`` is given (SB3 training and RLlib share it)."""
    if n is None:
        yield
        return
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"torch_threads must be an integer >= 1, got {n!r}")
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(int(n))
    try:
        yield
    finally:
        torch.set_num_threads(before)
