"""The host's delay tube (safetime_env.delay): every path a late packet can make stays within
``offset + growth * mu`` of the path sent, and a tube any narrower misses some of them."""

from __future__ import annotations

import numpy as np
import pytest

from safetime_env.delay import SentPackets, Tube, command_box, tube_levels
from safetime_env.planning import remaining_plan
from safetime_env.plans import poses_along, poses_along_each, single_arc

W = 2 * np.pi


def _scenes(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """n nominal plans of 1-4 arcs (some single commands), held boxes (with 0) and delays."""
    k = 4
    plans = np.zeros((n, k, 3))
    plans[..., 0] = rng.uniform(-0.3, 0.3, (n, k))
    plans[..., 1] = rng.uniform(-W, W, (n, k))
    plans[..., 2] = rng.choice([0.0, 0.02, 0.1, 0.3, 1.0], (n, k))
    plans[:, -1, 2] = np.inf
    single = rng.random(n) < 0.3
    plans[single, 1:, 2] = 0.0
    plans[single, 0, 2] = np.inf
    lo = rng.uniform(-0.3, 0.0, (n, 2)) * rng.choice([0.0, 1.0], (n, 2))
    hi = rng.uniform(0.0, 0.3, (n, 2)) * rng.choice([0.0, 1.0], (n, 2))
    held = np.stack((lo[:, 0], hi[:, 0], lo[:, 1] * W / 0.3, hi[:, 1] * W / 0.3), axis=1)
    max_delay = rng.choice([0.02, 0.05, 0.1, 0.15, 0.3], n)
    return plans, held, max_delay, rng.uniform(-np.pi, np.pi, n)


def _worst_ratio(seed: int, n: int = 400, shrink: float = 1.0) -> float:
    """max over paths of |X - N| / (shrink * tube width): <= 1 means every path is inside."""
    rng = np.random.default_rng(seed)
    plans, held, max_delay, heading = _scenes(rng, n)
    tube = Tube.of(plans, held, max_delay)
    z = np.c_[np.zeros((n, 2)), heading]
    mu = np.linspace(0.0, 2.0, 201)
    nominal = poses_along(z, plans, mu)                               # (T, n, 3)
    worst = 0.0
    for _ in range(6):
        d = max_delay * rng.choice([0.0, 0.5, 1.0, rng.random()])      # the switch, unknown to the host
        # before it: up to 3 arcs drawn from the held box, then the plan from plan time d
        pre = np.zeros((n, 3, 3))
        pre[..., 0] = rng.uniform(held[:, None, 0], held[:, None, 1], (n, 3))
        pre[..., 1] = rng.uniform(held[:, None, 2], held[:, None, 3], (n, 3))
        corner = rng.random((n, 3)) < 0.5  # the box's corners are the worst commands
        pre[..., 0] = np.where(corner, held[:, None, rng.integers(0, 2)], pre[..., 0])
        pre[..., 1] = np.where(corner, held[:, None, 2 + rng.integers(0, 2)], pre[..., 1])
        cuts = np.sort(rng.uniform(0, 1, (n, 2)), axis=1) * d[:, None]
        pre[:, 0, 2], pre[:, 1, 2], pre[:, 2, 2] = cuts[:, 0], cuts[:, 1] - cuts[:, 0], d - cuts[:, 1]
        switch = poses_along_each(z, pre, d[:, None])[:, 0]            # (n, 3) at each robot's own d
        rest = remaining_plan(plans, d)
        before = poses_along(z, pre, mu)                                # (T, n, 3), valid for mu < d
        after = poses_along_each(switch, rest, np.maximum(mu[None, :] - d[:, None], 0.0)).transpose(1, 0, 2)
        actual = np.where((mu[:, None] < d[None, :])[..., None], before, after)
        gap = np.hypot(*(actual[..., :2] - nominal[..., :2]).transpose(2, 0, 1))
        width = shrink * (tube.offset[None, :] + tube.growth[None, :] * mu[:, None])
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(gap > 1e-12, gap / width, 0.0)
        worst = max(worst, float(np.nanmax(ratio)))
    return worst


@pytest.mark.parametrize("seed", range(6))
def test_every_late_path_stays_in_the_tube(seed: int) -> None:
    assert _worst_ratio(seed) <= 1.0 + 1e-9


def test_a_narrower_tube_misses_some_paths() -> None:
    # the bound is tight: at 80 % of its width some drawn path leaves it
    assert max(_worst_ratio(seed, shrink=0.8) for seed in range(3)) > 1.0


def test_no_delay_no_tube_and_the_held_box_of_stopped_robots() -> None:
    plans = single_arc(np.array([[0.2, 1.0], [0.0, 0.0]]))
    tube = Tube.of(plans, np.zeros((2, 4)), 0.0)
    assert (tube.offset == 0).all() and (tube.growth == 0).all()
    # a robot that stood still before takes its command up late: offset D |v| (the lag), no growth
    # from heading if it does not turn; a turning command adds heading growth
    tube = Tube.of(single_arc(np.array([[0.2, 0.0], [0.2, 1.0]])), np.zeros((2, 4)), 0.1)
    assert tube.offset.tolist() == pytest.approx([0.02, 0.02 + 0.2 * 1.0 * 0.01 / 2])
    assert tube.growth[0] == 0.0 and tube.growth[1] == pytest.approx(2 * np.sin(0.05) * 0.2)


def test_sent_packets_remember_the_deadlines_and_the_braking() -> None:
    sent = SentPackets(2, dt=0.1, max_delay=0.1, horizon=1.0)
    sent.record(0.0, single_arc(np.array([[0.2, 1.0], [-0.1, 0.0]])), np.array([0.5, 0.05]))
    assert sent.box_at(0.03).tolist() == [[0.0, 0.2, 0.0, 1.0], [-0.1, 0.0, 0.0, 0.0]]
    box = sent.box_at(0.3)      # robot 0 runs until 0.5; robot 1 stopped at 0.05 (strict deadlines)
    assert box.tolist() == [[0.0, 0.2, 0.0, 1.0], [0.0, 0.0, 0.0, 0.0]]
    assert sent.box_at(0.6).tolist() == [[0.0] * 4] * 2
    # with inertia a robot still moves while it brakes: v / a_max + h (here 0.2 / 0.5 + 0.02)
    braking = SentPackets(1, dt=0.1, max_delay=0.0, horizon=1.0, accel=(0.5, None), h=0.02, limits=(0.3, W))
    braking.record(0.0, single_arc(np.array([[0.2, 1.0]])), np.array([0.5]))
    assert braking.box_at(0.9)[0].tolist() == [0.0, 0.2, 0.0, 1.0]
    assert braking.box_at(0.93)[0].tolist() == [0.0] * 4
    # the ring is deep enough for the longest deadline and braking from top speed
    assert braking.depth * 0.1 >= 1.0 + 0.3 / 0.5 + 0.02
    assert sent.depth * 0.1 >= 1.0 + 0.1


def test_command_box_and_levels() -> None:
    plans = np.array([[[0.2, 1.0, 0.1], [-0.1, -2.0, 0.0], [0.05, 0.5, np.inf]]])
    assert command_box(plans).tolist() == [[0.0, 0.2, 0.0, 1.0]]  # the zero-length arc never runs
    assert command_box(plans, 0.0, 0.05).tolist() == [[0.0, 0.2, 0.0, 1.0]]
    assert command_box(plans, 0.2).tolist() == [[0.0, 0.05, 0.0, 0.5]]
    assert tube_levels(0.25, 2.0).tolist() == [0.25, 0.5, 1.0, 2.0]
    assert tube_levels(0.3, 2.0).tolist() == [0.3, 0.6, 1.2, 2.0]
    assert tube_levels(3.0, 2.0).tolist() == [2.0]


def firmware_paths(seed: int, max_delay: float, accel: tuple | None, plans: bool) -> tuple:
    """N robots through the real firmware: m earlier packets (random commands, safe times,
    deliveries and delays), then packet k (the nominal, safe time L) and nothing after.
    Returns the gaps |X - N| at every sub-step end after t_k, the tube, mu, and the braking
    check's worst ratio."""
    from safetime_env import firmware as fw
    from safetime_env.unicycle import chord

    rng = np.random.default_rng(seed)
    n, dt, substeps, horizon, m = 300, 0.1, 5, 2.0, 12
    h = dt / substeps
    effect = fw.effective_delay(max_delay, h)  # (what the host certifies: the delay on the grid)
    sent = SentPackets(n, dt, effect, horizon, accel, h, (0.3, W))
    state = fw.initial_state(n)
    pose = np.c_[np.zeros((n, 2)), rng.uniform(-np.pi, np.pi, n)]
    lim = np.array([0.3, W])

    def advance(state, pose, packets, delivered, delay, t, plan=None):
        state, sub, _ = fw.step(state, packets, delivered, t, dt, substeps, plans=plan, delay=delay,
                                max_delay=max_delay, accel=accel, closed_loop=False)
        track = []
        for s in range(substeps):
            dx, dy, dth = chord(pose[:, 2], sub[s, :, 0], sub[s, :, 1], h)
            pose = pose + np.c_[dx, dy, dth]
            track.append(pose.copy())
        return state, pose, track, sub

    for j in range(m):
        cmd = rng.uniform(-1, 1, (n, 2)) * lim * rng.choice([0.0, 1.0], (n, 1), p=[0.2, 0.8])
        safe = rng.choice([0.0, 0.3, 1.0, horizon], n)
        delay = rng.uniform(0, 1.3 * max_delay, n) if max_delay > 0 else np.zeros(n)
        delivered = rng.random(n) < 0.6
        state, pose, _, _ = advance(state, pose, np.c_[cmd, safe], delivered, delay, j * dt)
        sent.record(j * dt, single_arc(cmd), safe)
    t_k = m * dt
    start = pose.copy()
    cmd = rng.uniform(-1, 1, (n, 2)) * lim
    plan = None
    nominal_plan = single_arc(cmd)
    if plans:
        plan = np.zeros((n, 3, 3))
        plan[:, :, :2] = rng.uniform(-1, 1, (n, 3, 2)) * lim
        plan[:, 0, :2] = cmd
        plan[:, :, 2] = [dt, rng.choice([0.2, 0.6]), np.inf]
        nominal_plan = plan
    tube = Tube.of(nominal_plan, sent.box_at(t_k), effect, *(accel or (None, None)), h)
    delay = rng.choice([0.0, 0.5, 1.0], n) * max_delay
    track, subs = [], []
    state, pose, tr, sub = advance(state, pose, np.c_[cmd, np.full(n, horizon)], np.ones(n, bool), delay, t_k, plan)
    track += tr
    subs.append(sub)
    steps = int(round((horizon + 3.0) / dt))
    for q in range(1, steps):
        state, pose, tr, sub = advance(state, pose, np.zeros((n, 3)), np.zeros(n, bool), np.full(n, np.inf),
                                       t_k + q * dt)
        track += tr
        subs.append(sub)
    track = np.array(track)                                   # (T, n, 3) at sub-step ends
    mu = (np.arange(len(track)) + 1) * h
    run = mu <= horizon + 1e-9
    nominal = poses_along(start, nominal_plan, mu[run])
    gap = np.hypot(*(track[run, :, :2] - nominal[..., :2]).transpose(2, 0, 1))
    # braking from the deadline t_k + L: within brake_distance of where it began, stopped by brake_time
    at_deadline = track[run][-1]
    after = ~run
    reach = np.hypot(*(track[after, :, :2] - at_deadline[None, :, :2]).transpose(2, 0, 1)).max(axis=0)
    velocity = np.concatenate(subs)[:, :, 0]
    moving_after = (np.abs(velocity) > 0) & (mu[:, None] > horizon + tube.brake_time[None, :] + 1e-9)
    # the braking from the deadline: where it runs, in time since the deadline, and the pose
    # the host certifies it from (the nominal's at L, the tube's width there)
    braking = (track[after], mu[after] - horizon, poses_along(start, nominal_plan, np.array(horizon)),
               tube.offset + tube.growth * horizon)
    return gap, tube, mu[run], reach, moving_after, braking


@pytest.mark.parametrize("max_delay,accel,plans", [
    (0.05, None, False), (0.15, None, True), (0.0, (0.3, None), False), (0.0, (1.0, 10.0), True),
    (0.1, (0.5, 5.0), False), (0.15, (0.3, 3.0), True)])
def test_the_firmware_s_paths_stay_in_the_tube_and_brake_within_its_bounds(max_delay, accel, plans) -> None:
    gap, tube, mu, reach, moving_after, _ = firmware_paths(7, max_delay, accel, plans)
    width = tube.offset[None, :] + tube.growth[None, :] * mu[:, None]
    assert (gap <= width + 1e-9).all(), float((gap - width).max())
    if accel is not None and accel[0] is not None:
        assert (reach <= tube.brake_distance + 1e-9).all()
        assert not moving_after.any()
        # the tube is not loose by much: some path uses a good part of it (measured 0.41-0.96)
        assert (gap / np.maximum(width, 1e-12)).max() > 0.3


def test_a_tube_without_the_inertia_terms_misses_the_lagging_paths() -> None:
    gap, tube, mu, _, _, _ = firmware_paths(7, 0.0, (0.3, 3.0), False)
    assert (gap > 1e-6).any()  # without the lag terms the tube of zero delay is empty
