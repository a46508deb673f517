"""Tests of safetime_env.firmware: the robot-side rule "run the last received command until
stamp + safe_time, stopping at the sub-step at or before it" (thesis 4.3, E9 in docs/errata.md)."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from safetime_env import firmware as fw
from safetime_env.comms import Scripted
from safetime_env.firmware import CLOSED_LOOP, MODE_NAMES, OPEN_LOOP, STOPPED

INF = math.inf


def test_mode_constants():
    assert (CLOSED_LOOP, OPEN_LOOP, STOPPED) == (0, 1, 2)
    assert MODE_NAMES == ("closed_loop", "open_loop", "stopped")


# ----------------------------------------------------------------------------- scalar reference
def reference_step(cmd, safe, stamp, packet, delivered, t, dt, substeps):
    """One robot, plain floats, written straight from the rule (not from the module)."""
    h = dt / substeps
    subs, modes = [], []
    for s in range(substeps):
        end = t + (s + 1) * h
        if delivered:
            subs.append((packet[0], packet[1]))
            modes.append(CLOSED_LOOP)
        elif stamp != -INF and end <= stamp + safe + 1e-9 * (abs(t) + h):
            subs.append(tuple(cmd))
            modes.append(OPEN_LOOP)
        else:
            subs.append((0.0, 0.0))
            modes.append(STOPPED)
    if delivered:
        cmd, safe, stamp = (packet[0], packet[1]), packet[2], t
    return (cmd, safe, stamp), subs, modes


def one_robot(packet_list, delivered_list, dt, substeps, k0=0):
    """Drive a single robot through periods k0, k0+1, ...; returns per-period (subs, modes)."""
    state = fw.initial_state(1)
    out = []
    for j, (packet, delivered) in enumerate(zip(packet_list, delivered_list)):
        t = (k0 + j) * dt
        state, subs, modes = fw.step(state, np.array([packet], dtype=float),
                                     np.array([delivered]), t, dt, substeps)
        out.append((subs[:, 0], modes[:, 0]))
    return state, out


# ----------------------------------------------------------------------------- basic cases
def test_nothing_received_is_stopped():
    state = fw.initial_state(4)
    assert state.stamp.tolist() == [-INF] * 4 and not state.received.any()
    packets = np.array([[0.2, 0.5, INF]] * 4)
    new, subs, modes = fw.step(state, packets, np.zeros(4, dtype=bool), 0.0, 0.2, 5)
    assert np.all(modes == STOPPED) and np.all(subs == 0.0)
    assert np.all(fw.open_loop_remaining(new, 0.2) == 0.0)
    assert np.all(fw.open_loop_remaining(new, 0.2, h=0.04) == 0.0)


def test_delivered_robots_run_the_new_packet_closed_loop():
    rng = np.random.default_rng(0)
    n, substeps = 50, 6
    old = fw.FirmwareState(rng.normal(size=(n, 2)), rng.uniform(0, 2, n), np.full(n, 0.4))
    packets = np.column_stack([rng.normal(size=(n, 2)), rng.choice([0.0, 0.3, INF], n)])
    delivered = rng.random(n) < 0.5
    new, subs, modes = fw.step(old, packets, delivered, 0.6, 0.2, substeps)
    assert subs.shape == (substeps, n, 2) and modes.shape == (substeps, n)
    assert modes.dtype == np.int8
    assert np.all(modes[:, delivered] == CLOSED_LOOP)
    assert np.all(modes[:, ~delivered] != CLOSED_LOOP)
    assert np.array_equal(subs[:, delivered], np.broadcast_to(packets[delivered, :2],
                                                              (substeps, delivered.sum(), 2)))
    assert np.array_equal(new.command[delivered], packets[delivered, :2])
    assert np.array_equal(new.safe_time[delivered], packets[delivered, 2])
    assert np.all(new.stamp[delivered] == 0.6)
    # Robots that missed the packet keep their last received one.
    assert np.array_equal(new.command[~delivered], old.command[~delivered])
    assert np.array_equal(new.safe_time[~delivered], old.safe_time[~delivered])
    assert np.all(new.stamp[~delivered] == 0.4)


# ----------------------------------------------------------------------------- exact timing
SAFE_TIMES = ["0", "0.01", "0.2", "0.25", "0.3", "0.31", "0.37", "0.4", "0.45", "0.55",
              "0.6", "1.0", "inf"]


@pytest.mark.parametrize("k0", [3, 50_000])       # t_k = 0.6 s and 10 000 s
@pytest.mark.parametrize("substeps", [1, 4, 10])
@pytest.mark.parametrize("safe", SAFE_TIMES)
def test_fallback_stops_at_the_substep_at_or_before_the_deadline(safe, substeps, k0):
    dt = Fraction("0.2")
    h = dt / substeps
    command = (0.2, -0.7)
    lost_periods = 5
    packets = [(command[0], command[1], float(safe))] + [(9.0, 9.0, 9.0)] * lost_periods
    delivered = [True] + [False] * lost_periods
    _, out = one_robot(packets, delivered, float(dt), substeps, k0=k0)

    subs, modes = out[0]
    assert np.all(modes == CLOSED_LOOP)          # E9: the received period is closed loop
    assert np.all(subs == command)
    for j in range(1, lost_periods + 1):          # j-th lost period starts at t_k + j dt
        subs, modes = out[j]
        if safe == "inf":
            expected = substeps
        else:
            expected = (Fraction(safe) - j * dt) / h  # exact decimal arithmetic
            expected = min(max(math.floor(expected), 0), substeps)
        moving = modes == OPEN_LOOP
        assert moving.sum() == expected, (j, modes)
        assert np.all(moving[:expected])          # a prefix: it moves, then stops for good
        assert np.all(modes[expected:] == STOPPED)
        assert np.all(subs[:expected] == command)
        assert np.all(subs[expected:] == 0.0)


def test_stop_and_hold_fallbacks():
    # safe_time 0 ("stop"): the first missed packet stops the robot at once.
    _, out = one_robot([(0.2, 0.1, 0.0), (1, 1, 1), (1, 1, 1)], [True, False, False], 0.2, 8)
    assert np.all(out[1][1] == STOPPED) and np.all(out[2][1] == STOPPED)
    # safe_time inf ("hold"): keeps going with the old command until the link returns.
    packets = [(0.2, 0.1, INF)] + [(5, 5, 0.0)] * 40 + [(0.1, -0.3, INF)]
    delivered = [True] + [False] * 40 + [True]
    state, out = one_robot(packets, delivered, 0.2, 8)
    for subs, modes in out[1:41]:
        assert np.all(modes == OPEN_LOOP) and np.all(subs == (0.2, 0.1))
    assert np.all(out[41][1] == CLOSED_LOOP) and np.all(out[41][0] == (0.1, -0.3))
    assert fw.open_loop_remaining(state, 42 * 0.2)[0] == INF


def test_modes_over_a_scripted_loss_burst():
    # One robot, dt 0.2 s, 4 sub-steps (h 0.05 s), safe time 0.5 s; packets of
    # t = 0.4 ... 1.0 lost (periods k = 2..5), link back at k = 6.
    dt, substeps = 0.2, 4
    channel = Scripted([(0, 0.4, 1.1)])
    rng = np.random.default_rng(0)
    cstate = channel.reset(1, rng)
    state = fw.initial_state(1)
    got = []
    for k in range(8):
        t = k * dt
        cstate, delivered = channel.sample(cstate, k, t, dt, rng)
        packet = np.array([[0.1 * (k + 1), 0.0, 0.5]])
        state, subs, modes = fw.step(state, packet, delivered, t, dt, substeps)
        got.append(modes[:, 0].tolist())
        assert fw.mode_at_end(modes)[0] == modes[-1, 0]
    C, O, S = CLOSED_LOOP, OPEN_LOOP, STOPPED
    # last received packet: k = 1, stamp 0.2 -> deadline 0.7 s
    assert got == [
        [C, C, C, C],      # k=0
        [C, C, C, C],      # k=1
        [O, O, O, O],      # k=2 [0.4, 0.6): ends 0.45..0.6 <= 0.7
        [O, O, S, S],      # k=3 [0.6, 0.8): ends 0.65, 0.70 <= 0.7 < 0.75
        [S, S, S, S],      # k=4
        [S, S, S, S],      # k=5
        [C, C, C, C],      # k=6 link back
        [C, C, C, C],
    ]


def test_link_returning_mid_outage_resumes_closed_loop():
    # Returns while still open-loop (safe time 1 s) and after having stopped (safe 0.1 s).
    for safe, lost in ((1.0, 2), (0.1, 4)):
        packets = [(0.2, 0.3, safe)] + [(0.0, 0.0, 0.0)] * lost + [(-0.1, 0.5, safe)]
        delivered = [True] + [False] * lost + [True]
        state, out = one_robot(packets, delivered, 0.2, 5)
        subs, modes = out[-1]
        assert np.all(modes == CLOSED_LOOP) and np.all(subs == (-0.1, 0.5))
        assert state.stamp[0] == pytest.approx((lost + 1) * 0.2)
        assert state.command[0].tolist() == [-0.1, 0.5]


# ----------------------------------------------------------------------------- vectorization
@pytest.mark.parametrize("substeps", [1, 4, 7])
def test_vectorized_matches_scalar_reference(substeps):
    rng = np.random.default_rng(substeps)
    n, periods, dt = 120, 60, 0.2
    link = rng.uniform(0.0, 1.0, n)                 # per-robot delivery probability
    link[:10] = 0.0                                 # never connected: always stopped
    link[10:20] = 1.0                               # perfect links
    state = fw.initial_state(n)
    ref = [((0.0, 0.0), 0.0, -INF)] * n
    for k in range(periods):
        t = k * dt
        kind = rng.integers(0, 4, n)
        safe = np.select([kind == 0, kind == 1, kind == 2],
                         [0.0, INF, dt * rng.integers(1, 6, n)], rng.uniform(0.0, 1.5, n))
        packets = np.column_stack([rng.uniform(-0.3, 0.3, n), rng.uniform(-6, 6, n), safe])
        delivered = rng.random(n) < link
        state, subs, modes = fw.step(state, packets, delivered, t, dt, substeps)
        for i in range(n):
            (cmd, s_i, stamp), r_subs, r_modes = reference_step(
                *ref[i], tuple(packets[i]), bool(delivered[i]), t, dt, substeps)
            ref[i] = (cmd, s_i, stamp)
            assert modes[:, i].tolist() == r_modes, (k, i)
            assert np.array_equal(subs[:, i], np.array(r_subs)), (k, i)
        assert np.array_equal(state.command, np.array([r[0] for r in ref]))
        assert np.array_equal(state.safe_time, np.array([r[1] for r in ref]))
        assert np.array_equal(state.stamp, np.array([r[2] for r in ref]))
    assert np.all(modes[:, :10] == STOPPED)


@settings(max_examples=150, deadline=None)
@given(k0=st.integers(0, 100_000), safe=st.floats(0.0, 5.0), j=st.integers(1, 30),
       substeps=st.integers(1, 20), dt=st.sampled_from([0.05, 0.1, 0.2, 0.25, 1 / 3]))
def test_never_moves_after_the_deadline_nor_stops_a_substep_early(k0, safe, j, substeps, dt):
    stamp = k0 * dt
    state = fw.FirmwareState(np.array([[0.2, 1.0]]), np.array([safe]), np.array([stamp]))
    t = (k0 + j) * dt
    _, _, modes = fw.step(state, np.zeros((1, 3)), np.array([False]), t, dt, substeps)
    h = dt / substeps
    ends = t + (np.arange(substeps) + 1) * h
    slack = 1e-9 * (abs(t) + h)
    deadline = stamp + safe
    moving = modes[:, 0] == OPEN_LOOP
    assert np.all(ends[moving] <= deadline + slack)          # never after
    assert np.all(ends[~moving] > deadline - slack)          # and not a sub-step early
    remaining = fw.open_loop_remaining(state, t, h=h)[0]
    # open_loop_remaining (rounded to sub-steps) is what step runs, cut at the period end.
    assert min(remaining, substeps * h) == pytest.approx(moving.sum() * h)


def test_open_loop_remaining():
    state = fw.FirmwareState(np.zeros((5, 2)), np.array([0.5, INF, 0.0, 0.33, 0.1]),
                             np.array([1.0, 1.0, 1.0, 1.0, -INF]))
    rem = fw.open_loop_remaining(state, 1.2)
    assert rem == pytest.approx([0.3, INF, 0.0, 0.13, 0.0])
    rem_h = fw.open_loop_remaining(state, 1.2, h=0.05)
    assert rem_h == pytest.approx([0.3, INF, 0.0, 0.10, 0.0])
    assert np.all(fw.open_loop_remaining(state, 5.0)[[0, 2, 3, 4]] == 0.0)


# ----------------------------------------------------------------------------- purity, errors
def test_step_is_pure():
    state = fw.FirmwareState(np.ones((3, 2)), np.full(3, 0.5), np.zeros(3))
    packets = np.array([[0.1, 0.2, 0.3]] * 3)
    before = (state.command.copy(), state.safe_time.copy(), state.stamp.copy(), packets.copy())
    new, subs, modes = fw.step(state, packets, np.array([True, False, True]), 0.2, 0.2, 4)
    for a, b in zip(before, (state.command, state.safe_time, state.stamp, packets)):
        assert np.array_equal(a, b)
    with pytest.raises(ValueError):
        new.command[0, 0] = 5.0                     # read-only arrays
    packets[0, 0] = 7.0
    assert new.command[0, 0] == 0.1                 # the state copied its inputs


@pytest.mark.parametrize("kwargs, name", [
    (dict(packets=np.zeros((3, 2))), "packets"),
    (dict(packets=np.zeros((4, 3))), "packets"),
    (dict(packets=np.array([[np.nan, 0, 0]] * 3)), "packets"),
    (dict(packets=np.array([[0, 0, np.nan]] * 3)), "safe_time"),
    (dict(packets=np.array([[0, 0, -0.1]] * 3)), "safe_time"),
    (dict(delivered=np.ones(3)), "delivered"),
    (dict(delivered=np.ones(2, dtype=bool)), "delivered"),
    (dict(t=float("nan")), "t must"),
    (dict(t=0.0), "t="),                             # state holds a packet stamped at 0.4
    (dict(dt=0.0), "dt"),
    (dict(dt=float("inf")), "dt"),
    (dict(substeps=0), "substeps"),
    (dict(substeps=2.0), "substeps"),
    (dict(state="x"), "state"),
])
def test_step_validation(kwargs, name):
    args = dict(state=fw.FirmwareState(np.zeros((3, 2)), np.zeros(3), np.full(3, 0.4)),
                packets=np.zeros((3, 3)), delivered=np.ones(3, dtype=bool), t=0.6, dt=0.2,
                substeps=4)
    args.update(kwargs)
    with pytest.raises(ValueError, match=name):
        fw.step(**args)


@pytest.mark.parametrize("fields, name", [
    ((np.zeros((3, 3)), np.zeros(3), np.zeros(3)), "command"),
    ((np.full((3, 2), np.inf), np.zeros(3), np.zeros(3)), "command"),
    ((np.zeros((3, 2)), np.zeros(2), np.zeros(3)), "safe_time"),
    ((np.zeros((3, 2)), np.array([0, np.nan, 0]), np.zeros(3)), "safe_time"),
    ((np.zeros((3, 2)), np.array([0, -1.0, 0]), np.zeros(3)), "safe_time"),
    ((np.zeros((3, 2)), np.zeros(3), np.array([0, np.inf, 0])), "stamp"),
    ((np.zeros((3, 2)), np.zeros(3), np.zeros(4)), "stamp"),
])
def test_state_validation(fields, name):
    with pytest.raises(ValueError, match=name):
        fw.FirmwareState(*fields)


def test_helper_validation():
    state = fw.initial_state(2)
    with pytest.raises(ValueError, match="n must"):
        fw.initial_state(-1)
    with pytest.raises(ValueError, match="h must"):
        fw.open_loop_remaining(state, 0.0, h=0.0)
    with pytest.raises(ValueError, match="t must"):
        fw.open_loop_remaining(state, float("inf"))
    with pytest.raises(ValueError, match="sub_modes"):
        fw.mode_at_end(np.zeros(3))


# ----------------------------------------------------------------------------- plans (issue 15)
def _random_periods(rng, n, periods):
    packets = [np.column_stack((rng.uniform(-0.2, 0.2, n), rng.uniform(-2, 2, n), rng.choice([0.0, 0.25, 0.7, INF], n)))
               for _ in range(periods)]
    delivered = [rng.random(n) < 0.5 for _ in range(periods)]
    return packets, delivered


@pytest.mark.parametrize("seed", range(3))
def test_single_arc_plans_run_exactly_as_commands(seed):
    """A plan [[v, omega, inf]] is the packet's command: the same sub-commands and modes."""
    rng = np.random.default_rng(seed)
    n, dt, substeps = 7, 0.1, 4
    packets, delivered = _random_periods(rng, n, 12)
    a, b = fw.initial_state(n), fw.initial_state(n)
    for k, (p, d) in enumerate(zip(packets, delivered)):
        plans = np.concatenate((p[:, None, :2], np.full((n, 1, 1), INF)), axis=2)
        a, sub_a, mode_a = fw.step(a, p, d, k * dt, dt, substeps)
        b, sub_b, mode_b = fw.step(b, p, d, k * dt, dt, substeps, plans=plans)
        assert np.array_equal(sub_a, sub_b) and np.array_equal(mode_a, mode_b)
        assert np.array_equal(a.command, b.command) and b.plan is not None


