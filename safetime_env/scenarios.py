"""Scenarios: the robots, their limits and the geometry of the thesis's experiments.

A :class:`Scenario` is a frozen, validated dataclass; :func:`make_scenario` builds one of
the presets with keyword overrides (unknown names or keys are errors that name them).

=============  ==============================================================================
Preset         What it is
=============  ==============================================================================
``corridor``   Thesis section 4.6 (Figures 14-16): a team of GRITSBots (v_max 0.254 m/s,
               w_max 2 pi rad/s, radius 0.05 m, L = 2 s) patrolling counter-clockwise along
               waypoints round a rectangular ring corridor: outer walls 3.0 x 2.0 m
               (Robotarium-like), an inner block 2.0 x 1.0 m, so the corridor is 0.5 m wide;
               10 waypoints on its centreline (2.5 x 1.5 m, 8.0 m long): the 4 corners, 2
               more on each long side and the middle of each short side. 4 robots by
               default, at most ``max_robots`` (47).
``testbed``    Chapter 5 (Figure 19): 4 Khepera III (diameter 0.13 m, v_max 0.3 m/s,
               w_max 2 pi rad/s, L = 3 s = the time to cross half the testbed at full speed,
               so it is 1.8 m across), 5 Hz host: a 1.8 x 1.8 m ring with a 0.9 x 0.9 m
               inner block (corridor 0.45 m wide), 8 waypoints on its centreline (1.35 m
               square, 5.4 m long): corners and mid-sides. The testbed's tracking was good
               to 5 mm: set ``tracking_noise=0.005`` to model it (the default 0.0 is exact).
``arena``      N robots (default 20, any N; 1,000 and more work) at random poses in an open
               square box whose side is ``sqrt(N / density)`` (default 2 robots per m^2),
               each with its own random route of ``n_waypoints`` waypoints. GRITSBot limits,
               L = 2 s. Its routes are random, so they come from ``initial_conditions``.
=============  ==============================================================================

Fields (defaults of the dataclass; presets set the rest):

====================  ==========  =====================================================
Field                 Default     Meaning
====================  ==========  =====================================================
``name``              (required)  scenario name
``layout``            (required)  ``"ring"`` (corridor round an inner block) or ``"box"``
``n_robots``          (required)  team size N >= 1
``v_max``             (required)  max linear speed, m/s
``w_max``             (required)  max angular speed, rad/s
``horizon``           (required)  L, the cap on safe times, s
``radius``            (required)  robot radius, m
``dt``                0.2         host period, s (5 Hz)
``substeps``          5           physics sub-steps per host period
``tracking_noise``    0.0         std of the tracked position noise, m (0 = exact);
                                  the error is Gaussian, its length truncated at
                                  ``TRACKING_SIGMAS`` = 4 sigma (a bounded error, which
                                  every margin covering it assumes)
``heading_noise``     0.0         std of the tracked heading noise, rad (0 = exact); the
                                  shield's default margin grows with it along the path,
                                  up to ``8 heading_noise v_max horizon`` (a heading off
                                  by d moves an open-loop path, and a neighbour's set, by
                                  at most d times their length; with ``a_max``, braking
                                  included: ``shield_margin``,
                                  :mod:`safetime_env.tracking_margin`)
``max_cycles``        500         default episode length, host steps
``outer``             None        ring: outer walls (xmin, ymin, xmax, ymax), m
``inner``             None        ring: inner block (xmin, ymin, xmax, ymax), m
``waypoint_spacing``  0.9         ring: longest gap between consecutive waypoints, m
``density``           2.0         box: robots per m^2 (sets the box side)
``n_waypoints``       8           box: waypoints per robot route
``clearance``         0.02        gap kept at placement: centres >= 2 r + g apart,
                                  >= r + wall_radius + g from every wall, g = clearance +
                                  the shield's clearance a host period into a path
                                  (``start_gap``); route waypoints keep
                                  the same wall margin
``wall_radius``       0.0         half thickness of the wall segments (as in the World)
``lookahead``         0.05        look-ahead distance (m) of the barrier filter whose
                                  safe set the starts are placed in (the default of
                                  ``BarrierParams``); 0: bodies only
``max_delay``         0.0         D, the bound on packet delay (s) that host and robots
                                  know (E11): a packet arriving later than its stamp +
                                  D is lost; 0 = packets arrive at once or never (the
                                  thesis's model). With a delaying channel (``{"kind":
                                  "delay", ...}``) it must be > 0
``a_max``             None        bound on the robots' linear acceleration, m/s^2 (E12):
                                  the firmware moves v towards its command by at most
                                  this rate, so stopping is braking; None = the
                                  instant model (the thesis's)
``alpha_max``         None        the same for omega, rad/s^2
====================  ==========  =====================================================

Derived (properties): ``accel`` (``(a_max, alpha_max)`` or None), ``bounds``, ``walls``
(M, 2, 2), ``waypoints`` (W, 2) (ring) and
``routes`` (N, W, 2) (ring: the same loop for every robot; box: None, see
``initial_conditions``), ``loop_length``, ``corridor_width``, ``max_robots``,
``substep_dt`` (h = dt / substeps), ``shield_margin`` (the most a shield's default margin
takes, ``8 tracking_noise + 8 heading_noise v_max L``: 0 with exact tracking),
``tracking_clearance(mu)`` (that margin ``mu`` s into a path), ``start_gap`` (``clearance +
tracking_clearance(dt + D')``), ``wall_margin`` (r + wall_radius + start_gap),
``box_side``, ``lookahead_clearance``, ``lookahead_spacing``. (With tracking noise the
starts keep the shield's margin for the first host period: a robot placed within it of a
wall or a robot could not be certified until its next packet, and under strict deadlines
would not move.)

How many robots fit a ring: robots start on the centreline at least
``d = sqrt(2) * (2 r + clearance)`` apart along it, since two points at arc distance d
either side of a right-angle corner are d / sqrt(2) apart in the plane; so
``max_robots = floor(loop_length / d)``.

``initial_conditions(rng)`` -> ``poses (N, 3), routes (N, W, 2), next_waypoint (N,)``,
using only ``rng``. Ring: evenly spaced along the loop from a random phase, with random
jitter along and across the corridor, heading along the patrol direction, the next
waypoint ahead of each robot; box: uniform random positions (random sequential
adsorption), uniform random headings, uniform random routes, next waypoint 0. Both are
rejection-checked: no two robots closer than ``2 r + start_gap``, none closer than
``wall_margin`` to a wall. Starts also lie in the safe set of a barrier filter with
look-ahead ``l = lookahead`` (E10 in docs/errata.md: no robot starts where its filter must recover):
look-ahead points ``z + l e(phi)`` at least ``2 r + 2 l + g`` apart and ``r + l +
wall_radius + g`` from every wall, ``g = lookahead_clearance = clearance + 8
(tracking_noise + l heading_noise)`` (the filter's margins, grown for 4 sigma of tracking
error on each robot). A ring keeps that when its robots are at least
``lookahead_spacing`` apart along the loop (up to 25 in the corridor, 15 on the testbed); a
denser ring, or a box too dense for it, starts with bodies apart only (the filter then
starts those robots recovering).

Version history: v0 (initial); v1: starts in the barrier filter's safe set (``lookahead``); v2:
starts keep the shield's margin (``shield_margin``, ``start_gap``; unchanged with exact tracking);
v3: the starts keep the shield's clearance one host period into a path (``tracking_clearance``;
the shield's margin grows along the path, :mod:`safetime_env.tracking_margin`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from ._checks import is_real

__all__ = ["Scenario", "make_scenario", "list_scenarios", "TRACKING_SIGMAS"]

#: The bound on tracking error, in standard deviations: the env draws tracked poses with
#: Gaussian errors truncated at this many sigmas (a motion-capture system's error is
#: bounded), and every margin that covers tracking error (the shield's safe-time margin,
#: the barrier filters', the placement of starts) assumes it.
TRACKING_SIGMAS = 4.0

_LAYOUTS = ("ring", "box")
# Largest fraction of the usable box area covered by the placement discs (radius
# r + clearance / 2); random sequential adsorption jams near 0.547, this stays well below.
_MAX_PACKING = 0.3
_RING_ATTEMPTS = 50
_BOX_ROUNDS = 10_000


def _is_int(x: object) -> bool:
    return isinstance(x, (int, np.integer)) and not isinstance(x, (bool, np.bool_))


def _rect(name: str, value: Iterable[object]) -> tuple[float, float, float, float]:
    try:
        t = tuple(value)
    except TypeError:
        raise ValueError(f"{name} must be (xmin, ymin, xmax, ymax), got {value!r}") from None
    numbers = [v for v in t if is_real(v) and math.isfinite(v)]
    if len(t) != 4 or len(numbers) != 4:
        raise ValueError(f"{name} must be 4 finite numbers (xmin, ymin, xmax, ymax), got {value!r}")
    x0, y0, x1, y1 = (float(v) for v in numbers)
    if not (x0 < x1 and y0 < y1):
        raise ValueError(f"{name} must have xmin < xmax and ymin < ymax, got {(x0, y0, x1, y1)}")
    return x0, y0, x1, y1


def _rect_walls(r: tuple[float, float, float, float]) -> np.ndarray:
    """The 4 sides of a rectangle, counter-clockwise from the bottom-left corner."""
    x0, y0, x1, y1 = r
    c = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)
    return np.stack((c, np.roll(c, -1, axis=0)), axis=1)


def _point_segment_distance(p: np.ndarray, walls: np.ndarray) -> np.ndarray:
    """(N, M) distances from points (N, 2) to segments (M, 2, 2)."""
    a, b = walls[None, :, 0], walls[None, :, 1]
    ab = b - a
    len2 = np.einsum("nmi,nmi->nm", ab, ab)
    ap = p[:, None, :] - a
    t = np.clip(np.einsum("nmi,nmi->nm", ap, ab) / np.where(len2 > 0, len2, 1.0), 0.0, 1.0)
    d = ap - t[..., None] * ab
    return np.hypot(d[..., 0], d[..., 1])


@dataclass(frozen=True)
class Scenario:
    """Robots, limits, timing and geometry of one experiment (see the module doc)."""

    name: str
    layout: str
    n_robots: int
    v_max: float
    w_max: float
    horizon: float
    radius: float
    dt: float = 0.2
    substeps: int = 5
    tracking_noise: float = 0.0
    heading_noise: float = 0.0
    max_cycles: int = 500
    outer: tuple[float, float, float, float] | None = None
    inner: tuple[float, float, float, float] | None = None
    waypoint_spacing: float = 0.9
    density: float = 2.0
    n_waypoints: int = 8
    clearance: float = 0.02
    wall_radius: float = 0.0
    lookahead: float = 0.05
    max_delay: float = 0.0
    a_max: float | None = None
    alpha_max: float | None = None

    # ------------------------------------------------------------------ validation
    def __post_init__(self) -> None:
        def setf(k: str, v: object) -> None:
            object.__setattr__(self, k, v)

        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"name must be a non-empty string, got {self.name!r}")
        if self.layout not in _LAYOUTS:
            raise ValueError(f"layout must be one of {_LAYOUTS}, got {self.layout!r}")
        for k, lo in (("n_robots", 1), ("substeps", 1), ("max_cycles", 1), ("n_waypoints", 2)):
            v = getattr(self, k)
            if not _is_int(v) or v < lo:
                raise ValueError(f"{k} must be an integer >= {lo}, got {v!r}")
            setf(k, int(v))
        for k in ("v_max", "w_max", "horizon", "radius", "dt", "waypoint_spacing", "density"):
            v = getattr(self, k)
            if not is_real(v) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"{k} must be a finite number > 0, got {v!r}")
            setf(k, float(v))
        for k in ("tracking_noise", "heading_noise", "clearance", "wall_radius", "lookahead", "max_delay"):
            v = getattr(self, k)
            if not is_real(v) or not math.isfinite(v) or v < 0:
                raise ValueError(f"{k} must be a finite number >= 0, got {v!r}")
            setf(k, float(v))
        for k in ("a_max", "alpha_max"):
            v = getattr(self, k)
            if v is not None:
                if not is_real(v) or not math.isfinite(v) or v <= 0:
                    raise ValueError(f"{k} must be None (no bound) or a finite number > 0, got {v!r}")
                setf(k, float(v))
        if self.layout == "ring":
            self._validate_ring(setf)
        else:
            self._validate_box()

    def _validate_ring(self, setf: Callable[[str, object], None]) -> None:
        if self.outer is None or self.inner is None:
            raise ValueError("outer and inner must both be given for layout 'ring'")
        outer, inner = _rect("outer", self.outer), _rect("inner", self.inner)
        setf("outer", outer)
        setf("inner", inner)
        if not (outer[0] < inner[0] and outer[1] < inner[1]
                and inner[2] < outer[2] and inner[3] < outer[3]):
            raise ValueError(f"inner {inner} must lie strictly inside outer {outer}")
        need = 2.0 * (self.radius + self.wall_radius + self.clearance)
        if self._ring_corridor_width() < need:
            raise ValueError(
                f"inner: the corridor is {self._ring_corridor_width():.4g} m wide at its narrowest, "
                f"less than 2 * (radius + wall_radius + clearance) = {need:.4g} m")
        if self.n_robots > self._ring_max_robots():
            raise ValueError(
                f"n_robots={self.n_robots} does not fit scenario {self.name!r}: at most "
                f"{self._ring_max_robots()} robots (loop {self._ring_loop_length():.3f} m long, robots at "
                f"least {self._arc_spacing:.4f} m apart along it)")

    def _validate_box(self) -> None:
        for k in ("outer", "inner"):
            if getattr(self, k) is not None:
                raise ValueError(
                    f"{k} is only for layout 'ring'; a 'box' is sized by density, got {k}="
                    f"{getattr(self, k)!r}")
        usable = self._box_side() - 2.0 * self.wall_margin
        if usable <= 2.0 * self.radius + self.start_gap:
            raise ValueError(
                f"density={self.density} makes the box ({self.box_side:.4g} m) too small for "
                f"n_robots={self.n_robots} of radius {self.radius}")
        frac = self.n_robots * math.pi * (self.radius + 0.5 * self.start_gap) ** 2 / usable ** 2
        if frac > _MAX_PACKING:
            raise ValueError(
                f"density={self.density} is too high for radius={self.radius}: the robots "
                f"would cover {frac:.0%} of the usable box (at most {_MAX_PACKING:.0%})")

    # ------------------------------------------------------------------ derived
    @property
    def accel(self) -> tuple[float | None, float | None] | None:
        """``(a_max, alpha_max)`` for the firmware's inertia, None for the instant model."""
        if self.a_max is None and self.alpha_max is None:
            return None
        return (self.a_max, self.alpha_max)

    @property
    def substep_dt(self) -> float:
        """Physics sub-step h = dt / substeps, s."""
        return self.dt / self.substeps

    @property
    def shield_margin(self) -> float:
        """The most a shield's default margin takes (m), at the horizon (the shield certifies
        it growing along the path, :mod:`safetime_env.tracking_margin`; rules without
        ``certifies_tracking`` use this): ``8 tracking_noise + 8 heading_noise v_max L``,
        4 sigma of tracking error on each of two robots (a heading off by ``d`` moves an
        open-loop path, and a neighbour's set, by at most ``d`` times their length); with
        ``a_max`` the lengths grow by the braking: the robot's by ``d_b = v_max^2 / (2
        a_max)``, the neighbour's set, taken ``t_b = v_max / a_max + h`` later, by ``v_max
        t_b``. 0 with exact tracking."""
        return self.tracking_clearance(self.horizon)

    def tracking_clearance(self, mu: float) -> float:
        """The shield's default clearance between two robots ``mu`` s into a path (m),
        :mod:`safetime_env.tracking_margin` for the fastest robot: ``8 tracking_noise + 4
        heading_noise (2 v_max mu + d_b + v_max t_b)`` (braking terms with ``a_max``)."""
        reach = self.v_max * mu
        if self.a_max is None:
            return 2.0 * TRACKING_SIGMAS * (self.tracking_noise + self.heading_noise * reach)
        braking = self.v_max ** 2 / (2.0 * self.a_max) + self.v_max * (self.v_max / self.a_max + self.substep_dt)
        return 2.0 * TRACKING_SIGMAS * self.tracking_noise + TRACKING_SIGMAS * self.heading_noise * (2.0 * reach
                                                                                                     + braking)

    @property
    def start_gap(self) -> float:
        """Gap (m) kept at placement between bodies, and between a body and a wall:
        ``clearance`` plus the shield's default clearance one host period (and the delay
        bound, rounded up a sub-step) into a path, ``tracking_clearance(dt + D')`` (a robot
        placed within it could not be certified for the period before its next packet, and
        under strict deadlines would not move; v1 kept the whole ``shield_margin``, which
        refused dense noisy arenas); in a ring corridor too narrow for that, as much as its
        centreline leaves."""
        window = self.dt + (self.max_delay + self.substep_dt if self.max_delay > 0 else 0.0)
        margin = self.tracking_clearance(window)
        if margin > 0.0 and self.layout == "ring" and self.outer is not None and self.inner is not None:
            room = 0.5 * self._ring_corridor_width() - self.radius - self.wall_radius - self.clearance - 1e-6
            margin = min(margin, max(room, 0.0))
        return self.clearance + margin

    @property
    def wall_margin(self) -> float:
        """Least centre-to-wall distance kept at placement: r + wall_radius + start_gap."""
        return self.radius + self.wall_radius + self.start_gap

    @property
    def box_side(self) -> float | None:
        """Box: side sqrt(N / density), m; ring: None."""
        if self.layout != "box":
            return None
        return self._box_side()

    def _box_side(self) -> float:
        return math.sqrt(self.n_robots / self.density)

    def _rects(self) -> tuple[tuple[float, float, float, float], tuple[float, float, float, float]]:
        """A ring's ``(outer, inner)`` (both set for a ring: checked at construction)."""
        assert self.outer is not None and self.inner is not None, self.layout
        return self.outer, self.inner

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of the walled area, m."""
        if self.layout == "ring":
            return self._rects()[0]
        h = 0.5 * self._box_side()
        return (-h, -h, h, h)

    @property
    def walls(self) -> np.ndarray:
        """(M, 2, 2) wall segments: the outer rectangle, then the inner block (ring)."""
        w = _rect_walls(self.bounds)
        if self.layout == "ring":
            w = np.concatenate((w, _rect_walls(self._rects()[1])), axis=0)
        return w

    @property
    def corridor_width(self) -> float | None:
        """Ring: the narrowest of the four corridor sides, m; box: None."""
        if self.layout != "ring":
            return None
        return self._ring_corridor_width()

    def _ring_corridor_width(self) -> float:
        o, i = self._rects()
        return min(i[0] - o[0], i[1] - o[1], o[2] - i[2], o[3] - i[3])

    @property
    def _centreline(self) -> tuple[float, float, float, float]:
        o, i = self._rects()
        return (0.5 * (o[0] + i[0]), 0.5 * (o[1] + i[1]),
                0.5 * (o[2] + i[2]), 0.5 * (o[3] + i[3]))

    @property
    def waypoints(self) -> np.ndarray | None:
        """Ring: (W, 2) the patrol loop, counter-clockwise from the bottom-left corner of
        the centreline, corners included, no edge longer than ``waypoint_spacing``
        (the loop closes from the last waypoint back to the first); box: None."""
        if self.layout != "ring":
            return None
        return self._ring_waypoints()

    def _ring_waypoints(self) -> np.ndarray:
        corners = _rect_walls(self._centreline)[:, 0]
        pts = []
        for k in range(4):
            a, b = corners[k], corners[(k + 1) % 4]
            n_seg = max(1, math.ceil(np.linalg.norm(b - a) / self.waypoint_spacing - 1e-9))
            t = np.arange(n_seg)[:, None] / n_seg
            pts.append(a + t * (b - a))
        return np.concatenate(pts, axis=0)

    @property
    def routes(self) -> np.ndarray | None:
        """Ring: (N, W, 2), the loop for every robot; box: None (random, from
        :meth:`initial_conditions`)."""
        w = self.waypoints
        return None if w is None else np.repeat(w[None], self.n_robots, axis=0)

    @property
    def loop_length(self) -> float | None:
        """Ring: length of the closed waypoint loop, m; box: None."""
        if self.layout != "ring":
            return None
        return self._ring_loop_length()

    def _ring_loop_length(self) -> float:
        w = self._ring_waypoints()
        return float(np.linalg.norm(np.roll(w, -1, axis=0) - w, axis=1).sum())

    @property
    def _arc_spacing(self) -> float:
        return math.sqrt(2.0) * (2.0 * self.radius + self.start_gap)

    @property
    def max_robots(self) -> int | None:
        """Ring: the largest team that fits the loop (module doc); box: None (the box
        grows with N)."""
        if self.layout != "ring":
            return None
        return self._ring_max_robots()

    def _ring_max_robots(self) -> int:
        return int(math.floor(self._ring_loop_length() / self._arc_spacing + 1e-9))

    # ------------------------------------------------------------------ placement
    def initial_conditions(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``poses (N, 3), routes (N, W, 2), next_waypoint (N,) int64`` from ``rng`` only."""
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        if self.layout == "ring":
            return self._ring_initial(rng)
        return self._box_initial(rng)

    def _placement_ok(self, pos: np.ndarray) -> bool:
        if len(pos) > 1 and cKDTree(pos).query_pairs(2.0 * self.radius + self.start_gap):
            return False
        return bool(np.all(_point_segment_distance(pos, self.walls) >= self.wall_margin))

    def _lookahead_points(self, pos: np.ndarray, phi: np.ndarray) -> np.ndarray:
        return pos + self.lookahead * np.stack((np.cos(phi), np.sin(phi)), axis=1)

    def _lookahead_conflicts(self, pos: np.ndarray, phi: np.ndarray) -> np.ndarray:
        """Indices of robots to move so that every look-ahead point is at least ``2 r + 2 l
        + g`` from another's and ``r + l + wall_radius + g`` from a wall (``g`` the
        ``lookahead_clearance``: the safe set of a barrier filter with look-ahead ``l`` and
        margins up to ``g``): those near a wall and one robot of every close pair."""
        if self.lookahead == 0.0:
            return np.zeros(0, dtype=np.intp)
        p = self._lookahead_points(pos, phi)
        gap = self.lookahead_clearance
        wall_reach = self.radius + self.lookahead + self.wall_radius + gap
        near_wall = _point_segment_distance(p, self.walls).min(axis=1) < wall_reach
        pairs = cKDTree(p).query_pairs(2.0 * (self.radius + self.lookahead) + gap, output_type="ndarray")
        return np.union1d(np.flatnonzero(near_wall), pairs.max(axis=1, initial=-1)).astype(np.intp)

    @property
    def lookahead_clearance(self) -> float:
        """Gap (m) kept between look-ahead points at placement: ``clearance + 8
        (tracking_noise + lookahead heading_noise)``, the growth of a filter's margins for
        4 sigma of tracking error on each robot."""
        return self.clearance + 2.0 * TRACKING_SIGMAS * (self.tracking_noise + self.lookahead * self.heading_noise)

    @property
    def lookahead_spacing(self) -> float:
        """Ring: the arc spacing at which evenly spaced robots on the centreline, headed
        along it, keep their look-ahead points apart (``sqrt 2 (2 r + 2 l + clearance)``)."""
        return math.sqrt(2.0) * (2.0 * (self.radius + self.lookahead) + self.lookahead_clearance)

    def _ring_initial(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        wp = self._ring_waypoints()
        n, n_wp = self.n_robots, len(wp)
        seg = np.roll(wp, -1, axis=0) - wp
        seg_len = np.linalg.norm(seg, axis=1)
        cum = np.concatenate(([0.0], np.cumsum(seg_len)))
        length = cum[-1]
        gap = length / n
        along_max = 0.25 * max(0.0, gap - self._arc_spacing)
        lat_max = 0.5 * max(0.0, 0.5 * self._ring_corridor_width() - self.wall_margin)

        def place(phase: float, along: np.ndarray, lat: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            s = np.mod(phase + gap * np.arange(n) + along, length)
            k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, n_wp - 1)
            u = seg[k] / seg_len[k, None]
            p = wp[k] + (s - cum[k])[:, None] * u
            p = p + lat[:, None] * np.stack((-u[:, 1], u[:, 0]), axis=1)  # left = inwards
            return p, np.arctan2(u[:, 1], u[:, 0]), (k + 1) % n_wp

        # Look-ahead points apart too (in the barrier filter's safe set) if the team is
        # sparse enough for that; a denser team starts with bodies apart only.
        spread = gap >= self.lookahead_spacing
        for _ in range(_RING_ATTEMPTS):
            phase = rng.uniform(0.0, length)
            along = rng.uniform(-1.0, 1.0, n) * along_max
            lat = rng.uniform(-1.0, 1.0, n) * lat_max
            p, phi, nxt = place(phase, along, lat)
            if self._placement_ok(p) and not (spread and len(self._lookahead_conflicts(p, phi))):
                break
        else:
            # Evenly spaced on the centreline always fits (that is how max_robots is set).
            p, phi, nxt = place(phase, np.zeros(n), np.zeros(n))
            if not self._placement_ok(p):  # pragma: no cover - a geometry bug
                raise RuntimeError(f"could not place {n} robots in scenario {self.name!r}")
        poses = np.column_stack((p, phi))
        return poses, np.repeat(wp[None], n, axis=0), nxt.astype(np.int64)

    def _box_initial(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n, m = self.n_robots, self.wall_margin
        x0, y0, x1, y1 = self.bounds
        lo, hi = np.array([x0 + m, y0 + m]), np.array([x1 - m, y1 - m])
        pos = rng.uniform(lo, hi, size=(n, 2))
        phi = rng.uniform(-math.pi, math.pi, size=n)
        d_min = 2.0 * self.radius + self.start_gap
        # Random sequential adsorption of the bodies and, for the first half of the rounds,
        # of the look-ahead points too (a box too dense for those keeps bodies apart only):
        # each round redraws one robot of every offending pair, and those near a wall.
        spread = self.lookahead > 0
        for k in range(_BOX_ROUNDS):
            pairs = cKDTree(pos).query_pairs(d_min, output_type="ndarray")
            redo = np.unique(pairs.max(axis=1))
            if spread and k < _BOX_ROUNDS // 2:
                redo = np.union1d(redo, self._lookahead_conflicts(pos, phi))
            if len(redo) == 0:
                break
            pos[redo] = rng.uniform(lo, hi, size=(len(redo), 2))
            phi[redo] = rng.uniform(-math.pi, math.pi, size=len(redo))
        else:  # pragma: no cover - excluded by the packing check of __post_init__
            raise RuntimeError(f"could not place {n} robots in scenario {self.name!r}")
        routes = rng.uniform(lo, hi, size=(n, self.n_waypoints, 2))
        return np.column_stack((pos, phi)), routes, np.zeros(n, dtype=np.int64)

    # ------------------------------------------------------------------ dict / replace
    def to_dict(self) -> dict[str, Any]:
        """Plain dict of the fields (``Scenario.from_dict`` inverts it)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Scenario:
        """Build from a dict of fields; unknown keys are an error naming them."""
        _check_keys(d)
        return cls(**d)

    def replace(self, **kw: Any) -> Scenario:
        """A copy with some fields changed (validated again); unknown keys are errors."""
        _check_keys(kw)
        return dataclasses.replace(self, **kw)


_FIELDS = tuple(f.name for f in dataclasses.fields(Scenario))


def _check_keys(d: Iterable[str]) -> None:
    unknown = sorted(set(d) - set(_FIELDS))
    if unknown:
        raise ValueError(f"unknown Scenario field(s): {', '.join(unknown)} "
                         f"(known: {', '.join(_FIELDS)})")


_PRESETS: dict[str, dict[str, Any]] = {
    # Thesis 4.6: GRITSBot limits, L = 2 s; a Robotarium-sized ring corridor 0.5 m wide.
    "corridor": dict(
        name="corridor", layout="ring", n_robots=4, v_max=0.254, w_max=2.0 * math.pi,
        horizon=2.0, radius=0.05, outer=(-1.5, -1.0, 1.5, 1.0),
        inner=(-1.0, -0.5, 1.0, 0.5), waypoint_spacing=0.9),
    # Thesis ch. 5: 4 Khepera III, 0.3 m/s, L = 3 s (half of a 1.8 m testbed), 5 Hz.
    "testbed": dict(
        name="testbed", layout="ring", n_robots=4, v_max=0.3, w_max=2.0 * math.pi,
        horizon=3.0, radius=0.065, dt=0.2, outer=(-0.9, -0.9, 0.9, 0.9),
        inner=(-0.45, -0.45, 0.45, 0.45), waypoint_spacing=0.9, tracking_noise=0.0),
    # Random poses and routes at a fixed density, GRITSBot limits (thesis 4.5.2 scaling).
    "arena": dict(
        name="arena", layout="box", n_robots=20, v_max=0.254, w_max=2.0 * math.pi,
        horizon=2.0, radius=0.05, density=2.0, n_waypoints=8),
}


def list_scenarios() -> tuple[str, ...]:
    """Names accepted by :func:`make_scenario`."""
    return tuple(_PRESETS)


def make_scenario(name: str, /, **overrides: Any) -> Scenario:
    """The preset ``name`` with ``overrides`` applied; unknown names/keys -> ValueError."""
    if name not in _PRESETS:
        raise ValueError(f"unknown scenario {name!r}; known: {', '.join(_PRESETS)}")
    _check_keys(overrides)
    return Scenario(**{**_PRESETS[name], **overrides})
