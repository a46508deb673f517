"""Pictures of the patrol testbed in the style of the thesis's Figures 14-16 (section 4.6).

Pure drawing: a :class:`Frame` of plain NumPy arrays in, pixels out. Nothing here
simulates or decides anything; the environment fills a Frame from its own state.
pygame is imported only when a :class:`Renderer` is built, imageio only inside
:func:`save_png` (Pillow inside :func:`save_gif`), so ``import safetime_env.render`` needs
neither.

What is drawn (thesis section 4.6)
==================================  =====================================================
element                             look
==================================  =====================================================
walls                               thick dark grey segments
next waypoint of each robot         hollow purple diamond (not a circle: circles are
                                    robots and the red rings where open-loop paths end)
route (``routes="all"``)            thin light purple closed polyline through the route's
                                    waypoints, hollow purple squares on them
``Frame.waypoints``                 hollow purple squares (always drawn)
robot, packet received this step    green disc with a black heading tick
robot, no packet this step          red disc (it runs its last command open-loop)
robot in mode ``stopped``           dark red disc, thick black ring; ``STOP`` beside it
                                    where there is room
safe time                           ``"1.32 s"`` beside the robot (``inf`` as ``"inf"``,
                                    NaN draws nothing); which robots are labelled: see
                                    *Labels* below
open-loop path (unlinked robots)    red polyline (NaN-padded), a red ring where it ends
limiting neighbour set (open-loop)  blue rotated ellipse ``[cx, cy, a, b, angle]``
                                    (48-point polygon, faint blue fill under everything,
                                    outline over the robots so that a set smaller than
                                    the neighbour's disc still shows)
limiting wall (open-loop)           the wall segment drawn over in blue
header                              title and the fallback's meaning (``Frame.fallback``)
                                    top-left; ``t = 12.4 s`` and the playback speed
                                    (``"2x real time"``) top-right
legend                              bottom strip, with a metre scale bar
==================================  =====================================================

Labels
------
Text is placed, never just dropped on top of things: each robot's text block tries
sixteen boxes around it (the side away from its heading first) and takes the first that
stays inside the world area and overlaps no other label, no waypoint marker and no
robot, preferring boxes that cross no wall; a block that fits nowhere is left out
(:attr:`Renderer.last_dropped_labels`). The boxes drawn are
:attr:`Renderer.last_label_boxes`. Which robots carry a safe time: with a per-robot
fallback (``safe_time``, ``thesis``) the robots running open-loop (the safe time of the
packet they run) and the connected robots whose safe time is below the horizon (the
rest have ``L``, said once in the header); with a constant fallback (``stop``, ``hold``,
a timeout) none, the header states it; with ``fallback=None`` (a hand-made frame) every
robot whose safe time is not NaN. Placement order: open-loop robots, then the lowest
safe times, then ``STOP`` tags, then ``Frame.labels``.

The :class:`~safetime_env.frame.Frame` it draws: :mod:`safetime_env.frame` (its fields, the
colours); writing pictures to files: :mod:`safetime_env.images`. Both are re-exported here.

Renderer arguments
==================  =======================  ============================================
argument            default                  meaning
==================  =======================  ============================================
``render_mode``     (required)               ``"human"`` (window, ticks at ``fps``) or
                                             ``"rgb_array"`` (returns ``(H, W, 3)`` uint8)
``size``            ``(800, 560)``           picture ``(width, height)`` in pixels
``fps``             ``5``                    frame rate of the window (5 Hz host)
``routes``          ``"auto"``               ``"next"``: only each robot's next waypoint;
                                             ``"all"``: full routes too; ``"auto"``: full
                                             routes unless the scene is crowded (more
                                             than 12 robots or 24 distinct waypoints)
``playback_speed``  ``None``                 how many times real time the frames will be
                                             played at (``fps * dt`` of a GIF), stated
                                             top-right; None states nothing
``legend``          ``True``                 False: the bottom strip holds the scale bar
                                             only (compositions show one shared legend,
                                             :meth:`Renderer.legend_image`)
==================  =======================  ============================================

World to pixels (y up, aspect kept, centred in the area between header and legend)::

    s  = min((W_area - 2 m) / (xmax - xmin), (H_area - 2 m) / (ymax - ymin))
    px = cx + s (x - (xmin + xmax) / 2),   py = cy - s (y - (ymin + ymax) / 2)

Ellipse polygon: ``c + R(angle) [a cos t, b sin t]`` for 48 values of t.

Size (about 680 lines, one concept): the Renderer's drawing, label placement and legend
share its fonts, scale and surface; what a picture shows is :mod:`safetime_env.frame`, the
files :mod:`safetime_env.images`.

Version history: v0 (initial); v1: purple hollow waypoints and routes, placed labels,
scale bar, the fallback's meaning and the playback speed in the header, ellipse outlines
over the robots.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from .frame import (
    BLACK,
    BLUE,
    DARK_RED,
    ELLIPSE_POINTS,
    FALLBACK_KINDS,
    GREEN,
    GREY,
    LIGHT_BLUE,
    LIGHT_PURPLE,
    LINK_COLOURS,
    OPEN_LOOP,
    PURPLE,
    RED,
    ROUTE_MODES,
    STOPPED,
    TEXT,
    WALL,
    WHITE,
    Fallback,
    Frame,
    LabelBox,
    ScaleBar,
    ellipse_polygons,
    playback_text,
    resolve_routes,
)
from .images import check_frames, save_gif, save_png, surface_to_array

if TYPE_CHECKING:
    import pygame

__all__ = [
    "RENDER_MODES",
    "ROUTE_MODES",
    "FALLBACK_KINDS",
    "Fallback",
    "Frame",
    "LabelBox",
    "ScaleBar",
    "Renderer",
    "ellipse_polygons",
    "playback_text",
    "resolve_routes",
    "check_frames",
    "surface_to_array",
    "save_gif",
    "save_png",
    "WHITE", "WALL", "GREEN", "RED", "DARK_RED", "BLUE", "LIGHT_BLUE", "TEXT", "PURPLE",
    "LIGHT_PURPLE", "BLACK", "GREY", "LINK_COLOURS", "ELLIPSE_POINTS", "OPEN_LOOP", "STOPPED",
]

RENDER_MODES = ("human", "rgb_array")

_Colour = tuple[int, int, int]
#: a legend item ``(kind, colour, text)``, and placed in a row ``(kind, colour, text, x, width)``
_Item = tuple[str, _Colour, str]
_Placed = tuple[str, _Colour, str, int, int]
_Rect = tuple[float, float, float, float]


def _format_safe_time(s: float) -> str:
    if np.isnan(s):
        return ""
    if np.isinf(s):
        return "inf"
    return f"{s:.2f} s"


def _finite_runs(points: np.ndarray) -> list[slice]:
    """Maximal runs of consecutive finite rows of ``points`` (K, 2), as index slices."""
    ok = np.isfinite(points).all(axis=1)
    edges = np.flatnonzero(np.diff(np.concatenate(([0], ok.astype(np.int8), [0]))))
    return [slice(a, b) for a, b in zip(edges[::2], edges[1::2])]


def _nice_length(limit: float) -> float:
    """The largest 1, 2 or 5 times a power of ten that is <= ``limit`` (> 0)."""
    k = math.floor(math.log10(limit))
    for m in (5.0, 2.0, 1.0):
        v = m * 10.0 ** k
        if v <= limit * (1 + 1e-12):
            return v
    return 10.0 ** k  # pragma: no cover - 1 * 10^k <= limit always


def _format_metres(m: float) -> str:
    return f"{m:g} m" if m >= 0.01 else f"{m * 1000:g} mm"


class Renderer:
    """Draws :class:`Frame` objects with pygame (see the module docstring).

    ``rgb_array`` draws on an off-screen ``pygame.Surface`` and never initializes
    ``pygame.display``; ``human`` opens a window on the first :meth:`render`.

    After each :meth:`render`: :attr:`last_label_boxes` (the text blocks placed, pairwise
    disjoint), :attr:`last_dropped_labels` (robots whose text found no free place),
    :attr:`last_waypoint_boxes` (the waypoint markers' bounding boxes),
    :attr:`last_ellipses` (robots whose limiting neighbour's set was drawn),
    :attr:`last_limit_walls` (``(robot, wall)`` pairs: limiting walls drawn),
    :attr:`last_routes` (``"next"`` or ``"all"``: what was drawn of the routes) and
    :attr:`last_scale_bar`.
    """

    metadata = {"render_modes": list(RENDER_MODES)}

    def __init__(self, render_mode: str, size: tuple[int, int] = (800, 560), fps: int = 5,
                 routes: str = "auto", playback_speed: float | None = None, legend: bool = True) -> None:
        if render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be one of {RENDER_MODES}, got {render_mode!r}")
        try:
            w, h = (int(v) for v in size)
            bad_size = (w, h) != tuple(size) or w < 160 or h < 120
        except (TypeError, ValueError):
            bad_size = True
        if bad_size:
            raise ValueError(f"size must be two integers (width >= 160, height >= 120), got {size!r}")
        if isinstance(fps, bool) or not isinstance(fps, (int, np.integer)) or fps <= 0:
            raise ValueError(f"fps must be a positive integer, got {fps!r}")
        if routes not in ROUTE_MODES:
            raise ValueError(f"routes must be one of {ROUTE_MODES}, got {routes!r}")
        if not isinstance(legend, bool):
            raise ValueError(f"legend must be True or False, got {legend!r}")
        self.legend = legend
        self._playback = None if playback_speed is None else playback_text(playback_speed)
        self.render_mode = render_mode
        self.size = (w, h)
        self.fps = int(fps)
        self.routes = routes
        self.playback_speed = None if playback_speed is None else float(playback_speed)

        os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
        import pygame  # lazy: only a Renderer needs it

        self._pg = pygame
        pygame.font.init()  # fonts only; display is initialized by human mode alone
        unit = min(w, h)
        self._font = pygame.font.Font(None, max(14, round(unit / 22)))      # safe times
        self._font_small = pygame.font.Font(None, max(12, round(unit / 28)))  # labels, legend
        self._font_title = pygame.font.Font(None, max(16, round(unit / 19)))
        self._surface: pygame.Surface | None = pygame.Surface((w, h))  # None once closed
        self._window: pygame.Surface | None = None
        self._clock: pygame.time.Clock | None = None
        self._last_bounds: _Rect | None = None

        pad = max(4, round(unit / 80))
        self._pad = pad
        self._margin = max(6, round(unit / 40))  # world margin inside the drawing area
        self._wall_width = max(2, round(unit / 110))
        self._line_width = max(2, round(unit / 190))
        self._marker_half = max(3, round(unit / 120))  # half side of a waypoint square
        self._ring_radius = max(5, round(unit / 64))  # half diagonal of a next-waypoint diamond
        self._scale_room = max(60, w // 6)  # longest scale bar, pixels
        # The legend's height is reserved for every item, so the world area (and with it
        # every pixel position) is the same in every frame of a video.
        legend_rows = self._layout_legend(self._legend_items(routes_drawn=True) if legend else [], w)
        legend_h = len(legend_rows) * (self._font_small.get_linesize() + pad) + pad
        header_h = self._font_title.get_linesize() + self._font_small.get_linesize() + 2 * pad
        self._area = (0, header_h, w, h - header_h - legend_h)  # x, y, width, height

        self.last_label_boxes: tuple[LabelBox, ...] = ()
        self.last_dropped_labels: tuple[int, ...] = ()
        self.last_waypoint_boxes: tuple[tuple[int, int, int, int], ...] = ()
        self.last_ellipses: tuple[int, ...] = ()
        self.last_limit_walls: tuple[tuple[int, int], ...] = ()
        self.last_routes: str | None = None
        self.last_scale_bar: ScaleBar | None = None

    # ---- geometry -------------------------------------------------------------------
    @property
    def world_rect(self) -> tuple[int, int, int, int]:
        """``(x, y, width, height)`` in pixels of the area the world is drawn in (between
        the header and the legend); world drawing is clipped to it."""
        return self._area

    def scale(self, bounds: tuple[float, float, float, float] | None = None) -> float:
        """Pixels per metre for world ``bounds`` (default: the last rendered frame's)."""
        b = self._bounds(bounds)
        _, _, aw, ah = self._area
        m = self._margin
        return min((aw - 2 * m) / (b[2] - b[0]), (ah - 2 * m) / (b[3] - b[1]))

    def to_pixels(self, xy: ArrayLike, bounds: tuple[float, float, float, float] | None = None) -> np.ndarray:
        """World points ``(..., 2)`` (m) to float pixel coordinates ``(..., 2)`` (column,
        row; row 0 at the top). ``np.rint`` of the result is the pixel the renderer draws.
        ``bounds`` defaults to the last rendered frame's bounds."""
        b = self._bounds(bounds)
        xy = np.asarray(xy, dtype=float)
        if xy.shape[-1:] != (2,):
            raise ValueError(f"xy must have shape (..., 2), got {xy.shape}")
        s = self.scale(b)
        ax, ay, aw, ah = self._area
        cx, cy = ax + aw / 2.0, ay + ah / 2.0
        px = cx + s * (xy[..., 0] - 0.5 * (b[0] + b[2]))
        py = cy - s * (xy[..., 1] - 0.5 * (b[1] + b[3]))  # y up
        return np.stack([px, py], axis=-1)

    def _bounds(self, bounds: ArrayLike | None) -> _Rect:
        if bounds is None:
            if self._last_bounds is None:
                raise ValueError("bounds not given and no frame rendered yet")
            return self._last_bounds
        b = np.asarray(bounds, dtype=float)
        if b.shape != (4,) or not np.isfinite(b).all() or b[2] <= b[0] or b[3] <= b[1]:
            raise ValueError(f"bounds must be finite (xmin, ymin, xmax, ymax), got {bounds!r}")
        x0, y0, x1, y1 = (float(v) for v in b)
        return x0, y0, x1, y1

    # ---- drawing --------------------------------------------------------------------
    def render(self, frame: Frame) -> np.ndarray | None:
        """Draw ``frame``; ``rgb_array``: return ``(H, W, 3)`` uint8, ``human``: show it
        in the window (ticking at ``fps``) and return None."""
        if not isinstance(frame, Frame):
            raise ValueError(f"frame must be a Frame, got {type(frame).__name__}")
        surface = self._surface
        if surface is None:
            raise ValueError("render called after close")
        self._last_bounds = frame.bounds
        self._draw(frame, surface)
        if self.render_mode == "rgb_array":
            return surface_to_array(surface)
        self._show(surface)
        return None

    def _show(self, surface: pygame.Surface) -> None:
        pg = self._pg
        if self._window is None or self._clock is None:
            pg.display.init()
            self._window = pg.display.set_mode(self.size)
            pg.display.set_caption("safetime_env")
            self._clock = pg.time.Clock()
        pg.event.pump()  # keep the window responsive
        self._window.blit(surface, (0, 0))
        pg.display.flip()
        self._clock.tick(self.fps)

    def close(self) -> None:
        """Close the window (human mode); idempotent."""
        if self._window is not None:
            self._pg.display.quit()
            self._window = None
            self._clock = None
        self._surface = None

    def _draw(self, f: Frame, surf: pygame.Surface) -> None:
        pg = self._pg
        # (Frame fills these in; None is only what a caller may pass)
        assert f.routes is not None and f.next_waypoint is not None
        assert f.limit_walls is not None and f.path_ends is not None
        surf.fill(WHITE)
        # World drawing stays in its area: big reachable sets must not run over the legend.
        surf.set_clip(pg.Rect(*self._area))
        s = self.scale(f.bounds)
        n = f.n_robots
        rint = lambda a: np.rint(a).astype(int)  # noqa: E731
        centres = self.to_pixels(f.poses[:, :2])
        rpx = np.maximum(3.0, f.radii * s)
        c_int, r_int = rint(centres), np.maximum(2, rint(rpx))

        # Limiting neighbour sets of open-loop robots: faint fill under everything.
        show_ell = (f.modes == OPEN_LOOP) & np.isfinite(f.ellipses).all(axis=1)
        self.last_ellipses = tuple(int(i) for i in np.flatnonzero(show_ell))
        polys = rint(self.to_pixels(np.nan_to_num(ellipse_polygons(f.ellipses[show_ell]))))
        for poly in polys:
            pg.draw.polygon(surf, LIGHT_BLUE, poly.tolist())

        routes = resolve_routes(self.routes, f)
        self.last_routes = routes
        has_routes = f.routes.shape[1] > 0
        if has_routes and routes == "all":
            for route in np.unique(f.routes.reshape(n, -1), axis=0):  # shared loops once
                pts = rint(self.to_pixels(route.reshape(-1, 2)))
                if len(pts) >= 2:
                    pg.draw.lines(surf, LIGHT_PURPLE, True, pts.tolist(), 1)

        for seg in rint(self.to_pixels(f.walls)):
            pg.draw.line(surf, WALL, seg[0].tolist(), seg[1].tolist(), self._wall_width)
            for end in seg:  # round caps so corners join
                pg.draw.circle(surf, WALL, end.tolist(), self._wall_width // 2)

        # Waypoints: hollow purple squares (route and extra waypoints), hollow diamonds
        # (each robot's next one).
        boxes = []
        half = self._marker_half
        squares = f.waypoints
        if has_routes and routes == "all":
            squares = np.concatenate((squares, f.routes.reshape(-1, 2)))
        for c in rint(self.to_pixels(np.unique(squares, axis=0))) if len(squares) else ():
            rect = pg.Rect(int(c[0]) - half, int(c[1]) - half, 2 * half + 1, 2 * half + 1)
            pg.draw.rect(surf, PURPLE, rect, 2)
            boxes.append(rect)
        if has_routes and n:
            rr = self._ring_radius
            nxt = rint(self.to_pixels(f.routes[np.arange(n), f.next_waypoint]))
            for c in np.unique(nxt, axis=0):
                x, y = int(c[0]), int(c[1])
                pg.draw.polygon(surf, PURPLE, [(x, y - rr), (x + rr, y), (x, y + rr), (x - rr, y)], 2)
                boxes.append(pg.Rect(x - rr, y - rr, 2 * rr + 1, 2 * rr + 1))
        self.last_waypoint_boxes = tuple((int(b.x), int(b.y), int(b.w), int(b.h)) for b in boxes)

        # Open-loop paths of robots without a packet this step.
        ghosts, path_segments = [], []
        for i in np.flatnonzero(~f.link).tolist():
            runs = _finite_runs(f.paths[i])
            for run in runs:
                seg = rint(self.to_pixels(f.paths[i][run]))
                if len(seg) >= 2:
                    pg.draw.lines(surf, RED, False, seg.tolist(), self._line_width)
                    path_segments += list(zip(seg[:-1].tolist(), seg[1:].tolist()))
            if runs and f.path_ends[i]:  # ghost of the robot where the path ends (where it will stop)
                end = rint(self.to_pixels(f.paths[i][runs[-1].stop - 1]))
                rg = max(2, round(rpx[i]))
                pg.draw.circle(surf, RED, end.tolist(), rg, 1)
                ghosts.append(pg.Rect(int(end[0]) - rg - 1, int(end[1]) - rg - 1, 2 * rg + 3, 2 * rg + 3))

        # Robots: disc, black rim, heading tick that leaves the centre pixel uncovered.
        colour = np.where(f.link[:, None], np.array(GREEN),
                          np.where((f.modes == STOPPED)[:, None], np.array(DARK_RED), np.array(RED)))
        heading = np.stack([np.cos(f.poses[:, 2]), -np.sin(f.poses[:, 2])], axis=-1)  # pixel frame
        tick0 = rint(centres + 0.35 * rpx[:, None] * heading)
        tick1 = rint(centres + rpx[:, None] * heading)
        for i in range(n):
            c, r = c_int[i].tolist(), int(r_int[i])
            pg.draw.circle(surf, tuple(int(v) for v in colour[i]), c, r)
            stopped = f.modes[i] == STOPPED
            pg.draw.circle(surf, BLACK, c, r + (1 if stopped else 0), 2 if stopped else 1)
            pg.draw.line(surf, BLACK, tick0[i].tolist(), tick1[i].tolist(), max(2, self._line_width))

        # Outlines over the robots: a set still inside its robot's disc stays visible.
        for poly in polys:
            pg.draw.polygon(surf, BLUE, poly.tolist(), self._line_width)
        # Walls that limit an open-loop robot's safe time, drawn over in blue.
        limited = np.flatnonzero((f.modes == OPEN_LOOP) & (f.limit_walls >= 0))
        self.last_limit_walls = tuple((int(i), int(f.limit_walls[i])) for i in limited)
        wall_px = rint(self.to_pixels(f.walls))
        for k in np.unique(f.limit_walls[limited]):
            a, b = wall_px[k]
            pg.draw.line(surf, BLUE, a.tolist(), b.tolist(), self._wall_width)

        self._draw_labels(f, surf, c_int, r_int, heading, boxes + ghosts, path_segments)
        surf.set_clip(None)
        self._draw_header(f, surf)
        self.last_scale_bar = self._draw_legend(
            surf, self._area[1] + self._area[3],
            self._legend_items(has_routes and routes == "all") if self.legend else [], s)

    # ---- labels ---------------------------------------------------------------------
    def _label_blocks(self, f: Frame,
                      ) -> list[tuple[tuple[int, float, int], int, list[tuple[pygame.font.Font, str, _Colour]]]]:
        """``(priority, robot, [(font, text, colour), ...])`` for every robot with text,
        in placement order."""
        shown = f.shown_safe_times()
        open_loop = (f.modes == OPEN_LOOP) & ~f.link
        blocks = []
        for i in range(f.n_robots):
            lines = []
            if shown[i]:
                lines.append((self._font, _format_safe_time(f.safe_times[i]), TEXT))
            if f.modes[i] == STOPPED:
                lines.append((self._font_small, "STOP", DARK_RED))
            if f.labels and f.labels[i]:
                lines.append((self._font_small, f.labels[i], GREY))
            if not lines:
                continue
            if shown[i] and open_loop[i]:
                prio = 0
            elif shown[i]:
                prio = 1
            elif f.modes[i] == STOPPED:
                prio = 2
            else:
                prio = 3
            st = f.safe_times[i]
            blocks.append(((prio, st if shown[i] else math.inf, i), i, lines))
        blocks.sort(key=lambda b: b[0])
        return blocks

    def _draw_labels(self, f: Frame, surf: pygame.Surface, c_int: np.ndarray, r_int: np.ndarray, heading: np.ndarray,
                     marker_boxes: Sequence[pygame.Rect], path_segments: list[tuple[list[int], list[int]]]) -> None:
        pg = self._pg
        area = pg.Rect(*self._area)
        # Hard obstacles: every robot's disc, every waypoint marker and every end-of-path
        # ring; walls and open-loop paths only if no other place is left (text over a
        # line stays readable).
        obstacles = [pg.Rect(int(c[0]) - int(r) - 1, int(c[1]) - int(r) - 1, 2 * int(r) + 3, 2 * int(r) + 3)
                     for c, r in zip(c_int, r_int)]
        obstacles += list(marker_boxes)
        half_wall = self._wall_width // 2 + 1
        walls = np.rint(self.to_pixels(f.walls)).astype(int).tolist() if len(f.walls) else []
        walls += path_segments
        placed: list[pygame.Rect] = []
        dropped: list[int] = []
        out: list[LabelBox] = []
        gap = 3
        diag = 1.0 / math.sqrt(2.0)
        dirs = [(1, 0), (-1, 0), (0, -1), (0, 1), (diag, -diag), (-diag, -diag), (diag, diag), (-diag, diag)]
        for _, i, lines in self._label_blocks(f):
            imgs = [font.render(t, True, col) for font, t, col in lines]
            tw = max(im.get_width() for im in imgs)
            th = sum(im.get_height() for im in imgs)
            cx, cy, r = int(c_int[i, 0]), int(c_int[i, 1]), int(r_int[i])
            cands = []
            for ring, extra in enumerate((0, th)):
                for dx, dy in dirs:
                    d = r + gap + extra
                    # the box's nearest edge (or corner, diagonally) d pixels from the centre
                    x = cx + dx * d + (0 if dx > 0.1 else -tw if dx < -0.1 else -tw / 2)
                    y = cy + dy * d + (0 if dy > 0.1 else -th if dy < -0.1 else -th / 2)
                    away = dx * heading[i, 0] + dy * heading[i, 1]  # < 0: behind the robot
                    cands.append((ring, away, pg.Rect(round(x), round(y), tw, th)))
            cands.sort(key=lambda c: (c[0], c[1]))
            chosen = None
            for allow_walls in (False, True):
                for _, _, rect in cands:
                    if not area.contains(rect) or rect.collidelist(obstacles) >= 0 or rect.collidelist(placed) >= 0:
                        continue
                    if not allow_walls and any(rect.inflate(2 * half_wall, 2 * half_wall).clipline(a, b)
                                               for a, b in walls):
                        continue
                    chosen = rect
                    break
                if chosen is not None:
                    break
            if chosen is None:
                dropped.append(i)
                continue
            placed.append(chosen)
            y = chosen.y
            for im in imgs:
                surf.blit(im, (chosen.x, y))
                y += im.get_height()
            out.append(LabelBox(i, (chosen.x, chosen.y, chosen.w, chosen.h),
                                "\n".join(t for _, t, _ in lines)))
        self.last_label_boxes = tuple(out)
        self.last_dropped_labels = tuple(dropped)

    # ---- header and legend ----------------------------------------------------------
    def _fit(self, font: pygame.font.Font, text: str, width: int) -> str:
        """``text`` shortened with an ellipsis to at most ``width`` pixels."""
        if font.size(text)[0] <= width:
            return text
        while text and font.size(text + "...")[0] > width:
            text = text[:-1]
        return text + "..." if text else ""

    def _draw_header(self, f: Frame, surf: pygame.Surface) -> None:
        pad, w = self._pad, self.size[0]
        t_img = self._font_title.render(f"t = {f.time:.1f} s", True, TEXT)
        surf.blit(t_img, (w - pad - t_img.get_width(), pad))
        room = w - 4 * pad - t_img.get_width()
        if f.title:
            surf.blit(self._font_title.render(self._fit(self._font_title, f.title, room), True, TEXT), (pad, pad))
        y2 = pad + self._font_title.get_linesize()
        right = 0
        if self._playback:
            p_img = self._font_small.render(self._playback, True, TEXT)
            right = p_img.get_width()
            surf.blit(p_img, (w - pad - right, y2))
        if f.fallback is not None:
            text = f.fallback.describe()
            if f.fallback.per_robot and math.isfinite(f.horizon):
                text += f" (at most L = {f.horizon:g} s)"
            text = self._fit(self._font_small, text, w - 4 * pad - right)
            surf.blit(self._font_small.render(text, True, GREY), (pad, y2))

    def _legend_items(self, routes_drawn: bool) -> list[_Item]:
        items: list[_Item] = [("disc", GREEN, "packet received"), ("disc", RED, "no packet: open loop"),
                 ("stopped", DARK_RED, "stopped"), ("line", RED, "open-loop path, ring: its end"),
                 ("ellipse", BLUE, "limiting neighbour's reachable set"), ("wall", BLUE, "limiting wall"),
                 ("next", PURPLE, "next waypoint")]
        if routes_drawn:
            items.append(("route", PURPLE, "route"))
        items.append(("text", TEXT, "safe time (open loop, or < L)"))
        return items

    def _item_width(self, kind: str, text: str) -> int:
        icon = 2 * self._font_small.get_height()
        if kind == "scale":
            return self._scale_room + 4 + self._font_small.size("500 mm")[0] + 3 * self._pad
        if kind == "text":
            icon = self._font.size("1.3 s")[0]
        return icon + 4 + self._font_small.size(text)[0] + 3 * self._pad

    def _layout_legend(self, items: Sequence[_Item], width: int, scale_bar: bool = True) -> list[list[_Placed]]:
        """Rows of legend items ``(kind, colour, text, x, width)`` that fit ``width``, and
        the scale bar right-aligned in the last row (or a row of its own)."""
        rows: list[list[_Placed]] = []
        row: list[_Placed] = []
        used = self._pad
        for kind, col, text in items:
            iw = self._item_width(kind, text)
            if row and used + iw > width:
                rows.append(row)
                row, used = [], self._pad
            row.append((kind, col, text, used, iw))
            used += iw
        if scale_bar:
            sw = self._item_width("scale", "")
            if row and used + sw > width:
                rows.append(row)
                row = []
            row.append(("scale", BLACK, "", width - sw + 2 * self._pad, sw))
        rows.append(row)
        return rows

    def legend_image(self, width: int) -> np.ndarray:
        """The legend alone (no scale bar: that belongs to a picture's scale), ``(H,
        width, 3)`` uint8, for a composition of panels rendered with ``legend=False``
        that shows one legend for all."""
        if isinstance(width, bool) or not isinstance(width, (int, np.integer)) or width < 160:
            raise ValueError(f"width must be an integer >= 160, got {width!r}")
        items = self._legend_items(routes_drawn=self.routes != "next")
        rows = self._layout_legend(items, int(width), scale_bar=False)
        height = len(rows) * (self._font_small.get_linesize() + self._pad) + self._pad
        surf = self._pg.Surface((int(width), height))
        surf.fill(WHITE)
        self._draw_legend(surf, 0, items, None, rows, rule=False)
        return surface_to_array(surf)

    def _draw_legend(self, surf: pygame.Surface, y0: int, items: Sequence[_Item], scale: float | None,
                     rows: list[list[_Placed]] | None = None, rule: bool = True) -> ScaleBar | None:
        """Draw the legend rows from pixel row ``y0`` of ``surf``; returns the scale bar
        drawn (None without ``scale``)."""
        pg, pad = self._pg, self._pad
        font = self._font_small
        fh, ls = font.get_height(), font.get_linesize()
        icon = 2 * fh
        width = surf.get_width()
        if rule:
            pg.draw.line(surf, (200, 200, 200), (0, y0), (width, y0), 1)
        y = y0 + pad
        bar = None
        if rows is None:
            rows = self._layout_legend(items, width, scale_bar=scale is not None)
        for row in rows:
            cy = y + fh // 2
            for kind, col, text, x, _width in row:
                cx = x + icon // 2
                r = max(3, fh // 2 - 1)
                tx = x + icon + 4
                if kind == "disc":
                    pg.draw.circle(surf, col, (cx, cy), r)
                    pg.draw.circle(surf, BLACK, (cx, cy), r, 1)
                elif kind == "stopped":
                    pg.draw.circle(surf, col, (cx, cy), r)
                    pg.draw.circle(surf, BLACK, (cx, cy), r + 1, 2)
                elif kind == "line":
                    pg.draw.line(surf, col, (x, cy), (x + icon - r - 2, cy), self._line_width)
                    pg.draw.circle(surf, col, (x + icon - r, cy), r, 1)
                elif kind == "ellipse":
                    rect = pg.Rect(x, cy - r, icon, 2 * r)
                    pg.draw.ellipse(surf, LIGHT_BLUE, rect)
                    pg.draw.ellipse(surf, col, rect, self._line_width)
                elif kind == "wall":
                    pg.draw.line(surf, col, (x, cy), (x + icon, cy), self._wall_width)
                elif kind == "next":
                    d = min(r + 1, self._ring_radius)
                    pg.draw.polygon(surf, col, [(cx, cy - d), (cx + d, cy), (cx, cy + d), (cx - d, cy)], 2)
                elif kind == "route":
                    pg.draw.line(surf, LIGHT_PURPLE, (x, cy), (x + icon, cy), 1)
                    h = min(r, self._marker_half)
                    pg.draw.rect(surf, col, pg.Rect(cx - h, cy - h, 2 * h + 1, 2 * h + 1), 2)
                elif kind == "text":
                    sample = self._font.render("1.3 s", True, TEXT)
                    surf.blit(sample, (x, cy - sample.get_height() // 2))
                    tx = x + sample.get_width() + 4
                if kind == "scale":
                    assert scale is not None  # a scale item only with a scale
                    bar = self._draw_scale_bar(surf, x, cy, scale)
                else:
                    surf.blit(font.render(text, True, TEXT), (tx, y))
            y += ls + pad
        return bar

    def _draw_scale_bar(self, surf: pygame.Surface, x: int, cy: int, scale: float) -> ScaleBar:
        pg = self._pg
        metres = _nice_length(self._scale_room / scale)
        length = int(round(metres * scale))
        x1 = x + length
        pg.draw.line(surf, BLACK, (x, cy), (x1, cy), 2)
        for end in (x, x1):  # end ticks
            pg.draw.line(surf, BLACK, (end, cy - 4), (end, cy + 3), 1)
        label = self._font_small.render(_format_metres(metres), True, TEXT)
        surf.blit(label, (x1 + 4, cy - label.get_height() // 2))
        return ScaleBar(metres, int(x), int(x1), int(cy))
