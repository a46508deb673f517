"""Pictures of every scenario, checked on their pixels and on what the renderer placed:
waypoints in a colour no link state uses, labels that never overlap each other, robots or
waypoints, a scale bar that measures what it says, the fallback's meaning in the header,
the limiting neighbour's set (or wall) whenever an open-loop robot has one, and rendering
that leaves the simulation alone."""

from __future__ import annotations

import colorsys
import hashlib
import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

import numpy as np
import pytest

from safetime_env import patrol_v0
from safetime_env import render as R
from safetime_env.experiments import make_env, make_policy

LOSSY = {"kind": "compose", "models": [
    {"kind": "gilbert_elliott", "mean_loss": 0.4, "mean_burst": 8.0},
    {"kind": "host_outages", "mean_gap": 6.0, "mean_duration": 2.0}]}
SCENES = [("corridor", None), ("testbed", None), ("arena", 20)]


def episode(scenario, n_robots=None, fallback="safe_time", steps=60, seed=0, routes="auto", policy="patrol",
            size=(800, 560)):
    """Play a lossy episode, rendering every step: yields (frame, image, renderer, infos)."""
    kw = {} if n_robots is None else {"n_robots": n_robots}
    env = make_env(scenario, fallback=fallback, channel=LOSSY, max_cycles=steps, **kw)
    base = env.unwrapped
    pol = make_policy(policy, seed=seed)
    pol.reset(seed)
    obs, _ = env.reset(seed=seed)
    renderer = R.Renderer("rgb_array", size=size, routes=routes)
    try:
        while env.agents:
            obs, _, _, _, infos = env.step(pol.act(obs, base.host_view()))
            frame = base.render_frame()
            yield frame, renderer.render(frame), renderer, infos
    finally:
        renderer.close()
        env.close()


def colour_of(img, x, y):
    return tuple(int(v) for v in img[y, x])


def overlaps(a, b) -> bool:
    """Interiors of two (x, y, w, h) boxes intersect (shared edges do not count)."""
    return a[0] < b[0] + b[2] and b[0] < a[0] + a[2] and a[1] < b[1] + b[3] and b[1] < a[1] + a[3]


def test_waypoint_colours_are_far_from_every_link_state_colour():
    def hue(c):
        return 360.0 * colorsys.rgb_to_hsv(*(v / 255.0 for v in c))[0]

    for way in (R.PURPLE, R.LIGHT_PURPLE):
        for link in R.LINK_COLOURS:
            assert np.linalg.norm(np.subtract(way, link)) > 100, (way, link)
            d = abs(hue(way) - hue(link)) % 360.0
            assert min(d, 360.0 - d) >= 60.0, (way, link)  # another hue, not a shade of it


@pytest.mark.parametrize("scenario,n", SCENES)
def test_every_scenario_frame(scenario, n):
    """Over a lossy episode of each scenario: the waypoint markers are purple outlines (no
    link-state colour), the labels' boxes are pairwise disjoint and clear of robots and
    waypoints, the scale bar is black and as long as its metres, the header states the
    fallback."""
    seen_labels = 0
    seen_open_loop = 0
    for k, (f, img, r, _) in enumerate(episode(scenario, n, steps=40)):
        wp = r.last_waypoint_boxes
        assert wp, "every scenario has routes: the next waypoints at least"
        # the markers' outlines are purple wherever nothing is drawn over them
        radius = np.maximum(2, np.rint(np.maximum(3.0, f.radii * r.scale()))).astype(int)
        robots = [(int(c[0]) - rr - 2, int(c[1]) - rr - 2, 2 * rr + 5, 2 * rr + 5)
                  for c, rr in zip(np.rint(r.to_pixels(f.poses[:, :2])).astype(int), radius)]
        free = [b for b in wp if not any(overlaps(b, o) for o in robots)]
        assert free
        for x, y, w, h in free:
            # a 2-pixel purple outline (a path or a set's outline may cross a few pixels)
            purple = (img[y:y + h, x:x + w] == np.array(R.PURPLE, np.uint8)).all(axis=-1)
            assert purple.sum() >= 12, (scenario, k, (x, y, w, h), purple.sum())
        # labels
        boxes = [b.rect for b in r.last_label_boxes]
        seen_labels += len(boxes)
        ax, ay, aw, ah = r.world_rect
        for i, a in enumerate(boxes):
            assert ax <= a[0] and ay <= a[1] and a[0] + a[2] <= ax + aw and a[1] + a[3] <= ay + ah
            for b in boxes[i + 1:]:
                assert not overlaps(a, b), (scenario, k, a, b)
            for b in wp:
                assert not overlaps(a, b), (scenario, k, "waypoint", a, b)
            for b in robots:
                assert not overlaps(a, (b[0] + 1, b[1] + 1, b[2] - 2, b[3] - 2)), (scenario, k, "robot", a, b)
        # scale bar: black from x0 to x1, a 1-2-5 length, true to the scale
        bar = r.last_scale_bar
        assert bar is not None and bar.x1 - bar.x0 >= 20
        assert abs((bar.x1 - bar.x0) - bar.metres * r.scale()) <= 1.0
        mantissa = bar.metres / 10.0 ** np.floor(np.log10(bar.metres))
        assert min(abs(mantissa - m) for m in (1, 2, 5)) < 1e-9
        row = img[bar.y, bar.x0:bar.x1 + 1]
        assert (row == 0).all(), scenario
        assert f.fallback == R.Fallback("safe_time") and np.isfinite(f.horizon)  # set by the shield
        seen_open_loop += int(((f.modes == 1) & ~f.link).sum())
    assert seen_open_loop > 0 and seen_labels > 0  # the episode exercised both


