"""What the host senses: tracking (motion capture) and the robots' observations.

Only what the host knows goes into an observation: tracked poses and velocities and what
it sent, never whether a packet arrived (E7, docs/errata.md). One :class:`Sensing` serves
one env (a single scene) or many copies of it at once (the vector env: ``scene_size``
robots per copy, copies never see each other), with the same operations element by
element, so a batched observation equals the single env's bit for bit.

The observation of one robot is laid out as :class:`ObservationLayout` says (the table
with every column is in :mod:`safetime_env.patrol_v0`'s docstring, where its users read
it): pose (0-3), tracked velocity (4-5), the command and the safe time sent (6-8), the
next ``W`` waypoints, ``K`` neighbours of 7 columns each, ``R`` ray distances.

Tracking: Gaussian position and heading errors truncated at ``TRACKING_SIGMAS`` sigmas
(:func:`track`); velocities are finite differences of tracked poses
(:func:`estimate_velocity`).

Version history: v0 (initial: out of ``patrol_v0``); v1: per-robot limits (mixed teams), the
compiled ray casting (:mod:`safetime_env.rays_jit`, the same bits); v2: the position error
is truncated by its length, not per axis (a per-axis clip let it reach ``sqrt(2)`` times the
bound the margins assume; the same draws, changed only where the length exceeds the bound).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .backend import default_backend
from .scenarios import TRACKING_SIGMAS, Scenario

__all__ = ["ObservationLayout", "Sensing", "track", "estimate_velocity", "BRUTE_FORCE_NEIGHBOURS"]

#: Scenes up to this size find their neighbours by brute force over all (N, N) distances,
#: larger ones with a cKDTree (whose build and query cost more than that for a few robots).
BRUTE_FORCE_NEIGHBOURS = 64


@dataclass(frozen=True)
class ObservationLayout:
    """Where each block of a robot's observation lies (module docstring)."""

    n_waypoints: int
    n_neighbours: int
    n_rays: int

    POSITION = slice(0, 2)
    HEADING = slice(2, 4)
    VELOCITY = slice(4, 6)
    COMMAND = slice(6, 8)
    SAFE_TIME = 8
    #: columns of one neighbour's block: position (2), heading cos, sin (2), velocity (2), mask
    NEIGHBOUR_WIDTH = 7
    NEIGHBOUR_MASK = 6

    @property
    def waypoints(self) -> slice:
        return slice(self.SAFE_TIME + 1, self.SAFE_TIME + 1 + 2 * self.n_waypoints)

    @property
    def neighbours(self) -> slice:
        start = self.waypoints.stop
        return slice(start, start + self.NEIGHBOUR_WIDTH * self.n_neighbours)

    @property
    def rays(self) -> slice:
        start = self.neighbours.stop
        return slice(start, start + self.n_rays)

    @property
    def size(self) -> int:
        return self.rays.stop


def track(poses: np.ndarray, position_std: float, heading_std: float, rng: np.random.Generator) -> np.ndarray:
    """Tracked poses (N, 3) of true ``poses`` (a fresh array, used as is without noise):
    Gaussian errors truncated at ``TRACKING_SIGMAS`` (the bound every margin assumes: the
    position error's *length*, so a margin of ``TRACKING_SIGMAS * position_std`` per robot
    holds in every direction), positions drawn first, then headings (so position-only runs
    draw the same numbers)."""
    if position_std <= 0 and heading_std <= 0:
        return poses
    tracked = poses.copy()
    if position_std > 0:
        bound = TRACKING_SIGMAS * position_std
        error = rng.normal(0.0, position_std, size=(len(poses), 2))
        # v1 clipped each axis at the bound: an error of up to sqrt(2) bound, beyond the margins
        length = np.hypot(error[:, 0], error[:, 1])
        over = length > bound
        if over.any():
            error[over] *= (bound / length[over])[:, None]
        tracked[:, :2] += error
    if heading_std > 0:
        bound = TRACKING_SIGMAS * heading_std
        tracked[:, 2] += np.clip(rng.normal(0.0, heading_std, size=len(poses)), -bound, bound)
    return tracked


