"""What a picture shows: the :class:`Frame` (plain NumPy arrays the env fills from its
own state), the fallback it states (:class:`Fallback`), the colours, and the geometry
helpers the renderer and the tests share. No pygame, no drawing: :mod:`safetime_env.render`
draws Frames, :mod:`safetime_env.images` writes the pictures to files.

Colours say one thing each: green, red and dark red are the link states of robots and
nothing else; waypoints and routes are purple, hollow; the limiting neighbour's set is
blue. A reader never has to tell a waypoint from a robot that missed its packet.

Frame fields (N robots, M walls, W waypoints, P route waypoints, K path points)
=================  ==========  ==========================================================
field              shape       meaning
=================  ==========  ==========================================================
``bounds``         (4,)        world ``xmin, ymin, xmax, ymax`` (m)
``walls``          (M, 2, 2)   segments ``[[x0, y0], [x1, y1]]``
``waypoints``      (W, 2)      extra waypoint markers, always drawn (may be empty)
``poses``          (N, 3)      ``[x, y, phi]``
``radii``          (N,)        robot radii (m)
``link``           (N,) bool   packet received this step
``modes``          (N,) int    0 closed_loop, 1 open_loop, 2 stopped (``firmware`` codes)
``safe_times``     (N,)        seconds: sent this step, or run open-loop (``inf`` allowed,
                               NaN = not shown)
``paths``          (N, K, 2)   remaining open-loop path of each robot, NaN-padded
``ellipses``       (N, 5)      limiting neighbour set of robot i, NaN row = none
``time``           scalar      simulation time (s), drawn top-right
``title``          str         drawn top-left
``labels``         N strings   optional per-robot labels (or empty)
``routes``         (N, P, 2)   each robot's cyclic route (default: none, ``(N, 0, 2)``)
``next_waypoint``  (N,) int    index into ``routes[i]`` of robot i's next waypoint
``horizon``        scalar      the cap L on safe times (s, ``inf`` = none): safe times
                               below it are "limited" and labelled
``fallback``       Fallback    what a robot does on packet loss (or None: unknown)
``limit_walls``    (N,) int    the wall segment that limits robot i (-1 = none; default)
``path_ends``      (N,) bool   the robot stops where its path ends: ring drawn there
                               (default True; False for ``hold``, which never stops)
=================  ==========  ==========================================================

Mode codes: ``CLOSED_LOOP = 0``, ``OPEN_LOOP = 1``, ``STOPPED = 2``, the firmware's
(:mod:`safetime_env.firmware`; not imported: pictures do not depend on the simulation).

Version history: v0 (initial: out of ``render``, v1 of which introduced the purple waypoints,
the placed labels' boxes and the scale bar).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    "ROUTE_MODES", "FALLBACK_KINDS", "CLOSED_LOOP", "OPEN_LOOP", "STOPPED", "ELLIPSE_POINTS",
    "AUTO_ROUTES_MAX_ROBOTS", "AUTO_ROUTES_MAX_WAYPOINTS", "Fallback", "Frame", "LabelBox", "ScaleBar",
    "ellipse_polygons", "playback_text", "resolve_routes",
    "WHITE", "WALL", "GREEN", "RED", "DARK_RED", "BLUE", "LIGHT_BLUE", "TEXT", "GREY", "PURPLE",
    "LIGHT_PURPLE", "BLACK", "LINK_COLOURS",
]

ROUTE_MODES = ("auto", "next", "all")

# Colours (RGB). Tests compare pixels against these exact values.
WHITE = (255, 255, 255)
WALL = (64, 64, 64)
GREEN = (0, 170, 60)
RED = (225, 30, 30)
DARK_RED = (120, 0, 0)
BLUE = (20, 60, 230)
LIGHT_BLUE = (222, 230, 255)
TEXT = (20, 20, 20)
GREY = (110, 110, 110)
BLACK = (0, 0, 0)
# Waypoints: a hue (about 280 degrees) far from the link states' green and reds, and
# from the blue of the reachable sets.
PURPLE = (120, 50, 170)
LIGHT_PURPLE = (195, 160, 215)
#: The colours that mean a link state; nothing else is drawn in them.
LINK_COLOURS = (GREEN, RED, DARK_RED)

#: Vertices of each drawn ellipse polygon.
ELLIPSE_POINTS = 48
#: ``routes="auto"`` draws full routes up to this many robots and distinct waypoints.
AUTO_ROUTES_MAX_ROBOTS = 12
AUTO_ROUTES_MAX_WAYPOINTS = 24

CLOSED_LOOP, OPEN_LOOP, STOPPED = 0, 1, 2  # the firmware's codes (not imported: layering; a test holds them equal)

FALLBACK_KINDS = ("stop", "hold", "timeout", "safe_time", "thesis", "custom")


@dataclass(frozen=True)
class Fallback:
    """What a robot does when its packets stop arriving, as the picture states it.

    ``kind`` is one of :data:`FALLBACK_KINDS` (the shield's fallbacks; ``"timeout"`` is
    a fixed number of seconds, given as ``timeout``; ``"custom"`` a rule of the user's,
    named ``rule``). The bare environment sends safe time 0: ``Fallback("stop")``.
    """

    kind: str
    timeout: float | None = None
    rule: str | None = None

    def __post_init__(self):
        if self.kind not in FALLBACK_KINDS:
            raise ValueError(f"Fallback kind must be one of {FALLBACK_KINDS}, got {self.kind!r}")
        if (self.kind == "custom") != isinstance(self.rule, str):
            raise ValueError(f"Fallback rule names a custom rule: give it exactly with kind 'custom', got "
                             f"kind {self.kind!r} with rule {self.rule!r}")
        if self.kind == "timeout":
            t = self.timeout
            if (isinstance(t, bool) or not isinstance(t, numbers.Real) or not math.isfinite(t)
                    or t < 0):
                raise ValueError(f"Fallback timeout must be a finite number of seconds >= 0, got {t!r}")
            object.__setattr__(self, "timeout", float(t))
        elif self.timeout is not None:
            raise ValueError(f"Fallback timeout is only for kind 'timeout', got kind {self.kind!r} "
                             f"with timeout {self.timeout!r}")

    @property
    def per_robot(self) -> bool:
        """Safe times differ robot by robot (worth a label), or are one constant."""
        return self.kind in ("safe_time", "thesis", "custom")

    def describe(self) -> str:
        """One line for the picture's header."""
        if self.kind == "timeout":
            if self.timeout == 0:
                return "on loss: stop at once (timeout 0 s)"
            return f"on loss: run on for {self.timeout:g} s, then stop"
        if self.kind == "custom":
            return f"on loss: run on for the safe time of {self.rule}, then stop"
        return {
            "stop": "on loss: stop at once",
            "hold": "on loss: run on until the link returns (no timeout)",
            "safe_time": "on loss: run on for the certified safe time, then stop",
            "thesis": "on loss: run on for the thesis's safe time (unsound), then stop",
        }[self.kind]


