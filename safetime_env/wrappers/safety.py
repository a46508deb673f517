"""SafeTimeShield: the host's safety layer around any policy (thesis chapter 4, corrected).

Each step, from the host-side view only (E7: tracked poses, the commands about to be sent,
walls, radii, limits; never whether a packet arrived), the shield optionally filters the
commands with barrier certificates (so that the policy meets Definition 15, E8), then
computes every robot's safe time for the command it is about to send and writes it into
that packet. A robot that misses a later packet keeps going along its last command for
that long, then stops (Theorem 3). The fallbacks differ only in the safe time written:

==============  ====================================================================
``fallback``    safe time in the packet
==============  ====================================================================
``"safe_time"`` the certified kernel (:func:`safetime_env.safetime.safe_times`): the
                corrected ellipse intersected with the reach disc (E1, E5), inflated by
                both radii and ``margin`` (E3), walls included as capsules of the host
                view's ``wall_radius`` (E4), never late (E2)
``"thesis"``    the method exactly as printed (Theorem 1's ellipse, Def 17's gradient
                descent, point robots, no walls): unsound, for ablations
``"stop"``      0: stop as soon as a packet is missing (the strategy the thesis argues
                against; also what the bare env does)
``"hold"``      infinity: keep going until the link returns (naive, unsafe)
a number        a fixed timeout in seconds (ROS 2's diff_drive controller uses 0.5 s)
a rule          any :class:`~safetime_env.wrappers.fallbacks.FallbackRule` (the five
                above are rules too: :mod:`safetime_env.wrappers.fallbacks`)
==============  ====================================================================

The shield talks to the environment only through :class:`safetime_env.host.HostedEnv`
(the host's view, the validation of actions, the next packets' safe times).

==================  ===========  ======================================================
argument            default      meaning
==================  ===========  ======================================================
``env``                          a ``patrol_v0`` parallel env (possibly wrapped)
``fallback``        safe_time    see above
``filter``          ``None``     ``None`` or ``"cbf"`` (barrier certificates on the
                                 commands, :mod:`safetime_env.wrappers.cbf`)
``margin``          derived      extra distance (m) in the safe-time sets, the same for
                                 every path; default (None): the tracking error's
                                 clearance as it grows along the path
                                 (:mod:`safetime_env.tracking_margin`: 4 sigma on each
                                 robot's position, and a heading off by d moves a path
                                 run for mu s, and a neighbour's set, by at most d times
                                 their radius ``v_max mu``; walls only the path's), at
                                 most ``Scenario.shield_margin`` = ``8 * tracking_noise + 8
                                 * heading_noise * v_max * L`` (what :attr:`margin` reports,
                                 and what rules without ``certifies_tracking`` use)
``filter_params``   ``None``     :class:`~safetime_env.wrappers.cbf.BarrierParams` (or
                                 a dict of its fields); its margins grow for tracking
                                 noise each step (``with_tracking_noise``, 4 sigma);
                                 only with ``filter="cbf"``
``plan_horizon``    0            seconds of plan per packet; 0: each packet carries its
                                 command alone (the thesis's packet)
``planner``         ``None``     with ``plan_horizon > 0``: a :data:`Planner`, e.g.
                                 ``PatrolController().plan`` (the route ahead)
``neighbours``      reachable    what a safe time assumes of the other robots:
                                 ``"reachable"``, anywhere their limits allow (the
                                 thesis's sets); ``"sent"``, only what the host sent
                                 them (:mod:`safetime_env.commitments`,
                                 :mod:`safetime_env.wrappers.sent`: every motion
                                 certified, closed loop too; exact tracking, no delay,
                                 no inertia, ``fallback="safe_time"``)
==================  ===========  ======================================================

Plans in packets
================

With ``plan_horizon > 0`` every packet carries a plan (:mod:`safetime_env.plans`): its
first arc is the (filtered) command for one host period ``dt``, then the planner's arcs
from where that command leads, ``planner(host, start, horizon)`` with ``start`` (N, 3)
the poses after the first period and ``horizon = plan_horizon - dt``; after the plan the
robot stands still. The shield moves the planner's arc boundaries to the firmware's
sub-step grid (``dt / host.substeps``: the firmware switches arcs only there, so the path
certified is the path run) and cuts the plan at ``plan_horizon``. The safe time written
certifies the whole plan (:func:`safetime_env.safetime.safe_times` on plans). A policy's
own action stays the command of the period; the planner says what follows it. The
``thesis`` fallback has no plans (the printed method is for single commands).

Refused with a ``ValueError`` that says what to pass instead: an AEC env (wrap the parallel
env, then :func:`safetime_env.patrol_v0.to_aec`), an env that is already shielded (the
outer shield would send the inner one's safe times under its own name), a non-number
``margin`` (``"0.1"``, ``True``), ``filter_params`` of the wrong type or without the filter.
``step()`` before ``reset()`` is a ``RuntimeError``.

Per-agent info added to the env's: ``shield_fallback`` (the fallback's name),
``filter_active`` (the filter changed this robot's command), ``filter_correction`` (norm
of the change of the normalized action), ``filter_recovering`` (the robot started the step
outside the filter's safe set, some ``h < 0``: the filter kept its body clear and led it
back), ``filter_failed`` (the QP failed and the defined
fallback, stop, was used), ``safe_time_limiter`` (index of the robot that limits this
one's safe time, -1 none, -2 a wall; ``safe_time`` and ``thesis`` only). The env's own
info already holds ``safe_time`` (what was sent) and ``collisions_open_loop`` (the number
Theorem 3 promises is zero).

For pictures the shield hands the env, with each packet's safe times, the limiting
neighbour's set or the limiting wall (``set_safe_times(times, ellipses, limit_walls)``;
``safe_time`` and ``thesis``) and
sets ``render_fallback`` (a :class:`safetime_env.render.Fallback`) so that the header
says what the fallback does.

Version history: v0 (initial); v1: refuses AEC and shielded envs, non-number margins, stray
``filter_params``; ``filter_params`` may be a dict; the ``thesis`` fallback reports its
limiter and overlay too (same safe times); ``render_fallback``; v2: plans in packets
(``plan_horizon``, ``planner``); v3: the default margin grows along the path
(``tracking_margin``, ``tracking_for``; a constant 8 sigma heading margin froze robots
next to walls); v4: ``neighbours="sent"`` (certified against commitments, issue 15).
"""

