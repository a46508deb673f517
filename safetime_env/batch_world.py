"""BatchWorld: many copies of :class:`~safetime_env.world.World` stepped at once, without pymunk.

The vector environment runs ``B`` independent copies of one scenario. pymunk stays the
reference physics of ``patrol_v0`` (:mod:`safetime_env.world`); this module reproduces the
same model for all copies in one compiled pass per sub-step, and is held to the pymunk
World by tests (poses to 1e-9 m, identical contact events over thousands of steps, every
scenario):

* free motion: each body moves by its chord velocity times ``h`` per sub-step, summed as
  pymunk sums it (``p + v h``), headings ``phi + omega h`` (contacts never turn a robot);
* contacts: after every sub-step, the pairs that overlap (``|c_i - c_j|^2 < (r_i + r_j)^2``
  for two robots, ``|c_i - q|^2 < (r_i + wall_radius)^2`` for a wall, ``q`` the closest
  point of its segment, the same float operations as pymunk's narrow phase) are the
  contacts held; a contact *begins* when its pair overlaps now and did not after the
  previous sub-step (pymunk's begin event with ``collision_persistence = 1``);
* resolution: the World's Jacobi projection of the held pairs back to ``COLLISION_SLOP``
  overlap (robot pairs half each, walls all on the robot, sweeps averaged over a body's
  contacts, at most ``PROJECTION_ITERATIONS``; one sweep when no body is in two pairs),
  with the same operations in the same order as ``world._project_few``.

==================  ===========================================================
Argument            Meaning
==================  ===========================================================
``walls``           (M, 2, 2) static segments shared by every copy
``radii``           (N,) robot radii (m), the same in every copy
``wall_radius``     half thickness of the walls (m)
``n_copies``        B >= 1
==================  ===========================================================

``reset(poses, copies=None)`` places copies (all, or the listed ones) at ``poses`` (B, N, 3)
(or (len(copies), N, 3)) at rest; ``run(sub_commands, h)`` takes ``(S, B, N, 2)`` commands
and returns a :class:`BatchContacts` (begin events with their copy index). ``poses`` is
(B, N, 3), ``phi`` unwrapped as in the World.

Version history: v0 (initial).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import ArrayLike

from ._checks import as_walls
from .unicycle import chord_velocity
from .world import COLLISION_SLOP, PROJECTION_ITERATIONS

__all__ = ["BatchWorld", "BatchContacts"]

_RESOLVED_TOL = 1e-12  # as world._RESOLVED_TOL: overlap beyond the slop that counts as rounding
_JIT: dict[str, Any] = dict(cache=True, nogil=True, error_model="numpy")


@dataclass(frozen=True)
class BatchContacts:
    """Contact begin events of one :meth:`BatchWorld.run` call: ``robot_robot`` (K, 4)
    int64 rows ``[copy, i, j, s]`` (``i < j``), ``robot_wall`` (K, 4) ``[copy, i, m, s]``,
    sorted by copy, then as the World sorts them (sub-step, then indices)."""

    robot_robot: np.ndarray
    robot_wall: np.ndarray

    def of_copy(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Copy ``k``'s events as the World returns them: ``[i, j, s]`` and ``[i, m, s]``."""
        rr = self.robot_robot[self.robot_robot[:, 0] == k, 1:]
        rw = self.robot_wall[self.robot_wall[:, 0] == k, 1:]
        return rr, rw


