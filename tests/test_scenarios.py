"""Tests of safetime_env.scenarios: presets, strictness, geometry, initial conditions."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from scipy.spatial.distance import pdist

from safetime_env.scenarios import Scenario, list_scenarios, make_scenario
from safetime_env.world import World

RINGS = ("corridor", "testbed")


def seg_dist(p, walls):
    """(N, M) point-segment distances, computed independently of the module."""
    out = np.empty((len(p), len(walls)))
    for m, (a, b) in enumerate(walls):
        ab = b - a
        t = np.clip(((p - a) @ ab) / (ab @ ab), 0.0, 1.0)
        out[:, m] = np.linalg.norm(p - (a + t[:, None] * ab), axis=1)
    return out


def inside(p, rect, strict=True):
    x0, y0, x1, y1 = rect
    if strict:
        return (p[:, 0] > x0) & (p[:, 0] < x1) & (p[:, 1] > y0) & (p[:, 1] < y1)
    return (p[:, 0] >= x0) & (p[:, 0] <= x1) & (p[:, 1] >= y0) & (p[:, 1] <= y1)


def check_placement(sc, poses):
    p = poses[:, :2]
    assert poses.shape == (sc.n_robots, 3) and np.all(np.isfinite(poses))
    if sc.n_robots > 1:
        assert pdist(p).min() >= 2 * sc.radius + sc.clearance - 1e-12
    assert seg_dist(p, sc.walls).min() >= sc.wall_margin - 1e-12
    assert np.all(inside(p, sc.bounds))
    if sc.layout == "ring":
        assert not np.any(inside(p, sc.inner, strict=False))  # not inside the block


# ---------------------------------------------------------------- presets
def test_presets_carry_the_thesis_numbers():
    assert list_scenarios() == ("corridor", "testbed", "arena")
    c = make_scenario("corridor")
    assert (c.n_robots, c.v_max, c.w_max, c.horizon, c.radius) == (4, 0.254, 2 * math.pi, 2.0, 0.05)
    assert (c.dt, c.substeps, c.substep_dt) == (0.2, 5, 0.2 / 5)
    x0, y0, x1, y1 = c.bounds
    assert (x1 - x0, y1 - y0) == (3.0, 2.0) and c.corridor_width == 0.5
    t = make_scenario("testbed")
    assert (t.n_robots, t.v_max, t.w_max, t.horizon, 2 * t.radius) == (4, 0.3, 2 * math.pi, 3.0, 0.13)
    assert t.dt == 0.2 and t.tracking_noise == 0.0 and t.corridor_width == 0.45
    # L = time to cross half the testbed at full speed.
    assert math.isclose(t.horizon * t.v_max, 0.5 * (t.bounds[2] - t.bounds[0]))
    a = make_scenario("arena")
    assert (a.n_robots, a.density, a.v_max, a.horizon, a.layout) == (20, 2.0, 0.254, 2.0, "box")
    for name in list_scenarios():
        assert make_scenario(name).name == name


def test_noise_fields():
    t = make_scenario("testbed", tracking_noise=0.005)
    assert (t.tracking_noise, t.heading_noise) == (0.005, 0.0)  # independent: heading exact by default
    assert make_scenario("testbed", tracking_noise=0.005, heading_noise=0.01).heading_noise == 0.01


# ---------------------------------------------------------------- strictness
def test_unknown_names_and_keys_are_errors_naming_them():
    with pytest.raises(ValueError, match="maze"):
        make_scenario("maze")
    with pytest.raises(ValueError, match="bogus.*colour|colour.*bogus"):
        make_scenario("corridor", colour=1, bogus=2)
    sc = make_scenario("corridor")
    with pytest.raises(ValueError, match="speed"):
        sc.replace(speed=1.0)
    d = sc.to_dict()
    d["extra_key"] = 0
    with pytest.raises(ValueError, match="extra_key"):
        Scenario.from_dict(d)
    with pytest.raises(dataclasses.FrozenInstanceError):
        sc.radius = 1.0


@pytest.mark.parametrize("name,kw,field", [
    ("corridor", dict(radius=-0.05), "radius"),
    ("corridor", dict(radius=0.0), "radius"),
    ("corridor", dict(v_max=0.0), "v_max"),
    ("corridor", dict(w_max=-1.0), "w_max"),
    ("corridor", dict(horizon=float("nan")), "horizon"),
    ("corridor", dict(dt=float("inf")), "dt"),
    ("corridor", dict(substeps=0), "substeps"),
    ("corridor", dict(substeps=2.5), "substeps"),
    ("corridor", dict(n_robots=0), "n_robots"),
    ("corridor", dict(n_robots=True), "n_robots"),
    ("corridor", dict(n_robots=3.0), "n_robots"),
    ("corridor", dict(max_cycles=0), "max_cycles"),
    ("corridor", dict(tracking_noise=-0.001), "tracking_noise"),
    ("corridor", dict(heading_noise=-0.1), "heading_noise"),
    ("corridor", dict(heading_noise=None), "heading_noise"),
    ("corridor", dict(clearance=-0.01), "clearance"),
    ("corridor", dict(wall_radius=-0.01), "wall_radius"),
    ("corridor", dict(waypoint_spacing=0.0), "waypoint_spacing"),
    ("corridor", dict(layout="maze"), "layout"),
    ("corridor", dict(name=""), "name"),
    ("corridor", dict(outer=(0.0, 0.0, 1.0)), "outer"),
    ("corridor", dict(outer=(1.0, 0.0, 0.0, 1.0)), "outer"),
    ("corridor", dict(inner=None), "inner"),
    ("corridor", dict(inner=(-1.0, -0.5, 2.0, 0.5)), "inner"),   # sticks out of outer
    ("corridor", dict(radius=0.24), "inner"),                    # corridor too narrow
    ("arena", dict(outer=(0.0, 0.0, 1.0, 1.0)), "outer"),
    ("arena", dict(density=-1.0), "density"),
    ("arena", dict(density=200.0), "density"),                   # cannot pack them
    ("arena", dict(n_waypoints=1), "n_waypoints"),
])
def test_validation_names_the_field(name, kw, field):
    with pytest.raises(ValueError, match=field):
        make_scenario(name, **kw)


def test_max_team_size_is_computed_and_enforced():
    for name, expect in (("corridor", 47), ("testbed", 25)):
        sc = make_scenario(name)
        spacing = math.sqrt(2) * (2 * sc.radius + sc.clearance)
        assert sc.max_robots == expect == math.floor(sc.loop_length / spacing)
        make_scenario(name, n_robots=expect)  # fits
        with pytest.raises(ValueError, match=f"n_robots={expect + 1}.*at most {expect} robots"):
            make_scenario(name, n_robots=expect + 1)
        with pytest.raises(ValueError, match=f"at most {expect} robots"):
            sc.replace(n_robots=1000)
    assert make_scenario("arena").max_robots is None


def test_to_dict_replace_and_json_round_trip():
    for name in list_scenarios():
        sc = make_scenario(name)
        d = sc.to_dict()
        assert set(d) == {f.name for f in dataclasses.fields(Scenario)}
        assert Scenario.from_dict(d) == sc
        assert Scenario.from_dict(json.loads(json.dumps(d))) == sc  # lists back to tuples
        r = sc.replace(n_robots=3, horizon=1.5)
        assert (r.n_robots, r.horizon) == (3, 1.5)
        assert r.replace(n_robots=sc.n_robots, horizon=sc.horizon) == sc
    assert make_scenario("corridor", n_robots=6) == make_scenario("corridor").replace(n_robots=6)


# ---------------------------------------------------------------- geometry
@pytest.mark.parametrize("name,n_wp", [("corridor", 10), ("testbed", 8)])
def test_ring_waypoints_loop_counter_clockwise_inside_the_corridor(name, n_wp):
    sc = make_scenario(name)
    wp = sc.waypoints
    assert wp.shape == (n_wp, 2)
    assert sc.walls.shape == (8, 2, 2)
    # Inside the outer walls, outside the inner block, clear of every wall.
    assert np.all(inside(wp, sc.outer)) and not np.any(inside(wp, sc.inner, strict=False))
    assert seg_dist(wp, sc.walls).min() >= sc.wall_margin
    # So is every point of the loop between waypoints.
    nxt = np.roll(wp, -1, axis=0)
    t = np.linspace(0, 1, 50)[:, None, None]
    path = (wp[None] + t * (nxt - wp)[None]).reshape(-1, 2)
    assert seg_dist(path, sc.walls).min() >= sc.wall_margin - 1e-12
    assert not np.any(inside(path, sc.inner, strict=False))
    # Closed, counter-clockwise (positive shoelace area), every turn a left turn or none.
    area = 0.5 * np.sum(wp[:, 0] * nxt[:, 1] - nxt[:, 0] * wp[:, 1])
    assert area > 0
    e = nxt - wp
    e2 = np.roll(e, -1, axis=0)
    assert np.all(e[:, 0] * e2[:, 1] - e[:, 1] * e2[:, 0] >= -1e-12)
    # Spacing and length; the centreline's corners are waypoints.
    gaps = np.linalg.norm(e, axis=1)
    assert gaps.max() <= sc.waypoint_spacing and gaps.min() > 0
    assert math.isclose(sc.loop_length, gaps.sum())
    (o, i) = (sc.outer, sc.inner)
    cx, cy = (o[0] + i[0]) / 2, (o[1] + i[1]) / 2
    assert [cx, cy] in wp.tolist() and [-cx, -cy] in wp.tolist()
    routes = sc.routes
    assert routes.shape == (sc.n_robots, n_wp, 2)
    assert np.all(routes == wp[None])


def test_arena_box_follows_the_density():
    for n, density in ((1, 2.0), (20, 2.0), (50, 0.5), (1000, 2.0), (7, 4.0)):
        sc = make_scenario("arena", n_robots=n, density=density)
        side = math.sqrt(n / density)
        assert math.isclose(sc.box_side, side)
        assert sc.bounds == (-side / 2, -side / 2, side / 2, side / 2)
        w = sc.walls
        assert w.shape == (4, 2, 2)
        assert np.allclose(np.abs(w), side / 2)
        assert sc.waypoints is None and sc.routes is None and sc.corridor_width is None


# ---------------------------------------------------------------- initial conditions
@pytest.mark.parametrize("name", RINGS)
def test_ring_initial_conditions_for_many_seeds_and_team_sizes(name):
    base = make_scenario(name)
    for n in (1, 4, 13, base.max_robots):
        sc = base.replace(n_robots=n)
        wp = sc.waypoints
        for seed in range(25):
            poses, routes, nxt = sc.initial_conditions(np.random.default_rng(seed))
            check_placement(sc, poses)
            assert routes.shape == (n, len(wp), 2) and np.all(routes == wp[None])
            assert nxt.dtype == np.int64 and np.all((0 <= nxt) & (nxt < len(wp)))
            # Heading along the patrol direction of the robot's leg; next waypoint ahead.
            leg = wp[nxt] - wp[nxt - 1]
            u = np.column_stack((np.cos(poses[:, 2]), np.sin(poses[:, 2])))
            np.testing.assert_allclose(u, leg / np.linalg.norm(leg, axis=1)[:, None],
                                       atol=1e-12)
            assert np.all(np.einsum("ij,ij->i", wp[nxt] - poses[:, :2], u) > 0)


def test_arena_initial_conditions():
    for n in (1, 20, 300):
        sc = make_scenario("arena", n_robots=n)
        m = sc.wall_margin
        for seed in range(10):
            poses, routes, nxt = sc.initial_conditions(np.random.default_rng(seed))
            check_placement(sc, poses)
            assert np.all((poses[:, 2] >= -math.pi) & (poses[:, 2] < math.pi))
            assert routes.shape == (n, sc.n_waypoints, 2)
            assert np.all(np.abs(routes) <= sc.box_side / 2 - m)
            assert seg_dist(routes.reshape(-1, 2), sc.walls).min() >= m - 1e-12
            np.testing.assert_array_equal(nxt, np.zeros(n, dtype=np.int64))
    # Headings and routes really are random: spread over the whole range.
    poses, routes, _ = make_scenario("arena", n_robots=300).initial_conditions(
        np.random.default_rng(0))
    assert np.ptp(poses[:, 2]) > 6.0
    assert len({tuple(r[0]) for r in routes}) == 300


def test_arena_of_a_thousand_robots():
    sc = make_scenario("arena", n_robots=1500)
    poses, routes, nxt = sc.initial_conditions(np.random.default_rng(1))
    check_placement(sc, poses)
    assert routes.shape == (1500, 8, 2)


@pytest.mark.parametrize("name", list_scenarios())
def test_initial_conditions_deterministic_per_seed_and_rng_only(name):
    sc = make_scenario(name)
    state = np.random.get_state()
    a = sc.initial_conditions(np.random.default_rng(42))
    b = sc.initial_conditions(np.random.default_rng(42))
    c = sc.initial_conditions(np.random.default_rng(43))
    assert np.random.get_state()[1].tolist() == state[1].tolist()  # global RNG untouched
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a[0], c[0])
    with pytest.raises(ValueError, match="rng"):
        sc.initial_conditions(np.random.RandomState(0))
    with pytest.raises(ValueError, match="rng"):
        sc.initial_conditions(42)


@pytest.mark.parametrize("name,n", [("corridor", 47), ("testbed", 25), ("arena", 200)])
def test_initial_conditions_start_without_contact_in_the_world(name, n):
    sc = make_scenario(name, n_robots=n)
    poses, _, _ = sc.initial_conditions(np.random.default_rng(3))
    w = World(sc.walls, np.full(n, sc.radius), sc.wall_radius)
    w.reset(poses)
    out = w.run(np.zeros((sc.substeps, n, 2)), sc.substep_dt)
    assert not out.any
    np.testing.assert_array_equal(w.poses, poses)


@pytest.mark.parametrize("name,sizes,noise", [
    ("corridor", (1, 4, 12, 25), 0.0), ("testbed", (4, 8, 15), 0.0), ("testbed", (4, 8), 0.005),
    ("arena", (2, 20, 60, 300), 0.0), ("arena", (20,), 0.005)])
def test_starts_lie_in_the_barrier_filters_safe_set(name, sizes, noise):
    """E10: no robot starts where its filter must recover (some h < 0): with the filter's
    default parameters, grown for the tracking noise as the shield grows them, every start
    is in its safe set, for every team that the spacing allows; a denser ring starts with
    bodies apart only, and lookahead=0 is the v0 placement (bodies only)."""
    from safetime_env.wrappers.cbf import BarrierParams, barrier_filter

    for n in sizes:
        sc = make_scenario(name, n_robots=n, tracking_noise=noise)
        params = BarrierParams().with_tracking_noise(noise, 0.0, 4.0)
        for seed in range(25):
            poses, _, _ = sc.initial_conditions(np.random.default_rng(seed))
            check_placement(sc, poses)
            _, report = barrier_filter(poses, np.zeros((n, 2)), radii=sc.radius, walls=sc.walls,
                                       v_max=sc.v_max, w_max=sc.w_max, dt=sc.dt, params=params)
            assert not report.recovering.any(), (n, seed)
    if name != "arena":  # the densest ring still places its bodies
        dense = make_scenario(name, n_robots=make_scenario(name).max_robots)
        poses, _, _ = dense.initial_conditions(np.random.default_rng(0))
        check_placement(dense, poses)
    with pytest.raises(ValueError, match="lookahead"):
        make_scenario(name, lookahead=-0.1)


@pytest.mark.parametrize("name", ["corridor", "testbed", "arena"])
def test_starts_keep_the_shield_s_margin_under_tracking_noise(name):
    """A robot placed within the shield's clearance of a wall or a robot cannot be certified
    for the period before its next packet (a sweep found testbed robots frozen for whole
    episodes at heading noise 0.014 rad, with the constant margin): with noise the starts
    keep ``clearance`` plus the clearance one host period (and the delay bound) into a path;
    with exact tracking nothing changes."""
    exact = make_scenario(name)
    assert exact.shield_margin == 0.0 and exact.start_gap == exact.clearance
    noisy = make_scenario(name, tracking_noise=0.002, heading_noise=0.015, max_delay=0.05)
    assert noisy.shield_margin == pytest.approx(8 * (0.002 + 0.015 * noisy.v_max * noisy.horizon))
    assert noisy.tracking_clearance(noisy.horizon) == noisy.shield_margin
    window = noisy.dt + 0.05 + noisy.substep_dt
    assert noisy.start_gap == pytest.approx(noisy.clearance + 8 * (0.002 + 0.015 * noisy.v_max * window))
    for seed in range(20):
        poses, _, _ = noisy.initial_conditions(np.random.default_rng(seed))
        check_placement(noisy, poses)
        assert seg_dist(poses[:, :2], noisy.walls).min() >= noisy.radius + noisy.wall_radius + noisy.start_gap - 1e-12
        if len(poses) > 1:
            assert pdist(poses[:, :2]).min() >= 2 * noisy.radius + noisy.start_gap
    # a corridor too narrow for the whole margin keeps what its centreline leaves
    narrow = make_scenario("testbed", tracking_noise=0.02)
    assert narrow.start_gap == pytest.approx(0.5 * narrow.corridor_width - narrow.radius - narrow.wall_radius, abs=1e-5)
    check_placement(narrow, narrow.initial_conditions(np.random.default_rng(0))[0])
