"""Commitments: certify a packet against the plans the host sent, not the neighbours' reachable sets.

The reachable-set certificate (:mod:`safetime_env.safetime`) assumes a neighbour may be
anywhere its limits allow. The host knows more: it sent every packet, so a robot can only be
running one of the packets sent to it (and then standing where that packet's plan stops it),
or standing where it started. This module keeps that record and certifies new packets
against it (issue 15; ``SafeTimeShield(..., neighbours="sent")``).

The invariant
=============

For every robot ``i`` the host keeps its *commitments* ``C_i``: the motions, in absolute
time, that robot ``i`` may be executing. A commitment is a packet's plan from the robot's
tracked pose at the packet's stamp ``t_k``, run until ``t_k + S`` (its safe time), after
which the robot stands still for ever; at reset each robot's one commitment is to stand
where it is. The invariant: **for every pair of robots, every commitment of one and every
commitment of the other keep the two discs apart at every time** (``r_i + r_j + margin``).
The robots then never touch, in open loop or closed loop, whatever the channel does:

* a robot runs the last packet it received (:mod:`safetime_env.firmware`), whose motion is
  in ``C_i`` (with zero delay a packet takes effect at its stamp or never);
* a new packet ``p`` for robot i is sent only if its motion keeps clear of every
  commitment of every other robot; then ``p`` joins ``C_i``. So every pair of commitments
  is covered by the newer of the two packets;
* the packets of one period are certified in *rounds*: a robot's round is one more than
  that of every robot of lower index whose path may come within reach of its own
  (:meth:`Commitments.interacting`, bounding boxes of the paths), and each round is
  certified against the record that holds the earlier rounds' new packets. Two robots of
  one round cannot meet; of two that can, the later one's packet is the newer. (A first
  version certified one period's packets against each other's *swept prefix*, all at once:
  two robots queueing one behind the other then blocked each other for ever.)
* stopping is no longer free: a commitment ends with the robot standing at ``P_i(S)`` for
  ever, and another robot's older commitment may cross that point later. So the safe time
  ``S`` must keep the *standing tail* clear too; that condition is not monotone in ``S``,
  so it is searched on the sub-step grid;
* a robot for which no new packet can be certified is sent its *continuation*: the rest of
  a commitment it may be executing, cut at that commitment's deadline. Its motion is that
  commitment's, so nothing new joins ``C_i`` and the invariant holds. Every robot has one
  (a robot always executes some commitment), so the host can always send something safe.

``C_i`` shrinks by observation: with exact tracking the host sees where robot i is, and a
commitment whose motion puts the robot elsewhere now (by more than ``tolerance``) is not
the one it runs (and can never become it: packets only take effect at their stamps), so it
is dropped. A robot at no commitment's pose is a RuntimeError: the host lost track of it.

Checking continuous time on a grid
==================================

Every motion is sampled on the firmware's sub-step grid ``g = dt / substeps``: every
stamp and every arc boundary lies on it, so between two samples each robot runs one arc,
and pymunk moves it along that arc's chord (E9: the chord's velocity lands on the arc's
end). Two robots on their chords at once move linearly relative to each other, so the
least distance over the interval is a point's distance to a segment (exact); a standing
robot's distance to the other's chord likewise. Each robot's arc strays from its chord by
at most the sagitta ``v_max w_max g^2 / 8`` (0.3 mm in the corridor), which the clearance
pays, so the check holds for the ideal arcs as well as for pymunk's chords. The clearance
is ``r_i + r_j + margin + 2 tolerance`` plus the two sagittas (one for a standing robot);
from walls (the certified kernel on each robot alone) ``r_i + wall_radius + margin +
tolerance``.
The ``2 tolerance`` covers how far each robot may be from its commitment's prediction
(the physics' integration error, float32 actions, a continuation run from where the
robot truly is): the pruning allows half of it in position and half through the heading
(:attr:`Commitments.heading_tolerance`).

Scope: exact tracking, no delay, no inertia (each would let the robot leave the predicted
motion; :class:`Commitments` refuses them with a ValueError naming the setting). Mixed
teams: per-robot radii and limits.

Version history: v0 (initial, issue 15).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .backend import default_backend
from .planning import cut_plans, remaining_plan
from .plans import padded, poses_along_each

__all__ = ["Commitments", "Certificate", "DEFAULT_TOLERANCE"]

#: Distance (m) a robot may be from its commitment's prediction (and the pruning's slack);
#: pymunk follows a plan to about 1e-6 m over 3 s (tests/test_planning.py).
DEFAULT_TOLERANCE = 1e-3
#: Pairs per distance block: the standing tails compare every sample with every later one.
_PAIR_CHUNK = 64


@dataclass(frozen=True)
class Certificate:
    """What :meth:`Commitments.certify` found for each option: ``times`` (O, N) the largest
    certified safe time (s, on the grid, ``-1`` none at all), ``limiter`` (O, N) the robot
    that limits it (-1: the horizon or the walls, -2: the walls)."""

    times: np.ndarray
    limiter: np.ndarray


class Commitments:
    """The host's record of what each robot may be running, and the certificate against it.

    ``n`` robots, host period ``dt`` with ``substeps`` sub-steps (the grid ``g``),
    ``horizon`` L (s): the longest safe time; ``radii`` and ``v_max`` (N,); ``margin`` (m)
    added to every pair's clearance; ``tolerance`` (m) as in the module docstring.

    Example::

        >>> import numpy as np
        >>> from safetime_env.commitments import Commitments
        >>> c = Commitments(2, dt=0.2, substeps=5, horizon=2.0, radii=np.full(2, 0.05), v_max=np.full(2, 0.3),
        ...                 w_max=np.full(2, 6.0))
        >>> c.reset(0.0, np.array([[0.0, 0.0, 0.0], [1.0, 0.0, np.pi]]))
        >>> plans = np.array([[[0.3, 0.0, 2.0]], [[0.0, 0.0, 2.0]]])   # robot 0 drives at robot 1
        >>> cert = c.certify(0.0, np.array([[0.0, 0.0, 0.0], [1.0, 0.0, np.pi]]), plans[None])
        >>> float(cert.times[0, 0]) < 3.0, float(cert.times[0, 1])   # 0 stops short; 1 stands: L
        (True, 2.0)
    """

    def __init__(self, n: int, *, dt: float, substeps: int, horizon: float, radii: np.ndarray,
                 v_max: np.ndarray, w_max: np.ndarray, margin: float = 0.0,
                 tolerance: float = DEFAULT_TOLERANCE) -> None:
        self.n = int(n)
        self.dt = float(dt)
        # the check grid is the firmware's sub-steps: every stamp and arc boundary lies on
        # it, so between two samples each robot runs one arc (pymunk: its chord)
        self.g = float(dt) / int(substeps)
        self.steps = int(np.floor(float(horizon) / self.g + 1e-9))  # samples 0 .. steps
        self.horizon = self.steps * self.g
        self.radii = np.broadcast_to(np.asarray(radii, dtype=float), (self.n,)).copy()
        self.v_max = np.broadcast_to(np.asarray(v_max, dtype=float), (self.n,)).copy()
        self.w_max = np.broadcast_to(np.asarray(w_max, dtype=float), (self.n,)).copy()
        #: (N,) how far a robot's arc between two samples strays from its chord (the
        #: sagitta v w g^2 / 8: pymunk runs the chord, the ideal robot the arc)
        self.sagitta = self.v_max * self.w_max * self.g**2 / 8.0
        self.margin = float(margin)
        self.tolerance = float(tolerance)
        self._grid = np.arange(self.steps + 1) * self.g
        self.owner = np.zeros(0, dtype=np.intp)
        self.stamp = np.zeros(0)
        self.start = np.zeros((0, 3))
        self.plans = np.zeros((0, 1, 3))
        self._cache: tuple[float, np.ndarray] | None = None

    # -- the record ---------------------------------------------------------------------

    def reset(self, time: float, poses: np.ndarray, walls: np.ndarray | None = None,
              wall_radius: float = 0.0) -> None:
        """Every robot's one commitment: stand at ``poses`` (N, 3) from ``time`` on. Robots
        that overlap each other or a wall (segments (M, 2, 2), ``wall_radius`` thick) are a
        ValueError naming them: the physics would push them apart, off every commitment."""
        xy = np.asarray(poses, dtype=float)[:, :2]
        gap = np.hypot(*(xy[:, None] - xy[None]).transpose(2, 0, 1)) - (self.radii[:, None] + self.radii[None])
        np.fill_diagonal(gap, np.inf)
        if (gap < 0.0).any():
            i, j = (int(k) for k in np.argwhere(gap < 0.0)[0])
            raise ValueError(f"robots {i} and {j} overlap at the start ({-gap[i, j]:.3g} m): commitments need a "
                             "collision-free start")
        if walls is not None and len(walls):
            w = np.asarray(walls, dtype=float).reshape(-1, 2, 2)
            d = _point_chord(xy[:, None, :], w[None, :, 0], w[None, :, 1]) - self.radii[:, None] - wall_radius
            if (d < 0.0).any():
                i, m = (int(k) for k in np.argwhere(d < 0.0)[0])
                raise ValueError(f"robot {i} overlaps wall {m} at the start ({-d[i, m]:.3g} m): commitments need "
                                 "a collision-free start")
        self._cache = None
        self.owner = np.arange(self.n)
        self.stamp = np.full(self.n, float(time))
        self.start = np.array(poses, dtype=float)
        self.plans = np.zeros((self.n, 1, 3))

    @property
    def count(self) -> np.ndarray:
        """(N,) commitments per robot."""
        return np.bincount(self.owner, minlength=self.n)

    def predicted(self, time: float) -> np.ndarray:
        """(C, 3) where each commitment puts its robot at ``time``."""
        return self.positions(time, np.zeros(1))[:, 0]

    def positions(self, time: float, offsets: np.ndarray) -> np.ndarray:
        """(C, T, 3) each commitment's poses at ``time + offsets`` (T,)."""
        t = np.maximum(float(time) + offsets[None, :] - self.stamp[:, None], 0.0)
        return poses_along_each(self.start, self.plans, t)

    def _old_positions(self, time: float) -> np.ndarray:
        """(C, T, 2) every commitment's positions on the grid from ``time``, kept for the
        step (the record only grows within one: :meth:`record` appends)."""
        cached = self._cache
        if cached is None or cached[0] != time or cached[1].shape[0] > self.owner.size:
            cached = (time, self.positions(time, self._grid)[..., :2])
        elif cached[1].shape[0] < self.owner.size:
            t = np.maximum(float(time) + self._grid[None, :] - self.stamp[cached[1].shape[0]:, None], 0.0)
            extra = poses_along_each(self.start[cached[1].shape[0]:], self.plans[cached[1].shape[0]:], t)[..., :2]
            cached = (time, np.concatenate((cached[1], extra)))
        self._cache = cached
        return cached[1]

    @property
    def heading_tolerance(self) -> float:
        """The pruning's slack on headings (rad): a heading off by this turns a path of the
        longest length ``v_max L`` by half of ``tolerance`` at its end."""
        return self.tolerance / (2.0 * max(float(self.v_max.max()) * self.horizon, self.tolerance))

    def observe(self, time: float, poses: np.ndarray) -> np.ndarray:
        """Drop the commitments that disagree with the tracked ``poses`` (N, 3) at ``time``
        by more than half of ``tolerance`` (or :attr:`heading_tolerance`); returns (N,)
        the index (into the record) of each robot's nearest remaining one (the newest on
        ties). Its continuation, run from the robot's true pose, stays within the
        tolerance of it: half from the position, half from the heading. (A robot that then
        strays beyond the pruning's slack is a RuntimeError, never a contact: the pair
        clearances pay the whole tolerance per robot.)"""
        pred = self.predicted(time)
        actual = poses[self.owner]
        off = np.hypot(pred[:, 0] - actual[:, 0], pred[:, 1] - actual[:, 1])
        turn = np.abs(np.angle(np.exp(1j * (pred[:, 2] - actual[:, 2]))))
        keep = (off <= 0.5 * self.tolerance) & (turn <= self.heading_tolerance)
        lost = np.setdiff1d(np.arange(self.n), self.owner[keep])
        if lost.size:
            i = int(lost[0])
            mine = self.owner == i
            raise RuntimeError(
                f"robot {i} is at {poses[i].round(4).tolist()}, where no packet the host sent it puts it "
                f"(nearest commitment {float(off[mine].min()):.2e} m, {float(turn[mine].min()):.2e} rad off; "
                f"allowed {0.5 * self.tolerance:g} m, {self.heading_tolerance:.2e} rad): "
                "the host lost track of it (a contact, tracking noise, delay or inertia?)")
        self._keep(keep)
        # the nearest by the distance its motion may end up from the robot's (records are
        # in time order, so a stable sort by that leaves the newest last among equals)
        score = (off + turn * float(self.v_max.max()) * self.horizon)[keep]
        order = np.lexsort((-score, self.owner))  # by robot, then farthest first
        owners = self.owner[order]
        last = np.flatnonzero(np.append(owners[1:] != owners[:-1], True))  # each robot's last
        nearest = np.full(self.n, -1)
        nearest[owners[last]] = order[last]
        return nearest

    def _keep(self, keep: np.ndarray) -> None:
        self._cache = None
        self.owner, self.stamp = self.owner[keep], self.stamp[keep]
        self.start, self.plans = self.start[keep], self.plans[keep]

    def record(self, time: float, poses: np.ndarray, plans: np.ndarray, times: np.ndarray,
               new: np.ndarray) -> None:
        """Add the packets of robots ``new`` (N,) bool sent at ``time`` from ``poses`` with
        ``plans`` (N, K, 3) and safe ``times`` (N,) (the robots not in ``new`` were sent
        continuations: nothing new)."""
        if not new.any():
            return
        rows = np.flatnonzero(new)
        cut = cut_plans(np.asarray(plans, dtype=float)[rows], np.minimum(times[rows], self.horizon))
        # a robot told to stand where it already stands for ever commits nothing new (else
        # a robot standing still would add one commitment per period, never pruned)
        still = ~np.any((cut[:, :, :2] != 0.0) & (cut[:, :, 2:] > 0.0), axis=(1, 2))
        if still.any():
            old_still = ~np.any((self.plans[:, :, :2] != 0.0) & (self.plans[:, :, 2:] > 0.0), axis=(1, 2))
            here = np.asarray(poses, dtype=float)[rows, :2]
            same = ((self.owner[None, :] == rows[:, None]) & old_still[None, :]
                    & np.all(self.start[None, :, :2] == here[:, None, :], axis=2)
                    & (self.stamp[None, :] <= float(time)))
            keep = ~(still & same.any(axis=1))
            rows, cut = rows[keep], cut[keep]
            if not rows.size:
                return
        width = max(cut.shape[1], self.plans.shape[1])
        self.owner = np.concatenate((self.owner, rows))
        self.stamp = np.concatenate((self.stamp, np.full(rows.size, float(time))))
        self.start = np.concatenate((self.start, np.asarray(poses, dtype=float)[rows]))
        self.plans = np.concatenate((padded(self.plans, width), padded(cut, width)))

    def continuation(self, time: float, index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The continuation of the commitments ``index`` (N,): plans (N, K, 3), the rest of
        each from ``time`` (finished arcs dropped; the first arc is the one running), and
        their safe times (s): the time left to each one's stop (0: it stands)."""
        rest = remaining_plan(self.plans[index], float(time) - self.stamp[index])
        # the arcs of duration 0 (finished, or never reached) to the back, in a stable order:
        # the first arc is the one running
        order = np.argsort(rest[:, :, 2] <= 0.0, axis=1, kind="stable")
        arcs = np.take_along_axis(rest, order[:, :, None], axis=1)
        left = arcs[:, :, 2].sum(axis=1)
        arcs[left <= 0.0] = 0.0
        return arcs, left

    # -- the certificate ----------------------------------------------------------------

    def sample(self, poses: np.ndarray, options: np.ndarray) -> np.ndarray:
        """(O, N, T, 2) the positions on the grid of each option's plan (``options`` (O, N,
        K, 3), or one (N, K, 3)) from ``poses`` (N, 3)."""
        opts = np.asarray(options, dtype=float)
        opts = opts[None] if opts.ndim == 3 else opts
        n_opt = opts.shape[0]
        path = poses_along_each(np.tile(poses, (n_opt, 1)), opts.reshape(n_opt * self.n, *opts.shape[2:]),
                                np.broadcast_to(self._grid, (n_opt * self.n, self.steps + 1)))[..., :2]
        return path.reshape(n_opt, self.n, self.steps + 1, 2)

    def certify(self, time: float, poses: np.ndarray, options: np.ndarray, walls: np.ndarray | None = None,
                robots: np.ndarray | None = None, path: np.ndarray | None = None) -> Certificate:
        """The largest safe time of each option's plan (``options`` (O, N, K, 3), each from
        ``poses`` (N, 3) at ``time``) against every other robot's commitments, capped by
        ``walls`` (O, N) (the walls' safe times, s; None: no walls) and the horizon; on the
        grid, -1 where not even standing still is safe. ``robots`` (N,) bool: certify only
        these (the others' rows are -1). ``path``: :meth:`sample` of the options, if the
        caller has it."""
        grid = self._grid
        steps = self.steps
        path = self.sample(poses, options) if path is None else path             # (O, N, T, 2)
        n_opt = path.shape[0]
        mask = np.ones(self.n, dtype=bool) if robots is None else np.asarray(robots, dtype=bool)
        old = self._old_positions(time)                                          # (C, T, 2)
        ok = np.ones((n_opt, self.n, steps + 1), dtype=bool)
        limiter = np.full((n_opt, self.n, steps + 1), -1)

        base = self.radii + self.tolerance  # per robot: its radius and its slack
        for o, i, c in self._near_pairs(path, old, self.owner, mask):
            j = self.owner[c]
            moving = base[i] + base[j] + self.margin + self.sagitta[i] + self.sagitta[j]
            standing = base[i] + base[j] + self.margin + self.sagitta[j]
            a, b = path[o, i], old[c]                                                  # (P, T, 2)
            run = np.logical_and.accumulate(_run_gaps(a, b) >= moving[:, None], axis=1)
            upto = run.sum(axis=1)  # (the run holds for the first upto samples)
            self._combine(ok, limiter, o, i, j, run & self._tail_clear(a, b, standing, upto))

        times = np.where(ok, grid, -1.0)
        if walls is not None:
            times = np.where(grid[None, None, :] <= np.asarray(walls)[..., None] + 1e-9, times, -1.0)
        best = np.argmax(times, axis=2)
        out = np.take_along_axis(times, best[..., None], axis=2)[..., 0]
        # the limiter: what forbids the grid time after the best one
        after = np.minimum(best + 1, steps)
        lim = np.take_along_axis(limiter, after[..., None], axis=2)[..., 0]
        if walls is not None:
            lim = np.where((lim < 0) & (out < self.horizon), -2, lim)
        lim = np.where(out >= self.horizon, -1, lim)
        out[:, ~mask] = -1.0
        return Certificate(out, lim)

    def interacting(self, path: np.ndarray) -> np.ndarray:
        """(N, N) bool: the robots some of whose options' paths (``path`` (O, N, T, 2),
        :meth:`sample`) come within reach of each other's within the horizon: packets of
        robots that do not interact need no check against each other."""
        lo, hi = path.min(axis=(0, 2)), path.max(axis=(0, 2))
        gap = np.maximum(lo[None, :] - hi[:, None], lo[:, None] - hi[None, :])   # (N, N, 2)
        near = np.all(gap < self._reach, axis=-1)
        np.fill_diagonal(near, False)
        return near

    @property
    def _reach(self) -> float:
        """A pair's largest clearance plus a sub-step of motion each (and float slack)."""
        return float(2 * (self.radii.max() + self.tolerance + self.sagitta.max()) + self.margin + 1e-6)

    @staticmethod
    def _combine(ok: np.ndarray, limiter: np.ndarray, o: np.ndarray, i: np.ndarray, j: np.ndarray,
                 clear: np.ndarray) -> None:
        bad = ~clear
        rows, cols = np.nonzero(bad)
        ok[o[rows], i[rows], cols] = False
        limiter[o[rows], i[rows], cols] = j[rows]

    def _near_pairs(self, path: np.ndarray, other: np.ndarray, owner: np.ndarray, mask: np.ndarray,
                    ) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Chunks of (option, robot in ``mask``, commitment of another robot) whose bounding
        boxes come within reach (the rest cannot meet)."""
        rows = np.flatnonzero(mask)
        lo, hi = path[:, rows].min(axis=2), path[:, rows].max(axis=2)   # (O, M, 2)
        olo, ohi = other.min(axis=1), other.max(axis=1)                  # (C, 2)
        gap = np.maximum(olo[None, None] - hi[:, :, None], lo[:, :, None] - ohi[None, None])  # (O, M, C, 2)
        near = np.all(gap < self._reach, axis=-1)
        near &= owner[None, None, :] != rows[None, :, None]
        o, m, c = np.nonzero(near)
        i = rows[m]
        return [(o[k:k + _PAIR_CHUNK], i[k:k + _PAIR_CHUNK], c[k:k + _PAIR_CHUNK])
                for k in range(0, o.size, _PAIR_CHUNK)]

    @staticmethod
    def _tail_clear(a: np.ndarray, b: np.ndarray, clearance: np.ndarray, upto: np.ndarray) -> np.ndarray:
        """(P, T): standing at ``a[:, s]`` from sample s on keeps ``clearance`` from ``b``
        at every later time: from each of its chords ``b[:, k] -> b[:, k + 1]``, ``k >=
        s``, and from its last sample (where it stands for ever); for ``s < upto`` only (the
        samples the run reaches; False beyond)."""
        if default_backend() == "numba":
            from .commitments_jit import tail_clear

            return tail_clear(np.ascontiguousarray(a), np.ascontiguousarray(b), np.ascontiguousarray(clearance),
                              upto.astype(np.intp))
        t = a.shape[1]
        reach = int(upto.max(initial=0))
        out = np.zeros(a.shape[:2], dtype=bool)
        if reach == 0:
            return out
        # d[p, s, k]: a[s] to the chord b[k] -> b[k + 1] (k = t - 1: the point b[t - 1]),
        # in blocks of samples s (the memory of a block: pairs x 32 x t)
        b0, b1 = b, np.concatenate((b[:, 1:], b[:, -1:]), axis=1)
        for s0 in range(0, reach, 32):
            s1 = min(s0 + 32, reach)
            d = _point_chord(a[:, s0:s1, None, :], b0[:, None, :, :], b1[:, None, :, :])
            d = np.where(np.arange(t)[None, None, :] < np.arange(s0, s1)[None, :, None], np.inf, d)  # k >= s
            out[:, s0:s1] = (d.min(axis=2) >= clearance[:, None]) & (np.arange(s0, s1)[None] < upto[:, None])
        return out


def _point_chord(p: np.ndarray, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """The distance from points ``p`` to the segments ``q0 -> q1`` (``(..., 2)`` each, broadcast)."""
    d = q1 - q0
    length2 = d[..., 0] ** 2 + d[..., 1] ** 2
    w = p - q0
    with np.errstate(invalid="ignore", divide="ignore"):
        tau = np.clip((w[..., 0] * d[..., 0] + w[..., 1] * d[..., 1]) / length2, 0.0, 1.0)
    tau = np.where(length2 > 0.0, tau, 0.0)
    return np.hypot(w[..., 0] - tau * d[..., 0], w[..., 1] - tau * d[..., 1])


def _run_gaps(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(P, T): column 0 the distance of ``a[:, 0]`` and ``b[:, 0]``; column k the least
    distance while both run their chords from sample k - 1 to sample k at once (the two
    points move linearly, so their difference does: a point to a segment)."""
    r = a - b                                                                   # (P, T, 2)
    out = np.empty(a.shape[:2])
    out[:, 0] = np.hypot(r[:, 0, 0], r[:, 0, 1])
    out[:, 1:] = _point_chord(np.zeros(2), r[:, :-1], r[:, 1:])
    return out