@njit(**_JIT)
def _project(px, py, radii, wall_radius, walls_g, pr_i, pr_j, n_rr, pw_i, pw_m, n_rw, tol, slop,
             iterations, dx, dy, delta_x, delta_y, count, touched):
    """world._project_few on one copy's positions ``px``, ``py`` (N,), in place: robot pairs
    ``pr_i[:n_rr] < pr_j``, robot-wall pairs ``pw_i[:n_rw]``, ``pw_m`` (both sorted).
    ``walls_g`` (M, 8): a0, a1, ab0, ab1, len2, safe_len2, n0, n1. The rest is scratch."""
    # isolated: every body in at most one pair
    isolated = True
    for b in range(px.shape[0]):
        touched[b] = 0
    for k in range(n_rr):
        touched[pr_i[k]] += 1
        touched[pr_j[k]] += 1
    for k in range(n_rw):
        touched[pw_i[k]] += 1
    for b in range(px.shape[0]):
        if touched[b] > 1:
            isolated = False
    for _ in range(iterations):
        for k in range(n_rr):
            dx[k] = px[pr_j[k]] - px[pr_i[k]]
            dy[k] = py[pr_j[k]] - py[pr_i[k]]
        for k in range(n_rw):
            i = pw_i[k]
            m = pw_m[k]
            a0 = walls_g[m, 0]
            a1 = walls_g[m, 1]
            ab0 = walls_g[m, 2]
            ab1 = walls_g[m, 3]
            if walls_g[m, 4] > 0:
                t = min(max(((px[i] - a0) * ab0 + (py[i] - a1) * ab1) / walls_g[m, 5], 0.0), 1.0)
            else:
                t = 0.0
            dx[n_rr + k] = px[i] - (a0 + t * ab0)
            dy[n_rr + k] = py[i] - (a1 + t * ab1)
        any_push = False
        if not isolated:
            for b in touched.nonzero()[0]:
                delta_x[b] = 0.0
                delta_y[b] = 0.0
                count[b] = 0.0
        # the pushes in world._project_few's order: on i of every robot pair, then on j,
        # then the walls' (the order np.add.at applies them, hence the same float sums)
        for phase in range(3):
            for k in range(n_rr if phase < 2 else n_rw):
                q = k if phase < 2 else n_rr + k
                dist = math.hypot(dx[q], dy[q])
                if phase < 2:
                    excess = radii[pr_i[k]] + radii[pr_j[k]] - dist - slop
                else:
                    excess = radii[pw_i[k]] + wall_radius - dist - slop
                if not excess > tol:
                    continue
                if dist > 0:
                    nx = dx[q] / dist
                    ny = dy[q] / dist
                elif phase < 2:
                    nx = 1.0
                    ny = 0.0
                else:
                    nx = walls_g[pw_m[k], 6]
                    ny = walls_g[pw_m[k], 7]
                if phase < 2:
                    half = 0.5 * excess
                    qx = half * nx
                    qy = half * ny
                    if phase == 0:
                        b = pr_i[k]
                        qx = -qx
                        qy = -qy
                    else:
                        b = pr_j[k]
                else:
                    b = pw_i[k]
                    qx = excess * nx
                    qy = excess * ny
                any_push = True
                if isolated:  # distinct bodies: each moves once
                    px[b] = px[b] + qx
                    py[b] = py[b] + qy
                else:
                    delta_x[b] = delta_x[b] + qx
                    delta_y[b] = delta_y[b] + qy
                    count[b] = count[b] + 1.0
        if not any_push:
            break
        if isolated:
            break
        for b in touched.nonzero()[0]:
            if count[b] > 0:
                px[b] = px[b] + delta_x[b] / count[b]
                py[b] = py[b] + delta_y[b] / count[b]


