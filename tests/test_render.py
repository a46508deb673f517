"""Tests of safetime_env.render: pixels where the transform says, colours by link/mode,
NaN rows draw nothing, lazy pygame import, GIF/PNG output."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

import numpy as np
import pytest

from safetime_env import render as R
from safetime_env.reachability import reachable_ellipse
from safetime_env.unicycle import arc_positions

REPO = Path(__file__).resolve().parents[1]
NAN5 = [np.nan] * 5

# Ring corridor: outer 3.0 x 2.0 m, inner block leaving a 0.5 m corridor.
OUTER = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 2.0], [0.0, 2.0]])
INNER = np.array([[0.5, 0.5], [2.5, 0.5], [2.5, 1.5], [0.5, 1.5]])
WALLS = np.concatenate([np.stack([P, np.roll(P, -1, axis=0)], axis=1) for P in (OUTER, INNER)])
BOUNDS = (0.0, 0.0, 3.0, 2.0)


def make_frame(poses, link, modes=None, safe_times=None, paths=None, ellipses=None, **kw):
    poses = np.asarray(poses, dtype=float).reshape(-1, 3)
    n = len(poses)
    return R.Frame(
        bounds=kw.pop("bounds", BOUNDS),
        walls=kw.pop("walls", WALLS),
        waypoints=kw.pop("waypoints", np.zeros((0, 2))),
        poses=poses,
        radii=kw.pop("radii", np.full(n, 0.05)),
        link=np.asarray(link, dtype=bool).reshape(n),
        modes=np.zeros(n, np.int8) if modes is None else modes,
        safe_times=np.full(n, 1.0) if safe_times is None else safe_times,
        paths=np.full((n, 0, 2), np.nan) if paths is None else paths,
        ellipses=np.full((n, 5), np.nan) if ellipses is None else ellipses,
        **kw,
    )


@pytest.fixture(scope="module")
def renderer():
    r = R.Renderer("rgb_array", size=(640, 448))
    yield r
    r.close()


def px(renderer, img, xy):
    c, r = np.rint(renderer.to_pixels(np.asarray(xy, float))).astype(int)
    return tuple(int(v) for v in img[r, c])


def test_shape_dtype_and_size():
    r = R.Renderer("rgb_array", size=(500, 300))
    img = r.render(make_frame([[1.0, 0.25, 0.0]], [True]))
    r.close()
    assert img.shape == (300, 500, 3) and img.dtype == np.uint8


def test_robot_centre_colours(renderer):
    poses = [[0.25, 1.0, 0.3], [1.5, 0.25, 2.0], [2.75, 1.0, -1.0], [1.5, 1.75, 3.0]]
    link = [True, False, True, False]
    modes = np.array([0, 1, 0, 2], np.int8)
    img = renderer.render(make_frame(poses, link, modes))
    got = [px(renderer, img, p[:2]) for p in poses]
    assert got == [R.GREEN, R.RED, R.GREEN, R.DARK_RED]
    # and the world background is white away from everything
    assert px(renderer, img, [1.5, 1.0]) == R.WHITE


def test_walls_are_dark(renderer):
    img = renderer.render(make_frame(np.zeros((0, 3)), []))
    mids = 0.5 * (WALLS[:, 0] + WALLS[:, 1])
    for m in mids:
        assert px(renderer, img, m) == R.WALL
    # off-wall points inside the corridor are not dark
    assert px(renderer, img, [0.25, 1.0]) == R.WHITE


def test_to_pixels_keeps_aspect_and_y_up(renderer):
    p = renderer.to_pixels(np.array([[0.0, 0.0], [3.0, 0.0], [0.0, 2.0]]), bounds=BOUNDS)
    sx = (p[1, 0] - p[0, 0]) / 3.0
    sy = (p[0, 1] - p[2, 1]) / 2.0  # rows grow downwards: y up means smaller row
    assert sx == pytest.approx(sy) and sx > 0
    assert sx == pytest.approx(renderer.scale(BOUNDS))
    # world fits inside the picture with the margin
    w, h = renderer.size
    assert (p >= 0).all() and (p[:, 0] < w).all() and (p[:, 1] < h).all()
    with pytest.raises(ValueError, match="xy"):
        renderer.to_pixels(np.zeros((2, 3)), bounds=BOUNDS)


def test_path_and_ellipse_of_unlinked_robot(renderer):
    pose = np.array([[1.2, 0.25, 0.0], [1.9, 0.3, 0.4]])
    mu = np.linspace(0.0, 1.5, 31)
    path = arc_positions(pose[:1], np.array([[0.25, 0.6]]), mu)  # (1, 31, 2)
    paths = np.full((2, 31, 2), np.nan)
    paths[0] = path[0]
    ell = np.array([[1.9, 0.3, 0.22, 0.12, 0.4], NAN5])
    frame = make_frame(pose, [False, True], np.array([1, 0], np.int8), paths=paths, ellipses=ell)
    img = renderer.render(frame)
    # path vertices away from the robot's own disc are red
    for k in (12, 20, 30):
        assert px(renderer, img, path[0, k]) == R.RED, k
    # ellipse polygon vertices (not under the neighbour's disc) are blue
    poly = R.ellipse_polygons(ell[:1])[0]
    assert poly.shape == (R.ELLIPSE_POINTS, 2)
    for k in (0, 12, 24, 36):
        assert px(renderer, img, poly[k]) == R.BLUE, k
    for bad in range(5):  # any non-finite entry -> no polygon at all
        row = np.array([[1.0, 1.0, 0.2, 0.1, 0.3]])
        row[0, bad] = np.nan
        assert np.isnan(R.ellipse_polygons(row)).all(), bad
    # rotation: the major-axis vertex lies along the angle
    assert poly[0] == pytest.approx([1.9 + 0.22 * np.cos(0.4), 0.3 + 0.22 * np.sin(0.4)])
    assert poly[12] == pytest.approx([1.9 - 0.12 * np.sin(0.4), 0.3 + 0.12 * np.cos(0.4)])
    # ellipse interior (between neighbour disc and outline) has the faint fill
    assert px(renderer, img, [1.9 - 0.15 * np.cos(0.4), 0.3 - 0.15 * np.sin(0.4)]) == R.LIGHT_BLUE


def test_path_only_for_unlinked_and_ellipse_only_for_open_loop(renderer):
    pose = np.array([[1.2, 0.25, 0.0], [1.9, 0.3, 0.4]])
    paths = np.full((2, 2, 2), np.nan)
    paths[0] = [[1.3, 0.25], [1.7, 0.25]]
    ell = np.array([[1.9, 0.3, 0.22, 0.12, 0.4], NAN5])
    base = make_frame(pose, [True, True])
    linked = make_frame(pose, [True, True], np.array([0, 0], np.int8), paths=paths, ellipses=ell)
    assert np.array_equal(renderer.render(linked), renderer.render(base))
    unlinked = make_frame(pose, [False, True], np.array([1, 0], np.int8), paths=paths, ellipses=ell)
    img = renderer.render(unlinked)
    assert px(renderer, img, [1.5, 0.25]) == R.RED
    assert (img == np.array(R.BLUE, np.uint8)).all(axis=-1).sum() > 100


def test_nan_rows_draw_nothing(renderer):
    pose = np.array([[1.2, 0.25, 0.0], [1.9, 0.3, 0.4]])
    modes = np.array([1, 1], np.int8)
    plain = make_frame(pose, [False, False], modes)
    nan_paths = np.full((2, 7, 2), np.nan)
    partial_ell = np.array([[1.9, 0.3, np.nan, 0.1, 0.0], NAN5])  # any NaN -> none
    nan_frame = make_frame(pose, [False, False], modes, paths=nan_paths, ellipses=partial_ell)
    assert np.array_equal(renderer.render(nan_frame), renderer.render(plain))
    # NaN safe time draws no text: same picture as an empty team plus discs only
    a = renderer.render(make_frame(pose, [True, True], safe_times=np.array([np.nan, np.nan])))
    b = renderer.render(make_frame(pose, [True, True], safe_times=np.array([1.0, np.nan])))
    assert not np.array_equal(a, b)  # the text of robot 0 is visible
    # NaN-padded path in the middle: both finite runs are drawn
    gap = np.full((2, 5, 2), np.nan)
    gap[0, :2] = [[1.4, 0.2], [1.6, 0.2]]
    gap[0, 3:] = [[1.4, 0.35], [1.6, 0.35]]
    img = renderer.render(make_frame(pose, [False, True], np.array([1, 0], np.int8), paths=gap))
    assert px(renderer, img, [1.5, 0.2]) == R.RED and px(renderer, img, [1.5, 0.35]) == R.RED


def test_safe_time_text_inf_and_number(renderer):
    pose = np.array([[1.0, 0.25, np.pi / 2]])
    imgs, boxes = {}, {}
    for s in (np.nan, np.inf, 1.32, 0.0):
        imgs[s] = renderer.render(make_frame(pose, [True], safe_times=np.array([s])))
        boxes[s] = renderer.last_label_boxes
    assert R._format_safe_time(np.inf) == "inf" and R._format_safe_time(1.3249) == "1.32 s"
    assert R._format_safe_time(np.nan) == ""
    assert boxes[np.nan] == ()
    c, r = np.rint(renderer.to_pixels(pose[0, :2])).astype(int)
    for s in (np.inf, 1.32, 0.0):
        (box,) = boxes[s]
        assert box.robot == 0 and box.text == R._format_safe_time(s)
        x, y, w, h = box.rect
        # beside the robot (touching neither its disc nor the world's edge), and the text is
        # there: dark pixels that the NaN picture lacks
        assert abs(x + w / 2 - c) < 60 and abs(y + h / 2 - r) < 40
        diff = (imgs[s][y:y + h, x:x + w] != imgs[np.nan][y:y + h, x:x + w]).any(axis=-1)
        assert diff.sum() > 20, s
    assert not np.array_equal(imgs[np.inf], imgs[1.32])


def test_empty_team_and_waypoints(renderer):
    wps = np.array([[0.25, 0.25], [2.75, 0.25], [2.75, 1.75]])
    f = R.Frame(bounds=BOUNDS, walls=[], waypoints=wps, poses=[], radii=[], link=[], modes=[],
                safe_times=[], paths=[], ellipses=[], time=3.0, title="empty")
    assert f.n_robots == 0 and f.walls.shape == (0, 2, 2) and f.paths.shape == (0, 0, 2)
    assert f.routes.shape == (0, 0, 2) and f.next_waypoint.shape == (0,)
    img = renderer.render(f)
    assert img.shape == (448, 640, 3)
    assert len(renderer.last_waypoint_boxes) == 3
    centres = {(x + bw // 2, y + bh // 2): y for x, y, bw, bh in renderer.last_waypoint_boxes}
    for w in wps:
        c, r = (int(v) for v in np.rint(renderer.to_pixels(w)))
        assert (c, r) in centres
        # hollow: a purple outline round a white centre
        assert px(renderer, img, w) == R.WHITE
        assert tuple(int(v) for v in img[centres[c, r], c]) == R.PURPLE


def test_bad_render_mode_and_arguments():
    with pytest.raises(ValueError, match="render_mode.*'ansi'"):
        R.Renderer("ansi")
    with pytest.raises(ValueError, match="render_mode"):
        R.Renderer(None)
    with pytest.raises(ValueError, match="size"):
        R.Renderer("rgb_array", size=(10, 10))
    with pytest.raises(ValueError, match="fps"):
        R.Renderer("rgb_array", fps=0)


@pytest.mark.parametrize("field,value,match", [
    ("poses", np.zeros((2, 2)), "poses"),
    ("radii", np.ones(3), "radii"),
    ("link", np.ones(2), "link"),
    ("modes", np.array([0, 5]), "modes"),
    ("safe_times", np.array([-1.0, 1.0]), "safe_times"),
    ("paths", np.zeros((2, 3, 3)), "paths"),
    ("ellipses", np.zeros((2, 4)), "ellipses"),
    ("bounds", (0, 0, -1, 1), "bounds"),
    ("labels", ("a",), "labels"),
])
def test_frame_validation_names_field(field, value, match):
    kw = dict(bounds=BOUNDS, walls=WALLS, waypoints=np.zeros((0, 2)), poses=np.zeros((2, 3)),
              radii=np.ones(2) * 0.05, link=np.ones(2, bool), modes=np.zeros(2, np.int8),
              safe_times=np.ones(2), paths=np.zeros((2, 0, 2)), ellipses=np.full((2, 5), np.nan))
    f = R.Frame(**kw)  # the base is valid; the frame holds frozen copies
    assert kw["poses"].flags.writeable and kw["paths"].flags.writeable
    assert not f.poses.flags.writeable and not f.paths.flags.writeable
    kw[field] = value
    with pytest.raises(ValueError, match=match):
        R.Frame(**kw)


def _run(code: str) -> str:
    env = dict(os.environ, SDL_VIDEODRIVER="dummy", PYTHONPATH=str(REPO))
    out = subprocess.run([sys.executable, "-c", code], env=env, cwd=REPO, capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_import_does_not_import_pygame():
    out = _run(
        "import sys, numpy as np\n"
        "import safetime_env, safetime_env.render as R\n"
        "f = R.Frame(bounds=(0,0,1,1), walls=[], waypoints=[], poses=[[0.5,0.5,0]], radii=[0.1],"
        " link=[True], modes=[0], safe_times=[1.0], paths=np.zeros((1,0,2)), ellipses=[[np.nan]*5])\n"
        "print('pygame' in sys.modules, 'imageio' in sys.modules)\n")
    assert out.split() == ["False", "False"]


def test_rgb_array_leaves_display_alone_and_human_mode_works():
    out = _run(
        "import numpy as np, safetime_env.render as R, pygame\n"
        "f = R.Frame(bounds=(0,0,1,1), walls=[], waypoints=[], poses=[[0.5,0.5,0]], radii=[0.1],"
        " link=[False], modes=[1], safe_times=[np.inf], paths=np.zeros((1,0,2)), ellipses=[[np.nan]*5])\n"
        "r = R.Renderer('rgb_array'); img = r.render(f); r.close()\n"
        "print(img.shape, pygame.display.get_init())\n"
        "h = R.Renderer('human', size=(320, 240), fps=30); res = h.render(f); res2 = h.render(f)\n"
        "print(res is None and res2 is None, pygame.display.get_init(), pygame.display.get_surface().get_size())\n"
        "h.close(); print(pygame.display.get_init())\n")
    lines = out.strip().splitlines()
    assert lines[0] == "(560, 800, 3) False"
    assert lines[1] == "True True (320, 240)"
    assert lines[2] == "False"


def test_save_gif_and_png(tmp_path, renderer):
    import imageio.v3 as iio

    frames = [renderer.render(make_frame([[0.25 + 0.5 * k, 0.25, 0.0]], [k % 2 == 0], time=0.2 * k))
              for k in range(5)]
    gif = R.save_gif(frames, tmp_path / "sub" / "a.gif", fps=5)
    back = iio.imread(gif, index=None)
    assert back.shape[0] == 5 and back.shape[1:3] == frames[0].shape[:2]
    meta = iio.immeta(gif)
    assert meta["loop"] == 0 and meta["duration"] == pytest.approx(200)
    # GIF palette: the drawing colours survive exactly, and nearly every other pixel too
    c, r = np.rint(renderer.to_pixels([0.25, 0.25])).astype(int)
    assert tuple(int(v) for v in back[0, r, c, :3]) == R.GREEN
    for k in range(5):
        for colour in (R.GREEN, R.RED, R.WALL, R.WHITE, R.PURPLE):
            drawn = (frames[k] == np.array(colour, np.uint8)).all(axis=-1)
            assert (back[k, ..., :3][drawn] == np.array(colour, np.uint8)).all()
        assert (back[k, ..., :3] == frames[k]).all(axis=-1).mean() > 0.99
    png = R.save_png(frames[1], tmp_path / "b.png")
    assert np.array_equal(iio.imread(png)[..., :3], frames[1])
    with pytest.raises(ValueError, match="frames"):
        R.save_gif([], tmp_path / "c.gif")
    with pytest.raises(ValueError, match=r"frames\[1\]"):
        R.save_gif([frames[0], frames[0][..., :2]], tmp_path / "c.gif")
    with pytest.raises(ValueError, match="fps"):
        R.save_gif(frames, tmp_path / "c.gif", fps=0)
    with pytest.raises(ValueError, match="frame_array"):
        R.save_png(np.zeros((4, 4)), tmp_path / "d.png")


def corridor_frame() -> R.Frame:
    """A realistic patrol picture (thesis Figure 15): four GRITSBot-sized robots in the ring
    corridor, robot 1 without a packet running open loop behind robot 2, whose reachable set
    over robot 1's safe time is drawn, robot 3 stopped."""
    v_max, w_max, L = 0.254, 2 * np.pi, 2.0
    poses = np.array([[0.25, 1.05, np.pi / 2], [0.8, 0.2, 0.05], [1.62, 0.27, 0.0],
                      [2.72, 1.30, np.pi / 2 + 0.1]])
    radii = np.full(4, 0.05)
    cmd = np.array([[0.24, 0.35]])
    # first instant at which robot 1's path meets robot 2's reachable ellipse grown by r1 + r2
    mu = np.linspace(0.0, L, 401)
    path = arc_positions(poses[1:2], cmd, mu)[0]
    a, b = reachable_ellipse(mu, v_max, w_max)
    a, b = a + radii[1] + radii[2], b + radii[1] + radii[2]
    d = path - poses[2, :2]
    c, s = np.cos(poses[2, 2]), np.sin(poses[2, 2])
    u, w = c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]
    inside = (u / a) ** 2 + (w / b) ** 2 <= 1.0
    k = int(np.argmax(inside)) if inside.any() else len(mu) - 1
    s1 = mu[k]
    paths = np.full((4, 41, 2), np.nan)
    paths[1] = arc_positions(poses[1:2], cmd, np.linspace(0.0, s1, 41))[0]
    ell = np.full((4, 5), np.nan)
    ell[1] = [poses[2, 0], poses[2, 1], a[k], b[k], poses[2, 2]]
    wps = np.array([[0.25, 0.25], [1.5, 0.25], [2.75, 0.25], [2.75, 1.0], [2.75, 1.75],
                    [1.5, 1.75], [0.25, 1.75], [0.25, 1.0]])
    return R.Frame(bounds=BOUNDS, walls=WALLS, waypoints=wps, poses=poses, radii=radii,
                   link=np.array([True, False, True, False]), modes=np.array([0, 1, 0, 2], np.int8),
                   safe_times=np.array([2.0, s1, 1.74, 0.0]), paths=paths, ellipses=ell,
                   time=12.4, title="patrol_v0 corridor  fallback=safe_time",
                   labels=("r0", "r1", "r2", "r3"))