def test_labels_only_where_they_say_something():
    """Without the shield no robot is labelled (it used to read "0.00 s" everywhere); the
    header says what the bare env does. With safe times: only open-loop robots and safe
    times below the horizon carry one."""
    env = patrol_v0.parallel_env(scenario="arena", n_robots=20, channel=LOSSY, render_mode="rgb_array",
                                 max_cycles=30)
    pol = make_policy("patrol")
    pol.reset(0)
    obs, _ = env.reset(seed=0)
    while env.agents:
        obs, *_ = env.step(pol.act(obs, env.host_view()))
        env.render()
        f = env.render_frame()
        assert f.fallback == R.Fallback("stop") and f.fallback.describe() == "on loss: stop at once"
        assert not f.shown_safe_times().any()
        assert not any(b.text.endswith(" s") for b in env._renderer.last_label_boxes)
    env.close()

    limited_seen = 0
    for f, _, r, _ in episode("arena", 20, steps=30):
        shown = f.shown_safe_times()
        open_loop = (f.modes == 1) & ~f.link
        expect = open_loop | (f.link & (f.safe_times < f.horizon))
        assert np.array_equal(shown, expect)
        limited_seen += int((f.link & (f.safe_times < f.horizon)).sum())
        labelled = {b.robot for b in r.last_label_boxes if b.text.split("\n")[0].endswith(" s")}
        assert labelled | set(r.last_dropped_labels) >= set(np.flatnonzero(shown).tolist())
        assert labelled <= set(np.flatnonzero(shown).tolist())
    assert limited_seen > 0


@pytest.mark.parametrize("fallback,text", [
    ("stop", "on loss: stop at once"),
    ("hold", "on loss: run on until the link returns (no timeout)"),
    (0.5, "on loss: run on for 0.5 s, then stop"),
    ("safe_time", "on loss: run on for the certified safe time, then stop"),
    ("thesis", "on loss: run on for the thesis's safe time (unsound), then stop"),
])
def test_the_header_states_what_the_fallback_does(fallback, text):
    env = make_env("corridor", fallback=fallback, max_cycles=3)
    env.reset(seed=0)
    f = env.unwrapped.render_frame()
    assert f.fallback.describe() == text
    r = R.Renderer("rgb_array")
    with_text = r.render(f)
    plain = r.render(R.Frame(**{**{k: getattr(f, k) for k in f.__dataclass_fields__}, "fallback": None}))
    r.close()
    y0 = r.world_rect[1]
    assert not np.array_equal(with_text[:y0], plain[:y0])  # drawn in the header


@pytest.mark.parametrize("scenario,n,fallback", [("corridor", None, "safe_time"), ("testbed", None, "safe_time"),
                                                 ("arena", 20, "safe_time"), ("arena", 20, "thesis")])