@njit(**_JIT)
def _run(pos, steps, radii, wall_radius, walls_g, held_rr, held_rw, tol, slop, iterations):
    """All sub-steps of every copy. ``pos`` (B, N, 2) updated in place; ``steps`` (S, B, N, 2)
    the displacements ``v h`` of each free sub-step; ``held_rr`` (B, N, N) / ``held_rw``
    (B, N, M) uint8: the pairs overlapping after the previous sub-step (updated). Returns
    the begin events ``rr`` (K, 4) and ``rw`` (K, 4) in (copy, sub-step, index) order."""
    n_sub, n_copies, n = steps.shape[0], steps.shape[1], steps.shape[2]
    m_walls = walls_g.shape[0]
    cap = n * (n - 1) // 2 + n * m_walls
    pr_i = np.empty(cap, np.intp)
    pr_j = np.empty(cap, np.intp)
    pw_i = np.empty(cap, np.intp)
    pw_m = np.empty(cap, np.intp)
    dx = np.empty(cap)
    dy = np.empty(cap)
    delta_x = np.zeros(n)
    delta_y = np.zeros(n)
    count = np.zeros(n)
    touched = np.zeros(n, np.intp)
    px = np.empty(n)
    py = np.empty(n)
    events_rr = []
    events_rw = []
    for c in range(n_copies):
        for i in range(n):
            px[i] = pos[c, i, 0]
            py[i] = pos[c, i, 1]
        for s in range(n_sub):
            for i in range(n):
                px[i] = px[i] + steps[s, c, i, 0]
                py[i] = py[i] + steps[s, c, i, 1]
            n_rr = 0
            n_rw = 0
            for i in range(n):
                for j in range(i + 1, n):
                    ddx = px[j] - px[i]
                    ddy = py[j] - py[i]
                    r = radii[i] + radii[j]
                    now = ddx * ddx + ddy * ddy < r * r
                    if now:
                        pr_i[n_rr] = i
                        pr_j[n_rr] = j
                        n_rr += 1
                        if not held_rr[c, i, j]:
                            events_rr.append((c, i, j, s))
                    held_rr[c, i, j] = now
                for m in range(m_walls):
                    a0 = walls_g[m, 0]
                    a1 = walls_g[m, 1]
                    ab0 = walls_g[m, 2]
                    ab1 = walls_g[m, 3]
                    # chipmunk's circle-segment test: t clamped to [0, 1], q = a + t ab
                    t = (ab0 * (px[i] - a0) + ab1 * (py[i] - a1)) / (ab0 * ab0 + ab1 * ab1)
                    t = min(max(t, 0.0), 1.0)
                    ddx = px[i] - (a0 + ab0 * t)
                    ddy = py[i] - (a1 + ab1 * t)
                    r = radii[i] + wall_radius
                    now = ddx * ddx + ddy * ddy < r * r
                    if now:
                        pw_i[n_rw] = i
                        pw_m[n_rw] = m
                        n_rw += 1
                        if not held_rw[c, i, m]:
                            events_rw.append((c, i, m, s))
                    held_rw[c, i, m] = now
            if n_rr + n_rw:
                _project(px, py, radii, wall_radius, walls_g, pr_i, pr_j, n_rr, pw_i, pw_m, n_rw,
                         tol, slop, iterations, dx, dy, delta_x, delta_y, count, touched)
        for i in range(n):
            pos[c, i, 0] = px[i]
            pos[c, i, 1] = py[i]
    rr = np.empty((len(events_rr), 4), np.int64)
    for k in range(len(events_rr)):
        e = events_rr[k]
        rr[k, 0] = e[0]
        rr[k, 1] = e[1]
        rr[k, 2] = e[2]
        rr[k, 3] = e[3]
    rw = np.empty((len(events_rw), 4), np.int64)
    for k in range(len(events_rw)):
        e = events_rw[k]
        rw[k, 0] = e[0]
        rw[k, 1] = e[1]
        rw[k, 2] = e[2]
        rw[k, 3] = e[3]
    return rr, rw


def _sorted_events(ev: np.ndarray) -> np.ndarray:
    """Rows ``[copy, a, b, s]`` sorted by (copy, s, a, b), as the World sorts its own."""
    if len(ev) == 0:
        return np.zeros((0, 4), np.int64)
    return ev[np.lexsort((ev[:, 2], ev[:, 1], ev[:, 3], ev[:, 0]))]


