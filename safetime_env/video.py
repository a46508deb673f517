"""Fallbacks side by side on one episode: the video behind ``safetime video``.

Each panel is the same scenario, team, seed and policy under a different fallback
(default ``stop``, ``hold``, ``safe_time``). The env draws its channel from its own RNG
stream, independent of what the robots do, so the same seed gives every panel the same
packet losses; :func:`compare_frames` checks that at every step (the ``link`` infos of
all panels must agree) and raises if they ever differ. Under each panel run its counters
so far: contacts (robot-robot and robot-wall), waypoints reached and stop-and-go events
(the firmware halting a moving robot), summed over the team, from the env's infos, the
same numbers :func:`safetime_env.experiments.run_episode` reports.

==================  ==================  ==================================================
argument            default             meaning
==================  ==================  ==================================================
``scenario``        ``"corridor"``      scenario name (``corridor``, ``testbed``, ``arena``)
``fallbacks``       stop, hold,         one panel each, left to right (shield fallbacks:
                    safe_time           names or a timeout in seconds)
``seed``            0                   the episode's seed (all panels)
``steps``           300                 host periods
``channel``         ``"default"``       the env's packet-loss model (a spec for
                                        :func:`safetime_env.comms.make_channel`)
``filter``          None                the shield's command filter (None or ``"cbf"``)
``policy``          ``"patrol"``        :func:`safetime_env.experiments.make_policy` name
``fps``             10                  frames per second of the video; the header states
                                        the playback speed ``fps * dt`` ("2x real time")
``panel_size``      (520, 440)          pixels per panel
``note``            ``""``              appended to the header (e.g. the channel in words)
``env_kwargs``                          further ``patrol_v0`` arguments (``n_robots``, ...)
==================  ==================  ==================================================

:func:`compare_video` writes the GIF (always, Pillow through imageio) and an MP4 (H.264
through imageio-ffmpeg, part of the ``render`` extra) when asked and installed; each file
replaces an existing one only once it is complete.

Face layer. Imports :mod:`safetime_env.experiments`, :mod:`safetime_env.outputs`,
:mod:`safetime_env.progress` and :mod:`safetime_env.report` of the face (and the renderer);
imported by the CLI.
"""

from __future__ import annotations

import importlib.util
import os
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np

from . import experiments
from .experiments import ChannelSpec, patrol_env
from .outputs import replacing
from .progress import progress_bar
from .render import TEXT, WHITE, Renderer, check_frames, playback_text, save_gif, surface_to_array
from .report import fallback_label

__all__ = ["DEFAULT_FALLBACKS", "PanelCounts", "CompareFrame", "CompareResult", "compare_frames",
           "compare_video", "save_mp4", "mp4_available"]

DEFAULT_FALLBACKS = ("stop", "hold", "safe_time")
_GAP = 4  # pixels between panels
_GAP_COLOUR = (200, 200, 200)


@dataclass(frozen=True)
class PanelCounts:
    """One panel's counters so far, summed over the team."""

    contacts: int  # robot-robot contacts (pairs) + robot-wall contacts
    waypoints: int
    stops: int  # stop-and-go events

    def text(self) -> str:
        return f"contacts {self.contacts}   waypoints {self.waypoints}   stop-and-go {self.stops}"


@dataclass(frozen=True)
class CompareFrame:
    """One composed picture, the counters it shows (panel by panel) and where things are:
    ``panel_boxes`` / ``counter_boxes`` are ``(x, y, w, h)`` of each panel's world
    picture and of the counter strip under it."""

    image: np.ndarray
    counts: tuple[PanelCounts, ...]
    panel_boxes: tuple[tuple[int, int, int, int], ...]
    counter_boxes: tuple[tuple[int, int, int, int], ...]
    playback_speed: float


@dataclass(frozen=True)
class CompareResult:
    """What :func:`compare_video` wrote, and the counters at the end of the episode."""

    gif: Path
    mp4: Path | None  # None: not asked for, or imageio-ffmpeg missing (``mp4_skipped`` says)
    mp4_skipped: str | None
    frames: int
    fallbacks: tuple[str, ...]
    counts: tuple[PanelCounts, ...]  # at the end of the episode
    panel_boxes: tuple[tuple[int, int, int, int], ...]  # (x, y, w, h) of each world panel
    counter_boxes: tuple[tuple[int, int, int, int], ...]  # (x, y, w, h) of each counter strip
    playback_speed: float
    seconds: float