def test_a_plan_runs_arc_by_arc_from_its_stamp_then_stands_still():
    """Arcs switch at their boundaries (on the sub-step grid), the robot stands still after
    the plan's end although its safe time has not passed, and stops at the deadline."""
    dt, substeps = 0.1, 5  # h = 0.02
    plan = np.array([[[0.1, 0.0, 0.1], [0.2, 1.0, 0.06], [0.0, -1.0, 0.14], [0.3, 0.0, 0.1]]])  # 0.4 s
    state = fw.initial_state(1)
    state, subs, modes = fw.step(state, np.array([[0.1, 0.0, 10.0]]), np.array([True]), 0.0, dt, substeps,
                                 plans=plan)
    got = [subs[:, 0]]
    for k in range(1, 6):  # lost from here on
        state, subs, modes = fw.step(state, np.array([[0.0, 0.0, 0.0]]), np.array([False]), k * dt, dt, substeps)
        got.append(subs[:, 0])
        # safe time 10 s: open-loop while the plan (0.4 s) runs, then stopped
        ends = k * dt + np.arange(substeps) * 0.02
        assert modes[:, 0].tolist() == [OPEN_LOOP if e < 0.4 - 1e-9 else STOPPED for e in ends]
    got = np.concatenate(got)  # (30, 2), one row per sub-step of 0.02 s
    ends = np.cumsum(plan[0, :, 2])
    for s, row in enumerate(got):
        tau = s * 0.02
        arc = int(np.count_nonzero(ends <= tau + 1e-9))
        want = plan[0, arc, :2] if arc < 4 else [0.0, 0.0]
        assert row.tolist() == list(want), (s, row, want)


