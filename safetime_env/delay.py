"""Safe times under packet delay (E11 in docs/errata.md): what the host certifies when a packet
may take effect up to ``max_delay`` after its stamp, from a pose it does not know exactly.

The firmware (:mod:`safetime_env.firmware`, *Delay*) takes packet ``k`` (stamp ``t_k``, plan
``P_k``, safe time ``S_k``) into use at ``t_k + d``, ``d`` in ``[0, D]`` unknown to the host
(E7), and runs it until ``t_k + max(S_k, dt + D)``. Until then the robot runs whatever it
held: an earlier packet's arcs, or nothing. Two things make every motion safe:

1. **The tube** (this module). Let ``N(tau)`` be the nominal path, ``P_k`` from the tracked
   pose at ``t_k``, and ``X(tau)`` the path run. Every command the robot may run before the
   switch (the arcs of the packets whose motion window ``t_j + max(S_j, dt + D)`` reaches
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

2. **The closed-loop guard** (the shield). The firmware runs a packet for at least ``dt + D``
   (its closed-loop window: the next packet may take that long), whatever its safe time;
   the thesis leaves that window to the controller (Definition 15), and a filter certifies
   its command for ``dt`` from a pose it knows, neither of which holds under delay. So the
   shield sends ``v = omega = 0`` to every robot whose certified safe time is below ``dt +
   D``; standing still is always safe (each neighbour's safe time covers this robot's
   whole reachable set). Then every motion of every robot lies inside a certificate that
   was computed against every neighbour's reachable set, and no two bodies touch (Theorem
   3 without the controller's half). With ``max_delay = 0`` nothing here runs: the shield
   is today's, bit for bit.

Version history: v0 (initial, issue 14).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .plans import arc_start_times, as_plans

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
    the command box and the end of the motion window ``t_j + max(S_j, dt + D)`` of each of
    the last packets, enough to know every command a robot may still be running."""

    def __init__(self, n_robots: int, dt: float, max_delay: float, horizon: float) -> None:
        # a packet's window ends by t_j + max(S_j, dt + D), S_j <= L: older ones are over
        self.depth = int(math.ceil((max(horizon, dt + max_delay) + dt) / dt)) + 1
        self.n_robots = n_robots
        self.dt, self.max_delay = float(dt), float(max_delay)
        self.window_end = np.full((self.depth, n_robots), -np.inf)
        self.box = np.zeros((self.depth, n_robots, 4))
        self._next = 0

    def reset(self) -> None:
        self.window_end[:] = -np.inf
        self.box[:] = 0.0
        self._next = 0

    def record(self, stamp: float, plans: np.ndarray, safe_times: np.ndarray) -> None:
        """Remember the packets sent at ``stamp``: plans (N, K, 3) (single commands as
        :func:`~safetime_env.plans.single_arc`), their safe times (N,)."""
        row = self._next % self.depth
        self.window_end[row] = stamp + np.maximum(safe_times, self.dt + self.max_delay)
        self.box[row] = command_box(plans)
        self._next += 1

    def box_at(self, t: float) -> np.ndarray:
        """(N, 4) ``[v_lo, v_hi, w_lo, w_hi]``: every command a robot may run at or after
        ``t`` before its next packet takes effect (0 included: it may stand still)."""
        live = self.window_end > t                                  # (depth, N)
        box = np.where(live[..., None], self.box, 0.0)
        return np.stack((box[..., 0].min(axis=0), box[..., 1].max(axis=0),
                         box[..., 2].min(axis=0), box[..., 3].max(axis=0)), axis=1)


@dataclass(frozen=True)
class Tube:
    """Robot i's path is within ``offset[i] + growth[i] * mu`` (m) of its nominal path at
    ``mu`` seconds after the stamp (module docstring, point 1)."""

    offset: np.ndarray
    growth: np.ndarray

    @classmethod
    def of(cls, plans: np.ndarray, held: np.ndarray, max_delay: float) -> Tube:
        """The tube of the nominal ``plans`` (N, K, 3) (or (N, 2) commands) taken up to
        ``max_delay`` (s, or (N,)) late by robots that run commands in ``held`` (N, 4) boxes
        before (:meth:`SentPackets.box_at`)."""
        plans = as_plans(plans)
        n = plans.shape[0]
        d = np.broadcast_to(np.asarray(max_delay, dtype=float), (n,))  # (per robot: a test's many scenes)
        if not d.any():
            return cls(np.zeros(n), np.zeros(n))
        start = arc_start_times(plans)
        runs = start[:, 1:] > start[:, :-1]                # arcs of positive duration
        early = runs & (start[:, :-1] < d[:, None])        # ... that run within [0, D)
        v, w = plans[..., 0], plans[..., 1]
        # the nominal's own range within [0, D) (a plan of zero duration stands still: 0)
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
        growth = 2.0 * np.sin(np.minimum(d * dw, math.pi) / 2.0) * v_top
        return cls(offset, growth)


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
