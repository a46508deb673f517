"""Safe times under packet delay (E11 in docs/errata.md): what the host certifies when a packet
may take effect up to ``max_delay`` after its stamp, from a pose it does not know exactly.

The firmware (:mod:`safetime_env.firmware`, *Delay*) takes packet ``k`` (stamp ``t_k``, plan
``P_k``, safe time ``S_k``) into use at ``t_k + d``, ``d`` in ``[0, D]`` unknown to the host
(E7), and runs it until exactly ``t_k + S_k`` (strict deadlines: the env runs the firmware
with ``closed_loop=False`` under delay or inertia). (``D`` here is the scenario's
``max_delay`` rounded up to the sub-step grid, ``HostView.effect_delay``: a packet takes
effect at the first sub-step start after its arrival.) Until then the robot runs whatever it
held: an earlier packet's arcs, or nothing. Two things make every motion safe:

1. **The tube** (this module). Let ``N(tau)`` be the nominal path, ``P_k`` from the tracked
   pose at ``t_k``, and ``X(tau)`` the path run. Every command the robot may run before the
   switch (the arcs of the packets whose deadline ``t_j + S_j`` reaches
   past ``t_k``, and standing still) lies in a box the host knows from what it sent
   (:class:`SentPackets`); with ``dv``, ``dw`` the largest gaps between such a command and
   the nominal's arcs during ``[0, D]`` (``|v_c - v_n| <= dv``, ``|omega_c - omega_n| <= dw``),
   ``V_D`` the nominal's top ``|v|`` during ``[0, D]`` and ``V`` over the whole plan:

   * the heading at the switch is off by ``|phi| <= b = D dw``;
   * the position at the switch is off by at most ``a = D dv + V_D dw D^2 / 2``
     (``|X' - N'| <= int_0^d |v_c - v_n| + |v_n| |theta(s) - theta_N(s)| ds``);
   * after the switch the robot runs ``P_k`` from plan time ``d`` (the firmware picks arcs
     by time since the stamp), i.e. the nominal's remaining path moved rigidly by the
     switch's offset and turned by ``phi``; so for every ``tau >= t_k``

         |X(tau) - N(tau)|  <=  a + 2 sin(min(b, pi) / 2) V (tau - t_k)  =:  a + g (tau - t_k),

     which also bounds the time before the switch (then ``|X - N| <= a``).

   The kernel certifies a constant ``own_margin`` around robot i's own path
   (:func:`safetime_env.safetime.safe_times`), so the tube is cut into levels ``T_1 < ... <
   T_m = L``: with ``S_l`` the safe time at ``own_margin = a + g T_l``, every ``mu <
   min(S_l, T_l)`` is clear at the tube's true width, and ``S = max_l min(S_l, T_l)`` is never
   late (:func:`tube_levels`: ``dt + D`` doubled up to ``L``; one level when ``g = 0``).

2. **Strict deadlines, and the guard** (the firmware and the shield). The thesis's
   firmware runs a delivered packet for its whole period whatever its safe time, and leaves
   that closed-loop motion to the controller (Definition 15); a barrier filter certifies a
   command for ``dt`` from a pose it knows, neither of which holds under delay or inertia.
   So here the firmware stops a robot at its packet's safe time, however soon
   (:mod:`safetime_env.firmware`, *Strict deadlines*), and every motion of every robot lies
   inside a certificate computed against every neighbour's whole reachable set: no two
   bodies touch, whatever the controller does (Theorem 3 without the controller's half;
   standing still, or braking from a certified path, is always safe: each neighbour's safe
   time covers this robot's whole reachable set). A safe time below ``dt + D`` then stops
   the robot before its next packet can arrive; the shield's guard tries the same curve at
   half, a quarter, a tenth of the speed (``wrappers.safety.GUARD_SCALES``: a shorter lag
   and braking path, often a longer safe time) and sends whichever covers the most ground
   before the next packet. Rules that do not certify delay (``stop``, ``hold``, timeouts)
   send at least ``dt + D``, which is what they mean. With ``max_delay = 0`` and no inertia
   nothing here runs: the firmware and the shield are today's, bit for bit.

3. **Inertia** (E12; the scenario's ``a_max``, ``alpha_max``). The firmware moves the
   velocity towards its target by at most ``a h`` per sub-step (:mod:`safetime_env.firmware`,
   *Inertia*). Every velocity a robot runs lies in the hull of the commands it may hold
   (the box, which includes 0) and the nominal's arcs, so:

   * *lag*: after the switch and at each arc boundary the velocity trails the nominal's;
     the integral of the gap is at most ``J^2 / (2 a)`` with ``J`` the sum of the jumps
     (from the box to the first arc, then between arcs): added to the offset (``v``) and to
     the heading bound ``b`` (``omega``, with ``alpha_max``);
   * *braking*: "stop" (the deadline, a plan's end, a zero packet) brakes from a speed ``v
     <= V'`` (the box's and the plan's largest): the robot runs at most ``d_b = V'^2 / (2
     a)`` and stops within ``t_b = V' / a + h``. So the safe time means *the time by which
     braking must start*, and the kernel certifies, at each level, discs that hold the
     braking path (:mod:`safetime_env.braking`), each the point ``own_offset`` ahead of the
     path inflated by its radius (added to the tube's width; robots and walls) against each
     neighbour's set at the end of its stage (``own_time_shift``: the sets grow with time,
     walls stand still): :attr:`Tube.braking`, one disc ahead of the robot for any velocity
     it may run (a cone round its heading), and :attr:`Tube.known_braking`, the firmware's
     braking path in four staged discs from a single command's own velocity, which it runs
     exactly once the ramp from the box is over (:attr:`Tube.settle`: the gap shrinks by
     ``a h`` per sub-step from the switch). The shield takes the second only where both
     safe times reach ``settle``: then braking from any ``mu`` before the larger is
     certified, which a packet cut short needs. Every level and stage is a variant of one
     kernel call (independent copies of the scene). The host remembers a packet's
     velocities for ``t_b`` past its deadline (:class:`SentPackets`). Neighbours' reachable
     sets stay the kinematic ones (a sound superset: inertia only removes motions).

Version history: v0 (initial, issue 14); v1: braking as discs ahead of the robot
(``Tube.braking``, ``known_braking``, ``settle``; :mod:`safetime_env.braking`); v2: tracking
error as tube widths (``Tube.with_tracking``, ``exact``, ``widths``; the shield's default
margin, :mod:`safetime_env.tracking_margin`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from .braking import BrakingStages, cone_stage, known_stages
from .plans import arc_start_times, as_plans

if TYPE_CHECKING:
    from .tracking_margin import TrackingMargin

__all__ = ["SentPackets", "Tube", "tube_levels", "command_box"]


def command_box(plans: np.ndarray, t0: float | np.ndarray = 0.0, t1: float | np.ndarray = math.inf,
                ) -> np.ndarray:
    """(N, 4) ``[v_lo, v_hi, w_lo, w_hi]`` over the arcs of ``plans`` (N, K, 3) that run for a
    positive time within ``[t0, t1)`` seconds since the stamp (and 0: after a plan the robot
    stands still; NaN-free: a plan with no such arc gives the zero box)."""
    start = arc_start_times(plans)
    t0 = np.broadcast_to(np.asarray(t0, dtype=float), (plans.shape[0],))[:, None]
    t1 = np.broadcast_to(np.asarray(t1, dtype=float), (plans.shape[0],))[:, None]
    runs = (start[:, 1:] > start[:, :-1]) & (start[:, :-1] < t1) & (start[:, 1:] > t0)
    v, w = plans[..., 0], plans[..., 1]
    return np.stack((np.where(runs, v, 0.0).min(axis=1).clip(max=0.0),
                     np.where(runs, v, 0.0).max(axis=1).clip(min=0.0),
                     np.where(runs, w, 0.0).min(axis=1).clip(max=0.0),
                     np.where(runs, w, 0.0).max(axis=1).clip(min=0.0)), axis=1)


class SentPackets:
    """The host's memory of what it sent (E7: it does not know what arrived): per robot,
    the command box and the deadline ``t_j + S_j`` of each of the last packets (plus, with
    inertia, the time it takes to brake from the box's fastest command), enough to know
    every velocity a robot may still be running."""

    def __init__(self, n_robots: int, dt: float, max_delay: float, horizon: float,
                 accel: tuple[float | None, float | None] | None = None, h: float = 0.0,
                 limits: tuple[float, float] = (0.0, 0.0)) -> None:
        self.accel = accel
        self.h = float(h)
        linger = self._linger(np.array([[-limits[0], limits[0], -limits[1], limits[1]]]))[0]
        # a packet runs until t_j + S_j, then brakes for linger; S_j <= L: older ones are over
        self.depth = int(math.ceil((max(horizon, dt + max_delay) + linger + dt) / dt)) + 1
        self.n_robots = n_robots
        self.dt, self.max_delay = float(dt), float(max_delay)
        self.window_end = np.full((self.depth, n_robots), -np.inf)
        self.box = np.zeros((self.depth, n_robots, 4))
        self._next = 0

    def _linger(self, box: np.ndarray) -> np.ndarray:
        """(N,) s: how long after its window a robot may still move with a box's velocities
        (braking: |v| / a_max, |omega| / alpha_max, plus a sub-step; 0 in the instant model)."""
        if self.accel is None:
            return np.zeros(box.shape[0])
        out = np.zeros(box.shape[0])
        for rate, lo, hi in ((self.accel[0], 0, 1), (self.accel[1], 2, 3)):
            if rate is not None:
                out = np.maximum(out, np.maximum(-box[:, lo], box[:, hi]) / rate)
        return np.where(out > 0, out + self.h, 0.0)

    def reset(self, rows: np.ndarray | None = None) -> None:
        """Forget everything sent (``rows``: only to those robots, e.g. one copy of the
        vector env starting a new episode; :meth:`box_at` takes min and max over the
        memory, so the slots' order does not matter)."""
        if rows is None:
            self.window_end[:] = -np.inf
            self.box[:] = 0.0
            self._next = 0
            return
        self.window_end[:, rows] = -np.inf
        self.box[:, rows] = 0.0

    def record(self, stamp: float | np.ndarray, plans: np.ndarray, safe_times: np.ndarray) -> None:
        """Remember the packets sent at ``stamp`` (s, or (N,) per robot: the vector env's
        copies have their own times): plans (N, K, 3) (single commands as
        :func:`~safetime_env.plans.single_arc`), their safe times (N,)."""
        row = self._next % self.depth
        box = command_box(plans)
        # (strict deadlines: a packet runs until its stamp + safe time; then it brakes)
        self.window_end[row] = stamp + safe_times + self._linger(box)
        self.box[row] = box
        self._next += 1

    def box_at(self, t: float | np.ndarray) -> np.ndarray:
        """(N, 4) ``[v_lo, v_hi, w_lo, w_hi]``: every velocity a robot may run at or after
        ``t`` (s, or (N,) per robot) before its next packet takes effect (0 included: it
        may stand still)."""
        live = self.window_end > t                                  # (depth, N)
        box = np.where(live[..., None], self.box, 0.0)
        return np.stack((box[..., 0].min(axis=0), box[..., 1].max(axis=0),
                         box[..., 2].min(axis=0), box[..., 3].max(axis=0)), axis=1)


@dataclass(frozen=True)
class Tube:
    """Robot i's path is within ``offset[i] + growth[i] * mu`` (m) of its nominal path at
    ``mu`` seconds after the stamp (module docstring, point 1), and from any point of it the
    robot stops within ``brake_distance[i]`` (m) and ``brake_time[i]`` (s) (point 3; 0 in
    the instant model); the neighbours' sets are within ``set_offset[i] + set_growth[i] *
    mu`` of those computed (tracking error, :meth:`with_tracking`; in robot i's pairs, not
    at walls)."""

    offset: np.ndarray
    growth: np.ndarray
    brake_distance: np.ndarray
    brake_time: np.ndarray
    #: the discs of braking from any velocity the robot may run (None: no braking, the
    #: instant model; :func:`safetime_env.braking.cone_stage`)
    braking: BrakingStages | None = None
    #: the discs of braking from the nominal command exactly (single commands;
    #: :func:`safetime_env.braking.known_stages`), which hold once braking starts at or
    #: after ``settle`` (N,) s after the stamp (inf: never known, e.g. a plan)
    known_braking: BrakingStages | None = None
    settle: np.ndarray | None = None
    set_offset: np.ndarray | None = None
    set_growth: np.ndarray | None = None

    @classmethod
    def exact(cls, n: int) -> Tube:
        """The tube of ``n`` robots that run their nominal paths exactly, in the instant model."""
        return cls(np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n))

    def with_tracking(self, margin: TrackingMargin) -> Tube:
        """This tube widened by the clearances that cover tracking error
        (:mod:`safetime_env.tracking_margin`): the robot's own path by ``own_offset +
        own_growth mu``, the neighbours' sets by ``set_offset + set_growth mu``."""
        n = len(self.offset)
        set_offset = np.broadcast_to(margin.set_offset, (n,))
        set_growth = np.broadcast_to(np.asarray(margin.set_growth, dtype=float), (n,))
        if self.set_offset is not None and self.set_growth is not None:
            set_offset, set_growth = self.set_offset + set_offset, self.set_growth + set_growth
        return replace(self, offset=self.offset + margin.own_offset, growth=self.growth + margin.own_growth,
                       set_offset=set_offset, set_growth=set_growth)

    def widths(self, levels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(len(levels), N) the tube's widths at each level ``T``: round the robot's pairs
        (its path's and its neighbours' sets') and from walls (its path's)."""
        walls = self.offset[None, :] + self.growth[None, :] * levels[:, None]
        if self.set_offset is None or self.set_growth is None:
            return walls, walls
        return walls + self.set_offset[None, :] + self.set_growth[None, :] * levels[:, None], walls

    @property
    def grows(self) -> bool:
        """Some width grows along the path (the kernel then certifies it by levels)."""
        return bool(self.growth.any() or (self.set_growth is not None and self.set_growth.any()))

    @classmethod
    def of(cls, plans: np.ndarray, held: np.ndarray, max_delay: float | np.ndarray,
           a_max: float | None = None, alpha_max: float | None = None, h: float = 0.0) -> Tube:
        """The tube of the nominal ``plans`` (N, K, 3) (or (N, 2) commands) taken up to
        ``max_delay`` (s, or (N,)) late by robots that run commands in ``held`` (N, 4) boxes
        before (:meth:`SentPackets.box_at`), with the acceleration bounds ``a_max``,
        ``alpha_max`` (None: instant) and the firmware's sub-step ``h`` (s)."""
        plans = as_plans(plans)
        n = plans.shape[0]
        d = np.broadcast_to(np.asarray(max_delay, dtype=float), (n,))  # (per robot: a test's many scenes)
        start = arc_start_times(plans)
        runs = start[:, 1:] > start[:, :-1]                # arcs of positive duration
        early = runs & (start[:, :-1] <= d[:, None])       # ... running at some time in [0, D]
        v, w = plans[..., 0], plans[..., 1]
        # the nominal's own range within [0, D] (a plan of zero duration stands still: 0)
        nv_lo = np.where(early, v, np.inf).min(axis=1)
        nv_hi = np.where(early, v, -np.inf).max(axis=1)
        nw_lo = np.where(early, w, np.inf).min(axis=1)
        nw_hi = np.where(early, w, -np.inf).max(axis=1)
        still = ~early.any(axis=1)
        nv_lo, nv_hi, nw_lo, nw_hi = (np.where(still, 0.0, x) for x in (nv_lo, nv_hi, nw_lo, nw_hi))
        dv = np.maximum(held[:, 1] - nv_lo, nv_hi - held[:, 0]).clip(min=0.0)
        dw = np.maximum(held[:, 3] - nw_lo, nw_hi - held[:, 2]).clip(min=0.0)
        v_window = np.maximum(np.abs(nv_lo), np.abs(nv_hi))
        v_top = np.where(runs, np.abs(v), 0.0).max(axis=1)
        offset = d * dv + v_window * dw * d * d / 2.0
        heading = d * dw
        zero = np.zeros(n)
        brake_distance, brake_time = zero, zero
        braking: BrakingStages | None = None
        known: BrakingStages | None = None
        settle: np.ndarray | None = None
        if a_max is not None or alpha_max is not None:
            # the velocity lags the nominal's after the switch and at every arc boundary: the
            # lag's integral is at most (sum of the jumps)^2 / (2 a) (point 3)
            # (boundaries inside the plan, zero-length arcs included: a sound total variation)
            inside = start[:, 1:-1] < start[:, -1:]
            jumps_v = dv + np.where(inside, np.abs(np.diff(v, axis=1)), 0.0).sum(axis=1)
            jumps_w = dw + np.where(inside, np.abs(np.diff(w, axis=1)), 0.0).sum(axis=1)
            if a_max is not None:
                offset = offset + jumps_v ** 2 / (2.0 * a_max)
                speed = np.maximum(v_top, np.maximum(np.abs(held[:, 0]), np.abs(held[:, 1])))
                brake_distance = speed ** 2 / (2.0 * a_max)
                brake_time = np.where(speed > 0, speed / a_max + h, 0.0)
            if alpha_max is not None:
                heading = heading + jumps_w ** 2 / (2.0 * alpha_max)
            if a_max is not None:
                # every velocity it may run: the hull of the box and the nominal's arcs
                v_range = np.stack((np.minimum(held[:, 0], np.where(runs, v, np.inf).min(axis=1)),
                                    np.maximum(held[:, 1], np.where(runs, v, -np.inf).max(axis=1))), axis=1)
                w_range = np.stack((np.minimum(held[:, 2], np.where(runs, w, np.inf).min(axis=1)),
                                    np.maximum(held[:, 3], np.where(runs, w, -np.inf).max(axis=1))), axis=1)
                braking = cone_stage(brake_distance, brake_time, v_range, w_range, heading, alpha_max, h)
                # a single command: its velocity is the command once the ramp from the box
                # is over (the gap shrinks by a h per sub-step, exactly, from the switch)
                single = runs.sum(axis=1) <= 1
                with np.errstate(divide="ignore", invalid="ignore"):
                    ramp = np.ceil(dv / (a_max * h) * (1.0 + 1e-12)) + 1.0
                    if alpha_max is not None:
                        ramp = np.maximum(ramp, np.ceil(dw / (alpha_max * h) * (1.0 + 1e-12)) + 1.0)
                settle = np.where(single, d + ramp * h, np.inf)
                if h > 0.0 and single.any():  # (h = 0: no sub-steps to follow)
                    # the command of the arc that runs (a first arc of 0 s never does)
                    running = np.take_along_axis(plans[..., :2], np.argmax(runs, axis=1)[:, None, None],
                                                 axis=1)[:, 0]
                    known = known_stages(np.where(runs.any(axis=1, keepdims=True), running, 0.0), a_max, alpha_max,
                                         h, heading)
        growth = 2.0 * np.sin(np.minimum(heading, math.pi) / 2.0) * v_top
        return cls(offset, growth, brake_distance, brake_time, braking, known, settle)

    @property
    def any(self) -> bool:
        """Some robot's path is uncertain or it brakes (else the kernel's plain times hold)."""
        return bool(self.offset.any() or self.brake_distance.any() or self.grows
                    or (self.set_offset is not None and self.set_offset.any()))


def tube_levels(first: float, horizon: float) -> np.ndarray:
    """The tube's levels ``T_l``: ``first`` (``dt + D``, the shortest safe time the guard
    keeps) doubled until the horizon, then the horizon."""
    levels = []
    t = max(float(first), 1e-9)
    while t < horizon:
        levels.append(t)
        t *= 2.0
    levels.append(float(horizon))
    return np.array(levels)