from __future__ import annotations

import numbers
from collections.abc import Callable, Mapping
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np
from pettingzoo import AECEnv, ParallelEnv
from pettingzoo.utils.wrappers import BaseParallelWrapper

from safetime_env._checks import as_real
from safetime_env.commitments import Commitments
from safetime_env.delay import SentPackets, Tube
from safetime_env.host import HostedEnv, HostView
from safetime_env.planning import Planner, build_plans
from safetime_env.plans import single_arc
from safetime_env.safetime import SafeTimeReport
from safetime_env.tracking_margin import TrackingMargin

from .fallbacks import FALLBACKS, FallbackRule, PacketTimes, make_fallback
from .sent import NEIGHBOURS, certify_against_sent, check_sent_setting, make_commitments

if TYPE_CHECKING:
    from .cbf import BarrierParams

__all__ = ["SafeTimeShield", "FALLBACKS", "Planner", "certify_packets", "guard_packets"]

FILTERS = (None, "cbf")
#: the closed-loop guard's slower commands (shares of the command), tried in turn before 0
GUARD_SCALES = (0.5, 0.25, 0.1)


def _check_env(env: object) -> None:
    """Refuse what the shield cannot wrap, saying what to pass instead."""
    if isinstance(env, AECEnv):
        raise ValueError(
            "env must be a parallel env: SafeTimeShield wraps patrol_v0.parallel_env(...), not the AEC "
            "patrol_v0.env(); for an AEC view of the shielded env use "
            "patrol_v0.to_aec(SafeTimeShield(patrol_v0.parallel_env(...)))")
    layer = env
    while layer is not None:  # the wrapper chain, outermost first
        if isinstance(layer, SafeTimeShield):
            raise ValueError(
                f"env is already shielded ({layer}): the outer shield would send the inner one's safe "
                "times under its own name; pass the unshielded env instead, e.g. shield.env or "
                "patrol_v0.parallel_env(...), with the fallback and filter you want")
        inner = getattr(layer, "env", None)
        layer = inner if inner is not layer else None
    base = getattr(env, "unwrapped", None)
    if not isinstance(base, HostedEnv):
        raise ValueError("env must be a patrol_v0 parallel environment: its unwrapped env must implement "
                         "safetime_env.host.HostedEnv (possible_agents, host_view(), actions_to_commands(), "
                         f"set_safe_times(), render_title, render_fallback), got {type(env).__name__}")


