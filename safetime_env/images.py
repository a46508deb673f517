"""Pictures to files: GIF (one exact palette for all frames) and PNG, each replacing its
path only once the new file is complete, and the checks of what is written.

GIF: the drawing colours (:mod:`safetime_env.frame`) are always in the palette, exactly;
the rest is sampled from a few frames; every pixel is mapped to its nearest palette colour
without dithering (a 300-frame comparison: 4.0 MB -> 1.45 MB, the colours exact). Pillow
is imported inside :func:`save_gif`, imageio inside :func:`save_png`.

Version history: v0 (initial: out of ``render``).
"""

from __future__ import annotations

import numbers
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .frame import BLACK, BLUE, DARK_RED, GREEN, GREY, LIGHT_BLUE, LIGHT_PURPLE, PURPLE, RED, TEXT, WALL, WHITE
from .outputs import replacing

if TYPE_CHECKING:
    import pygame

__all__ = ["surface_to_array", "check_frames", "save_gif", "save_png"]


def surface_to_array(surface: pygame.Surface) -> np.ndarray:
    """A pygame Surface as a writable ``(H, W, 3)`` uint8 image (row-major RGB: one copy,
    where surfarray's column-major array needs a transpose and a second copy)."""
    import pygame

    w, h = surface.get_size()
    return np.frombuffer(pygame.image.tobytes(surface, "RGB"), dtype=np.uint8).reshape(h, w, 3).copy()


def _check_image(name: str, a: object) -> np.ndarray:
    a = np.asarray(a)
    if a.ndim != 3 or a.shape[2] != 3 or a.dtype != np.uint8 or 0 in a.shape:
        raise ValueError(f"{name} must be a non-empty (H, W, 3) uint8 array, got "
                         f"shape {a.shape} dtype {a.dtype}")
    return a


def check_frames(frames: Iterable[object]) -> list[np.ndarray]:
    """``frames`` as a non-empty list of equal ``(H, W, 3)`` uint8 arrays, else ValueError
    naming the bad one."""
    items = list(frames)
    if not items:
        raise ValueError("frames must not be empty")
    arrs = [_check_image(f"frames[{k}]", a) for k, a in enumerate(items)]
    if any(a.shape != arrs[0].shape for a in arrs):
        raise ValueError(f"frames must all have the same shape, got {sorted({a.shape for a in arrs})}")
    return arrs


#: Colours every GIF palette holds exactly (the legend's meanings must survive quantization).
_GIF_COLOURS = (WHITE, WALL, GREEN, RED, DARK_RED, BLUE, LIGHT_BLUE, TEXT, GREY, BLACK, PURPLE, LIGHT_PURPLE,
                (200, 200, 200))
_GIF_SAMPLES = 12  # frames sampled for the rest of the palette


def _gif_palette(arrs: Sequence[np.ndarray]) -> np.ndarray:
    """One palette ``(256, 3)`` uint8 for every frame: the drawing colours exactly, then a
    median cut (Pillow) of a few evenly spaced frames (anti-aliased text and lines)."""
    from PIL import Image

    picks = np.linspace(0, len(arrs) - 1, min(_GIF_SAMPLES, len(arrs))).round().astype(int)
    sample = Image.fromarray(np.concatenate([arrs[k] for k in picks], axis=0))
    rest = sample.quantize(colors=256 - len(_GIF_COLOURS), method=Image.Quantize.MEDIANCUT,
                           dither=Image.Dither.NONE).getpalette()
    assert rest is not None  # a quantized (mode P) image has a palette
    flat = [c for col in _GIF_COLOURS for c in col] + list(rest)
    return np.array((flat + [0] * 768)[:768], dtype=np.uint8).reshape(256, 3)


class _NearestColour:
    """Index of the nearest palette colour of every pixel, exact (Pillow's own mapping to a
    given palette looks colours up in coarse cells: it turned white into (252, 252, 252)).
    A lookup table over 24-bit colours, filled for the colours the frames hold."""

    def __init__(self, palette: np.ndarray) -> None:
        self._palette = palette.astype(np.int32)
        self._lut = np.full(1 << 24, -1, dtype=np.int16)

    def __call__(self, a: np.ndarray) -> np.ndarray:
        keys = (a[..., 0].astype(np.int32) << 16) | (a[..., 1].astype(np.int32) << 8) | a[..., 2]
        idx = self._lut[keys]
        missing = idx < 0
        if missing.any():
            new = np.unique(keys[missing])
            rgb = np.stack([new >> 16, (new >> 8) & 255, new & 255], axis=1)
            d = ((rgb[:, None, :] - self._palette[None, :, :]) ** 2).sum(axis=-1)
            self._lut[new] = d.argmin(axis=1)  # first of equals: the exact drawing colours
            idx = self._lut[keys]
        return idx.astype(np.uint8)


def save_gif(frames: Iterable[object], path: str | Path, fps: float = 5) -> Path:
    """Write ``frames`` (list of equal ``(H, W, 3)`` uint8 arrays) as an animated GIF that
    loops forever, ``1/fps`` s per frame. An existing file at ``path`` is replaced only once
    the new one is complete. Returns the path.

    One palette for all frames, no dithering, every pixel mapped to its nearest palette
    colour: the drawing colours stay exact and flat areas flat (a per-frame adaptive
    palette with dithering made the corridor comparison 2.9x larger). Pillow writes the
    file and merges consecutive identical frames into one with the summed duration (the
    timing is kept)."""
    arrs = check_frames(frames)
    if isinstance(fps, bool) or not isinstance(fps, numbers.Real) or not np.isfinite(fps) or fps <= 0:
        raise ValueError(f"fps must be a positive number, got {fps!r}")
    from PIL import Image  # lazy; Pillow comes with imageio

    palette = _gif_palette(arrs)
    nearest = _NearestColour(palette)
    flat = palette.ravel().tolist()
    images = []
    for a in arrs:
        im = Image.frombytes("P", (a.shape[1], a.shape[0]), nearest(a).tobytes())
        im.putpalette(flat)
        images.append(im)
    path = Path(path)
    with replacing(path) as tmp:
        images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:], duration=1000.0 / fps,
                       loop=0)
    return path


def save_png(frame_array: object, path: str | Path) -> Path:
    """Write one ``(H, W, 3)`` uint8 picture as PNG (replacing ``path`` only once the new
    file is complete). Returns the path."""
    a = _check_image("frame_array", frame_array)
    import imageio.v3 as iio  # lazy

    path = Path(path)
    with replacing(path) as tmp:
        iio.imwrite(tmp, a, extension=".png")
    return path