def test_a_plan_stops_at_its_safe_time():
    dt, substeps = 0.1, 2
    plan = np.array([[[0.2, 0.0, INF]], [[0.2, 0.0, 0.1]]]).reshape(2, 1, 3)
    state, _, _ = fw.step(fw.initial_state(2), np.array([[0.2, 0.0, 0.25], [0.2, 0.0, 0.25]]),
                          np.array([True, True]), 0.0, dt, substeps, plans=plan)
    state, subs, modes = fw.step(state, np.zeros((2, 3)), np.array([False, False]), dt, dt, substeps)
    assert subs[:, 0, 0].tolist() == [0.2, 0.2] and subs[:, 1, 0].tolist() == [0.0, 0.0]
    state, subs, modes = fw.step(state, np.zeros((2, 3)), np.array([False, False]), 2 * dt, dt, substeps)
    assert modes[:, 0].tolist() == [OPEN_LOOP, STOPPED]  # the deadline 0.25 s: after the first sub-step
    assert subs[0, 0, 0] == 0.2 and subs[1, 0, 0] == 0.0


def test_plans_are_checked():
    state = fw.initial_state(2)
    packets = np.array([[0.1, 0.0, 1.0], [0.1, 0.0, 1.0]])
    with pytest.raises(ValueError, match="first arc"):
        fw.step(state, packets, np.array([True, True]), 0.0, 0.1, 2, plans=np.array([[[0.2, 0.0, 1.0]]] * 2))
    with pytest.raises(ValueError, match="plans"):
        fw.step(state, packets, np.array([True, True]), 0.0, 0.1, 2, plans=np.zeros((2, 3)))
    with pytest.raises(ValueError, match="plans"):
        fw.step(state, packets, np.array([True, True]), 0.0, 0.1, 2,
                plans=np.array([[[0.1, 0.0, -1.0]]] * 2))
