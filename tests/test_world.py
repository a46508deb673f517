"""Tests of safetime_env.world: exact arcs, contact events, resolution, pickling, leaks."""

from __future__ import annotations

import gc
import pickle
import weakref

import cloudpickle
import numpy as np
import pytest
from scipy.spatial.distance import pdist

from safetime_env.scenarios import make_scenario
from safetime_env.unicycle import arc_pose
from safetime_env.world import COLLISION_SLOP, StepContacts, World

H = 0.04
R = 0.05
WR = 0.005


def box_walls(half: float) -> np.ndarray:
    c = np.array([[-half, -half], [half, -half], [half, half], [-half, half]])
    return np.stack((c, np.roll(c, -1, axis=0)), axis=1)


def hold(cmd, n_sub=5):
    """(n_sub, N, 2) sub-commands repeating one (N, 2) command."""
    return np.repeat(np.asarray(cmd, dtype=float)[None], n_sub, axis=0)


def crowd(n=30, half=0.6, seed=5):
    """A dense box of robots on a grid (many contacts under random commands)."""
    w = World(box_walls(half), np.full(n, R), WR)
    g = np.random.default_rng(seed)
    side = int(np.ceil(np.sqrt(n)))
    lin = np.linspace(-half + 0.15, half - 0.15, side)
    xy = np.stack(np.meshgrid(lin, lin), -1).reshape(-1, 2)[:n]
    w.reset(np.column_stack((xy, g.uniform(-np.pi, np.pi, n))))
    return w


def random_sub_commands(rng, n, n_sub=5, v=0.3, w=6.0):
    return np.stack((rng.uniform(-v, v, (n_sub, n)), rng.uniform(-w, w, (n_sub, n))), -1)


# ---------------------------------------------------------------- free motion
def test_free_bodies_land_on_the_exact_arc_every_substep():
    rng = np.random.default_rng(0)
    n = 8
    w = World(np.zeros((0, 2, 2)), np.full(n, R))
    start = np.column_stack((np.arange(n) * 20.0, np.zeros(n), rng.uniform(-3, 3, n)))
    w.reset(start)
    chained = start.copy()
    worst_step = worst_chain = 0.0
    for _ in range(60):
        cmd = np.column_stack((rng.uniform(-0.3, 0.3, n), rng.uniform(-2 * np.pi, 2 * np.pi, n)))
        cmd[0, 1] = 0.0            # straight line
        cmd[1, 0] = -abs(cmd[1, 0])  # reversing
        cmd[2, 1] = 1e-9           # nearly straight (no 0/0 in the chord)
        cmd[3] = 0.0               # standing still
        sub = random_sub_commands(rng, n) if _ % 3 == 0 else hold(cmd)
        before = w.poses
        out = w.run(sub, H)
        prev = before
        for s in range(sub.shape[0]):
            exact = arc_pose(prev, sub[s], H)
            worst_step = max(worst_step, np.abs(out.poses[s] - exact).max())
            # The heading is pymunk's a + w h, bit for bit.
            np.testing.assert_array_equal(out.poses[s, :, 2], prev[:, 2] + sub[s, :, 1] * H)
            chained = arc_pose(chained, sub[s], H)
            prev = out.poses[s]
        worst_chain = max(worst_chain, np.abs(w.poses - chained).max())
        assert not out.any
    assert worst_step < 1e-12
    assert worst_chain < 1e-12
    np.testing.assert_array_equal(w.poses, out.poses[-1])


def test_constant_command_follows_one_arc():
    w = World(np.zeros((0, 2, 2)), [R, R, R])
    start = np.array([[0.0, 0.0, 0.3], [5.0, 0.0, -1.0], [10.0, 0.0, 2.0]])
    cmd = np.array([[0.25, 1.7], [-0.2, -4.0], [0.3, 0.0]])
    w.reset(start)
    for k in range(1, 41):
        w.run(hold(cmd), H)
        exact = arc_pose(start, cmd, 5 * k * H)
        assert np.abs(w.poses - exact).max() < 1e-12


