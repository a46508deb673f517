"""The firmware under packet delay (E11, issue 14): arrival, reordering, late packets, the
closed-loop window, the deadline from the stamp, and v1 bit for bit at zero delay."""

from __future__ import annotations

import numpy as np
import pytest

from safetime_env import firmware as fw

A = [0.2, 0.5]
B = [0.1, -1.0]


def _run(steps: list[tuple[list, bool, float]], dt: float = 0.1, substeps: int = 4, max_delay: float = 0.3,
         state: fw.FirmwareState | None = None, k0: int = 0) -> tuple[fw.FirmwareState, np.ndarray, np.ndarray]:
    """One robot: each step ``([v, omega, safe], delivered, delay)``; returns the last state and
    the stacked sub-commands (steps * substeps, 2) and modes."""
    state = fw.initial_state(1) if state is None else state
    commands, modes = [], []
    for k, (packet, delivered, delay) in enumerate(steps):
        state, sub_c, sub_m = fw.step(state, [packet], np.array([delivered]), (k0 + k) * dt, dt, substeps,
                                      delay=[delay], max_delay=max_delay)
        commands.append(sub_c[:, 0])
        modes.append(sub_m[:, 0])
    return state, np.concatenate(commands), np.concatenate(modes)


@pytest.mark.parametrize("with_plans", [False, True])
@pytest.mark.parametrize("seed", range(4))
def test_zero_delay_is_v1_bit_for_bit(seed: int, with_plans: bool) -> None:
    rng = np.random.default_rng(seed)
    n, dt, substeps = 6, 0.1, 5
    old, new = fw.initial_state(n), fw.initial_state(n)
    for k in range(150):
        t = k * dt
        packets = np.c_[rng.uniform(-0.3, 0.3, (n, 2)), rng.choice([0.0, 0.05, 0.3, 1.0, np.inf], n)]
        delivered = rng.random(n) < 0.6
        plans = None
        if with_plans:
            plans = np.c_[rng.uniform(-0.3, 0.3, (n, 3, 2)), np.full((n, 3, 1), 0.0)]
            plans[:, :, 2] = [dt, 0.2, np.inf]
            plans[:, 0, :2] = packets[:, :2]
        old, c_old, m_old = fw.step(old, packets, delivered, t, dt, substeps, plans=plans)
        new, c_new, m_new = fw.step(new, packets, delivered, t, dt, substeps, plans=plans,
                                    delay=np.zeros(n), max_delay=0.0)
        assert np.array_equal(c_old, c_new) and np.array_equal(m_old, m_new), k
        assert np.array_equal(old.stamp, new.stamp) and np.array_equal(old.safe_time, new.safe_time)


def test_a_packet_takes_effect_at_the_first_sub_step_start_after_its_arrival() -> None:
    # h = 0.025 s; packet B stamped 0.1 arrives at 0.16: sub-step starts 0.1, 0.125, 0.15, 0.175
    _, c, m = _run([(A + [np.inf], True, 0.0), (B + [np.inf], True, 0.06)])
    assert np.array_equal(c[:4], [A] * 4)
    assert np.array_equal(c[4:7], [A] * 3) and np.array_equal(c[7], B)
    assert (m == fw.CLOSED_LOOP).all()


def test_a_packet_later_than_max_delay_is_lost() -> None:
    _, c, _ = _run([(A + [np.inf], True, 0.0), (B + [np.inf], True, 0.31), (A + [np.inf], False, 0.0),
                    (A + [np.inf], False, 0.0), (A + [np.inf], False, 0.0)], max_delay=0.3)
    assert np.array_equal(c, [A] * len(c))  # B never took effect


def test_a_packet_in_flight_across_periods_takes_effect_later() -> None:
    state, c, _ = _run([(A + [np.inf], True, 0.0), (B + [np.inf], True, 0.25)])
    assert state.in_flight is not None and state.in_flight.count.tolist() == [1]
    state, c2, _ = _run([(A + [np.inf], False, 0.0)] * 2, state=state, k0=2)
    # B (stamp 0.1) arrives at 0.35: A runs until then (periods at 0.2 and 0.3), B after
    assert (c == A).all()
    assert (c2[:6] == A).all() and (c2[6:] == B).all()
    assert state.in_flight is None