@dataclass(frozen=True)
class LabelBox:
    """A text block the renderer placed: ``rect`` is ``(x, y, width, height)`` in pixels."""

    robot: int
    rect: tuple[int, int, int, int]
    text: str


@dataclass(frozen=True)
class ScaleBar:
    """The scale bar drawn in the legend: ``metres`` long, from pixel column ``x0`` to
    ``x1`` on row ``y`` (``x1 - x0`` = ``metres`` times the scale, rounded)."""

    metres: float
    x0: int
    x1: int
    y: int


def playback_text(speed: float) -> str:
    """``2.0`` -> ``"2x real time"``, ``1.0`` -> ``"real time"``, ``0.5`` -> ``"0.5x real time"``."""
    if isinstance(speed, bool) or not isinstance(speed, numbers.Real) or not math.isfinite(speed) or speed <= 0:
        raise ValueError(f"playback_speed must be a positive finite number, got {speed!r}")
    if abs(speed - 1.0) < 1e-9:
        return "real time"
    return f"{speed:.3g}x real time"


def _as_array(name, value, dtype, tail):
    """``value`` as an array of shape ``(n, *tail)``; empty inputs of any shape become
    ``(0, *tail)`` so that ``[]`` works for an empty team or no walls."""
    arr = np.array(value, dtype=dtype)  # a copy: the frame freezes it, not the caller's array
    if arr.size == 0 and arr.shape[1:] != tail:
        arr = arr.reshape((0, *tail))
    if arr.ndim != 1 + len(tail) or arr.shape[1:] != tail:
        want = "(n, " + ", ".join(str(t) for t in tail) + ")" if tail else "(n,)"
        raise ValueError(f"{name} must have shape {want}, got {arr.shape}")
    return arr