class BatchWorld:
    """``n_copies`` copies of a World (see the module docstring)."""

    def __init__(self, walls: ArrayLike | None, radii: ArrayLike, wall_radius: float = 0.005,
                 n_copies: int = 1) -> None:
        self._walls = as_walls(walls)
        r = np.asarray(radii, dtype=float)
        if r.ndim != 1 or r.shape[0] < 1 or not np.all(np.isfinite(r)) or np.any(r <= 0):
            raise ValueError(f"radii must be a finite (N,) array of positive radii, N >= 1, got {r!r}")
        if isinstance(n_copies, bool) or not isinstance(n_copies, (int, np.integer)) or n_copies < 1:
            raise ValueError(f"n_copies must be an integer >= 1, got {n_copies!r}")
        wall_radius = float(wall_radius)
        if not math.isfinite(wall_radius) or wall_radius < 0:
            raise ValueError(f"wall_radius must be finite and >= 0, got {wall_radius}")
        self._radii = r
        self._wall_radius = wall_radius
        self._n_copies = int(n_copies)
        from .world import wall_geometry

        self._walls_g = np.ascontiguousarray(np.column_stack(wall_geometry(self._walls))) \
            if len(self._walls) else np.zeros((0, 8))
        n, m = len(r), len(self._walls)
        self._pos = np.zeros((self._n_copies, n, 2))
        self._phi = np.zeros((self._n_copies, n))
        self._held_rr = np.zeros((self._n_copies, n, n), np.uint8)
        self._held_rw = np.zeros((self._n_copies, n, m), np.uint8)

    @property
    def n_copies(self) -> int:
        return self._n_copies

    @property
    def n_robots(self) -> int:
        return int(self._radii.shape[0])

    @property
    def poses(self) -> np.ndarray:
        """(B, N, 3) ``[x, y, phi]`` (``phi`` unwrapped)."""
        return np.concatenate((self._pos, self._phi[..., None]), axis=2)

    def reset(self, poses: ArrayLike, copies: ArrayLike | None = None) -> None:
        """Place copies (all, or those listed in ``copies``) at ``poses``, at rest."""
        idx = np.arange(self._n_copies) if copies is None else np.asarray(copies, dtype=np.intp)
        p = np.asarray(poses, dtype=float)
        if p.shape != (len(idx), self.n_robots, 3) or not np.all(np.isfinite(p)):
            raise ValueError(f"poses must be a finite ({len(idx)}, {self.n_robots}, 3) array, got {p.shape}")
        self._pos[idx] = p[..., :2]
        self._phi[idx] = p[..., 2]
        self._held_rr[idx] = 0
        self._held_rw[idx] = 0

    def run(self, sub_commands: ArrayLike, h: float) -> BatchContacts:
        """``S`` sub-steps of ``h`` seconds; ``sub_commands`` (S, B, N, 2) ``[v, omega]``."""
        c = np.asarray(sub_commands, dtype=float)
        b, n = self._n_copies, self.n_robots
        if c.ndim != 4 or c.shape[1:] != (b, n, 2) or not np.isfinite(c).all():
            raise ValueError(f"sub_commands must be a finite (S, {b}, {n}, 2) array, got {c.shape}")
        h = float(h)
        if not math.isfinite(h) or h <= 0:
            raise ValueError(f"h must be finite and > 0, got {h}")
        n_sub = c.shape[0]
        # headings first, as the World sums them (phi_(s+1) = phi_s + omega_s h)
        phi = np.empty((n_sub + 1, b, n))
        phi[0] = self._phi
        np.multiply(c[:, :, :, 1], h, out=phi[1:])
        np.add.accumulate(phi, axis=0, out=phi)
        vx, vy = chord_velocity(phi[:-1], c[:, :, :, 0], c[:, :, :, 1], h)
        steps = np.stack((vx * h, vy * h), axis=-1)
        rr, rw = _run(self._pos, np.ascontiguousarray(steps), self._radii, self._wall_radius,
                      self._walls_g, self._held_rr, self._held_rw, _RESOLVED_TOL, COLLISION_SLOP,
                      PROJECTION_ITERATIONS)
        self._phi = phi[-1].copy()
        return BatchContacts(_sorted_events(rr), _sorted_events(rw))