def estimate_velocity(previous: np.ndarray, current: np.ndarray, dt: float) -> np.ndarray:
    """``[v, omega]`` (N, 2) from two tracked poses ``dt`` apart (the chord's projection on
    the mid heading, and the heading's change)."""
    d = current - previous  # dx, dy, dphi
    mid = 0.5 * (previous[:, 2] + current[:, 2])
    out = np.empty((len(current), 2))
    np.divide(d[:, 0] * np.cos(mid) + d[:, 1] * np.sin(mid), dt, out=out[:, 0])
    np.divide(d[:, 2], dt, out=out[:, 1])
    return out


class Sensing:
    """The observations of a scenario's robots (module docstring), for one scene or many
    copies of it (``scene_size`` robots each, consecutive)."""

    def __init__(self, scenario: Scenario, layout: ObservationLayout, neighbour_range: float, ray_range: float,
                 limits: np.ndarray | None = None):
        self.scenario = scenario
        self.layout = layout
        self.neighbour_range = float(neighbour_range)
        self.ray_range = float(ray_range)
        self.walls = np.asarray(scenario.walls, dtype=float).reshape(-1, 2, 2)
        bounds = np.asarray(scenario.bounds, dtype=float)
        self.centre = 0.5 * (bounds[:2] + bounds[2:])
        self.half_extent = 0.5 * (bounds[2:] - bounds[:2])
        self.diag = float(np.hypot(*(bounds[2:] - bounds[:2])))
        self.limits = np.array([scenario.v_max, scenario.w_max])
        #: a mixed team's (N, 2) per-robot limits (None: every robot has ``limits``); each
        #: robot's own velocity and command are normalised by its own, a neighbour's by the neighbour's
        self.robot_limits = None if limits is None else np.asarray(limits, dtype=float).reshape(scenario.n_robots, 2)
        self.ray_angles = np.arange(layout.n_rays) * (2.0 * np.pi / max(layout.n_rays, 1))
        n = scenario.n_robots
        # Divisors of the robot-frame block: D for the W waypoints, rho for the neighbours.
        self.frame_scale = np.concatenate((np.full(layout.n_waypoints, self.diag),
                                           np.full(min(layout.n_neighbours, n - 1), self.neighbour_range)))
        self._cache: dict[int, tuple[np.ndarray, ...]] = {}
        #: walls as rows (start x, start y, direction x, direction y) for the compiled rays
        self.wall_rows = np.ascontiguousarray(np.concatenate((self.walls[:, 0], self.walls[:, 1] - self.walls[:, 0]),
                                                             axis=1))
        #: cast rays with the compiled twin (:mod:`safetime_env.rays_jit`, the same bits)
        #: when the process's backend is numba
        self.compiled_rays = default_backend() == "numba"
        if self.compiled_rays:
            from .rays_jit import ray_hits

            self._ray_hits = ray_hits

    def _constants(self, m: int) -> tuple[np.ndarray, ...]:
        """For ``m`` robots: the observation template (zeros, the mask of the neighbour
        slots that can be filled, min(K, N - 1), already 1) and the ray casting's wall
        tiles (flat (m, R * M) arrays, ray r and wall k at column r * M + k: same-shape
        ufunc calls are much cheaper than 3-D broadcasting for small teams)."""
        if m not in self._cache:
            lay, n = self.layout, self.scenario.n_robots
            template = np.zeros((m, lay.size))
            first = lay.neighbours.start
            stop = first + lay.NEIGHBOUR_WIDTH * min(lay.n_neighbours, n - 1)
            template[:, first + lay.NEIGHBOUR_MASK:stop:lay.NEIGHBOUR_WIDTH] = 1.0
            w, tile = self.walls, (m, lay.n_rays)
            self._cache[m] = (template, np.tile(w[:, 0, 0], tile), np.tile(w[:, 0, 1], tile),
                              np.tile(w[:, 1, 0] - w[:, 0, 0], tile), np.tile(w[:, 1, 1] - w[:, 0, 1], tile))
        return self._cache[m]

    def observe(self, pose: np.ndarray, velocity: np.ndarray, sent_commands: np.ndarray,
                sent_safe_times: np.ndarray, waypoints_ahead: np.ndarray, scene_size: int | None = None) -> np.ndarray:
        """float32 observations (M, size) of M robots: tracked ``pose`` (M, 3) and
        ``velocity`` (M, 2), what was sent (M, 2), (M,), the next waypoints (M, max(W, 1), 2)
        (the target first); ``scene_size`` robots per scene (``None``: one scene)."""
        # Written in place, block by block, and clipped to [-1, 1] once at the end (which
        # also caps the safe time and the rays at 1).
        lay = self.layout
        m_robots = pose.shape[0]
        scene = m_robots if scene_size is None else scene_size
        n_wp, k = lay.n_waypoints, lay.n_neighbours
        template = self._constants(m_robots)[0]
        obs = template.copy()
        np.divide(pose[:, :2] - self.centre, self.half_extent, out=obs[:, lay.POSITION])
        c = np.cos(pose[:, 2], out=obs[:, 2])
        s = np.sin(pose[:, 2], out=obs[:, 3])
        limits = self.limits if self.robot_limits is None else self._rows_limits(m_robots)
        np.divide(velocity, limits, out=obs[:, lay.VELOCITY])
        np.divide(sent_commands, limits, out=obs[:, lay.COMMAND])
        np.divide(sent_safe_times, self.scenario.horizon, out=obs[:, lay.SAFE_TIME])
        cc, ss = c[:, None], s[:, None]
        # The next W waypoints and the m nearest neighbours in the robot frame, one rotation
        # for both: (c dx + s dy, -s dx + c dy), then / D (waypoints) or / rho (neighbours).
        m = min(k, scene - 1)
        if m > 0:
            idx, present = self.nearest(pose[:, :2], m, scene)
            others = pose[idx]  # (M, m, 3)
            pts = np.concatenate((waypoints_ahead, others[:, :, :2]), axis=1) if n_wp else others[:, :, :2]
        elif n_wp:
            pts = waypoints_ahead
        if n_wp or m > 0:
            scale = self.frame_scale[: n_wp + m]
            dx = pts[:, :, 0] - pose[:, 0:1]
            dy = pts[:, :, 1] - pose[:, 1:2]
            fx = cc * dx + ss * dy
            fx /= scale
            fy = -ss * dx + cc * dy
            fy /= scale
        col = lay.waypoints.start
        if n_wp:
            obs[:, col:col + 2 * n_wp:2] = fx[:, :n_wp]
            obs[:, col + 1:col + 2 * n_wp:2] = fy[:, :n_wp]
        if k:
            # a view: the slice is row-contiguous
            feats = obs[:, lay.neighbours].reshape(m_robots, k, lay.NEIGHBOUR_WIDTH)
            if m > 0:  # (slots m.. stay the template's zeros: padding)
                self._neighbour_features(others, pose, velocity, fx[:, n_wp:], fy[:, n_wp:], idx, present,
                                         feats[:, :m], limits)
        if lay.n_rays:
            if self.compiled_rays and len(self.walls):
                rays = np.empty((m_robots, lay.n_rays))
                angles = pose[:, 2:3] + self.ray_angles
                self._ray_hits(pose[:, 0], pose[:, 1], np.cos(angles), np.sin(angles), self.wall_rows, self.ray_range,
                         rays)
                obs[:, lay.rays] = rays
            else:
                self._ray_distances(pose, out=obs[:, lay.rays])
        np.maximum(obs, -1.0, out=obs)
        # the upper clip writes the float32 observation directly (the same rounding as astype)
        return np.minimum(obs, 1.0, out=np.empty(obs.shape, np.float32), casting="same_kind")

    def _rows_limits(self, m: int) -> np.ndarray:
        """The (m, 2) per-robot limits of m robots: copies of the team, consecutive."""
        key = -m  # beside the templates of _constants (keyed by m >= 0)
        if key not in self._cache:
            assert self.robot_limits is not None  # called for a mixed team only
            self._cache[key] = (np.tile(self.robot_limits, (m // self.scenario.n_robots, 1)),)
        return self._cache[key][0]

    def nearest(self, xy: np.ndarray, m: int, scene_size: int) -> tuple[np.ndarray, np.ndarray]:
        """``(idx (M, m), present (M, m))``: each robot's ``m`` nearest others of its scene
        by squared distance, nearest first, exact ties (robots held at the contact slop)
        lower index first; present when closer than the neighbour range (strictly, as
        cKDTree's bound)."""
        n = scene_size
        rho2 = self.neighbour_range * self.neighbour_range
        if n <= BRUTE_FORCE_NEIGHBOURS:
            copies = len(xy) // n
            x = xy[:, 0].reshape(copies, n)
            y = xy[:, 1].reshape(copies, n)
            dx = x[:, None, :] - x[:, :, None]
            dy = y[:, None, :] - y[:, :, None]
            d2 = dx * dx + dy * dy
            diag = np.arange(n)
            d2[:, diag, diag] = np.inf  # not its own neighbour
            local = d2.argsort(axis=2, kind="stable")[:, :, :m]
            present = np.take_along_axis(d2, local, axis=2) < rho2
            offset = (np.arange(copies) * n)[:, None, None]
            return (local + offset).reshape(-1, m), present.reshape(-1, m)
        parts = [self._tree_nearest(xy[k:k + n], m) for k in range(0, len(xy), n)]
        return (np.concatenate([p[0] + k * n for k, p in enumerate(parts)]),
                np.concatenate([p[1] for p in parts]))

    def _tree_nearest(self, xy: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
        dist, idx = cKDTree(xy).query(xy, k=m + 1, distance_upper_bound=self.neighbour_range)
        dist, idx = dist[:, 1:], idx[:, 1:]  # drop self
        present = np.isfinite(dist)
        idx = np.where(present, idx, 0)
        # The tree orders exact ties as its traversal meets them: re-sort by (d2, index),
        # the brute-force order, so that the team size does not change the tie rule.
        d = xy[idx] - xy[:, None, :]
        d2 = np.where(present, d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1], np.inf)
        order = np.lexsort((idx, d2), axis=-1)
        idx = np.take_along_axis(idx, order, axis=1)
        return idx, np.take_along_axis(present, order, axis=1)

    def _neighbour_features(self, others: np.ndarray, pose: np.ndarray, velocity: np.ndarray, x: np.ndarray,
                            y: np.ndarray, idx: np.ndarray, present: np.ndarray, out: np.ndarray,
                            limits: np.ndarray) -> None:
        """Write the (M, m, 7) features of the m nearest neighbours into ``out``: ``others``
        (M, m, 3) their tracked poses (indices ``idx``), ``x``, ``y`` (M, m) their scaled
        robot-frame positions, ``present`` (M, m) within range (else all zeros)."""
        dphi = others[:, :, 2] - pose[:, 2:3]
        out[..., 0] = x
        out[..., 1] = y
        np.cos(dphi, out=out[..., 2])
        np.sin(dphi, out=out[..., 3])
        np.divide(velocity[idx], limits if limits.ndim == 1 else limits[idx], out=out[..., 4:6])
        # out[..., 6], the mask, is the template's 1
        if not present.all():
            out[~present] = 0.0  # out of range: padding

    def _ray_distances(self, pose: np.ndarray, out: np.ndarray) -> None:
        """Write the (M, R) ray distances ``/ ray_range`` into ``out``, uncapped (inf for no
        hit): the observation's clip caps them at 1."""
        m_walls = len(self.walls)
        if m_walls == 0:
            out[...] = 1.0
            return
        n = len(pose)
        _, a0, a1, e0, e1 = self._constants(n)
        angles = pose[:, 2:3] + self.ray_angles  # (M, R): trig on these, then repeated
        d0 = np.cos(angles).repeat(m_walls, axis=1)  # (M, R * walls)
        d1 = np.sin(angles).repeat(m_walls, axis=1)
        ap0 = a0 - pose[:, 0:1]
        ap1 = a1 - pose[:, 1:2]
        # Solve p + t d = a + u e: t = cross(a - p, e) / cross(d, e), u = cross(a - p, d) / cross(d, e).
        denom = d0 * e1 - d1 * e0
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (ap0 * e1 - ap1 * e0) / denom
            u = (ap0 * d1 - ap1 * d0) / denom
        hit = (np.abs(denom) > 1e-12) & (t >= 0) & (u >= 0) & (u <= 1)
        shape = (n, self.layout.n_rays, m_walls)
        nearest = np.minimum.reduce(t.reshape(shape), axis=2, where=hit.reshape(shape), initial=np.inf)
        np.divide(nearest, self.ray_range, out=out)
