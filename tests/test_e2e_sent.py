"""Packets certified against what the host sent (``neighbours="sent"``), end to end.

policy -> shield (commitments) -> packets -> channel -> firmware -> pymunk, on every
scenario and host period, with team sizes, channels and seeds turning with the cell.
The policies include a random one *without* any barrier filter: the commitments certify
every motion, closed loop as much as open loop, so no policy can drive two robots into
each other (the reachable-set shield certifies open loop only and needs the filter for
the rest: the control below collides on the same cells). Besides pymunk's contact
counts, the true poses are checked after every step (the least gap between discs).

The unsafe variants of the commitments (no standing tails, every packet assumed
delivered, one period's packets unchecked against each other) collide here or leave the
motion the host predicts (a contact pushed the robot: "the host lost track"), so the test
can fail.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import safetime_env.wrappers.safety as safety
import safetime_env.wrappers.sent as sent
from safetime_env.agents import PatrolController, RandomPolicy
from safetime_env.commitments import Commitments
from safetime_env.experiments import make_env, run_episode
from safetime_env.wrappers import SafeTimeShield

SCENARIOS = {"corridor": (2, 4, 6), "testbed": (3, 4, 6), "arena": (8, 14, 20)}
DTS = (0.05, 0.1, 0.2, 0.3)
CHANNELS = (
    {"kind": "gilbert_elliott", "mean_loss": 0.5, "mean_burst": 10.0},
    {"kind": "compose", "models": [{"kind": "gilbert_elliott", "mean_loss": 0.3, "mean_burst": 25.0},
                                   {"kind": "host_outages", "mean_gap": 6.0, "mean_duration": 2.5}]},
    {"kind": "bernoulli", "p": 0.4},
)
HORIZONS = (2.0, 4.0, 8.0)


def _episode(scenario, dt, policy, seed, n, channel, horizon, seconds=10.0, on_step=None):
    env = make_env(scenario, fallback="safe_time+plan+sent", n_robots=n, dt=dt, channel=channel,
                   max_cycles=int(round(seconds / dt)), horizon=horizon)
    make = {"patrol": lambda: PatrolController(), "random": lambda: RandomPolicy(seed=seed + 1000)}[policy]
    return run_episode(env, make(), seed=seed, on_step=on_step)


def _least_gap(env) -> float:
    """The least distance between two discs now (m; tracking is exact here, so the host's
    poses are the true ones)."""
    host = env.unwrapped.host_view()
    xy, radii = host.poses[:, :2], np.asarray(host.radii)
    gap = np.hypot(*(xy[:, None] - xy[None]).transpose(2, 0, 1)) - (radii[:, None] + radii[None])
    np.fill_diagonal(gap, np.inf)
    return float(gap.min())


@pytest.mark.parametrize("scenario,dt", list(itertools.product(SCENARIOS, DTS)))
def test_sent_never_touches_anything_whatever_the_policy(scenario, dt):
    k = DTS.index(dt)
    for p, policy in enumerate(("random", "patrol")):
        seed = (k + p) % 3
        least: list[float] = [np.inf]
        m = _episode(scenario, dt, policy, seed, SCENARIOS[scenario][seed], CHANNELS[(k + p) % 3],
                     HORIZONS[(k + p) % 3], on_step=lambda env, gaps=least: gaps.append(_least_gap(env)))
        assert m.loss_rate > 0.1
        assert (m.collisions, m.wall_collisions, m.collisions_open_loop) == (0, 0, 0), (policy, seed, m)
        assert min(least) > 0.0, (policy, seed, min(least))
        if policy == "patrol":
            assert m.waypoints_per_robot_minute > 0.0, m


def test_the_reachable_set_shield_collides_there_without_the_filter():
    """The control: the reachable-set shield with plans and the same unfiltered random
    policy collides in closed loop (it certifies open loop only, E10)."""
    contacts = 0
    for seed in range(3):
        env = make_env("testbed", fallback="safe_time+plan", n_robots=6, channel=CHANNELS[0], max_cycles=50)
        m = run_episode(env, RandomPolicy(seed=seed + 1000), seed=seed)
        contacts += m.collisions + m.wall_collisions
    assert contacts > 0


class _NoTails(Commitments):
    @staticmethod
    def _tail_clear(a: np.ndarray, b: np.ndarray, clearance: np.ndarray, upto: np.ndarray) -> np.ndarray:
        return np.ones(a.shape[:2], dtype=bool)


class _AssumeDelivered(Commitments):
    def record(self, time, poses, plans, times, new):
        self._keep(~new[self.owner])
        super().record(time, poses, plans, times, new)

    def observe(self, time, poses):
        newest = np.full(self.n, -1)
        newest[self.owner] = np.arange(self.owner.size)
        return newest


def _failures(monkeypatch, variant: type[Commitments] | None, no_rounds: bool) -> int:
    """Episodes of a small grid that touch or lose track of a robot, under a variant."""
    if variant is not None:
        make = sent.make_commitments

        def make_variant(host, margin):
            record = make(host, margin)
            record.__class__ = variant
            return record

        monkeypatch.setattr(safety, "make_commitments", make_variant)
    if no_rounds:
        monkeypatch.setattr(sent, "_rounds", lambda near: np.zeros(near.shape[0], dtype=np.intp))
    failed = 0
    for seed, (scenario, n) in itertools.product(range(3), (("arena", 10), ("testbed", 4))):
        try:
            m = _episode(scenario, 0.2, "random", seed, n, CHANNELS[0], 4.0, seconds=20.0)
            failed += (m.collisions + m.wall_collisions) > 0
        except RuntimeError as err:  # a contact moved a robot off its predicted motion
            assert "lost track" in str(err)
            failed += 1
    return failed


@pytest.mark.parametrize("variant,no_rounds", [(None, False), (_NoTails, False), (_AssumeDelivered, False),
                                               (None, True)],
                         ids=["as built", "no standing tails", "every packet assumed delivered",
                              "one period unchecked"])
def test_the_unsafe_variants_fail_end_to_end(monkeypatch, variant, no_rounds):
    failed = _failures(monkeypatch, variant, no_rounds)
    if variant is None and not no_rounds:
        assert failed == 0
    else:
        assert failed > 0


def test_same_seed_same_trajectory_bit_for_bit():
    def run():
        env = make_env("testbed", fallback="safe_time+plan+sent", channel=CHANNELS[1], max_cycles=40)
        policy = RandomPolicy(seed=5)
        observations, _ = env.reset(seed=3)
        states = []
        while env.agents:
            observations, *_ = env.step(policy.act(observations, env.unwrapped.host_view()))
            states.append(env.unwrapped.state().copy())
        return np.array(states)

    assert np.array_equal(run(), run())


@pytest.mark.parametrize("kwargs, match", [
    ({"tracking_noise": 0.001}, "exact tracking"),
    ({"max_delay": 0.1, "channel": {"kind": "delay", "mean": 0.05, "jitter": 0.04}}, "without delay"),
    ({"a_max": 0.5}, "without inertia"),
])
def test_settings_it_cannot_certify_are_refused(kwargs, match):
    from safetime_env.patrol_v0 import parallel_env

    env = parallel_env(scenario="corridor", **kwargs)
    with pytest.raises(ValueError, match=match):
        SafeTimeShield(env, neighbours="sent")


def test_bad_neighbours_and_fallbacks_are_refused():
    from safetime_env.patrol_v0 import parallel_env

    with pytest.raises(ValueError, match="neighbours must be one of"):
        SafeTimeShield(parallel_env(scenario="corridor"), neighbours="all")
    with pytest.raises(ValueError, match="needs fallback='safe_time'"):
        SafeTimeShield(parallel_env(scenario="corridor"), fallback="stop", neighbours="sent")


def test_the_vector_env_says_it_has_no_commitments():
    from safetime_env import patrol_v0

    with pytest.raises(ValueError, match="reachable sets only"):
        patrol_v0.vector_env(2, scenario="corridor", fallback="safe_time", neighbours="sent")


def test_actions_out_of_range_are_slowed_along_the_curve_the_env_runs():
    """Found by a review: the slower options were built from the unclipped action, so for
    ``[10, 1.2]`` (clipped to ``[1, 1]``) the slowed packet turned on another curve, outside
    the box that decides which robots share a round, and robots 0 and 1 touched."""
    env = make_env("arena", fallback="safe_time+plan+sent", channel=None, n_robots=3, dt=0.3, horizon=0.3,
                   max_cycles=5)
    poses = np.array([[0.0, 0.0, 0.0], [0.2342, 0.0, np.pi], [0.075, 0.132, 0.0]])
    env.reset(seed=0, options={"poses": poses})
    actions = {"robot_0": np.float32([10.0, 1.2]), "robot_1": np.float32([1.0, 0.0]),
               "robot_2": np.float32([0.0, 0.0])}
    contacts = 0
    while env.agents:
        *_, infos = env.step(actions)
        contacts += sum(infos[a]["collisions"] + infos[a]["wall_collisions"] for a in infos)
        assert _least_gap(env) > 0.0
    assert contacts == 0


def test_two_robots_that_meet_head_on_do_not_wait_on_each_other_for_good():
    """Found by a review: in the arena two robots met head-on, each one's every option ran
    towards the other, and both stood for 42 s (208 steps) until the episode's end. The
    command's turn alone is the option that breaks it."""
    env = make_env("arena", fallback="safe_time+plan+sent", n_robots=8, max_cycles=200,
                   channel={"kind": "gilbert_elliott", "mean_loss": 0.5, "mean_burst": 10})
    m = run_episode(env, PatrolController(), seed=1)
    assert (m.collisions, m.wall_collisions) == (0, 0)
    assert m.longest_standstill < 15.0, m.longest_standstill


@pytest.mark.parametrize("poses, match", [
    ([[-0.47, 0.0, 0.0], [0.2, 0.0, np.pi]], "robot 0 overlaps wall"),
    ([[0.0, 0.0, 0.0], [0.09, 0.0, np.pi]], "robots 0 and 1 overlap"),
])
def test_a_start_that_overlaps_is_refused_at_reset(poses, match):
    """Found by a review: pymunk pushed such robots apart in the first step, and the next one
    said the host had lost track of them."""
    env = make_env("arena", fallback="safe_time+plan+sent", channel=None, n_robots=2, max_cycles=5)
    with pytest.raises(ValueError, match=match):
        env.reset(seed=0, options={"poses": np.array(poses)})