def test_limiting_set_is_drawn_whenever_an_open_loop_robot_has_one(scenario, n, fallback):
    """A whole lossy episode: every open-loop robot whose running packet was limited by a
    neighbour shows that neighbour's set (blue outline on the pixels), every one limited by
    a wall shows the wall in blue, and nothing else is drawn; the firmware runs the very
    packet whose limiter we track."""
    kw = {} if n is None else {"n_robots": n}
    steps = 80
    env = make_env(scenario, fallback=fallback, channel=LOSSY, max_cycles=steps, **kw)
    base = env.unwrapped
    pol = make_policy("patrol")
    pol.reset(1)
    obs, _ = env.reset(seed=1)
    agents = base.possible_agents
    nr = len(agents)
    r = R.Renderer("rgb_array")
    run_lim, run_wall = np.full(nr, -1), np.full(nr, -1)
    run_st, run_ell = np.zeros(nr), np.full((nr, 5), np.nan)
    drawn = walls_drawn = 0
    while env.agents:
        host = base.host_view()
        obs, _, _, _, infos = env.step(pol.act(obs, host))
        link = np.array([infos[a]["link"] for a in agents])
        lim = np.array([infos[a]["safe_time_limiter"] for a in agents])
        rep = env.last_report
        run_lim = np.where(link, lim, run_lim)
        run_wall = np.where(link, np.where(lim == -2, rep.wall, -1), run_wall)
        run_st = np.where(link, np.array([infos[a]["safe_time"] for a in agents]), run_st)
        # the overlay the packet carried: the limiter's tracked pose and the report's axes
        sent = np.full((nr, 5), np.nan)
        j = np.maximum(lim, 0)
        sent[:, :2], sent[:, 2:4], sent[:, 4] = host.poses[j, :2], rep.limiter_axes, host.poses[j, 2]
        sent[lim < 0] = np.nan
        run_ell = np.where(link[:, None], sent, run_ell)

        f = base.render_frame()
        img = r.render(f)
        open_loop = (f.modes == 1) & ~f.link
        assert np.array_equal(base._fw.safe_time[open_loop], run_st[open_loop])  # the packet it runs
        want = set(np.flatnonzero(open_loop & (run_lim >= 0)).tolist())
        assert set(r.last_ellipses) == want
        assert set(r.last_limit_walls) == {(i, int(run_wall[i])) for i in np.flatnonzero(open_loop & (run_lim == -2))}
        for i in want:
            assert np.array_equal(f.ellipses[i], run_ell[i])
            q = np.rint(r.to_pixels(R.ellipse_polygons(f.ellipses[i:i + 1])[0])).astype(int)
            ax, ay, aw, ah = r.world_rect
            on = (q[:, 0] >= ax) & (q[:, 0] < ax + aw) & (q[:, 1] >= ay) & (q[:, 1] < ay + ah)
            blue = (img[q[on, 1], q[on, 0]] == np.array(R.BLUE, np.uint8)).all(axis=-1)
            assert on.any() and blue.mean() >= 0.25, (base._time, i, blue.mean())
        for _, k in r.last_limit_walls:
            mid = np.rint(r.to_pixels(f.walls[k].mean(axis=0))).astype(int)
            assert colour_of(img, *mid) == R.BLUE
        drawn += len(want)
        walls_drawn += len(r.last_limit_walls)
    r.close()
    env.close()
    assert drawn > 0, "the episode must exercise the overlay"
    if scenario == "testbed":
        assert walls_drawn > 0


def test_routes_next_by_default_in_crowds_and_full_on_request():
    corridor = next(iter(episode("corridor", steps=1)))
    assert corridor[2].last_routes == "all"
    f, _, r, _ = next(iter(episode("arena", 20, steps=1)))
    assert r.last_routes == "next"
    nxt = np.unique(f.routes[np.arange(f.n_robots), f.next_waypoint], axis=0)
    assert len(r.last_waypoint_boxes) == len(nxt)  # one marker per next waypoint, nothing else
    f, _, r, _ = next(iter(episode("arena", 20, steps=1, routes="all")))
    assert r.last_routes == "all"
    distinct = np.unique(f.routes.reshape(-1, 2), axis=0)
    assert len(r.last_waypoint_boxes) == len(distinct) + len(nxt)
    env = patrol_v0.parallel_env(scenario="arena", render_mode="rgb_array", render_routes="all", max_cycles=2)
    env.reset(seed=0)
    env.render()
    assert env._renderer.last_routes == "all"
    env.close()
    with pytest.raises(ValueError, match="render_routes"):
        patrol_v0.parallel_env(render_routes="some")
    with pytest.raises(ValueError, match="routes"):
        R.Renderer("rgb_array", routes="some")