class SafeTimeShield(BaseParallelWrapper):
    """Host-side safety layer; see the module docstring."""

    def __init__(self, env: ParallelEnv, fallback: str | float | FallbackRule = "safe_time", filter: str | None = None,
                 margin: float | None = None, filter_params: BarrierParams | Mapping[str, Any] | None = None,
                 plan_horizon: float = 0.0, planner: Planner | None = None,
                 neighbours: str = "reachable") -> None:
        _check_env(env)
        if isinstance(fallback, FallbackRule):
            pass  # a rule of the caller's own (safetime_env.wrappers.fallbacks)
        elif isinstance(fallback, numbers.Real) and not isinstance(fallback, bool):
            if not np.isfinite(fallback) or fallback < 0:
                raise ValueError(f"fallback timeout must be a finite number of seconds >= 0, got {fallback!r}")
            fallback = float(fallback)
        elif not isinstance(fallback, str) or fallback not in FALLBACKS:
            raise ValueError(f"fallback must be one of {FALLBACKS} or a number of seconds, got {fallback!r}")
        rule = make_fallback(fallback)
        if filter is not None and (not isinstance(filter, str) or filter not in FILTERS):
            raise ValueError(f"filter must be one of {FILTERS}, got {filter!r}")
        if margin is not None:
            margin = as_real("margin", margin, low=0.0)
        if filter == "cbf":
            from .cbf import BarrierParams, barrier_filter

            self._barrier_filter = barrier_filter
            if filter_params is None:
                filter_params = BarrierParams()
            elif isinstance(filter_params, Mapping):
                filter_params = BarrierParams.from_dict(filter_params)  # unknown keys are errors
            elif not isinstance(filter_params, BarrierParams):
                raise ValueError("filter_params must be None, a BarrierParams or a dict of its fields, "
                                 f"got {filter_params!r} ({type(filter_params).__name__})")
        elif filter_params is not None:
            raise ValueError(f"filter_params is only used with filter='cbf' (filter is {filter!r}); "
                             "pass filter='cbf' or drop filter_params")
        plan_horizon = as_real("plan_horizon", plan_horizon, low=0.0)
        dt = float(env.unwrapped.scenario.dt)
        if 0 < plan_horizon < dt:
            raise ValueError(f"plan_horizon must be 0 (no plans) or at least the host period dt={dt:g} s (the "
                             f"period's own command runs for dt), got {plan_horizon:g}")
        if plan_horizon > 0:
            if planner is None or not callable(planner):
                raise ValueError(f"plan_horizon={plan_horizon:g} needs a planner: a callable (host, start, horizon) "
                                 f"-> (N, K, 3) arcs, e.g. PatrolController().plan; got {planner!r}")
            if rule.name == "thesis":
                raise ValueError("fallback 'thesis' has no plans (the printed method certifies single commands); "
                                 "use fallback='safe_time' with plan_horizon, or plan_horizon=0")
        elif planner is not None:
            raise ValueError("planner is only used with plan_horizon > 0 (seconds of plan per packet); "
                             "pass plan_horizon or drop planner")
        if neighbours not in NEIGHBOURS:
            raise ValueError(f"neighbours must be one of {NEIGHBOURS}, got {neighbours!r}")
        if neighbours == "sent":
            check_sent_setting(env.unwrapped, rule.name)
        super().__init__(env)
        base = env.unwrapped
        self.neighbours = neighbours
        #: with ``neighbours="sent"``: the host's record of what each robot may be running
        self.commitments: Commitments | None = None
        self.plan_horizon = plan_horizon
        self.planner = planner
        self.fallback = fallback
        self.rule = rule
        self.filter = filter
        self.filter_params = filter_params
        self._margin = margin
        #: with the default margin and tracking noise (set at reset, from the host view)
        self._tracking: TrackingMargin | None = None
        self.last_report: SafeTimeReport | None = None
        #: the plans of the last packets sent (None without plans)
        self.last_plans: np.ndarray | None = None
        self._agent_index = {agent: i for i, agent in enumerate(base.possible_agents)}
        n = len(base.possible_agents)
        # the infos of robots the filter did not touch, and of fallbacks without a limiter
        self._all_false = np.zeros(n, dtype=bool)
        self._all_zero = np.zeros(n)
        self._no_limiter = np.full(n, -1)
        #: under delay (a scenario with max_delay > 0): what the host sent, for the tube
        self._sent: SentPackets | None = None
        #: the robots the closed-loop guard stopped in the last step (delay only)
        self.last_guarded = self._all_false
        # (" vs sent": certified against what was sent; short, the panels are narrow)
        base.render_title = (f"shield: {self.fallback_name}" + (" vs sent" if neighbours == "sent" else "")
                             + (f" + {filter}" if filter else ""))
        if plan_horizon > 0:
            base.render_title += (f", {plan_horizon:g} s plans" if neighbours == "sent"
                                  else f", plans of {plan_horizon:g} s")
        # the picture states what the fallback does, not the safe time it writes (0, inf)
        base.render_fallback = rule.picture

    @property
    def fallback_name(self) -> str:
        return self.rule.name

    @property
    def margin(self) -> float:
        """The margin (m) of the safe-time sets: the caller's, else ``Scenario.shield_margin``
        (with tracking noise, rules with ``certifies_tracking`` use :attr:`tracking_margin`
        instead: the same clearance at the horizon, less along shorter paths)."""
        if self._margin is not None:
            return self._margin
        return float(self.env.unwrapped.scenario.shield_margin)

    @property
    def tracking_margin(self) -> TrackingMargin | None:
        """With the default margin and tracking noise, the clearances that cover the tracking
        error as they grow along the path (:mod:`safetime_env.tracking_margin`), from the last
        reset; else None."""
        return self._tracking

    def tracking_for(self, host: HostView) -> TrackingMargin | None:
        """:attr:`tracking_margin` for this host view (the vector env's copies): None if the
        caller set ``margin`` (it is then the whole margin) or tracking is exact."""
        return None if self._margin is not None else TrackingMargin.of(host)

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None,
              ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        observations, infos = self.env.reset(seed=seed, options=options)
        self.last_report = None  # after the env's reset: a refused reset changes nothing
        self.last_plans = None
        self.last_guarded = self._all_false
        host = self.env.unwrapped.host_view()
        accel = None if host.a_max is None and host.alpha_max is None else (host.a_max, host.alpha_max)
        self._tracking = self.tracking_for(host)
        if self.neighbours == "sent":
            self.commitments = make_commitments(host, self.margin)
            self.commitments.reset(host.time, host.poses, host.walls, host.wall_radius)
        self._sent = (SentPackets(host.n_robots, host.dt, host.effect_delay, host.horizon, accel,
                                  host.dt / host.substeps, (float(np.max(host.v_max)), float(np.max(host.w_max))))
                      if host.certifies_timing and self.rule.certifies_delay else None)
        self._add_infos(infos, self._all_false, self._all_zero, self._all_false, self._all_false,
                        self._no_limiter, self._all_false)
        return observations, infos

    def step(self, actions: Mapping[str, np.ndarray]) -> tuple[
            dict[str, np.ndarray], dict[str, float], dict[str, bool], dict[str, bool], dict[str, dict[str, Any]]]:
        base = self.env.unwrapped
        if not base.agents:
            raise RuntimeError("SafeTimeShield.step() called before reset() or after the episode ended; "
                               "call reset() first")
        host = base.host_view()
        commands, _ = base.actions_to_commands(actions)

        active = failed = recovering = self._all_false
        correction = self._all_zero
        if self.filter == "cbf":
            assert self.filter_params is not None  # made in __init__ with filter="cbf"
            filtered, report = self._barrier_filter(
                host.poses, commands, radii=host.radii, walls=host.walls, v_max=host.v_max,
                w_max=host.w_max, dt=host.dt, wall_radius=host.wall_radius,
                params=self.filter_params.with_tracking_noise(host.tracking_noise, host.heading_noise),
            )
            active, correction, failed = report.active, report.correction, report.failed
            recovering = report.recovering
            # Keep the caller's action for robots the filter left alone (bit for bit).
            scaled = (filtered / host.limits).astype(np.float32)  # per robot for a mixed team
            new_actions = dict(actions)
            for i in np.flatnonzero(active | failed):
                agent = host.agents[i]
                if agent in new_actions:
                    new_actions[agent] = scaled[i]
            # The safe times must certify exactly what the env will execute: the float32
            # actions scaled back, not the float64 filter output.
            actions = new_actions
            commands, _ = base.actions_to_commands(actions)

        plans = self.packet_plans(host, commands)
        guarded = self._all_false
        if self.commitments is not None:
            full = np.array([np.asarray(actions[agent], dtype=np.float32) for agent in host.agents])
            choice = certify_against_sent(self.commitments, host, full, commands, plans, self.margin,
                                          lambda a: base.actions_to_commands(
                                              {agent: a[i] for i, agent in enumerate(host.agents)})[0])
            guarded = choice.changed
            if guarded.any():
                actions = dict(actions)
                for i in np.flatnonzero(guarded):
                    actions[host.agents[i]] = choice.actions[i]
            commands, plans = choice.commands, choice.plans
            sent = PacketTimes(choice.times, choice.limiter)
        else:
            sent = self._certify(host, commands, plans)
        if self._sent is not None:
            actions, commands, plans, sent, guarded = self._guard(host, actions, commands, plans, sent)
            self._sent.record(host.time, single_arc(commands) if plans is None else plans, sent.times)
        elif host.certifies_timing:
            # a rule that does not certify delay or inertia keeps the thesis's meaning: run on
            # at least until the next packet can arrive (the firmware's deadlines are strict)
            sent = replace(sent, times=np.maximum(sent.times, host.dt + host.effect_delay))
        if sent.report is not None:
            self.last_report = sent.report
        self.last_plans = plans
        self.last_guarded = guarded
        # valid by construction (kernel output or constants, fresh arrays every step)
        base.set_safe_times(sent.times, sent.ellipses, sent.limit_walls, plans=plans, check=False)

        observations, rewards, terminations, truncations, infos = self.env.step(actions)
        self._add_infos(infos, active, correction, failed, recovering,
                        self._no_limiter if sent.report is None and self.commitments is None else sent.limiter,
                        guarded)
        return observations, rewards, terminations, truncations, infos

    def _certify(self, host: HostView, commands: np.ndarray, plans: np.ndarray | None) -> PacketTimes:
        """The rule's safe times for these packets (:func:`certify_packets`)."""
        return certify_packets(self.rule, host, commands, plans, self.margin, self._sent, host.time,
                               tracking=self._tracking)

    def _guard(self, host: HostView, actions: Mapping[str, np.ndarray], commands: np.ndarray,
               plans: np.ndarray | None, sent: PacketTimes,
               ) -> tuple[Mapping[str, np.ndarray], np.ndarray, np.ndarray | None, PacketTimes, np.ndarray]:
        """:func:`guard_packets` on the actions of a dict; returns the actions, commands, plans
        and times to send and the robots whose command was slowed."""
        base = self.env.unwrapped
        agents = host.agents

        def to_commands(scaled: np.ndarray) -> np.ndarray:
            return base.actions_to_commands({agent: scaled[i] for i, agent in enumerate(agents)})[0]

        full = None if not _moving_short(host, commands, plans, sent).any() else np.array(
            [np.asarray(actions[agent], dtype=np.float32) for agent in agents])
        if full is None:
            return actions, commands, plans, sent, np.zeros(host.n_robots, dtype=bool)
        new, commands, plans, sent, changed = guard_packets(
            host, full, commands, plans, sent, lambda c, p: self._certify(host, c, p), to_commands)
        if changed.any():
            actions = dict(actions)
            for i in np.flatnonzero(changed):
                agent = agents[i]
                if agent in actions:
                    actions[agent] = new[i]
        return actions, commands, plans, sent, changed

    def packet_plans(self, host: HostView, commands: np.ndarray) -> np.ndarray | None:
        """The plans of the packets about to be sent with ``commands`` (N, 2) (None without
        plans: each packet carries its command); the vector env asks it too."""
        if self.planner is None:
            return None
        return build_plans(host, commands, self.plan_horizon, self.planner)

    def _add_infos(self, infos: dict[str, dict[str, Any]], active: np.ndarray, correction: np.ndarray,
                   failed: np.ndarray, recovering: np.ndarray, limiter: np.ndarray, guarded: np.ndarray) -> None:
        index = self._agent_index
        name = self.fallback_name
        active, correction, failed, recovering, limiter, guarded = (
            active.tolist(), correction.tolist(), failed.tolist(), recovering.tolist(),
            limiter.tolist(), guarded.tolist())  # Python scalars, one call each
        for agent, info in infos.items():
            i = index[agent]
            info["shield_fallback"] = name
            info["filter_active"] = active[i]
            info["filter_correction"] = correction[i]
            info["filter_failed"] = failed[i]
            info["filter_recovering"] = recovering[i]
            info["safe_time_limiter"] = limiter[i]
            info["delay_guard"] = guarded[i]

    def __str__(self) -> str:
        plan = f", plan_horizon={self.plan_horizon:g}" if self.plan_horizon > 0 else ""
        sent = ", neighbours=sent" if self.neighbours == "sent" else ""
        return f"SafeTimeShield<{self.fallback_name}, filter={self.filter}{plan}{sent}>({self.env})"


