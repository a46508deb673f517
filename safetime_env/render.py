"""Pictures of the patrol testbed in the style of the thesis's Figures 14-16 (section 4.6).

Pure drawing: a :class:`Frame` of plain NumPy arrays in, pixels out. Nothing here
simulates or decides anything; the environment fills a Frame from its own state.
pygame is imported only when a :class:`Renderer` is built, imageio only inside
:func:`save_gif` / :func:`save_png`, so ``import safetime_env.render`` needs neither.

What is drawn (thesis section 4.6)
==================================  =====================================================
element                             look
==================================  =====================================================
walls                               thick dark grey segments
waypoints                           small red squares
robot, packet received this step    green disc with a black heading tick
robot, no packet this step          red disc
robot in mode ``stopped``           dark red disc, black ring and a ``STOP`` tag
safe time sent this step            ``"1.32 s"`` beside the robot; ``inf`` as ``"inf"``;
                                    NaN draws nothing
open-loop path (unlinked robots)    red polyline (NaN-padded), a red ring where it ends
limiting neighbour set (open-loop)  blue rotated ellipse ``[cx, cy, a, b, angle]``
                                    (48-point polygon, faint blue fill)
title / time / legend               top-left / top-right ``t = 12.4 s`` / bottom strip
==================================  =====================================================

Frame fields (N robots, M walls, W waypoints, K path points)
============  ==========  ===============================================================
field         shape       meaning
============  ==========  ===============================================================
``bounds``    (4,)        world ``xmin, ymin, xmax, ymax`` (m)
``walls``     (M, 2, 2)   segments ``[[x0, y0], [x1, y1]]``
``waypoints`` (W, 2)      waypoint positions
``poses``     (N, 3)      ``[x, y, phi]``
``radii``     (N,)        robot radii (m)
``link``      (N,) bool   packet received this step
``modes``     (N,) int    0 closed_loop, 1 open_loop, 2 stopped (``firmware`` codes)
``safe_times``(N,)        seconds sent this step (``inf`` allowed, NaN = not shown)
``paths``     (N, K, 2)   remaining open-loop path of each robot, NaN-padded
``ellipses``  (N, 5)      limiting neighbour set of robot i, NaN row = none
``time``      scalar      simulation time (s), drawn top-right
``title``     str         drawn top-left
``labels``    N strings   optional per-robot labels (or empty)
============  ==========  ===============================================================

Renderer arguments
==================  =======================  ============================================
argument            default                  meaning
==================  =======================  ============================================
``render_mode``     (required)               ``"human"`` (window, ticks at ``fps``) or
                                             ``"rgb_array"`` (returns ``(H, W, 3)`` uint8)
``size``            ``(800, 560)``           picture ``(width, height)`` in pixels
``fps``             ``5``                    frame rate of the window (5 Hz host)
==================  =======================  ============================================

World to pixels (y up, aspect kept, centred in the area between title and legend)::

    s  = min((W_area - 2 m) / (xmax - xmin), (H_area - 2 m) / (ymax - ymin))
    px = cx + s (x - (xmin + xmax) / 2),   py = cy - s (y - (ymin + ymax) / 2)

Ellipse polygon: ``c + R(angle) [a cos t, b sin t]`` for 48 values of t.

Version history: v0 (initial).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = [
    "RENDER_MODES",
    "Frame",
    "Renderer",
    "ellipse_polygons",
    "save_gif",
    "save_png",
    "WHITE", "WALL", "GREEN", "RED", "DARK_RED", "BLUE", "LIGHT_BLUE", "TEXT",
]

RENDER_MODES = ("human", "rgb_array")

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

#: Vertices of each drawn ellipse polygon.
ELLIPSE_POINTS = 48

_CLOSED_LOOP, _OPEN_LOOP, _STOPPED = 0, 1, 2  # same codes as firmware.py (not imported: layering)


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


def ellipse_polygons(ellipses, n_points: int = ELLIPSE_POINTS) -> np.ndarray:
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
        if not np.isin(modes, (_CLOSED_LOOP, _OPEN_LOOP, _STOPPED)).all():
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

    @property
    def n_robots(self) -> int:
        return int(self.poses.shape[0])


def _format_safe_time(s: float) -> str:
    if np.isnan(s):
        return ""
    if np.isinf(s):
        return "inf"
    return f"{s:.2f} s"


def _finite_runs(points: np.ndarray):
    """Maximal runs of consecutive finite rows of ``points`` (K, 2), as index slices."""
    ok = np.isfinite(points).all(axis=1)
    edges = np.flatnonzero(np.diff(np.concatenate(([0], ok.astype(np.int8), [0]))))
    return [slice(a, b) for a, b in zip(edges[::2], edges[1::2])]


class Renderer:
    """Draws :class:`Frame` objects with pygame (see the module docstring).

    ``rgb_array`` draws on an off-screen ``pygame.Surface`` and never initializes
    ``pygame.display``; ``human`` opens a window on the first :meth:`render`.
    """

    metadata = {"render_modes": list(RENDER_MODES)}

    def __init__(self, render_mode: str, size: tuple = (800, 560), fps: int = 5):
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
        self.render_mode = render_mode
        self.size = (w, h)
        self.fps = int(fps)

        os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
        import pygame  # lazy: only a Renderer needs it

        self._pg = pygame
        pygame.font.init()  # fonts only; display is initialized by human mode alone
        unit = min(w, h)
        self._font = pygame.font.Font(None, max(14, round(unit / 22)))      # safe times
        self._font_small = pygame.font.Font(None, max(12, round(unit / 28)))  # labels, legend
        self._font_title = pygame.font.Font(None, max(16, round(unit / 19)))
        self._surface = pygame.Surface((w, h))
        self._window = None
        self._clock = None
        self._last_bounds = None

        pad = max(4, round(unit / 80))
        self._pad = pad
        self._margin = max(6, round(unit / 40))  # world margin inside the drawing area
        self._wall_width = max(2, round(unit / 110))
        self._line_width = max(2, round(unit / 190))
        self._legend = self._layout_legend()
        legend_h = len(self._legend) * (self._font_small.get_linesize() + pad) + pad
        title_h = self._font_title.get_linesize() + 2 * pad
        self._area = (0, title_h, w, h - title_h - legend_h)  # x, y, width, height

    # ---- geometry -------------------------------------------------------------------
    @property
    def world_rect(self) -> tuple:
        """``(x, y, width, height)`` in pixels of the area the world is drawn in (between
        the title strip and the legend); world drawing is clipped to it."""
        return self._area

    def scale(self, bounds=None) -> float:
        """Pixels per metre for world ``bounds`` (default: the last rendered frame's)."""
        b = self._bounds(bounds)
        _, _, aw, ah = self._area
        m = self._margin
        return min((aw - 2 * m) / (b[2] - b[0]), (ah - 2 * m) / (b[3] - b[1]))

    def to_pixels(self, xy, bounds=None) -> np.ndarray:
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

    def _bounds(self, bounds):
        if bounds is None:
            if self._last_bounds is None:
                raise ValueError("bounds not given and no frame rendered yet")
            return self._last_bounds
        b = np.asarray(bounds, dtype=float)
        if b.shape != (4,) or not np.isfinite(b).all() or b[2] <= b[0] or b[3] <= b[1]:
            raise ValueError(f"bounds must be finite (xmin, ymin, xmax, ymax), got {bounds!r}")
        return tuple(float(v) for v in b)

    # ---- drawing --------------------------------------------------------------------
    def render(self, frame: Frame):
        """Draw ``frame``; ``rgb_array``: return ``(H, W, 3)`` uint8, ``human``: show it
        in the window (ticking at ``fps``) and return None."""
        if not isinstance(frame, Frame):
            raise ValueError(f"frame must be a Frame, got {type(frame).__name__}")
        if self._surface is None:
            raise ValueError("render called after close")
        self._last_bounds = frame.bounds
        self._draw(frame)
        if self.render_mode == "rgb_array":
            # surfarray is (W, H, 3); images are (H, W, 3)
            return np.ascontiguousarray(
                np.transpose(self._pg.surfarray.array3d(self._surface), (1, 0, 2)), dtype=np.uint8)
        self._show()
        return None

    def _show(self):
        pg = self._pg
        if self._window is None:
            pg.display.init()
            self._window = pg.display.set_mode(self.size)
            pg.display.set_caption("safetime_env")
            self._clock = pg.time.Clock()
        pg.event.pump()  # keep the window responsive
        self._window.blit(self._surface, (0, 0))
        pg.display.flip()
        self._clock.tick(self.fps)

    def close(self):
        """Close the window (human mode); idempotent."""
        if self._window is not None:
            self._pg.display.quit()
            self._window = None
            self._clock = None
        self._surface = None

    def _draw(self, f: Frame):
        pg, surf = self._pg, self._surface
        surf.fill(WHITE)
        # World drawing stays in its area: big reachable sets must not run over the legend.
        surf.set_clip(pg.Rect(*self._area))
        s = self.scale(f.bounds)
        n = f.n_robots
        rint = lambda a: np.rint(a).astype(int)  # noqa: E731

        # Limiting neighbour sets of open-loop robots: faint fill under everything.
        show_ell = (f.modes == _OPEN_LOOP) & np.isfinite(f.ellipses).all(axis=1)
        polys = rint(self.to_pixels(np.nan_to_num(ellipse_polygons(f.ellipses[show_ell]))))
        for poly in polys:
            pg.draw.polygon(surf, LIGHT_BLUE, poly.tolist())

        for seg in rint(self.to_pixels(f.walls)):
            pg.draw.line(surf, WALL, seg[0].tolist(), seg[1].tolist(), self._wall_width)
            for end in seg:  # round caps so corners join
                pg.draw.circle(surf, WALL, end.tolist(), self._wall_width // 2)

        half = max(3, round(min(self.size) / 120))
        for c in rint(self.to_pixels(f.waypoints)):
            pg.draw.rect(surf, RED, pg.Rect(int(c[0]) - half, int(c[1]) - half, 2 * half + 1, 2 * half + 1))

        centres = self.to_pixels(f.poses[:, :2])
        rpx = np.maximum(3.0, f.radii * s)

        # Open-loop paths of robots without a packet this step.
        for i in np.flatnonzero(~f.link):
            runs = _finite_runs(f.paths[i])
            for run in runs:
                seg = rint(self.to_pixels(f.paths[i][run]))
                if len(seg) >= 2:
                    pg.draw.lines(surf, RED, False, seg.tolist(), self._line_width)
            if runs:  # ghost of the robot where the path ends (where it will stop)
                end = rint(self.to_pixels(f.paths[i][runs[-1].stop - 1]))
                pg.draw.circle(surf, RED, end.tolist(), max(2, round(rpx[i])), 1)

        for poly in polys:
            pg.draw.polygon(surf, BLUE, poly.tolist(), self._line_width)

        # Robots: disc, black rim, heading tick that leaves the centre pixel uncovered.
        colour = np.where(f.link[:, None], np.array(GREEN),
                          np.where((f.modes == _STOPPED)[:, None], np.array(DARK_RED), np.array(RED)))
        heading = np.stack([np.cos(f.poses[:, 2]), -np.sin(f.poses[:, 2])], axis=-1)  # pixel frame
        tick0 = rint(centres + 0.35 * rpx[:, None] * heading)
        tick1 = rint(centres + rpx[:, None] * heading)
        c_int, r_int = rint(centres), np.maximum(2, rint(rpx))
        for i in range(n):
            c, r = c_int[i].tolist(), int(r_int[i])
            pg.draw.circle(surf, tuple(int(v) for v in colour[i]), c, r)
            stopped = f.modes[i] == _STOPPED
            pg.draw.circle(surf, BLACK, c, r + (1 if stopped else 0), 2 if stopped else 1)
            pg.draw.line(surf, BLACK, tick0[i].tolist(), tick1[i].tolist(), max(2, self._line_width))

        # Text beside robots: safe time, then label / STOP below it.
        w, h = self.size
        for i in range(n):
            lines = []
            txt = _format_safe_time(f.safe_times[i])
            if txt:
                lines.append((self._font, txt, TEXT))
            if f.modes[i] == _STOPPED:
                lines.append((self._font_small, "STOP", DARK_RED))
            if f.labels:
                lines.append((self._font_small, f.labels[i], GREY))
            if not lines:
                continue
            imgs = [font.render(t, True, col) for font, t, col in lines]
            tw = max(im.get_width() for im in imgs)
            th = sum(im.get_height() for im in imgs)
            # Beside the robot, on the side it is not heading to (its path goes there).
            right = c_int[i, 0] + r_int[i] + 4
            left = c_int[i, 0] - r_int[i] - 4 - tw
            x = left if np.cos(f.poses[i, 2]) > 0.5 else right
            if x + tw > w - 2:
                x = left
            if x < 2:
                x = right
            y = int(np.clip(c_int[i, 1] - th // 2, 0, h - th))
            for im in imgs:
                surf.blit(im, (int(x), y))
                y += im.get_height()

        surf.set_clip(None)
        self._draw_header(f)
        self._draw_legend()

    def _draw_header(self, f: Frame):
        surf, pad, w = self._surface, self._pad, self.size[0]
        t_img = self._font_title.render(f"t = {f.time:.1f} s", True, TEXT)
        surf.blit(t_img, (w - pad - t_img.get_width(), pad))
        if f.title:
            surf.blit(self._font_title.render(f.title, True, TEXT), (pad, pad))

    def _layout_legend(self):
        """Rows of legend items ``(kind, colour, text, width)`` that fit the width."""
        items = [("disc", GREEN, "packet received"), ("disc", RED, "no packet (open loop)"),
                 ("disc", DARK_RED, "stopped"), ("line", RED, "open-loop path"),
                 ("ellipse", BLUE, "neighbour's reachable set"), ("square", RED, "waypoint")]
        fh = self._font_small.get_height()
        icon = 2 * fh
        rows, row, used = [], [], self._pad
        for kind, col, text in items:
            iw = icon + 4 + self._font_small.size(text)[0] + 3 * self._pad
            if row and used + iw > self.size[0]:
                rows.append(row)
                row, used = [], self._pad
            row.append((kind, col, text, iw))
            used += iw
        rows.append(row)
        return rows

    def _draw_legend(self):
        pg, surf, pad = self._pg, self._surface, self._pad
        font = self._font_small
        fh, ls = font.get_height(), font.get_linesize()
        icon = 2 * fh
        y0 = self._area[1] + self._area[3]
        pg.draw.line(surf, (200, 200, 200), (0, y0), (self.size[0], y0), 1)
        y = y0 + pad
        for row in self._legend:
            x = pad
            cy = y + fh // 2
            for kind, col, text, iw in row:
                cx = x + icon // 2
                r = max(3, fh // 2 - 1)
                if kind == "disc":
                    pg.draw.circle(surf, col, (cx, cy), r)
                    pg.draw.circle(surf, BLACK, (cx, cy), r, 1)
                elif kind == "line":
                    pg.draw.line(surf, col, (x, cy), (x + icon, cy), self._line_width)
                elif kind == "ellipse":
                    rect = pg.Rect(x, cy - r, icon, 2 * r)
                    pg.draw.ellipse(surf, LIGHT_BLUE, rect)
                    pg.draw.ellipse(surf, col, rect, self._line_width)
                else:
                    pg.draw.rect(surf, col, pg.Rect(cx - r + 1, cy - r + 1, 2 * r - 1, 2 * r - 1))
                surf.blit(font.render(text, True, TEXT), (x + icon + 4, y))
                x += iw
            y += ls + pad


def _check_image(name, a) -> np.ndarray:
    a = np.asarray(a)
    if a.ndim != 3 or a.shape[2] != 3 or a.dtype != np.uint8 or 0 in a.shape:
        raise ValueError(f"{name} must be a non-empty (H, W, 3) uint8 array, got "
                         f"shape {a.shape} dtype {a.dtype}")
    return a


def save_gif(frames, path, fps: float = 5) -> Path:
    """Write ``frames`` (list of equal ``(H, W, 3)`` uint8 arrays) as an animated GIF that
    loops forever, ``1/fps`` s per frame. Pillow merges consecutive identical frames into
    one with the summed duration (the timing is kept). Returns the path."""
    frames = list(frames)
    if not frames:
        raise ValueError("frames must not be empty")
    arrs = [_check_image(f"frames[{k}]", a) for k, a in enumerate(frames)]
    if any(a.shape != arrs[0].shape for a in arrs):
        raise ValueError(f"frames must all have the same shape, got {sorted({a.shape for a in arrs})}")
    if isinstance(fps, bool) or not np.isfinite(fps) or fps <= 0:
        raise ValueError(f"fps must be a positive number, got {fps!r}")
    import imageio.v3 as iio  # lazy

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # pillow plugin: duration in ms per frame, loop=0 = forever
    iio.imwrite(path, np.stack(arrs), extension=".gif", duration=1000.0 / fps, loop=0)
    return path


def save_png(frame_array, path) -> Path:
    """Write one ``(H, W, 3)`` uint8 picture as PNG. Returns the path."""
    a = _check_image("frame_array", frame_array)
    import imageio.v3 as iio  # lazy

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    iio.imwrite(path, a, extension=".png")
    return path
