"""Tests of safetime_env.unicycle: the exact arc (Eq 41/52), its chord form, the chord
velocity that drives the physics (E9 in docs/errata.md) and the unit maps of Appendix A (E6)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from safetime_env.unicycle import (
    arc_pose,
    arc_positions,
    chord,
    chord_velocity,
    denormalize_length,
    denormalize_time,
    normalize_length,
    normalize_time,
    sinc,
)


def _random_case(rng, n, w_scale=2 * np.pi):
    pose = np.column_stack((rng.uniform(-2, 2, n), rng.uniform(-2, 2, n), rng.uniform(-7, 7, n)))
    cmd = np.column_stack((rng.uniform(-0.5, 0.5, n), rng.uniform(-w_scale, w_scale, n)))
    mu = rng.uniform(0.0, 3.0, n)
    return pose, cmd, mu


def _eq41(pose, cmd, mu):
    """Eq 41 exactly as printed for omega != 0."""
    x, y, phi = pose.T
    v, w = cmd.T
    return np.column_stack((x + v / w * (np.sin(w * mu + phi) - np.sin(phi)),
                            y + v / w * (np.cos(phi) - np.cos(w * mu + phi))))


def _rk4(pose, cmd, mu, steps=2000):
    """Classical RK4 on Eq 3 with constant (v, omega), vectorized over the cases."""
    state = pose.copy()
    h = (mu / steps)[:, None]
    v, w = cmd[:, 0:1], cmd[:, 1:2]

    def f(s):
        return np.concatenate((v * np.cos(s[:, 2:3]), v * np.sin(s[:, 2:3]), w + 0 * s[:, 2:3]), axis=1)

    for _ in range(steps):
        k1 = f(state)
        k2 = f(state + 0.5 * h * k1)
        k3 = f(state + 0.5 * h * k2)
        k4 = f(state + h * k3)
        state = state + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return state


def test_arc_pose_matches_eq41_for_nonzero_omega():
    rng = np.random.default_rng(1)
    pose, cmd, mu = _random_case(rng, 2000)
    cmd[:, 1] = np.where(np.abs(cmd[:, 1]) < 1e-2, 1e-2, cmd[:, 1])  # keep Eq 41 well conditioned
    got = arc_pose(pose, cmd, mu)
    np.testing.assert_allclose(got[:, :2], _eq41(pose, cmd, mu), rtol=0, atol=1e-13)
    np.testing.assert_allclose(got[:, 2], pose[:, 2] + cmd[:, 1] * mu, rtol=0, atol=1e-13)


def test_arc_pose_is_the_straight_line_exactly_for_zero_omega():
    """Eq 41's omega = 0 branch is printed as z + v (cos phi, sin phi); the factor mu is
    missing there (thesis typo). The straight line is z + v mu (cos phi, sin phi)."""
    rng = np.random.default_rng(2)
    pose, cmd, mu = _random_case(rng, 500)
    cmd[:, 1] = 0.0
    got = arc_pose(pose, cmd, mu)
    phi = pose[:, 2]
    expected = np.column_stack((pose[:, 0] + cmd[:, 0] * mu * np.cos(phi),
                                pose[:, 1] + cmd[:, 0] * mu * np.sin(phi), phi))
    np.testing.assert_array_equal(got, expected)  # bit-for-bit: sinc(0) == 1 exactly


@pytest.mark.parametrize("omega", [1e-9, -1e-9, 3e-10, -7e-9, 1e-12])
def test_arc_pose_precise_and_continuous_for_tiny_omega(omega):
    """For omega -> 0 the chord form keeps full relative precision (< 1e-12), where Eq 41
    as printed cancels catastrophically. The reference is the Taylor series in omega,
    int_0^mu (cos, sin)(phi + omega s) ds = sum_k omega^k mu^(k+1)/(k+1)! (cos, sin)(phi + k pi/2),
    summed exactly (math.fsum); terms k >= 4 are below 1e-40 here."""
    rng = np.random.default_rng(3)
    for _ in range(50):
        x, y, phi = rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-7, 7)
        v, mu = rng.uniform(-1, 1), rng.uniform(0.01, 3.0)
        terms_x = [v * omega**k * mu ** (k + 1) / math.factorial(k + 1) * math.cos(phi + k * math.pi / 2)
                   for k in range(4)]
        terms_y = [v * omega**k * mu ** (k + 1) / math.factorial(k + 1) * math.sin(phi + k * math.pi / 2)
                   for k in range(4)]
        ref = np.array([math.fsum(terms_x), math.fsum(terms_y)])
        got = arc_pose([x, y, phi], [v, omega], mu)
        disp = got[:2] - np.array([x, y])
        # relative to the displacement |v| mu (the cancellation x + dx - x costs at most an ulp of x)
        err = np.max(np.abs(chord(phi, v, omega, mu)[:2] - ref)) / (abs(v) * mu)
        assert err < 1e-12, err
        assert np.max(np.abs(disp - ref)) < 1e-12 * (abs(v) * mu) + 4e-16 * (abs(x) + abs(y))
        # continuity through omega = 0: the first-order term is v mu^2 / 2 (-sin phi, cos phi)
        straight = np.asarray(chord(phi, v, 0.0, mu)[:2])
        slope = v * mu**2 / 2 * np.array([-math.sin(phi), math.cos(phi)])
        lin = np.asarray(chord(phi, v, omega, mu)[:2]) - straight - omega * slope
        assert np.max(np.abs(lin)) <= abs(v) * (omega * mu) ** 2 * mu / 6 * 1.01 + 1e-15 * abs(v) * mu


def test_arc_pose_matches_rk4_of_eq3_including_reverse_and_right_turns():
    rng = np.random.default_rng(4)
    pose, cmd, mu = _random_case(rng, 400)
    cmd[:50, 1] = 0.0  # straight lines
    cmd[50:100, 0] = -np.abs(cmd[50:100, 0])  # reverse
    cmd[100:150, 1] = -np.abs(cmd[100:150, 1])  # right turns
    got = arc_pose(pose, cmd, mu)
    ref = _rk4(pose, cmd, mu)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-10)


def test_negative_commands_reflect_the_arc():
    """From the origin heading +x: (-v, omega) is the point reflection of (v, omega),
    (v, -omega) the mirror in the x axis, and running the arc for -mu undoes it."""
    rng = np.random.default_rng(5)
    v, w, mu = rng.uniform(0.01, 1, 200), rng.uniform(-3, 3, 200), rng.uniform(0, 3, 200)
    z = np.zeros((200, 3))
    p = arc_pose(z, np.column_stack((v, w)), mu)
    rev = arc_pose(z, np.column_stack((-v, w)), mu)
    mir = arc_pose(z, np.column_stack((v, -w)), mu)
    np.testing.assert_allclose(rev[:, :2], -p[:, :2], atol=1e-15)
    np.testing.assert_allclose(mir[:, :2], p[:, :2] * [1, -1], atol=1e-15)
    np.testing.assert_allclose(mir[:, 2], -p[:, 2], atol=1e-15)
    back = arc_pose(p, np.column_stack((v, w)), -mu)
    np.testing.assert_allclose(back, z, atol=1e-14)


def test_arc_positions_shape_and_agreement_with_arc_pose():
    rng = np.random.default_rng(6)
    pose, cmd, _ = _random_case(rng, 7)
    mu = np.linspace(0, 2.5, 11)
    pos = arc_positions(pose, cmd, mu)
    assert pos.shape == (7, 11, 2)
    ref = arc_pose(pose[:, None, :], cmd[:, None, :], mu[None, :])[..., :2]
    np.testing.assert_array_equal(pos, ref)
    np.testing.assert_array_equal(pos[:, 0], pose[:, :2])  # mu = 0 is the start
    with pytest.raises(ValueError, match="mu"):
        arc_positions(pose, cmd, mu[:, None])
    with pytest.raises(ValueError, match="pose"):
        arc_positions(pose[:, :2], cmd, mu)
    with pytest.raises(ValueError, match="command"):
        arc_pose(pose, cmd[:, :1], 1.0)


def test_chord_velocity_lands_on_the_arc_every_substep():
    """E9 in docs/errata.md: integrating the chord velocity of each sub-step (and omega for the
    heading) from the exact pose lands on Z_f at every sub-step, for any signs."""
    rng = np.random.default_rng(7)
    pose, cmd, _ = _random_case(rng, 300)
    cmd[:30, 1] = 0.0
    h, substeps = 0.2 / 8, 8
    state = pose.copy()
    for k in range(1, substeps + 1):
        vx, vy = chord_velocity(state[:, 2], cmd[:, 0], cmd[:, 1], h)
        state = state + h * np.column_stack((vx, vy, cmd[:, 1]))
        np.testing.assert_allclose(state, arc_pose(pose, cmd, k * h), rtol=0, atol=1e-14)
    # dt = 0: the instantaneous velocity of Eq 3
    vx, vy = chord_velocity(pose[:, 2], cmd[:, 0], cmd[:, 1], 0.0)
    np.testing.assert_allclose(vx, cmd[:, 0] * np.cos(pose[:, 2]), atol=1e-16)
    np.testing.assert_allclose(vy, cmd[:, 0] * np.sin(pose[:, 2]), atol=1e-16)
    with pytest.raises(ValueError, match="dt"):
        chord_velocity(0.0, 1.0, 1.0, -0.1)


def test_sinc_is_unnormalized_and_accurate_near_zero():
    x = np.array([0.0, 1e-300, 1e-12, 1e-6, 0.5, np.pi, -2.0])
    ref = np.array([1.0, 1.0, 1.0, 1 - 1e-12 / 6, math.sin(0.5) / 0.5, 0.0, math.sin(2.0) / 2.0])
    np.testing.assert_allclose(sinc(x), ref, rtol=1e-15, atol=1e-16)


def test_normalize_round_trip_and_appendix_a_scaling():
    """Appendix A / E6: the real arc equals the normalized arc (v/v_max, omega/w_max, time
    w_max mu) scaled by v_max / w_max."""
    rng = np.random.default_rng(8)
    for v_max, w_max in [(0.254, 2 * np.pi), (0.3, 2 * np.pi), (1.7, 0.4), (1.0, 1.0)]:
        length = rng.uniform(-5, 5, 100)
        mu = rng.uniform(0, 5, 100)
        np.testing.assert_allclose(denormalize_length(normalize_length(length, v_max, w_max), v_max, w_max),
                                   length, rtol=1e-15)
        np.testing.assert_allclose(denormalize_time(normalize_time(mu, w_max), w_max), mu, rtol=1e-15)
        np.testing.assert_allclose(normalize_length(length, v_max, w_max), length * w_max / v_max, rtol=1e-15)
        cmd_n = rng.uniform(-1, 1, (100, 2))
        heading = rng.uniform(-4, 4, 100)
        real = arc_pose(np.column_stack((np.zeros((100, 2)), heading)), cmd_n * [v_max, w_max], mu)
        norm = arc_pose(np.column_stack((np.zeros((100, 2)), heading)), cmd_n, normalize_time(mu, w_max))
        np.testing.assert_allclose(real[:, :2], denormalize_length(norm[:, :2], v_max, w_max), atol=1e-14)
        np.testing.assert_allclose(real[:, 2], norm[:, 2], atol=1e-14)


@pytest.mark.parametrize("bad", [0.0, -1.0, np.inf, np.nan])
def test_limits_are_validated_by_name(bad):
    with pytest.raises(ValueError, match="v_max"):
        normalize_length(1.0, bad, 1.0)
    with pytest.raises(ValueError, match="w_max"):
        denormalize_length(1.0, 1.0, bad)
    with pytest.raises(ValueError, match="w_max"):
        normalize_time(1.0, bad)
    with pytest.raises(ValueError, match="w_max"):
        denormalize_time(1.0, bad)