def test_playback_speed_in_the_header():
    assert R.playback_text(2.0) == "2x real time" and R.playback_text(1.0) == "real time"
    assert R.playback_text(0.5) == "0.5x real time"
    for bad in (0, -1.0, float("nan"), float("inf"), True, "2"):
        with pytest.raises(ValueError, match="playback_speed"):
            R.playback_text(bad)
    env = patrol_v0.parallel_env(render_mode="rgb_array", render_fps=10, max_cycles=2)
    env.reset(seed=0)
    a = env.render()
    assert env._renderer.playback_speed == pytest.approx(2.0) and env.metadata["render_fps"] == 10
    assert patrol_v0.PatrolEnv.metadata["render_fps"] == 5  # the class's stays
    plain = patrol_v0.parallel_env(render_mode="rgb_array", max_cycles=2)
    plain.reset(seed=0)
    b = plain.render()
    assert plain._renderer.playback_speed is None
    y0 = env._renderer.world_rect[1]
    w = a.shape[1]
    assert not np.array_equal(a[:y0, w // 2:], b[:y0, w // 2:]) and np.array_equal(a[y0:], b[y0:])
    for bad in (0, 2.5, True):
        with pytest.raises(ValueError, match="render_fps"):
            patrol_v0.parallel_env(render_fps=bad)


def test_hold_paths_have_no_end_ring():
    """hold never stops: its path is drawn over L with no ring claiming where it stops."""
    for f, _, _, _ in episode("corridor", fallback="hold", steps=40):
        ol = (f.modes == 1) & ~f.link
        if ol.any():
            assert not f.path_ends[ol].any()
            assert np.isfinite(f.paths[ol]).all()
            break
    else:
        pytest.fail("no open-loop robot in the episode")


def _digest(render: bool, fallback="safe_time") -> str:
    env = make_env("arena", n_robots=12, fallback=fallback, channel=LOSSY, max_cycles=40,
                   render_mode="rgb_array" if render else None)
    base = env.unwrapped
    pol = make_policy("patrol")
    pol.reset(3)
    obs, _ = env.reset(seed=3)
    h = hashlib.sha256()
    while env.agents:
        obs, rew, _, _, infos = env.step(pol.act(obs, base.host_view()))
        if render:
            env.render()
            base.render_frame()
        h.update(base._world.poses.tobytes())
        h.update(repr(sorted((a, sorted(i.items())) for a, i in infos.items())).encode())
        h.update(repr(sorted(rew.items())).encode())
    env.close()
    return h.hexdigest()


@pytest.mark.parametrize("fallback", ["safe_time", "hold"])
def test_rendering_never_changes_the_simulation(fallback):
    assert _digest(True, fallback) == _digest(False, fallback)


def test_new_frame_fields_and_fallback_are_validated():
    base = dict(bounds=(0, 0, 1, 1), walls=[[[0, 0], [1, 0]]], waypoints=[], poses=np.zeros((2, 3)),
                radii=np.full(2, 0.05), link=np.ones(2, bool), modes=np.zeros(2, np.int8),
                safe_times=np.ones(2), paths=np.zeros((2, 0, 2)), ellipses=np.full((2, 5), np.nan))
    routes = np.zeros((2, 3, 2))
    R.Frame(**base, routes=routes, next_waypoint=[0, 2], horizon=2.0, fallback=R.Fallback("hold"),
            limit_walls=[0, -1], path_ends=[True, False])
    for kw, match in [
        (dict(routes=np.zeros((3, 3, 2)), next_waypoint=[0, 0]), "routes"),
        (dict(routes=routes), "next_waypoint"),
        (dict(routes=routes, next_waypoint=[0, 3]), "next_waypoint"),
        (dict(routes=routes, next_waypoint=[0.0, 1.0]), "next_waypoint"),
        (dict(horizon=0.0), "horizon"),
        (dict(horizon=float("nan")), "horizon"),
        (dict(fallback="stop"), "fallback"),
        (dict(limit_walls=[1, -1]), "limit_walls"),
        (dict(limit_walls=[0]), "limit_walls"),
        (dict(path_ends=[1, 0]), "path_ends"),
    ]:
        with pytest.raises(ValueError, match=match):
            R.Frame(**base, **kw)
    with pytest.raises(ValueError, match="kind"):
        R.Fallback("wait")
    with pytest.raises(ValueError, match="timeout"):
        R.Fallback("timeout")
    with pytest.raises(ValueError, match="timeout"):
        R.Fallback("stop", 0.5)
    assert R.Fallback("timeout", 0).describe() == "on loss: stop at once (timeout 0 s)"
    env = patrol_v0.parallel_env(max_cycles=2)
    with pytest.raises(ValueError, match="render_fallback"):
        env.render_fallback = "stop"
    env.reset(seed=0)
    with pytest.raises(ValueError, match="limit_walls"):
        env.set_safe_times(np.zeros(4), limit_walls=np.full(4, 99))
    with pytest.raises(ValueError, match="legend"):
        R.Renderer("rgb_array", legend="no")
