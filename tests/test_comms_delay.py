"""Tests of the delay channel of safetime_env.comms (``Delay``, ``has_delay``, ``sample_delays``):
the delay distribution against its formulas (fixed seeds, 5-sigma tolerances as in test_comms),
reordering, how Compose combines delays and losses, and that delay-free channels draw exactly
what ``sample`` draws."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from safetime_env import comms
from safetime_env.comms import (
    Bernoulli,
    Compose,
    Delay,
    GilbertElliott,
    HostOutages,
    Perfect,
    RandomOutages,
    Scripted,
    make_channel,
)

Z = 5.0


def run_delays(model, n, k_periods, dt=0.1, seed=0, rng=None):
    """(K, N) delivered and (K, N) delay for periods k = 0..K-1 at t = k dt."""
    rng = np.random.default_rng(seed) if rng is None else rng
    state = model.reset(n, rng)
    delivered = np.empty((k_periods, n), dtype=bool)
    delay = np.empty((k_periods, n))
    for k in range(k_periods):
        state, d, dl = model.sample_delays(state, k, k * dt, dt, rng)
        assert d.shape == (n,) and d.dtype == bool and dl.shape == (n,) and dl.dtype == float
        delivered[k], delay[k] = d, dl
    return delivered, delay


# ----------------------------------------------------------------------------- Delay alone
@pytest.mark.parametrize("mean, jitter", [(0.05, 0.0), (0.2, 0.05), (0.1, 0.1), (0.03, 0.12), (0.0, 0.08)])
def test_delay_range_and_mean(mean, jitter):
    model = Delay(mean, jitter)
    n, k = 200, 200
    delivered, delay = run_delays(model, n, k, seed=1)
    assert delivered.all()  # netem delay loses nothing
    lo, hi = max(0.0, mean - jitter), mean + jitter
    assert model.max_delay == hi
    assert delay.min() >= lo and delay.max() <= hi
    if jitter == 0.0:
        assert np.all(delay == mean)
        return
    # the whole range is covered (40000 uniform draws reach both ends within 1 % of it)
    assert delay.min() <= lo + 0.01 * (hi - lo) and delay.max() >= hi - 0.01 * (hi - lo)
    if jitter <= mean:
        assert model.mean_delay == mean
    se = jitter / math.sqrt(3.0) / math.sqrt(n * k)  # sd of a uniform on [-j, j] bounds the clipped one
    assert abs(delay.mean() - model.mean_delay) < Z * se
    if jitter > mean:  # the clipping at 0 keeps a mass at 0: P(delay = 0) = (j - m) / (2 j)
        p0 = (jitter - mean) / (2 * jitter)
        assert abs((delay == 0.0).mean() - p0) < Z * math.sqrt(p0 * (1 - p0) / (n * k))


def test_delay_sample_is_a_perfect_link_that_draws_nothing():
    model = Delay(0.2, 0.1)
    rng = np.random.default_rng(5)
    state = model.reset(4, rng)
    before = rng.bit_generator.state
    for k in range(10):
        state, delivered = model.sample(state, k, 0.1 * k, 0.1, rng)
        assert delivered.all() and delivered.shape == (4,)
    assert rng.bit_generator.state == before
    assert model.stationary_loss == 0.0


def test_delay_draws_one_uniform_per_robot_and_period():
    model = Delay(0.2, 0.1)
    rng, ref = np.random.default_rng(8), np.random.default_rng(8)
    state = model.reset(6, rng)
    model.reset(6, ref)
    for k in range(5):
        state, _, delay = model.sample_delays(state, k, 0.1 * k, 0.1, rng)
        # rng.uniform is -1 + 2 u in NumPy's C code (which a compiler may fuse: 1 ulp apart)
        want = np.maximum(0.2 + 0.1 * ref.uniform(-1.0, 1.0, 6), 0.0)
        np.testing.assert_allclose(delay, want, rtol=0.0, atol=1e-15)
    assert rng.random() == ref.random()


def test_reordering_when_jitter_exceeds_half_period():
    dt, n, k = 0.1, 20, 100
    stamps = (np.arange(k) * dt)[:, None]
    _, delay = run_delays(Delay(0.3, 0.08), n, k, dt=dt, seed=3)  # 2 jitter = 0.16 > dt
    arrival = stamps + delay
    overtaken = arrival[:-1] > arrival[1:]  # packet k arrives after packet k + 1
    assert overtaken.any()
    # never with jitter 0 or 2 jitter < dt (consecutive arrivals differ by >= dt - 2 jitter)
    for jitter in (0.0, 0.04):
        _, delay = run_delays(Delay(0.3, jitter), n, k, dt=dt, seed=3)
        arrival = stamps + delay
        assert np.all(arrival[1:] > arrival[:-1])


def test_delay_determinism():
    model = Delay(0.1, 0.05)
    a = run_delays(model, 10, 50, seed=123)[1]
    b = run_delays(model, 10, 50, seed=123)[1]
    c = run_delays(model, 10, 50, seed=124)[1]
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_mean_and_max_delay():
    assert Delay(0.2, 0.05).max_delay == pytest.approx(0.25)
    assert Delay(0.2).max_delay == 0.2 and Delay(0.2).jitter == 0.0
    assert Delay(0.2, 0.05).mean_delay == 0.2
    assert Delay(0.0, 0.08).mean_delay == pytest.approx(0.02)   # half at 0, half U(0, j)
    assert Delay(0.05, 0.05).mean_delay == pytest.approx(0.05)  # the two formulas meet


# ----------------------------------------------------------------------------- Compose
def test_compose_gilbert_elliott_and_delay():
    ge = GilbertElliott.from_mean_loss_burst(0.3, 4.0)
    n, k, dt = 50, 80, 0.1
    for order in ("ge_first", "delay_first"):
        model = Compose(ge, Delay(0.2, 0.1)) if order == "ge_first" else Compose(Delay(0.2, 0.1), ge)
        rng, ref = np.random.default_rng(21), np.random.default_rng(21)
        state = model.reset(n, rng)
        ge_state = ge.reset(n, ref)  # Delay's reset draws nothing
        for kk in range(k):
            state, delivered, delay = model.sample_delays(state, kk, kk * dt, dt, rng)
            # the same draws in component order: GE's two uniforms and Delay's one
            if order == "ge_first":
                ge_state, want = ge.sample(ge_state, kk, kk * dt, dt, ref)
                u = ref.random(n)
            else:
                u = ref.random(n)
                ge_state, want = ge.sample(ge_state, kk, kk * dt, dt, ref)
            np.testing.assert_array_equal(delivered, want)
            assert np.all(np.isinf(delay[~delivered]))
            np.testing.assert_array_equal(delay[delivered], np.maximum(0.2 + 0.1 * (2 * u - 1), 0.0)[delivered])
        assert rng.random() == ref.random()
        assert model.has_delay and (~delivered).any() and delivered.any()


def test_compose_sample_ignores_the_delay_component():
    """Through the plain ``sample`` a Compose with a Delay is its loss components (Delay.sample
    draws nothing), bit for bit."""
    ge = GilbertElliott(0.1, 0.3, 0.05, 0.8)
    a, b = np.random.default_rng(4), np.random.default_rng(4)
    model = Compose(Delay(0.1, 0.05), ge)
    sa, sb = model.reset(7, a), ge.reset(7, b)
    for kk in range(40):
        sa, da = model.sample(sa, kk, 0.1 * kk, 0.1, a)
        sb, db = ge.sample(sb, kk, 0.1 * kk, 0.1, b)
        np.testing.assert_array_equal(da, db)


def test_compose_constant_delay_keeps_the_loss_stream():
    """A delay without jitter draws nothing: the loss draws are those of the channel without it."""
    ge = GilbertElliott.from_mean_loss_burst(0.3, 4.0)
    d_a, dl = run_delays(Compose(ge, Delay(0.25)), 30, 60, seed=9)
    d_b, _ = run_delays(ge, 30, 60, seed=9)
    np.testing.assert_array_equal(d_a, d_b)
    np.testing.assert_array_equal(dl, np.where(d_b, 0.25, np.inf))


def test_compose_of_two_delays_sums_them():
    a, b = Delay(0.1, 0.04), Delay(0.05, 0.02)
    n, k = 40, 50
    rng, ref = np.random.default_rng(17), np.random.default_rng(17)
    model = Compose(a, Delay(0.0), b)
    state = model.reset(n, rng)
    for kk in range(k):
        state, delivered, delay = model.sample_delays(state, kk, 0.1 * kk, 0.1, rng)
        want = np.maximum(0.1 + 0.04 * (2 * ref.random(n) - 1), 0.0)
        want = want + np.maximum(0.05 + 0.02 * (2 * ref.random(n) - 1), 0.0)
        assert delivered.all()
        np.testing.assert_array_equal(delay, want)
        assert np.all((delay >= 0.06) & (delay <= a.max_delay + b.max_delay))


@pytest.mark.parametrize("model, want", [
    (Perfect(), False), (Bernoulli(0.2), False), (GilbertElliott(0.1, 0.2), False),
    (RandomOutages(1.0, 0.5), False), (HostOutages(1.0, 0.5), False), (Scripted([]), False),
    (Delay(0.1), True), (Delay(0.0, 0.0), True),
    (Compose(GilbertElliott(0.1, 0.2), Bernoulli(0.1)), False),
    (Compose(GilbertElliott(0.1, 0.2), Delay(0.1, 0.02)), True),
    (Compose(Compose(Perfect(), Delay(0.1)), Bernoulli(0.1)), True),
], ids=repr)
def test_has_delay(model, want):
    assert model.has_delay is want


# ----------------------------------------------------------------------------- delay-free channels
DELAY_FREE = [
    None, {"kind": "bernoulli", "p": 0.35},
    {"kind": "gilbert_elliott", "mean_loss": 0.3, "mean_burst": 6.0},
    {"kind": "gilbert_elliott", "p": 0.1, "r": 0.3, "loss_good": 0.05, "loss_bad": 0.8},
    {"kind": "random_outages", "mean_gap": 1.0, "mean_duration": 0.5},
    {"kind": "host_outages", "mean_gap": 1.0, "mean_duration": 0.5, "initial": "stationary"},
    {"kind": "scripted", "schedule": [(1, 0.3, 1.1)]},
    {"kind": "compose", "models": [{"kind": "bernoulli", "p": 0.2},
                                   {"kind": "gilbert_elliott", "mean_loss": 0.3, "mean_burst": 4.0},
                                   {"kind": "host_outages", "mean_gap": 1.0, "mean_duration": 0.5}]},
]


def _ids(spec):
    return "perfect" if spec is None else spec["kind"]


@pytest.mark.parametrize("spec", DELAY_FREE, ids=_ids)
def test_sample_delays_without_delay_is_sample(spec):
    model = make_channel(spec)
    assert not model.has_delay
    a, b = np.random.default_rng(31), np.random.default_rng(31)
    sa, sb = model.reset(4, a), model.reset(4, b)
    for k in range(60):
        sa, delivered, delay = model.sample_delays(sa, k, 0.1 * k, 0.1, a)
        sb, want = model.sample(sb, k, 0.1 * k, 0.1, b)
        np.testing.assert_array_equal(delivered, want)
        np.testing.assert_array_equal(delay, np.where(want, 0.0, np.inf))
    assert a.random() == b.random()  # the same stream consumed


@pytest.mark.parametrize("spec", DELAY_FREE + [
    {"kind": "delay", "mean": 0.2, "jitter": 0.1},
    {"kind": "delay", "mean": 0.2},
    {"kind": "compose", "models": [{"kind": "gilbert_elliott", "mean_loss": 0.3, "mean_burst": 4.0},
                                   {"kind": "delay", "mean": 0.1, "jitter": 0.08},
                                   {"kind": "bernoulli", "p": 0.2},
                                   {"kind": "delay", "mean": 0.02, "jitter": 0.01}]},
], ids=_ids)
def test_sample_delays_copies_is_sample_delays_copy_by_copy(spec):
    """The batched path draws each copy's numbers from its own stream and gets what
    ``sample_delays`` gets, bit for bit, copies at different periods included."""
    model = make_channel(spec)
    copies, n, dt = 5, 3, 0.1
    rngs_a = [np.random.default_rng(100 + c) for c in range(copies)]
    rngs_b = [np.random.default_rng(100 + c) for c in range(copies)]
    states_a = [model.reset(n, r) for r in rngs_a]
    states_b = [model.reset(n, r) for r in rngs_b]
    k = np.array([0, 0, 3, 7, 1])
    for _ in range(40):
        t = k * dt
        states_a, got, got_delay = model.sample_delays_copies(states_a, k, t, dt, rngs_a)
        want, want_delay = [], []
        for c in range(copies):
            states_b[c], d, dl = model.sample_delays(states_b[c], int(k[c]), float(t[c]), dt, rngs_b[c])
            want.append(d)
            want_delay.append(dl)
        np.testing.assert_array_equal(got, np.stack(want))
        np.testing.assert_array_equal(got_delay, np.stack(want_delay))
        k = k + 1
    assert [r.random() for r in rngs_a] == [r.random() for r in rngs_b]


# ----------------------------------------------------------------------------- specs, validation
@pytest.mark.parametrize("model", [
    Delay(0.1), Delay(0.2, 0.05), Delay(0, 0),
    Compose(GilbertElliott.from_mean_loss_burst(0.2, 5.0), Delay(0.05, 0.02)),
], ids=repr)
def test_delay_to_dict_round_trip(model):
    spec = model.to_dict()
    assert make_channel(spec) == model
    assert make_channel(json.loads(json.dumps(spec))) == model


def test_make_channel_delay_forms():
    assert make_channel({"kind": "delay", "mean": 0.1}) == Delay(0.1, 0.0)
    assert make_channel({"kind": "delay", "mean": 1, "jitter": 0.5}) == Delay(1.0, 0.5)
    assert Delay(0.1, 0.02).to_dict() == {"kind": "delay", "mean": 0.1, "jitter": 0.02}
    assert comms.CHANNEL_KINDS["delay"] is Delay


@pytest.mark.parametrize("spec, needle", [
    ({"kind": "delay"}, "'mean'"),
    ({"kind": "delay", "mean": 0.1, "jiter": 0.1}, "jiter"),
    ({"kind": "delay", "mean": 0.1, "loss": 0.1}, "'loss'"),
    ({"kind": "delay", "mean": -0.1}, "mean"),
    ({"kind": "delay", "mean": 0.1, "jitter": -0.01}, "jitter"),
    ({"kind": "delay", "mean": float("nan")}, "mean must be finite"),
    ({"kind": "delay", "mean": 0.1, "jitter": float("nan")}, "jitter must be finite"),
    ({"kind": "delay", "mean": float("inf")}, "mean must be finite"),
    ({"kind": "delay", "mean": True}, "mean must be a real number"),
    ({"kind": "delay", "mean": 0.1, "jitter": False}, "jitter must be a real number"),
    ({"kind": "delay", "mean": "0.1"}, "mean must be a real number"),
    ({"kind": "compose", "models": [{"kind": "delay", "mean": 0.1, "jitter": -1}]}, "jitter"),
])
def test_bad_delay_specs_name_the_field(spec, needle):
    with pytest.raises(ValueError, match=needle):
        make_channel(spec)


def test_sample_delays_argument_validation():
    rng = np.random.default_rng(0)
    model = Delay(0.1, 0.05)
    state = model.reset(3, rng)
    with pytest.raises(ValueError, match="state"):
        model.sample_delays(GilbertElliott(0.1, 0.2).reset(3, rng), 0, 0.0, 0.2, rng)
    with pytest.raises(ValueError, match="k"):
        model.sample_delays(state, -1, 0.0, 0.2, rng)
    with pytest.raises(ValueError, match="dt"):
        model.sample_delays(state, 0, 0.0, 0.0, rng)
    with pytest.raises(ValueError, match="rng"):
        model.sample_delays(state, 0, 0.0, 0.2, None)
    _, delivered, delay = model.sample_delays(model.reset(0, rng), 0, 0.0, 0.2, rng)
    assert delivered.shape == delay.shape == (0,)