def test_corridor_picture(tmp_path):
    r = R.Renderer("rgb_array")
    f = corridor_frame()
    img = r.render(f)
    r.close()
    out = R.save_png(img, tmp_path / "render_check.png")
    assert out.stat().st_size > 5000
    got = [px(r, img, p[:2]) for p in f.poses]
    assert got == [R.GREEN, R.RED, R.GREEN, R.DARK_RED]
    finite = f.paths[1][np.isfinite(f.paths[1]).all(axis=1)]
    assert px(r, img, finite[len(finite) // 2]) == R.RED
    poly = R.ellipse_polygons(f.ellipses[1:2])[0]
    q = np.rint(r.to_pixels(poly)).astype(int)
    on = (q >= 0).all(axis=1) & (q[:, 0] < img.shape[1]) & (q[:, 1] < img.shape[0])
    blue = (img[q[on, 1], q[on, 0]] == np.array(R.BLUE, np.uint8)).all(axis=-1)
    assert on.sum() >= 24 and blue.mean() > 0.6  # the outline (walls and text cover some)
    # the open-loop path stops at the neighbour's ellipse: its end is on the outline
    e = f.ellipses[1]
    d = finite[-1] - e[:2]
    u, w = np.cos(e[4]) * d[0] + np.sin(e[4]) * d[1], -np.sin(e[4]) * d[0] + np.cos(e[4]) * d[1]
    assert (u / e[2]) ** 2 + (w / e[3]) ** 2 == pytest.approx(1.0, abs=0.1)


def test_world_drawing_is_clipped_to_its_area(renderer):
    pose = np.array([[1.5, 1.0, 0.0], [1.5, 0.25, 0.0]])
    paths = np.full((2, 2, 2), np.nan)
    paths[0] = [[1.5, 1.0], [1.5, -5.0]]  # runs off the world, through the legend strip
    huge = np.array([[1.5, 0.25, 9.0, 9.0, 0.0], NAN5])
    a = renderer.render(make_frame(pose, [False, True], np.array([1, 0], np.int8),
                                   paths=paths, ellipses=huge))
    b = renderer.render(make_frame(pose, [False, True], np.array([1, 0], np.int8)))
    x, y, w, h = renderer.world_rect
    assert y > 0 and y + h < renderer.size[1]
    assert np.array_equal(a[:y], b[:y]) and np.array_equal(a[y + h:], b[y + h:])
    assert not np.array_equal(a[y:y + h], b[y:y + h])