def _counts(infos: dict[str, dict[str, Any]], agents: Sequence[str]) -> PanelCounts:
    def total(key: str) -> int:
        return sum(int(infos[a][key]) for a in agents)

    # each robot-robot contact is counted for both robots (as run_episode halves it)
    return PanelCounts(contacts=round(total("collisions") / 2) + total("wall_collisions"),
                       waypoints=total("waypoints"), stops=total("stops"))


class _Text:
    """pygame text rendered into NumPy strips (pygame is what the panels use already)."""

    def __init__(self, size: int) -> None:
        os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
        import pygame

        pygame.font.init()
        self._pg = pygame
        self.font = pygame.font.Font(None, size)

    def strip(self, lines: Sequence[str], width: int, pad: int) -> np.ndarray:
        """Centred lines of text on white, ``width`` pixels wide (too long lines are cut)."""
        pg = self._pg
        ls = self.font.get_linesize()
        surf = pg.Surface((width, len(lines) * ls + 2 * pad))
        surf.fill(WHITE)
        for k, line in enumerate(lines):
            while len(line) > 1 and self.font.size(line)[0] > width - 2 * pad:
                line = line[:-4] + "..."
            img = self.font.render(line, True, TEXT)
            surf.blit(img, (max(pad, (width - img.get_width()) // 2), pad + k * ls))
        return surface_to_array(surf)


def compare_frames(scenario: str = "corridor", fallbacks: Sequence[str | float] = DEFAULT_FALLBACKS, *,
                   seed: int = 0, steps: int = 300, channel: ChannelSpec = "default", filter: str | None = None,
                   policy: str = "patrol", fps: int = 10, panel_size: tuple[int, int] = (520, 440),
                   note: str = "", **env_kwargs: Any) -> Iterator[CompareFrame]:
    """Yield the composed picture of every step (module docstring), the panels stepped in
    lock step. Raises RuntimeError if the panels' packet losses ever differ."""
    fallbacks = tuple(fallbacks)
    if len(fallbacks) < 1:
        raise ValueError("fallbacks must name at least one fallback")
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
        raise ValueError(f"steps must be a positive integer, got {steps!r}")
    if isinstance(fps, bool) or not isinstance(fps, (int, np.integer)) or fps < 1:
        raise ValueError(f"fps must be a positive integer, got {fps!r}")
    envs = [experiments.make_env(scenario, fallback=fb, filter=filter, channel=channel, max_cycles=int(steps),
                                 **env_kwargs) for fb in fallbacks]
    renderers: list[Renderer] = []
    try:
        bases = [patrol_env(e) for e in envs]
        dt = bases[0].scenario.dt
        speed = fps * dt
        policies = [experiments.make_policy(policy, seed=seed) for _ in fallbacks]
        renderers += [Renderer("rgb_array", size=panel_size, legend=False) for _ in fallbacks]
        observations: list[dict[str, np.ndarray]] = []
        for env, pol in zip(envs, policies):
            pol.reset(seed)
            observations.append(env.reset(seed=seed)[0])
        agents = bases[0].possible_agents
        pw = renderers[0].size[0]
        width = len(fallbacks) * pw + (len(fallbacks) - 1) * _GAP
        unit = min(panel_size)
        head = _Text(max(16, round(unit / 17)))
        counter = _Text(max(16, round(unit / 19)))
        header = head.strip([f"{bases[0].scenario.name}, {policy} policy, seed {seed}: the same packet losses in "
                             f"every panel   {playback_text(speed)}" + (f"   {note}" if note else "")],
                            width, pad=6)
        legend = renderers[0].legend_image(width)
        gap = np.full((1, _GAP, 3), _GAP_COLOUR, dtype=np.uint8)
        while all(e.agents for e in envs):
            panels: list[np.ndarray] = []
            counts: list[PanelCounts] = []
            links: list[list[bool]] = []
            for env, base, pol, ren, k in zip(envs, bases, policies, renderers, range(len(envs))):
                obs, _, _, _, infos = env.step(pol.act(observations[k], base.host_view()))
                observations[k] = obs
                links.append([infos[a]["link"] for a in agents])
                counts.append(_counts(infos, agents))
                panels.append(cast(np.ndarray, ren.render(base.render_frame())))  # rgb_array: the frame
            if any(li != links[0] for li in links[1:]):
                raise RuntimeError(f"the panels' packet losses differ at t = {bases[0].host_view().time:.1f} s: "
                                   "the channel must not depend on the fallback")
            strips = [counter.strip([c.text()], pw, pad=4) for c in counts]
            rows = []
            for k, (p, st) in enumerate(zip(panels, strips)):
                if k:
                    rows.append(np.repeat(gap, p.shape[0] + st.shape[0], axis=0))
                rows.append(np.concatenate((p, st), axis=0))
            body = np.concatenate(rows, axis=1)
            hh, ph, sh = header.shape[0], panels[0].shape[0], strips[0].shape[0]
            xs = [k * (pw + _GAP) for k in range(len(panels))]
            yield CompareFrame(np.concatenate((header, body, legend), axis=0), tuple(counts),
                               panel_boxes=tuple((x, hh, pw, ph) for x in xs),
                               counter_boxes=tuple((x, hh + ph, pw, sh) for x in xs),
                               playback_speed=speed)
    finally:
        for ren in renderers:
            ren.close()
        for env in envs:
            env.close()


def mp4_available() -> bool:
    """imageio-ffmpeg (the ``render`` extra) is importable."""
    return importlib.util.find_spec("imageio_ffmpeg") is not None


def save_mp4(frames: Sequence[np.ndarray], path: str | os.PathLike[str], fps: float) -> Path:
    """Write ``frames`` (equal ``(H, W, 3)`` uint8 arrays) as an H.264 MP4 (yuv420p, so
    that browsers play it; odd sizes are padded with white to even) through
    imageio-ffmpeg; replaces ``path`` only once the new file is complete."""
    arrs = check_frames(frames)
    if isinstance(fps, bool) or not np.isfinite(fps) or fps <= 0:
        raise ValueError(f"fps must be a positive number, got {fps!r}")
    import imageio_ffmpeg

    h, w = arrs[0].shape[:2]
    he, we = h + h % 2, w + w % 2
    target = Path(path)
    with replacing(target) as tmp:
        writer = imageio_ffmpeg.write_frames(str(tmp), (we, he), fps=float(fps), codec="libx264",
                                             pix_fmt_in="rgb24", pix_fmt_out="yuv420p", macro_block_size=2,
                                             output_params=["-movflags", "+faststart"])
        writer.send(None)  # start the generator
        try:
            for a in arrs:
                if (he, we) != (h, w):
                    a = np.pad(a, ((0, he - h), (0, we - w), (0, 0)), constant_values=255)
                writer.send(np.ascontiguousarray(a))
        finally:
            writer.close()
    return target


def compare_video(gif_path: str | os.PathLike, scenario: str = "corridor",
                  fallbacks: Sequence[str | float] = DEFAULT_FALLBACKS, *, mp4: bool = True,
                  progress: bool = False, **kwargs: Any) -> CompareResult:
    """Write the side-by-side GIF at ``gif_path`` (and, with ``mp4`` and imageio-ffmpeg
    installed, the MP4 next to it with suffix ``.mp4``). ``kwargs``: those of
    :func:`compare_frames`. Returns what was written and the final counters."""
    gif_path = Path(gif_path)
    if gif_path.suffix.lower() != ".gif":
        raise ValueError(f"gif_path must end in .gif, got {str(gif_path)!r}")
    fps = kwargs.get("fps", 10)
    steps = kwargs.get("steps", 300)
    t0 = time.perf_counter()
    images: list[np.ndarray] = []
    last: CompareFrame | None = None
    with progress_bar(steps, f"video ({scenario}: {', '.join(map(fallback_label, fallbacks))})", "step",
                      progress) as bar:
        for cf in compare_frames(scenario, fallbacks, **kwargs):
            images.append(cf.image)
            last = cf
            bar.update(1)
    assert last is not None  # compare_frames yields at least one frame (steps >= 1)
    gif = save_gif(images, gif_path, fps=fps)
    mp4_path, skipped = None, None
    if mp4:
        if mp4_available():
            mp4_path = save_mp4(images, gif_path.with_suffix(".mp4"), fps=fps)
        else:
            skipped = "imageio-ffmpeg is not installed (pip install 'safetime_env[render]')"
    return CompareResult(gif=gif, mp4=mp4_path, mp4_skipped=skipped, frames=len(images),
                         fallbacks=tuple(fallback_label(f) for f in fallbacks), counts=last.counts,
                         panel_boxes=last.panel_boxes, counter_boxes=last.counter_boxes,
                         playback_speed=last.playback_speed, seconds=time.perf_counter() - t0)