def certify_packets(rule: FallbackRule, host: HostView, commands: np.ndarray, plans: np.ndarray | None,
                    margin: float, sent: SentPackets | None, time: float | np.ndarray,
                    scene_size: int | None = None, tracking: TrackingMargin | None = None) -> PacketTimes:
    """The rule's safe times for these packets (the commands (N, 2), or their plans); with
    the host's memory ``sent`` (under delay or inertia, for rules that certify it) with the
    tube round each path (:mod:`safetime_env.delay`), the memory read at ``time`` (s, or
    (N,) per robot: the vector env's copies). ``scene_size``: the host view holds copies of
    a scene of that many robots (the vector env; ``None``: one scene, and a rule of one's own
    keeps its v0 signature). ``tracking``: the shield's default margin as clearances that grow
    along the path (:mod:`safetime_env.tracking_margin`): a rule that certifies them
    (``certifies_tracking``) gets them as tube widths in place of ``margin``, any other rule
    ``margin`` (which must then cover the tracking error at the horizon)."""
    paths = commands if plans is None else plans
    extra: dict[str, Any] = {} if scene_size is None else {"scene_size": scene_size}
    if not rule.certifies_tracking:
        tracking = None  # (``margin`` covers it)
    if sent is None and tracking is None:
        return rule.packets(host, paths, margin, **extra)
    tube = Tube.exact(host.n_robots) if sent is None else Tube.of(
        paths, sent.box_at(time), host.effect_delay, host.a_max, host.alpha_max, host.dt / host.substeps)
    if tracking is not None:
        margin = 0.0  # (the tube's widths carry the tracking error)
        tube = tube.with_tracking(tracking)
    return rule.packets(host, paths, margin, tube=tube, **extra)


