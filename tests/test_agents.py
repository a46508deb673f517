"""Policies: the patrol controller circulates safely in a ring corridor (Definition 15);
random and SB3 policies are seeded, bounded and interchangeable through ``Policy``.

The patrol is run in a kinematic simulator written here (the env is tested elsewhere):
exact unicycle arcs held for dt = 0.2 s, checked every 0.02 s; collision = centre distance
below ``r_i + r_j`` or below ``r_i`` from a wall segment. The corridor is the thesis's
(section 4.6): outer walls 3.0 x 2.0 m, an inner block leaving a 0.5 m corridor, 10
waypoints counter-clockwise on the centreline, a waypoint reached within 0.15 m.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from safetime_env.agents import PatrolController, Policy, RandomPolicy, SB3Policy
from safetime_env.host import HostView
from safetime_env.unicycle import arc_pose, arc_positions
from safetime_env.wrappers.cbf import BarrierParams

from geometry import segment_distance

V, W, DT, SUB = 0.254, 2.0 * np.pi, 0.2, 10
MU = DT * np.arange(1, SUB + 1) / SUB
R = 0.05
LIMITS = np.array([V, W])


def rect(x0, y0, x1, y1):
    c = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], float)
    return np.stack([c, np.roll(c, -1, axis=0)], axis=1)


WALLS = np.concatenate([rect(0.0, 0.0, 3.0, 2.0), rect(0.5, 0.5, 2.5, 1.5)])
CORNERS = np.array([[0.25, 0.25], [2.75, 0.25], [2.75, 1.75], [0.25, 1.75]])  # centreline, CCW
SIDES = np.array([2.5, 1.5, 2.5, 1.5])
PERIMETER = float(SIDES.sum())
WAYPOINTS = np.concatenate([CORNERS[k] + (CORNERS[(k + 1) % 4] - CORNERS[k]) * np.arange(m)[:, None] / m
                            for k, m in enumerate((3, 2, 3, 2))])  # 10 waypoints
OUTWARD = np.array([[0.0, -1.0], [1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]])  # towards the outer wall


def along(s):
    """Arc length s on the centreline -> (point, heading, side index)."""
    s = np.asarray(s, float) % PERIMETER
    starts = np.concatenate(([0.0], np.cumsum(SIDES)[:-1]))
    k = np.searchsorted(starts, s, side="right") - 1
    direction = (CORNERS[(k + 1) % 4] - CORNERS[k]) / SIDES[k][:, None]
    point = CORNERS[k] + (s - starts[k])[:, None] * direction
    return point, np.arctan2(direction[:, 1], direction[:, 0]), k


def arc_length(xy):
    """Position -> arc length of its projection on the centreline."""
    starts = np.concatenate(([0.0], np.cumsum(SIDES)[:-1]))
    best_d = np.full(len(xy), np.inf)
    best_s = np.zeros(len(xy))
    for k in range(4):
        a, b = CORNERS[k], CORNERS[(k + 1) % 4]
        t = np.clip((xy - a) @ (b - a) / SIDES[k] ** 2, 0.0, 1.0)
        d = np.hypot(*(xy - (a + t[:, None] * (b - a))).T)
        better = d < best_d
        best_d = np.where(better, d, best_d)
        best_s = np.where(better, starts[k] + t * SIDES[k], best_s)
    return best_s


def host_view(poses, next_wp, *, routes=WAYPOINTS, walls=WALLS, t=0.0, noise=0.0):
    n = len(poses)
    routes = np.broadcast_to(routes, (n,) + routes.shape) if routes.ndim == 2 else routes
    return HostView(
        agents=tuple(f"robot_{i}" for i in range(n)), time=t, dt=DT, poses=poses,
        velocities=np.zeros((n, 2)), last_commands=np.zeros((n, 2)), last_safe_times=np.zeros(n),
        radii=np.full(n, R), walls=walls, bounds=np.array([0.0, 0.0, 3.0, 2.0]), v_max=V, w_max=W,
        horizon=2.0, routes=routes, next_waypoint=np.asarray(next_wp), tracking_noise=noise,
    )


def patrol(n, seed, steps, *, controller=None, spacing=None, heading_jitter=1.2, frozen=None,
           frozen_offset=0.0, unfreeze_at=None, noise=0.0):
    """Run the patrol; returns dict(min_pair, min_wall, min_frozen, laps (N,) per minute,
    laps_after (N,) per minute after unfreezing)."""
    rng = np.random.default_rng(seed)
    spacing = PERIMETER / n if spacing is None else spacing
    s0 = rng.uniform(0, PERIMETER) + spacing * np.arange(n) + rng.uniform(-0.02, 0.02, n)
    xy, heading, side = along(s0)
    poses = np.c_[xy, heading + rng.uniform(-heading_jitter, heading_jitter, n)]
    wp_s = arc_length(WAYPOINTS)
    ahead = (wp_s[None, :] - (s0 % PERIMETER)[:, None]) % PERIMETER
    next_wp = np.argmin(np.where(ahead < 0.2, np.inf, ahead), axis=1)
    moving = np.ones(n, bool)
    if frozen is not None:
        moving[frozen] = False
        poses[frozen, :2] += frozen_offset * OUTWARD[side[frozen]]
        poses[frozen, 2] = heading[frozen]
    controller = controller or PatrolController()
    controller.reset(seed)
    out = dict(min_pair=np.inf, min_wall=np.inf, min_frozen=np.inf)
    progress = np.zeros(n)
    after = np.zeros(n)
    last = arc_length(poses[:, :2])
    for k in range(steps):
        if unfreeze_at is not None and k == unfreeze_at:
            moving[:] = True
        seen = poses.copy()
        if noise:
            seen[:, :2] += rng.normal(0.0, noise, (n, 2))
        commands = controller.commands(host_view(seen, next_wp, t=k * DT, noise=noise))
        assert np.all(np.abs(commands) <= LIMITS * (1 + 1e-12))
        c = np.where(moving[:, None], commands, 0.0)
        pos = arc_positions(poses, c, MU)
        diff = pos[:, None] - pos[None]
        gap = np.hypot(diff[..., 0], diff[..., 1]).min(-1) - 2 * R
        np.fill_diagonal(gap, np.inf)
        out["min_pair"] = min(out["min_pair"], gap.min())
        out["min_wall"] = min(out["min_wall"], segment_distance(pos, WALLS).min() - R)
        if frozen is not None:
            out["min_frozen"] = min(out["min_frozen"], gap[frozen].min())
        poses = arc_pose(poses, c, DT)
        reached = np.hypot(*(poses[:, :2] - WAYPOINTS[next_wp]).T) < 0.15
        next_wp = np.where(reached, (next_wp + 1) % len(WAYPOINTS), next_wp)
        s = arc_length(poses[:, :2])
        ds = (s - last + PERIMETER / 2) % PERIMETER - PERIMETER / 2
        progress += ds
        if unfreeze_at is not None and k >= unfreeze_at:
            after += ds
        last = s
    out["laps"] = progress / PERIMETER / (steps * DT / 60)
    if unfreeze_at is not None:
        out["laps_after"] = after / PERIMETER / ((steps - unfreeze_at) * DT / 60)
    return out


@pytest.fixture(scope="module")
def free_rate():
    """Laps per minute of one robot alone (no interactions), the reference rate."""
    rate = patrol(1, 0, 600, heading_jitter=0.0)["laps"][0]
    assert 1.5 < rate < 2.2  # ~ 60 v_max / 8 m = 1.9 laps/min (it cuts corners a little)
    return rate


# ------------------------------------------------------------------------ patrol


@pytest.mark.parametrize("n", [4, 8])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_patrol_ring_is_safe_and_keeps_circulating(n, seed, free_rate):
    """Packed start (0.3 m apart) with headings off by up to 1.2 rad: robots sort themselves
    out, never touch each other or a wall over 3 minutes, and circulate one way."""
    out = patrol(n, seed, 900, spacing=0.3)
    margin = BarrierParams().safety_margin
    assert out["min_pair"] >= margin - 1e-9 and out["min_wall"] >= BarrierParams().wall_margin - 1e-9
    assert np.all(out["laps"] > 0.6 * free_rate), out["laps"]


def test_patrol_with_tracking_noise_never_collides(free_rate):
    """5 mm tracking noise (the testbed's): margins grow by 3 sigma per robot."""
    out = patrol(8, 3, 900, spacing=0.3, noise=0.005)
    assert out["min_pair"] >= 0.0 and out["min_wall"] >= 0.0
    assert np.all(out["laps"] > 0.6 * free_rate)


@pytest.mark.parametrize("seed", [0, 1])
def test_others_pass_a_robot_frozen_near_the_outer_wall(seed, free_rate):
    """A robot that stopped for good (the host still commands it, not knowing) 0.11 m from
    the outer wall: the rest slide past it on the inside and keep circulating."""
    out = patrol(6, seed, 900, frozen=2, frozen_offset=0.14)
    assert out["min_pair"] >= 0.0 and out["min_frozen"] >= BarrierParams().safety_margin - 1e-9
    assert out["min_wall"] >= 0.0
    others = np.delete(out["laps"], 2)
    assert np.all(others > 0.6 * free_rate), others


def test_robot_frozen_on_the_centreline_blocks_safely_then_traffic_resumes(free_rate):
    """A robot frozen on the centreline of a 0.5 m corridor cannot be passed with sound
    margins (D_ij + D_w = 0.315 m > 0.25 m): the others queue behind it without touching
    it (what is asserted: no collision, and no permanent deadlock: once it moves again,
    after 90 s, everybody circulates at > 60 % of the free rate)."""
    out = patrol(6, 0, 900, frozen=2, unfreeze_at=450)
    assert out["min_pair"] >= 0.0 and out["min_frozen"] >= BarrierParams().safety_margin - 1e-9
    assert np.all(out["laps_after"] > 0.6 * free_rate), out["laps_after"]
    # While it was frozen, nobody got past it: everybody's progress was held up.
    assert np.all(out["laps"] < 0.8 * free_rate)


def test_without_the_filter_the_patrol_hits_a_frozen_robot():
    out = patrol(6, 0, 300, frozen=2, controller=PatrolController(avoid=False, circulate=0.0))
    assert out["min_frozen"] < 0.0


def test_the_right_hand_rule_alone_is_no_safety():
    """The right-hand rule shapes the nominal of constrained robots only: without the
    filter nothing is constrained, and the same crowd collides."""
    gap, _ = _swap(8, PatrolController(avoid=False))
    assert gap < 0.0


def _swap(n, controller, steps=400):
    ang = 2 * np.pi * np.arange(n) / n
    start = 1.5 + np.c_[np.cos(ang), np.sin(ang)]
    goal = 1.5 - np.c_[np.cos(ang), np.sin(ang)]
    poses = np.c_[start, ang + np.pi]
    walls = rect(0.0, 0.0, 3.0, 3.0)
    min_gap = np.inf
    for _ in range(steps):
        commands = controller.commands(host_view(poses, np.zeros(n, int), routes=goal[:, None, :], walls=walls))
        pos = arc_positions(poses, commands, MU)
        diff = pos[:, None] - pos[None]
        gap = np.hypot(diff[..., 0], diff[..., 1]).min(-1) - 2 * R
        np.fill_diagonal(gap, np.inf)
        min_gap = min(min_gap, gap.min())
        poses = arc_pose(poses, commands, DT)
    return min_gap, np.hypot(*(poses[:, :2] - goal).T).max()


def test_keep_right_resolves_a_head_on_deadlock():
    gap, miss = _swap(2, PatrolController(bias=0.0, circulate=0.0, steering="point"))
    assert gap >= 0 and miss > 1.0  # the plain filter stalls the point law face to face
    for controller in (PatrolController(circulate=0.0, steering="point"),  # the bias alone
                       PatrolController(bias=0.0, steering="point"),  # the right-hand rule alone
                       PatrolController()):  # the default (pursuit, point law when constrained)
        gap, miss = _swap(2, controller)
        assert gap >= 0 and miss < 0.15  # they pass and arrive


@pytest.mark.parametrize("n", [4, 8, 12, 16])
def test_right_hand_rule_resolves_crowded_crossings(n):
    gap, miss = _swap(n, PatrolController(circulate=0.0))
    assert gap >= 0 and miss > 1.0  # a constant small bias is not enough here
    gap, miss = _swap(n, PatrolController(), steps=600)
    assert gap >= 0 and miss < 0.15  # the default: every robot arrives


def test_patrol_act_returns_the_envs_actions_and_the_report():
    rng = np.random.default_rng(0)
    xy, heading, _ = along(rng.uniform(0, PERIMETER, 5))
    host = host_view(np.c_[xy, heading], np.zeros(5, int))
    ctrl = PatrolController()
    obs = {agent: np.zeros(3, np.float32) for agent in host.agents[:4]}  # robot_4 is done
    actions = ctrl.act(obs, host)
    assert set(actions) == set(obs)
    for a in actions.values():
        assert a.dtype == np.float32 and a.shape == (2,) and np.all(np.abs(a) <= 1)
    commands = PatrolController().commands(host)  # a fresh one: act() updated ctrl's keep-right state
    np.testing.assert_allclose(np.stack([actions[a] for a in obs]) * LIMITS, commands[:4], rtol=1e-6, atol=1e-7)
    assert ctrl.last_report is not None and ctrl.last_report.active.shape == (5,)
    assert ctrl(obs, host).keys() == actions.keys()
    ctrl.reset()
    assert ctrl.last_report is None
    with pytest.raises(ValueError, match="host"):
        ctrl.act(obs, None)


@pytest.mark.parametrize("kw,name", [
    (dict(gain=0.0), "gain"), (dict(bias=-0.1), "bias"), (dict(bias=0.5, max_bias=0.2), "bias"),
    (dict(max_bias=4.0), "max_bias"), (dict(noise_sigmas=-1.0), "noise_sigmas"),
    (dict(circulate=-1.0), "circulate"), (dict(radial=np.nan), "radial"),
    (dict(circulate_range=0.0), "circulate_range"), (dict(spin_angle=2.0), "spin_angle"),
    (dict(barrier={"gamma": 1.0}), "barrier"), (dict(lookahead=0.0), "lookahead"),
])
def test_patrol_bad_arguments(kw, name):
    with pytest.raises(ValueError, match=name):
        PatrolController(**kw)


# ------------------------------------------------------------------------ random


def _obs(n):
    return {f"robot_{i}": np.zeros(4, np.float32) for i in range(n)}


def _rollout(policy, steps, n=3):
    return np.stack([np.stack(list(policy.act(_obs(n), None).values())) for _ in range(steps)])


@pytest.mark.parametrize("smooth", [0.0, 0.9])
def test_random_policy_is_seeded_and_bounded(smooth):
    a = _rollout(RandomPolicy(seed=5, smooth=smooth), 200)
    b = _rollout(RandomPolicy(seed=5, smooth=smooth), 200)
    c = _rollout(RandomPolicy(seed=6, smooth=smooth), 200)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert a.dtype == np.float32 and np.all(np.abs(a) <= 1.0)
    p = RandomPolicy(seed=1, smooth=smooth)
    first = _rollout(p, 20)
    p.reset(seed=1)
    assert np.array_equal(_rollout(p, 20), first)  # reset(seed) reseeds
    p.reset()
    assert not np.array_equal(_rollout(p, 20), first)  # reset() keeps the stream going


def test_random_policy_marginals_are_uniform_and_smoothing_correlates():
    iid = _rollout(RandomPolicy(seed=0), 4000, n=2).reshape(4000, -1)
    ou = _rollout(RandomPolicy(seed=0, smooth=0.95), 4000, n=2).reshape(4000, -1)
    for x in (iid, ou[::40]):  # thinned: ~independent samples of the stationary law
        assert stats.kstest(x.ravel(), stats.uniform(-1, 2).cdf).pvalue > 1e-3
    lag1 = lambda x: np.mean([np.corrcoef(x[:-1, j], x[1:, j])[0, 1] for j in range(x.shape[1])])  # noqa: E731
    assert abs(lag1(iid)) < 0.05 and lag1(ou) > 0.85


def test_smoothed_random_robots_travel():
    """Smoothed actions with gentle turning carry a robot far; i.i.d. actions dither."""
    def travel(**kw):
        p = RandomPolicy(seed=3, **kw)
        dist = []
        for _ in range(30):
            pose = np.zeros((1, 3))
            for _ in range(50):  # 10 s
                a = p.act({"robot_0": np.zeros(1)}, None)["robot_0"]
                pose = arc_pose(pose, (a * LIMITS)[None], DT)
            dist.append(np.hypot(*pose[0, :2]))
        return np.median(dist)
    assert travel(smooth=0.95, turn_scale=0.2) > 2.5 * travel()
    a = _rollout(RandomPolicy(seed=0, smooth=0.95, turn_scale=0.2), 500)
    assert np.abs(a[..., 1]).max() <= 0.2 and np.abs(a[..., 0]).max() > 0.9


def test_random_policy_handles_agents_that_come_and_go():
    p = RandomPolicy(seed=0, smooth=0.9)
    p.act(_obs(3), None)
    out = p.act({"robot_1": np.zeros(4), "robot_7": np.zeros(4)}, None)
    assert set(out) == {"robot_1", "robot_7"} and all(np.all(np.abs(v) <= 1) for v in out.values())


@pytest.mark.parametrize("kw,name", [
    (dict(smooth=-0.1), "smooth"), (dict(smooth=1.0), "smooth"), (dict(smooth=np.nan), "smooth"),
    (dict(smooth="0.5"), "smooth"), (dict(turn_scale=0.0), "turn_scale"), (dict(turn_scale=1.5), "turn_scale"),
])
def test_random_policy_bad_arguments(kw, name):
    with pytest.raises(ValueError, match=name):
        RandomPolicy(**kw)


# ------------------------------------------------------------------------ SB3 adapter


class FakeModel:
    """Stands in for a Stable-Baselines3 model: a fixed linear map, recording its calls."""

    def __init__(self, out_dim=2, scale=3.0):
        self.calls = []
        self.out_dim = out_dim
        self.scale = scale

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        self.calls.append((np.array(observation), deterministic))
        return self.scale * observation[:, : self.out_dim], None


def test_sb3_policy_acts_per_agent_from_observations_in_one_batch():
    model = FakeModel()
    policy = SB3Policy(model)
    obs = {f"robot_{i}": np.array([0.1 * i, -0.2 * i, 7.0], np.float32) for i in range(4)}
    actions = policy.act(obs, None)
    assert len(model.calls) == 1  # one batched call
    batch, deterministic = model.calls[0]
    assert batch.shape == (4, 3) and deterministic is True
    np.testing.assert_array_equal(batch, np.stack(list(obs.values())))
    for agent in obs:
        expected = np.clip(3.0 * obs[agent][:2], -1, 1)
        assert actions[agent].dtype == np.float32
        np.testing.assert_allclose(actions[agent], expected, rtol=1e-6)
    SB3Policy(model, deterministic=False).act(obs)
    assert model.calls[-1][1] is False
    assert policy.act({}, None) == {}


def test_sb3_policy_bad_model():
    with pytest.raises(ValueError, match="model"):
        SB3Policy(object())
    with pytest.raises(ValueError, match="model.predict"):
        SB3Policy(FakeModel(out_dim=1)).act({"robot_0": np.zeros(3, np.float32)})


# ------------------------------------------------------------------------ protocol


def test_policies_meet_the_protocol():
    for p in (PatrolController(), RandomPolicy(seed=0), SB3Policy(FakeModel())):
        assert isinstance(p, Policy)
        p.reset(seed=0)

    class NoAct:
        def reset(self, seed=None):
            pass

    assert not isinstance(NoAct(), Policy)


def test_pursuit_commands_are_open_loop_plans_along_the_route():
    """On a straight leg the command is the straight line along it (so a robot that loses
    its link keeps patrolling); near a corner the arc turns into the next leg but passes
    within the waypoint radius of the corner."""
    ctrl = PatrolController()
    host = host_view(np.array([[1.2, 0.25, 0.0]]), np.array([2]))  # bottom leg, heading +x
    v, w = ctrl.nominal(host)[0]
    assert v == pytest.approx(V) and abs(w) < 1e-12
    carrot = ctrl.carrots(host)[0]
    assert carrot == pytest.approx([1.6, 0.25])
    # Just before the bottom-right corner (waypoint 3): the carrot is at most 0.1 m up the next leg.
    host = host_view(np.array([[2.6, 0.25, 0.0]]), np.array([3]))
    carrot = ctrl.carrots(host)[0]
    assert carrot == pytest.approx([2.75, 0.35])
    v, w = ctrl.nominal(host)[0]
    assert w > 0 and 0 < v <= V
    # Running that arc open-loop passes within 0.15 m of the corner waypoint.
    path = arc_positions(np.array([[2.6, 0.25, 0.0]]), np.array([[v, w]]), np.linspace(0, 2.0, 400))[0]
    assert np.hypot(*(path - WAYPOINTS[3]).T).min() < 0.15