def test_reordering_the_newest_stamp_wins_and_the_older_packet_is_discarded() -> None:
    # packet at 0.1 (B) is slow (0.25 s), the one at 0.2 (A) fast (0.01 s): A takes effect at
    # 0.21, B arrives at 0.35 and is discarded (its stamp is older than A's)
    steps = [([0.0, 0.0, np.inf], True, 0.0), (B + [np.inf], True, 0.25), (A + [np.inf], True, 0.01),
             ([0.3, 0.0, np.inf], False, 0.0), ([0.3, 0.0, np.inf], False, 0.0)]
    state, c, _ = _run(steps)
    h = 0.025
    times = np.arange(len(c)) * h
    assert not (c == B).all(axis=1).any()  # B never runs
    assert (c[times >= 0.225 - 1e-12] == A).all()
    assert state.stamp[0] == pytest.approx(0.2)
    assert state.in_flight is None


def test_deadline_counts_from_the_stamp_and_the_closed_loop_window_is_dt_plus_max_delay() -> None:
    # A stamped 0 with safe time 0.5, delay 0.1; nothing after: the robot runs A from 0.1
    # until 0.5 (the stamp + safe time), closed-loop until dt + D = 0.4, then open-loop
    steps = [(A + [0.5], True, 0.1)] + [(B + [np.inf], False, 0.0)] * 7
    _, c, m = _run(steps, max_delay=0.3)
    h = 0.025
    ends = (np.arange(len(c)) + 1) * h
    starts = ends - h
    running = (starts >= 0.1 - 1e-12) & (ends <= 0.5 + 1e-12)
    assert np.array_equal((c == A).all(axis=1), running)
    assert (m[starts < 0.1 - 1e-12] == fw.STOPPED).all()  # nothing has arrived yet
    assert (m[(starts >= 0.1 - 1e-12) & (ends <= 0.4 + 1e-12)] == fw.CLOSED_LOOP).all()
    assert (m[(ends > 0.4 + 1e-12) & (ends <= 0.5 + 1e-12)] == fw.OPEN_LOOP).all()
    assert (m[ends > 0.5 + 1e-12] == fw.STOPPED).all()


def test_a_short_safe_time_still_runs_the_closed_loop_window() -> None:
    steps = [(A + [0.0], True, 0.05)] + [(B + [np.inf], False, 0.0)] * 5
    _, c, _ = _run(steps, max_delay=0.2)
    h = 0.025
    ends = (np.arange(len(c)) + 1) * h
    starts = ends - h
    assert np.array_equal((c == A).all(axis=1), (starts >= 0.05 - 1e-12) & (ends <= 0.3 + 1e-12))


def test_nothing_received_yet_is_stopped_until_the_first_arrival() -> None:
    _, c, m = _run([(A + [np.inf], True, 0.15), (A + [np.inf], True, 0.15)])
    assert (c[:6] == 0).all() and (m[:6] == fw.STOPPED).all()
    assert (c[6:] == A).all()


def test_plans_under_delay_run_by_time_since_the_stamp() -> None:
    dt, substeps = 0.1, 4
    plan = np.array([[[0.2, 0.0, 0.1], [0.0, 1.0, 0.1], [0.1, 0.0, np.inf]]])
    state = fw.initial_state(1)
    state, c0, _ = fw.step(state, [[0.2, 0.0, 1.0]], np.array([True]), 0.0, dt, substeps, plans=plan,
                           delay=[0.15], max_delay=0.2)
    state, c1, _ = fw.step(state, [[0.0, 0.0, 0.0]], np.array([False]), 0.1, dt, substeps, delay=[np.inf],
                           max_delay=0.2)
    c = np.concatenate((c0[:, 0], c1[:, 0]))
    # arrival 0.15 -> effect at 0.15 (a sub-step start); time since the stamp 0.15: arc 1
    assert (c[:6] == 0).all()
    assert np.array_equal(c[6:8], [[0.0, 1.0]] * 2)


def test_argument_errors_name_the_argument() -> None:
    state = fw.initial_state(2)
    packets = np.zeros((2, 3))
    ok = np.array([True, True])
    with pytest.raises(ValueError, match="max_delay=0.1 needs delay="):
        fw.step(state, packets, ok, 0.0, 0.1, 2, max_delay=0.1)
    with pytest.raises(ValueError, match="max_delay must be"):
        fw.step(state, packets, ok, 0.0, 0.1, 2, delay=[0, 0], max_delay=-1.0)
    with pytest.raises(ValueError, match="delay must have shape"):
        fw.step(state, packets, ok, 0.0, 0.1, 2, delay=[0.0], max_delay=0.1)
    with pytest.raises(ValueError, match="delay of a delivered packet"):
        fw.step(state, packets, ok, 0.0, 0.1, 2, delay=[0.0, -0.1], max_delay=0.1)
    with pytest.raises(ValueError, match="delay of a delivered packet"):
        fw.step(state, packets, ok, 0.0, 0.1, 2, delay=[np.nan, 0.0], max_delay=0.1)
    late, _, _ = fw.step(state, packets, ok, 0.0, 0.1, 2, delay=[0.15, 0.15], max_delay=0.2)
    with pytest.raises(ValueError, match="packets in flight"):
        fw.step(late, packets, ok, 0.1, 0.1, 2)