def _moving_short(host: HostView, commands: np.ndarray, plans: np.ndarray | None, sent: PacketTimes) -> np.ndarray:
    """(N,) the moving robots whose safe time is below the window ``dt + D'``."""
    window = host.dt + host.effect_delay
    moving = (commands != 0.0).any(axis=1) if plans is None else (plans[..., :2] != 0.0).any(axis=(1, 2))
    return moving & (sent.times < window)


def guard_packets(host: HostView, actions: np.ndarray, commands: np.ndarray, plans: np.ndarray | None,
                  sent: PacketTimes, certify: Callable[[np.ndarray, np.ndarray | None], PacketTimes],
                  to_commands: Callable[[np.ndarray], np.ndarray],
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, PacketTimes, np.ndarray]:
    """The guard (:mod:`safetime_env.delay`, point 2): the firmware stops a robot at its
    safe time, so one shorter than a host period plus the delay bound (``dt + D'``,
    ``HostView.effect_delay``) stops it before its next packet can arrive. Such a robot
    gets its command slowed, to :data:`GUARD_SCALES` of it in turn (the same curve, a
    shorter lag and braking path), and is sent the fastest one certified for ``dt + D'``;
    failing that the slowest one if it moves at all; failing that ``v = omega = 0`` if its
    own command would not move either (a fast command cut short would leave the host
    assuming a fast robot), else its own command.

    ``actions`` (N, 2) float32: the actions of ``commands``; ``certify(commands, plans)``:
    the safe times of trial packets (:func:`certify_packets`); ``to_commands``: (N, 2)
    float32 actions -> commands (as the env turns actions into commands). Returns the
    actions (float32, the slowed ones changed), commands, plans and times to send and the
    robots whose command was slowed (the shield and the vector env share this)."""
    window = host.dt + host.effect_delay
    short = _moving_short(host, commands, plans, sent)
    if not short.any():
        return actions, commands, plans, sent, short
    n = commands.shape[0]
    best_scale = np.ones(n)
    best_ground = np.zeros(n)  # (the command itself, cut short, only if nothing better)
    options = []
    for factor in GUARD_SCALES:
        scaled = np.where(short[:, None], (actions * np.float32(factor)).astype(np.float32), actions)
        trial_commands = to_commands(scaled)
        trial_plans = None
        if plans is not None:  # every arc slowed alike; the first is the command exactly
            trial_plans = plans.copy()
            trial_plans[short, :, :2] *= factor
            trial_plans[:, 0, :2] = trial_commands
        tried = certify(trial_commands, trial_plans)
        # the fastest option certified for the window; failing that, the slowest that moves
        # (a fast command cut short would leave the host assuming a fast robot, E7)
        whole = tried.times >= window
        ground = np.where(whole, 1.0 + factor, factor * np.minimum(tried.times, window) / window)
        ground = np.where(whole | (factor <= GUARD_SCALES[-1]), ground, 0.0)
        better = short & (ground > best_ground)
        best_scale = np.where(better, factor, best_scale)
        best_ground = np.where(better, ground, best_ground)
        options.append((factor, trial_commands, trial_plans, tried))
    # nothing moves (every option's safe time is 0): send v = omega = 0, which is what the
    # robot does anyway, so that the host stops assuming it may be running that command
    still = short & (best_ground == 0.0) & (sent.times == 0.0)
    best_scale = np.where(still, 0.0, best_scale)
    options.append((0.0, np.zeros_like(commands), None if plans is None else plans * [0.0, 0.0, 1.0],
                    replace(sent, times=np.zeros_like(sent.times))))
    changed = best_scale != 1.0
    if not changed.any():
        return actions, commands, plans, sent, changed
    commands, plans, times = commands.copy(), None if plans is None else plans.copy(), sent.times.copy()
    limiter = sent.limiter.copy()
    ellipses = None if sent.ellipses is None else sent.ellipses.copy()
    walls = None if sent.limit_walls is None else sent.limit_walls.copy()
    actions = actions.copy()
    for factor, trial_commands, trial_plans, tried in options:
        pick = best_scale == factor
        if not pick.any():
            continue
        actions[pick] = (actions[pick] * np.float32(factor)).astype(np.float32)
        commands[pick] = trial_commands[pick]
        if plans is not None and trial_plans is not None:
            plans[pick] = trial_plans[pick]
        times[pick], limiter[pick] = tried.times[pick], tried.limiter[pick]
        if ellipses is not None and tried.ellipses is not None:
            ellipses[pick] = tried.ellipses[pick]
        if walls is not None and tried.limit_walls is not None:
            walls[pick] = tried.limit_walls[pick]
    report = None if sent.report is None else replace(sent.report, times=times, limiter=limiter)
    return actions, commands, plans, PacketTimes(times, limiter, ellipses, walls, report), changed