def test_velocities_are_measured_from_the_last_substep():
    w = World(box_walls(1.0), [R, R])
    w.reset([[0.0, 0.0, 0.0], [0.0, 0.5, np.pi / 2]])
    np.testing.assert_array_equal(w.velocities, np.zeros((2, 2)))
    cmd = np.array([[0.2, 1.3], [0.3, 0.0]])
    w.run(hold(cmd), H)
    np.testing.assert_allclose(w.velocities, cmd, rtol=0, atol=1e-12)
    # Robot 1 drives head-on into the top wall: once held there it makes no progress.
    for _ in range(10):
        w.run(hold(cmd), H)
    v = w.velocities
    assert abs(v[1, 0]) < 1e-9 and v[1, 1] == 0.0
    # Robot 0, circling freely, still measures its command.
    np.testing.assert_allclose(v[0], cmd[0], rtol=0, atol=1e-12)


# ---------------------------------------------------------------- contacts
def first_overlap_substep(gap0, closing_speed, contact_dist):
    """Index (from 0) of the first sub-step after which gap < contact_dist."""
    k = np.arange(1, 10_000)
    return int(np.argmax(gap0 - closing_speed * k * H < contact_dist))


def test_head_on_robots_give_one_begin_event_with_pair_and_substep():
    w = World(np.zeros((0, 2, 2)), [R, R, R])
    v = 0.25
    # Robots 2 and 0 drive at each other; robot 1 is far away.
    w.reset([[-0.315, 0.0, 0.0], [0.0, 3.0, 0.0], [0.315, 0.0, np.pi]])
    expect = first_overlap_substep(0.63, 2 * v, 2 * R)
    assert expect % 5 not in (0, 4)  # the event is inside a run, not at its edge
    cmd = np.array([[v, 0.0], [0.0, 0.0], [v, 0.0]])
    events = []
    for k in range(20):
        out = w.run(hold(cmd), H)
        events += [(k, *row) for row in out.robot_robot.tolist()]
        assert len(out.robot_wall) == 0
        gap = np.linalg.norm(out.poses[:, 0, :2] - out.poses[:, 2, :2], axis=1)
        # Resolved within the sub-step: never more than the slop of overlap.
        assert gap.min() >= 2 * R - COLLISION_SLOP - 1e-12
    assert events == [(expect // 5, 0, 2, expect % 5)]
    p = w.poses
    # Pushed equally: the midpoint stays put. (Frictionless discs pushing head-on are an
    # unstable equilibrium: the 1e-17 lateral offset of cos/sin(pi) grows, symmetrically.)
    assert abs(p[0, 0] + p[2, 0]) < 1e-12 and abs(p[0, 1] + p[2, 1]) < 1e-15
    assert abs(p[0, 1]) < 1e-6
    np.testing.assert_array_equal(p[1], [0.0, 3.0, 0.0])


def test_wall_contact_reports_the_wall_index_and_substep():
    walls = box_walls(1.0)  # 0 bottom, 1 right, 2 top, 3 left
    w = World(walls, [R, R], WR)
    w.reset([[0.0, 0.0, 0.0], [0.0, 0.5, np.pi / 2 + 0.4]])
    v = 0.3
    expect = first_overlap_substep(1.0, v, R + WR)
    cmd = np.array([[v, 0.0], [0.0, 0.0]])
    events = []
    for k in range(25):
        out = w.run(hold(cmd), H)
        events += [(k, *row) for row in out.robot_wall.tolist()]
        x = out.poses[:, 0, 0]
        assert x.max() <= 1.0 - (R + WR) + COLLISION_SLOP + 1e-12
    assert events == [(expect // 5, 0, 1, expect % 5)]
    # Now robot 1 drives obliquely into the top wall and keeps sliding along it.
    cmd = np.array([[0.0, 0.0], [v, 0.0]])
    events, last = [], None
    for k in range(25):
        out = w.run(hold(cmd), H)
        events += [(k, *row) for row in out.robot_wall.tolist()]
        last = out
    assert [e[1:3] for e in events] == [(1, 2)] and len(events) == 1
    top = last.poses[:, 1, 1]
    np.testing.assert_allclose(top, 1.0 - (R + WR) + COLLISION_SLOP, rtol=0, atol=1e-12)
    assert np.all(np.diff(last.poses[:, 1, 0]) < 0)  # slides left along the wall


def test_corner_gives_one_event_per_wall():
    w = World(box_walls(1.0), [R], WR)
    w.reset([[0.5, 0.5, np.pi / 4]])
    events = []
    for _ in range(30):
        events += w.run(hold([[0.3, 0.0]]), H).robot_wall[:, :2].tolist()
    assert sorted(map(tuple, events)) == [(0, 1), (0, 2)]
    p = w.poses[0]
    np.testing.assert_allclose(p[:2], 1.0 - (R + WR) + COLLISION_SLOP, rtol=0, atol=1e-4)


def test_passing_close_is_not_a_contact():
    w = World(box_walls(1.0), [R, R, R], WR)
    gap = 1e-3
    # Robots 0 and 1 pass each other on parallel lanes 2R + gap apart; robot 2 runs
    # along the bottom wall, R + WR + gap from it.
    start = np.array([[-0.6, 0.0, 0.0], [0.6, 2 * R + gap, np.pi],
                      [-0.8, -1.0 + R + WR + gap, 0.0]])
    cmd = np.array([[0.3, 0.0], [0.3, 0.0], [0.3, 0.0]])
    w.reset(start)
    for k in range(1, 21):
        out = w.run(hold(cmd), H)
        assert not out.any
        np.testing.assert_allclose(w.poses, arc_pose(start, cmd, 5 * k * H), rtol=0, atol=1e-12)
    assert w.poses[0, 0] > w.poses[1, 0]  # they did pass each other


def test_crowd_contacts_resolve_and_stay_bounded():
    w = crowd()
    rng = np.random.default_rng(3)
    n_events, worst = 0, 0.0
    for _ in range(60):
        out = w.run(random_sub_commands(rng, 30), H)
        n_events += len(out.robot_robot) + len(out.robot_wall)
        assert np.all(out.robot_robot[:, 0] < out.robot_robot[:, 1])
        for p in out.poses:
            worst = max(worst, 2 * R - pdist(p[:, :2]).min())
            assert np.abs(p[:, :2]).max() <= 0.6 - (R + WR) + 0.2 * R  # inside the box
    assert n_events > 20
    assert worst < 0.2 * R  # pushed apart: overlaps stay a small fraction of a radius


def test_robots_in_contact_helper():
    c = StepContacts(np.array([[0, 2, 1]]), np.array([[3, 0, 4]]), np.zeros((5, 5, 3)))
    np.testing.assert_array_equal(c.robots_in_contact(5), [True, False, True, True, False])
    assert c.any


# ---------------------------------------------------------------- state
def test_identical_inputs_give_bit_identical_results():
    rng = np.random.default_rng(7)
    cmds = [random_sub_commands(rng, 30) for _ in range(40)]
    a, b = crowd(), crowd()
    for c in cmds:
        ra, rb = a.run(c, H), b.run(c, H)
        np.testing.assert_array_equal(ra.poses, rb.poses)
        np.testing.assert_array_equal(ra.robot_robot, rb.robot_robot)
        np.testing.assert_array_equal(ra.robot_wall, rb.robot_wall)
    # A used World reset to the same poses replays a fresh one exactly.
    fresh = crowd()
    start = fresh.poses
    a.reset(start)
    for c in cmds:
        ra, rf = a.run(c, H), fresh.run(c, H)
        np.testing.assert_array_equal(ra.poses, rf.poses)
        np.testing.assert_array_equal(ra.robot_robot, rf.robot_robot)


@pytest.mark.parametrize("dumps,loads", [(pickle.dumps, pickle.loads),
                                         (cloudpickle.dumps, cloudpickle.loads)])
def test_pickled_copy_continues_bit_identically(dumps, loads):
    rng = np.random.default_rng(11)
    cmds = [random_sub_commands(rng, 30) for _ in range(120)]
    ref, w = crowd(), crowd()
    n_events = 0
    for k, c in enumerate(cmds):
        if k % 2 == 0:  # continue from a fresh copy every other step, contacts pending
            w = loads(dumps(w))
        rr, rw = ref.run(c, H), w.run(c, H)
        n_events += len(rr.robot_robot) + len(rr.robot_wall)
        np.testing.assert_array_equal(rr.poses, rw.poses)
        np.testing.assert_array_equal(rr.robot_robot, rw.robot_robot)
        np.testing.assert_array_equal(rr.robot_wall, rw.robot_wall)
        np.testing.assert_array_equal(ref.velocities, w.velocities)
    assert n_events > 50


def test_pickle_just_after_a_contact_ends_still_reports_the_next_begin():
    # pymunk caches an ended contact for a few steps, and its pickle would restore it as
    # an active one: a copy made just after the contact ended would miss the next begin.
    w = World(np.zeros((0, 2, 2)), [R, R])
    w.reset([[0.0, 0.0, 0.0], [2 * R + 0.004, 0.0, 0.0]])
    events = []
    for v in (0.3, 0.3, -0.3):  # one sub-step each: touch, push, leave
        events += w.run([[[v, 0.0], [0.0, 0.0]]], H).robot_robot.tolist()
    assert events == [[0, 1, 0]]
    copy = cloudpickle.loads(cloudpickle.dumps(w))
    again = [[[0.3, 0.0], [0.0, 0.0]]] * 2  # touches again in its first sub-step
    ro, rc = w.run(again, H), copy.run(again, H)
    assert ro.robot_robot.tolist() == [[0, 1, 0]]
    assert rc.robot_robot.tolist() == [[0, 1, 0]]
    np.testing.assert_array_equal(ro.poses, rc.poses)


def test_resets_do_not_leak_bodies_or_spaces():
    sc = make_scenario("corridor", n_robots=10)
    w = World(sc.walls, np.full(10, sc.radius), sc.wall_radius)
    rng = np.random.default_rng(0)
    refs = []
    for _ in range(150):
        w.reset(sc.initial_conditions(rng)[0])
        assert len(w.space.bodies) == 10 + len(sc.walls)  # robots + one static per wall
        assert len(w.space.shapes) == 10 + len(sc.walls)
        refs.append(weakref.ref(w.space))
        w.run(random_sub_commands(rng, 10, 2), H)
    gc.collect()
    assert sum(r() is not None for r in refs) == 1  # only the current Space survives


def rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096


def test_100k_substeps_without_growth():
    w = World(box_walls(0.4), np.full(4, R), WR)
    w.reset([[-0.2, -0.2, 0.0], [0.2, -0.2, 1.0], [0.2, 0.2, 2.0], [-0.2, 0.2, 3.0]])
    rng = np.random.default_rng(2)
    n_events, sizes = 0, []
    for k in range(2000):  # 2000 x 50 = 100,000 sub-steps
        out = w.run(random_sub_commands(rng, 4, 50), H)
        n_events += len(out.robot_robot) + len(out.robot_wall)
        if k == 400:
            gc.collect()
            base = rss_bytes()
        sizes.append((len(w.space.bodies), len(w.space.shapes), len(w.space._get_arbiters())))
    gc.collect()
    assert {s[:2] for s in sizes} == {(8, 8)}
    assert max(s[2] for s in sizes) <= 4 * 3 // 2 + 4 * 4  # at most all pairs cached
    assert len(w._recorder.robot_robot) == len(w._recorder.robot_wall) == 0
    assert n_events > 100
    assert rss_bytes() - base < 4 * 2**20


# ---------------------------------------------------------------- bad input
def test_bad_inputs_raise_value_errors_naming_the_argument():
    with pytest.raises(ValueError, match="walls"):
        World(np.zeros((3, 2)), [R])
    with pytest.raises(ValueError, match="walls"):
        World([[[0, 0], [1, np.nan]]], [R])
    with pytest.raises(ValueError, match="radii"):
        World(box_walls(1), [R, -R])
    with pytest.raises(ValueError, match="radii"):
        World(box_walls(1), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="radii"):
        World(box_walls(1), [])
    with pytest.raises(ValueError, match="wall_radius"):
        World(box_walls(1), [R], wall_radius=-0.1)
    w = World(box_walls(1), [R, R])
    with pytest.raises(RuntimeError, match="reset"):
        w.run(np.zeros((5, 2, 2)), H)
    with pytest.raises(ValueError, match="poses"):
        w.reset(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="poses"):
        w.reset([[0, 0, 0], [0.5, 0, np.inf]])
    w.reset([[0, 0, 0], [0.5, 0, 0]])
    with pytest.raises(ValueError, match="sub_commands"):
        w.run(np.zeros((5, 3, 2)), H)
    with pytest.raises(ValueError, match="sub_commands"):
        w.run(np.zeros((2, 2)), H)
    with pytest.raises(ValueError, match="sub_commands"):
        w.run(np.full((5, 2, 2), np.nan), H)
    for bad_h in (0.0, -H, np.nan):
        with pytest.raises(ValueError, match="h must"):
            w.run(np.zeros((5, 2, 2)), bad_h)