# ----------------------------------------------------------------------------- inertia (E12)
def test_inertia_moves_the_velocity_at_most_a_h_per_sub_step_and_stop_is_braking() -> None:
    dt, substeps, a, alpha = 0.1, 5, 0.5, 4.0
    h = dt / substeps
    state = fw.initial_state(1)
    runs = []
    for k in range(30):  # 1 s with the command, then lost packets with safe time 1 s
        packet = [[0.25, 1.5, 1.0]]
        state, c, m = fw.step(state, packet, np.array([k < 10]), k * dt, dt, substeps, accel=(a, alpha))
        runs.append(c[:, 0])
    run = np.concatenate(runs)
    steps = np.diff(np.vstack([[0.0, 0.0], run]), axis=0)
    assert (np.abs(steps[:, 0]) <= a * h + 1e-12).all() and (np.abs(steps[:, 1]) <= alpha * h + 1e-12).all()
    assert run[:, 0].max() == pytest.approx(0.25)  # it reaches its command
    # the deadline is 0.9 + 1.0 = 1.9 s: braking starts there and ends within v / a + h
    t_end = (np.arange(len(run)) + 1) * h
    braking = t_end > 1.9 + 1e-9
    assert (run[~braking & (t_end > 0.6)] == [0.25, 1.5]).all()
    stopped = t_end > 1.9 + 0.25 / a + h
    assert (run[stopped, 0] == 0).all() and (run[braking & ~stopped, 0] > 0).any()
    assert (run[braking, 0] * h).sum() <= 0.25 ** 2 / (2 * a) + 1e-12  # the braking distance bound


def test_no_inertia_is_bit_for_bit_and_bad_accel_is_refused() -> None:
    rng = np.random.default_rng(3)
    state = fw.initial_state(3)
    packets = np.c_[rng.uniform(-0.3, 0.3, (3, 2)), [0.5, 0.0, np.inf]]
    a = fw.step(state, packets, np.array([True, False, True]), 0.0, 0.1, 4)
    b = fw.step(state, packets, np.array([True, False, True]), 0.0, 0.1, 4, accel=None)
    assert np.array_equal(a[1], b[1]) and np.array_equal(a[2], b[2])
    big = fw.step(state, packets, np.array([True, False, True]), 0.0, 0.1, 4, accel=(1e9, 1e9))
    assert np.allclose(big[1], a[1], rtol=0, atol=1e-15)  # a huge bound is the instant model
    for accel in [(0.0, None), (-1.0, 1.0), (None, np.nan), (np.inf, None), (1.0,), "fast"]:
        with pytest.raises(ValueError, match="accel"):
            fw.step(state, packets, np.array([True, True, True]), 0.0, 0.1, 4, accel=accel)  # type: ignore[arg-type]


def test_strict_deadlines_stop_at_the_safe_time_even_in_closed_loop() -> None:
    # every packet arrives (delay 0.05 s) with safe time 0.06 s: the robot runs each one from
    # its arrival to its stamp + 0.06 s, then stands still until the next takes effect
    dt, substeps = 0.1, 10
    state = fw.initial_state(1)
    runs, modes = [], []
    for k in range(5):
        state, c, m = fw.step(state, [A + [0.06]], np.array([True]), k * dt, dt, substeps, delay=[0.05],
                              max_delay=0.05, closed_loop=False)
        runs.append(c[:, 0])
        modes.append(m[:, 0])
    run, mode = np.concatenate(runs), np.concatenate(modes)
    h = dt / substeps
    local = np.round((np.arange(len(run)) * h) % dt, 9)   # sub-step start within its period
    moving = (local >= 0.05 - 1e-9) & (local + h <= 0.06 + 1e-9)
    moving[:5] = False  # (nothing had arrived yet in the first period's first half)
    moving[5] = True
    assert np.array_equal((run == A).all(axis=1), moving)
    assert (mode[~moving] == fw.STOPPED).all() and (mode[moving] == fw.CLOSED_LOOP).all()
    # the same packets with the closed-loop window run without a pause once started
    state, runs = fw.initial_state(1), []
    for k in range(5):
        state, c, _ = fw.step(state, [A + [0.06]], np.array([True]), k * dt, dt, substeps, delay=[0.05],
                              max_delay=0.05)
        runs.append(c[:, 0])
    run = np.concatenate(runs)
    assert (run[5:] == A).all() and (run[:5] == 0).all()