def ellipse_polygons(ellipses: ArrayLike, n_points: int = ELLIPSE_POINTS) -> np.ndarray:
    """Polygons ``(E, n_points, 2)`` of ellipses ``(E, 5)`` rows ``[cx, cy, a, b, angle]``
    (a along ``angle``); rows with any non-finite entry give NaN polygons."""
    e = np.asarray(ellipses, dtype=float).reshape(-1, 5)
    t = np.linspace(0.0, 2.0 * np.pi, n_points, endpoint=False)
    ca, sa = np.cos(e[:, 4:5]), np.sin(e[:, 4:5])
    u = e[:, 2:3] * np.cos(t)  # along the major direction
    w = e[:, 3:4] * np.sin(t)
    pts = np.stack([e[:, 0:1] + ca * u - sa * w, e[:, 1:2] + sa * u + ca * w], axis=-1)
    pts[~np.isfinite(e).all(axis=1)] = np.nan
    return pts


@dataclass(frozen=True, eq=False)
class Frame:
    """Everything one picture needs, as plain arrays (see the module table). Validated
    and converted to read-only arrays on construction; a bad field raises ValueError
    naming it."""

    bounds: tuple
    walls: np.ndarray
    waypoints: np.ndarray
    poses: np.ndarray
    radii: np.ndarray
    link: np.ndarray
    modes: np.ndarray
    safe_times: np.ndarray
    paths: np.ndarray
    ellipses: np.ndarray
    time: float = 0.0
    title: str = ""
    labels: tuple = field(default=())
    routes: np.ndarray | None = None
    next_waypoint: np.ndarray | None = None
    horizon: float = math.inf
    fallback: Fallback | None = None
    limit_walls: np.ndarray | None = None
    path_ends: np.ndarray | None = None

    def __post_init__(self):
        def put(name, value):
            if isinstance(value, np.ndarray):
                value.setflags(write=False)
            object.__setattr__(self, name, value)

        b = np.asarray(self.bounds, dtype=float)
        if b.shape != (4,) or not np.isfinite(b).all() or b[2] <= b[0] or b[3] <= b[1]:
            raise ValueError(f"bounds must be finite (xmin, ymin, xmax, ymax) with xmax > xmin "
                             f"and ymax > ymin, got {self.bounds!r}")
        put("bounds", tuple(float(v) for v in b))

        walls = _as_array("walls", self.walls, float, (2, 2))
        if not np.isfinite(walls).all():
            raise ValueError("walls must be finite")
        put("walls", walls)
        waypoints = _as_array("waypoints", self.waypoints, float, (2,))
        if not np.isfinite(waypoints).all():
            raise ValueError("waypoints must be finite")
        put("waypoints", waypoints)

        poses = _as_array("poses", self.poses, float, (3,))
        if not np.isfinite(poses).all():
            raise ValueError("poses must be finite")
        n = poses.shape[0]
        put("poses", poses)

        def per_robot(name, value, dtype, tail=()):
            arr = _as_array(name, value, dtype, tail)
            if arr.shape[0] != n:
                raise ValueError(f"{name} has {arr.shape[0]} rows, poses has {n}")
            return arr

        radii = per_robot("radii", self.radii, float)
        if not (np.isfinite(radii).all() and (radii >= 0).all()):
            raise ValueError("radii must be finite and >= 0")
        put("radii", radii)

        link_raw = np.asarray(self.link)
        if link_raw.size and link_raw.dtype != bool:
            raise ValueError(f"link must be boolean, got dtype {link_raw.dtype}")
        put("link", per_robot("link", link_raw, bool))

        modes = per_robot("modes", self.modes, np.int64)
        if not np.isin(modes, (CLOSED_LOOP, OPEN_LOOP, STOPPED)).all():
            raise ValueError(f"modes must be 0 (closed_loop), 1 (open_loop) or 2 (stopped), "
                             f"got {np.unique(modes).tolist()}")
        put("modes", modes.astype(np.int8))

        st = per_robot("safe_times", self.safe_times, float)
        if (st < 0).any():  # NaN compares False: allowed ("not shown")
            raise ValueError("safe_times must be >= 0, inf or NaN")
        put("safe_times", st)

        paths = np.array(self.paths, dtype=float)
        if paths.size == 0 and paths.ndim != 3:
            paths = paths.reshape((n, 0, 2))
        if paths.ndim != 3 or paths.shape[0] != n or paths.shape[2] != 2:
            raise ValueError(f"paths must have shape ({n}, K, 2), got {paths.shape}")
        if np.isinf(paths).any():
            raise ValueError("paths must be finite or NaN (padding)")
        put("paths", paths)

        ell = per_robot("ellipses", self.ellipses, float, (5,))
        if (ell[:, 2:4] < 0).any():
            raise ValueError("ellipses semi-axes a, b must be >= 0")
        put("ellipses", ell)

        if not math.isfinite(float(self.time)):
            raise ValueError(f"time must be finite, got {self.time!r}")
        put("time", float(self.time))
        if not isinstance(self.title, str):
            raise ValueError(f"title must be a str, got {type(self.title).__name__}")
        labels = tuple(str(s) for s in self.labels)
        if labels and len(labels) != n:
            raise ValueError(f"labels has {len(labels)} entries, poses has {n}")
        put("labels", labels)

        routes = np.zeros((n, 0, 2)) if self.routes is None else np.array(self.routes, dtype=float)
        if routes.ndim != 3 or routes.shape[0] != n or routes.shape[2] != 2:
            raise ValueError(f"routes must have shape ({n}, P, 2), got {routes.shape}")
        if not np.isfinite(routes).all():
            raise ValueError("routes must be finite")
        put("routes", routes)
        p = routes.shape[1]
        if self.next_waypoint is None:
            if p:
                raise ValueError("next_waypoint must be given with routes")
            nxt = np.full(n, -1, dtype=np.int64)
        else:
            raw = np.asarray(self.next_waypoint)
            if raw.size and not np.issubdtype(raw.dtype, np.integer):
                raise ValueError(f"next_waypoint must be integers, got dtype {raw.dtype}")
            nxt = per_robot("next_waypoint", raw, np.int64)
            if p and ((nxt < 0) | (nxt >= p)).any():
                raise ValueError(f"next_waypoint must lie in [0, {p}) (the routes' length), got "
                                 f"{nxt.tolist()}")
        put("next_waypoint", nxt)

        try:
            horizon = float(self.horizon)
        except (TypeError, ValueError):
            raise ValueError(f"horizon must be a number of seconds > 0 or inf, got {self.horizon!r}") from None
        if not horizon > 0:  # NaN fails too
            raise ValueError(f"horizon must be a number of seconds > 0 or inf, got {self.horizon!r}")
        put("horizon", horizon)
        if self.limit_walls is None:
            lw = np.full(n, -1, dtype=np.int64)
        else:
            raw = np.asarray(self.limit_walls)
            if raw.size and not np.issubdtype(raw.dtype, np.integer):
                raise ValueError(f"limit_walls must be integers, got dtype {raw.dtype}")
            lw = per_robot("limit_walls", raw, np.int64)
            if ((lw < -1) | (lw >= len(walls))).any():
                raise ValueError(f"limit_walls must be -1 (none) or an index into walls "
                                 f"[0, {len(walls)}), got {lw.tolist()}")
        put("limit_walls", lw)
        if self.path_ends is None:
            ends = np.ones(n, dtype=bool)
        else:
            raw = np.asarray(self.path_ends)
            if raw.size and raw.dtype != bool:
                raise ValueError(f"path_ends must be boolean, got dtype {raw.dtype}")
            ends = per_robot("path_ends", raw, bool)
        put("path_ends", ends)
        if self.fallback is not None and not isinstance(self.fallback, Fallback):
            raise ValueError(f"fallback must be a safetime_env.render.Fallback or None, got "
                             f"{type(self.fallback).__name__}")

    @property
    def n_robots(self) -> int:
        return int(self.poses.shape[0])

    def shown_safe_times(self) -> np.ndarray:
        """(N,) bool: robots whose safe time the picture labels (module docstring, *Labels*)."""
        st = self.safe_times
        finite_or_inf = ~np.isnan(st)
        if self.fallback is None:
            return finite_or_inf
        if not self.fallback.per_robot:
            return np.zeros(self.n_robots, dtype=bool)
        open_loop = (self.modes == OPEN_LOOP) & ~self.link
        return finite_or_inf & (open_loop | (self.link & (st < self.horizon)))


def resolve_routes(mode: str, frame: Frame) -> str:
    """``"next"`` or ``"all"``: what ``mode`` (one of :data:`ROUTE_MODES`) draws for ``frame``."""
    if mode != "auto":
        return mode
    routes = frame.routes
    assert routes is not None  # Frame made it (N, P, 2)
    p = routes.shape[1]
    if p == 0:
        return "next"
    distinct = len(np.unique(routes.reshape(-1, 2), axis=0))
    crowded = frame.n_robots > AUTO_ROUTES_MAX_ROBOTS or distinct > AUTO_ROUTES_MAX_WAYPOINTS
    return "next" if crowded else "all"
