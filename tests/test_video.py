"""safetime_env.video: fallbacks side by side on the same seed and the same packet losses,
with counters that are the episode's own numbers; GIF and MP4 files; files replaced only
when complete."""

from __future__ import annotations

import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

import imageio.v3 as iio
import imageio_ffmpeg  # the render extra: an MP4 writer must be there, no skip
import numpy as np
import pytest

from safetime_env import experiments, video
from safetime_env import render as R
from safetime_env.agents import PatrolController
from safetime_env.cli import main
from safetime_env.outputs import replacing

LOSSY = {"kind": "compose", "models": [
    {"kind": "gilbert_elliott", "mean_loss": 0.4, "mean_burst": 6.0},
    {"kind": "host_outages", "mean_gap": 4.0, "mean_duration": 2.0}]}
PANEL = (400, 320)
STEPS = 30


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    out = tmp_path_factory.mktemp("video") / "cmp.gif"
    return video.compare_video(out, "corridor", steps=STEPS, seed=2, channel=LOSSY, fps=10, panel_size=PANEL)


def test_three_panels_side_by_side_with_counters(result):
    frames = iio.imread(result.gif, index=None)[..., :3]
    assert frames.shape[0] == STEPS == result.frames
    assert result.fallbacks == ("stop", "hold", "safe_time")
    assert len(result.panel_boxes) == 3 and len(result.counter_boxes) == 3
    w = frames.shape[2]
    assert w == 3 * PANEL[0] + 2 * 4
    assert [b[2:] for b in result.panel_boxes] == [PANEL] * 3
    last = frames[-1].astype(int)
    for (x, y, pw, ph), (cx, cy, cw, ch) in zip(result.panel_boxes, result.counter_boxes):
        assert cx == x and cy == y + ph and cw == pw
        strip = last[cy:cy + ch, cx:cx + cw]
        assert ((strip < 100).all(axis=-1)).sum() > 200  # the counters' text
        panel = last[y:y + ph, x:x + pw]
        assert (np.abs(panel - R.PURPLE).max(axis=-1) <= 8).sum() > 50  # a world picture (waypoints)
    # the panels show different runs: after the first losses the robots differ
    a, b, c = (last[y:y + ph, x:x + pw] for x, y, pw, ph in result.panel_boxes)
    assert not np.array_equal(a, b) and not np.array_equal(b, c)
    assert result.playback_speed == pytest.approx(2.0)
    meta = iio.immeta(result.gif)
    assert meta["duration"] == pytest.approx(100)


def test_counters_are_the_episodes_own_numbers(result):
    """Each panel's final counters equal run_episode's metrics of the same fallback, seed
    and channel, played independently."""
    for name, counts in zip(("stop", "hold", "safe_time"), result.counts):
        env = experiments.make_env("corridor", fallback=name, channel=LOSSY, max_cycles=STEPS)
        m = experiments.run_episode(env, PatrolController(), seed=2)
        robot_minutes = m.robots * m.seconds / 60.0
        assert counts.contacts == m.collisions + m.wall_collisions, name
        assert counts.waypoints == round(m.waypoints_per_robot_minute * robot_minutes), name
        assert counts.stops == round(m.stops_per_robot_minute * robot_minutes), name
    stop, hold, safe = result.counts
    assert stop.stops > safe.stops  # the lossy channel made the difference visible
    assert hold.stops == 0


def test_mp4_through_imageio_ffmpeg(result):
    assert result.mp4 is not None and result.mp4.suffix == ".mp4" and result.mp4_skipped is None
    reader = imageio_ffmpeg.read_frames(str(result.mp4))
    meta = next(reader)
    n = sum(1 for _ in reader)
    h, w = iio.imread(result.gif, index=0).shape[:2]
    assert n == STEPS
    assert tuple(meta["size"]) == (w + w % 2, h + h % 2)
    assert meta["fps"] == pytest.approx(10)


def test_same_losses_are_checked(monkeypatch, tmp_path):
    """If a panel's channel differed, compare_frames refuses instead of showing unequal runs."""
    real = experiments.make_env

    def skewed(scenario, *, fallback, channel, **kw):
        if fallback == "hold":
            channel = {"kind": "bernoulli", "p": 0.5}
        return real(scenario, fallback=fallback, channel=channel, **kw)

    monkeypatch.setattr(experiments, "make_env", skewed)
    target = tmp_path / "keep.gif"
    target.write_bytes(b"old")
    with pytest.raises(RuntimeError, match="packet losses differ"):
        video.compare_video(target, "corridor", steps=20, channel=LOSSY, panel_size=PANEL)
    assert target.read_bytes() == b"old"  # not overwritten by the failed run
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.gif"]


def test_bad_arguments_name_themselves(tmp_path):
    with pytest.raises(ValueError, match="gif_path"):
        video.compare_video(tmp_path / "a.png", steps=2)
    for kw, match in [({"steps": 0}, "steps"), ({"fps": 0}, "fps"), ({"fallbacks": ()}, "fallbacks")]:
        args = {"steps": 2, **kw}
        fbs = args.pop("fallbacks", video.DEFAULT_FALLBACKS)
        with pytest.raises(ValueError, match=match):
            next(video.compare_frames("corridor", fbs, **args))
    with pytest.raises(ValueError, match="fps"):
        video.save_mp4([np.zeros((4, 4, 3), np.uint8)], tmp_path / "a.mp4", fps=0)


def test_replacing_keeps_the_old_file_until_the_new_one_is_complete(tmp_path):
    target = tmp_path / "sub" / "f.txt"
    with replacing(target) as tmp:
        assert tmp.parent == target.parent and tmp.suffix == ".txt" and tmp != target
        tmp.write_text("one")
    assert target.read_text() == "one"
    assert oct(target.stat().st_mode & 0o777) == oct(0o666 & ~_umask())
    with pytest.raises(KeyError):
        with replacing(target) as tmp:
            tmp.write_text("half")
            raise KeyError("boom")
    assert target.read_text() == "one"
    assert sorted(p.name for p in target.parent.iterdir()) == ["f.txt"]


def _umask() -> int:
    m = os.umask(0o022)
    os.umask(m)
    return m


def test_cli_video(tmp_path, capsys):
    assert main(["video", "--steps", "8", "--out", str(tmp_path), "--quiet"]) == 0
    assert (tmp_path / "compare.gif").stat().st_size > 10_000
    assert (tmp_path / "compare.mp4").stat().st_size > 1_000
    out = capsys.readouterr().out
    assert "2x real time" in out
    for name in ("stop", "hold", "safe_time"):
        assert f"| {name} | " in out
    assert main(["video", "--steps", "3", "--out", str(tmp_path / "g"), "--quiet", "--no-mp4",
                 "--fallbacks", "stop", "0.5"]) == 0
    assert not (tmp_path / "g" / "compare.mp4").exists()
    assert iio.imread(tmp_path / "g" / "compare.gif", index=0).shape[1] > 2 * 480
