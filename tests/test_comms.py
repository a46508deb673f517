"""Tests of safetime_env.comms: each loss model's statistics against its formulas, with
tolerances of Z = 5 standard errors computed from the estimator's variance (a fixed seed
makes each run deterministic; 5 sigma keeps the tests meaningful under any seed)."""

from __future__ import annotations

import json
import math
import random

import numpy as np
import pytest

from safetime_env import comms
from safetime_env.comms import (
    Bernoulli,
    Compose,
    GilbertElliott,
    HostOutages,
    Perfect,
    RandomOutages,
    Scripted,
    make_channel,
)

Z = 5.0


def run(model, n, k_periods, dt=0.2, seed=0, rng=None):
    """(K, N) bool array of *lost* packets for periods k = 0..K-1 at t = k dt."""
    rng = np.random.default_rng(seed) if rng is None else rng
    state = model.reset(n, rng)
    lost = np.empty((k_periods, n), dtype=bool)
    for k in range(k_periods):
        state, delivered = model.sample(state, k, k * dt, dt, rng)
        assert delivered.shape == (n,) and delivered.dtype == bool
        lost[k] = ~delivered
    return lost


def markov_mean_se(pi, rho, k_periods, n):
    """Standard error of the mean of N independent stationary 0/1 sequences of length K
    whose autocovariance is pi (1 - pi) rho^lag (two-state Markov chains)."""
    lags = np.arange(1, k_periods)
    var_sum = pi * (1 - pi) * (k_periods + 2.0 * np.sum((k_periods - lags) * rho ** lags))
    return math.sqrt(var_sum / k_periods**2 / n)


def run_length_stats(lost):
    """Mean length of runs of consecutive losses, pooled over robots, and its delta-method
    standard error (robots are independent: ratio of sums of i.i.d. pairs (L_i, R_i)).

    Estimator: losses / run ends, counting only losses that have a successor in the window
    (``L = #{X_k = 1}``, ``R = #{X_k = 1, X_(k+1) = 0}`` over k < K - 1). For a stationary
    0/1 sequence ``E L / E R = P(X = 1) / P(X_k = 1, X_(k+1) = 0)``, the mean run length,
    with no bias from runs cut at the window's ends."""
    head, tail = lost[:-1], lost[1:]
    losses = head.sum(axis=0).astype(float)
    runs = (head & ~tail).sum(axis=0).astype(float)
    mean = losses.sum() / runs.sum()
    se = math.sqrt(np.sum((losses - mean * runs) ** 2)) / runs.sum()
    return mean, se


# ----------------------------------------------------------------------------- Perfect / Bernoulli
def test_perfect_delivers_everything():
    assert not run(Perfect(), 7, 50).any()
    assert Perfect().stationary_loss == 0.0


@pytest.mark.parametrize("p", [0.1, 0.5, 0.83])
def test_bernoulli_rate_and_independence_in_time(p):
    n, k = 2000, 400
    lost = run(Bernoulli(p), n, k, seed=1)
    se = math.sqrt(p * (1 - p) / (n * k))
    assert abs(lost.mean() - p) < Z * se
    # Consecutive packets independent: P(both lost) = p^2 (fails if draws were reused).
    both = (lost[1:] & lost[:-1]).mean()
    # Y_k = X_k X_(k+1): Var Y = p^2 - p^4, Cov(Y_k, Y_(k+1)) = p^3 - p^4, others 0.
    se2 = math.sqrt((p**2 - p**4 + 2 * (p**3 - p**4)) / (n * (k - 1)))
    assert abs(both - p * p) < Z * se2
    mean, se_run = run_length_stats(lost)
    assert abs(mean - Bernoulli(p).mean_burst) < Z * se_run


def test_bernoulli_extremes():
    assert not run(Bernoulli(0.0), 50, 30).any()
    assert run(Bernoulli(1.0), 50, 30).all()


# ----------------------------------------------------------------------------- Gilbert-Elliott
def test_gilbert_elliott_simple_stationary_loss_and_burst():
    model = GilbertElliott.from_mean_loss_burst(0.3, 5.0)
    assert model.r == pytest.approx(0.2) and model.p == pytest.approx(0.2 * 0.3 / 0.7)
    n, k = 4000, 400
    lost = run(model, n, k, seed=2)
    rho = 1.0 - model.p - model.r  # lag-1 autocorrelation of the state (= the loss here)
    se = markov_mean_se(0.3, rho, k, n)
    assert abs(lost.mean() - 0.3) < Z * se
    # Stationary from the first period on (reset draws the stationary distribution).
    assert abs(lost[0].mean() - 0.3) < Z * math.sqrt(0.21 / n)
    mean, se_run = run_length_stats(lost)
    assert model.mean_burst == pytest.approx(5.0)
    assert abs(mean - 5.0) < Z * se_run


def test_gilbert_elliott_general_losses_match_properties():
    model = GilbertElliott(p=0.1, r=0.3, loss_good=0.05, loss_bad=0.6)
    assert model.stationary_loss == pytest.approx(0.75 * 0.05 + 0.25 * 0.6)
    n, k = 3000, 400
    lost = run(model, n, k, seed=3)
    per_robot = lost.mean(axis=0)
    se = per_robot.std(ddof=1) / math.sqrt(n)
    assert abs(lost.mean() - model.stationary_loss) < Z * se
    mean, se_run = run_length_stats(lost)
    assert abs(mean - model.mean_burst) < Z * se_run
    # The general formula is not the simple 1/r: the test would see the difference.
    assert abs(model.mean_burst - 1 / model.r) > 10 * se_run


@pytest.mark.parametrize("mean_loss, mean_burst", [(0.01, 1.0), (0.3, 10.0), (0.5, 1.0),
                                                   (0.9, 9.0), (0.75, 42.0)])
def test_from_mean_loss_burst_round_trip(mean_loss, mean_burst):
    model = GilbertElliott.from_mean_loss_burst(mean_loss, mean_burst)
    assert model.stationary_loss == pytest.approx(mean_loss, rel=1e-12)
    assert model.mean_burst == pytest.approx(mean_burst, rel=1e-12)
    assert model.mean_bad_duration == pytest.approx(mean_burst, rel=1e-12)
    assert make_channel({"kind": "gilbert_elliott", "mean_loss": mean_loss,
                         "mean_burst": mean_burst}) == model


@pytest.mark.parametrize("kwargs, name", [
    (dict(mean_loss=0.3, mean_burst=0.5), "mean_burst"),
    (dict(mean_loss=0.0, mean_burst=3.0), "mean_loss"),
    (dict(mean_loss=1.0, mean_burst=3.0), "mean_loss"),
    (dict(mean_loss=0.9, mean_burst=2.0), "mean_burst"),   # needs p = 4.5 > 1
    (dict(mean_loss=float("nan"), mean_burst=2.0), "mean_loss"),
])
def test_from_mean_loss_burst_infeasible(kwargs, name):
    with pytest.raises(ValueError, match=name):
        GilbertElliott.from_mean_loss_burst(**kwargs)


def test_gilbert_elliott_ordering_transition_then_loss():
    n = 64
    rng = np.random.default_rng(4)
    good = comms.GilbertElliottState(bad=np.zeros(n, dtype=bool))
    # p = 1: every good robot switches to bad, and this very packet is lost in the new state.
    state, delivered = GilbertElliott(p=1.0, r=0.5).sample(good, 0, 0.0, 0.2, rng)
    assert not delivered.any() and state.bad.all()
    # p = r = 1 alternates; starting good, the losses are lost, delivered, lost, ...
    model = GilbertElliott(p=1.0, r=1.0)
    state, pattern = good, []
    for k in range(6):
        state, delivered = model.sample(state, k, 0.2 * k, 0.2, rng)
        pattern.append(delivered)
    assert np.array_equal(np.array(pattern)[:, 0], [False, True] * 3)
    assert np.all(np.array(pattern) == np.array(pattern)[:, :1])
    # Simple case: after sample, state.bad is exactly the state that lost the packet.
    model = GilbertElliott(p=0.2, r=0.3)
    state = model.reset(500, rng)
    for k in range(20):
        state, delivered = model.sample(state, k, 0.2 * k, 0.2, rng)
        assert np.array_equal(~delivered, state.bad)


def test_gilbert_elliott_initial_state_is_stationary():
    model = GilbertElliott(p=0.05, r=0.15)
    n = 40000
    bad = model.reset(n, np.random.default_rng(5)).bad
    assert abs(bad.mean() - 0.25) < Z * math.sqrt(0.25 * 0.75 / n)


def test_gilbert_elliott_needs_consecutive_periods():
    model = GilbertElliott(p=0.1, r=0.2)
    rng = np.random.default_rng(0)
    state = model.reset(3, rng)
    state, _ = model.sample(state, 5, 1.0, 0.2, rng)   # the first call may start anywhere
    state, _ = model.sample(state, 6, 1.2, 0.2, rng)
    with pytest.raises(ValueError, match="k=8"):
        model.sample(state, 8, 1.6, 0.2, rng)
    with pytest.raises(ValueError, match="k=6"):
        model.sample(state, 6, 1.2, 0.2, rng)


# ----------------------------------------------------------------------------- outages
def test_random_outages_loss_probability_from_connected_start():
    model = RandomOutages(mean_gap=3.0, mean_duration=1.0)
    n, dt, k = 20000, 0.25, 81
    lost = run(model, n, k, dt=dt, seed=6)
    assert not lost[0].any()  # failures are injected into a connected system
    for kk in (1, 2, 4, 8, 16, 40, 80):
        prob = float(model.loss_probability(kk * dt))
        assert abs(lost[kk].mean() - prob) < Z * math.sqrt(prob * (1 - prob) / n)
    # Long-run fraction of time lost: d / (g + d).
    assert model.stationary_loss == 0.25
    assert float(model.loss_probability(1e3)) == pytest.approx(0.25)


def test_random_outages_stationary_start_and_mean_duration():
    g, d, dt = 2.0, 1.0, 0.02
    model = RandomOutages(mean_gap=g, mean_duration=d, initial="stationary")
    n, k = 1000, 2000
    lost = run(model, n, k, dt=dt, seed=7)
    pi = d / (g + d)
    assert abs(lost[0].mean() - pi) < Z * math.sqrt(pi * (1 - pi) / n)
    rho = math.exp(-(1 / g + 1 / d) * dt)  # autocorrelation of the CTMC sampled every dt
    assert abs(lost.mean() - pi) < Z * markov_mean_se(pi, rho, k, n)
    # Mean run of lost packets, exactly as the sampled CTMC predicts ...
    mean, se = run_length_stats(lost)
    expected = model.mean_burst_packets(dt)
    assert abs(mean - expected) < Z * se
    # ... which is the mean outage duration d, up to the O(dt) sampling of its ends.
    assert abs(expected * dt - d) < d * (1 / g + 1 / d) * dt
    assert abs(mean * dt - d) < d * (1 / g + 1 / d) * dt + Z * se * dt


def test_random_outages_many_intervals_within_one_period():
    # Outages much shorter than the period: the schedule must be advanced several intervals
    # per call, and each sampled instant is then (almost) a fresh stationary draw.
    model = RandomOutages(mean_gap=0.01, mean_duration=0.03)
    n, k, dt = 2000, 200, 1.0
    lost = run(model, n, k, dt=dt, seed=8)
    later = lost[5:]
    assert abs(later.mean() - 0.75) < Z * math.sqrt(0.75 * 0.25 / later.size)


def test_random_outages_time_runs_forward():
    model = RandomOutages(1.0, 1.0)
    rng = np.random.default_rng(0)
    state = model.reset(4, rng)
    state, _ = model.sample(state, 10, 2.0, 0.2, rng)
    again, d_again = model.sample(state, 10, 2.0, 0.2, rng)  # same instant: allowed
    with pytest.raises(ValueError, match="t=1.8"):
        model.sample(state, 9, 1.8, 0.2, rng)


def test_host_outages_all_robots_together():
    g, d, dt = 3.0, 1.0, 0.2
    model = HostOutages(mean_gap=g, mean_duration=d, initial="stationary")
    n, k = 8, 20000
    lost = run(model, n, k, dt=dt, seed=9)
    assert np.all(lost == lost[:, :1])          # one schedule for the whole host
    assert lost.any() and not lost.all()
    rho = math.exp(-(1 / g + 1 / d) * dt)
    se = markov_mean_se(0.25, rho, k, 1)        # a single independent sequence
    assert abs(lost[:, 0].mean() - 0.25) < Z * se
    # One sequence: the sampled CTMC is Markov, so its loss runs are i.i.d. geometric.
    expected = model.mean_burst_packets(dt)
    mean, _ = run_length_stats(lost[:, :1])
    n_runs = int((lost[:-1, 0] & ~lost[1:, 0]).sum())
    stay = 1.0 - 1.0 / expected
    se_run = math.sqrt(stay / (1.0 - stay) ** 2 / n_runs)
    assert abs(mean - expected) < Z * se_run


def test_host_outages_connected_start():
    model = HostOutages(mean_gap=3.0, mean_duration=1.0)
    rng = np.random.default_rng(10)
    firsts = np.array([model.sample(model.reset(3, rng), 0, 0.0, 0.2, rng)[1] for _ in range(50)])
    assert firsts.all()


# ----------------------------------------------------------------------------- scripted, compose
def test_scripted_exact():
    model = Scripted([(0, 0.2, 0.6), (2, 0.4, float("inf")), (0, 1.0, 1.2), (1, 0.9, 0.95)])
    lost = run(model, 3, 10, dt=0.2)
    expected = np.zeros((10, 3), dtype=bool)
    expected[[1, 2], 0] = True   # t = 0.2, 0.4 (0.6 excluded: half-open)
    expected[5, 0] = True        # t = 1.0
    expected[2:, 2] = True       # from t = 0.4 on, forever
    # robot 1's interval [0.9, 0.95) holds no packet instant of a 0.2 s period
    assert np.array_equal(lost, expected)


def test_scripted_boundaries_written_as_decimals():
    # 3 * 0.3 = 0.8999999999999999: the packet "at 0.9" must be lost, the one at 1.2 not.
    lost = run(Scripted([(0, 0.9, 1.2)]), 1, 6, dt=0.3)
    assert lost[:, 0].tolist() == [False, False, False, True, False, False]


def test_scripted_robot_out_of_range():
    with pytest.raises(ValueError, match="robot 3"):
        Scripted([(3, 0.0, 1.0)]).reset(3, np.random.default_rng(0))


def test_compose_is_and_of_components():
    a = Scripted([(0, 0.0, 0.5), (1, 0.4, 1.0)])
    b = Scripted([(0, 0.3, 0.9), (2, 0.0, 0.3)])
    lost = run(Compose(a, b), 3, 6, dt=0.2)
    assert np.array_equal(lost, run(a, 3, 6, dt=0.2) | run(b, 3, 6, dt=0.2))
    # Independent draws: two fair coins lose 3/4 of the packets (1/2 if draws were shared).
    model = Compose(Bernoulli(0.5), Bernoulli(0.5))
    assert model.stationary_loss == pytest.approx(0.75)
    n, k = 1000, 200
    lost = run(model, n, k, seed=11)
    assert abs(lost.mean() - 0.75) < Z * math.sqrt(0.75 * 0.25 / (n * k))
    with pytest.raises(ValueError, match="stationary"):
        _ = Compose(Bernoulli(0.1), Scripted([])).stationary_loss


# ----------------------------------------------------------------------------- RNG discipline
def all_models():
    return [
        Perfect(),
        Bernoulli(0.3),
        GilbertElliott.from_mean_loss_burst(0.3, 4.0),
        GilbertElliott(0.1, 0.2, 0.05, 0.9),
        RandomOutages(1.0, 0.5),
        RandomOutages(1.0, 0.5, initial="stationary"),
        HostOutages(1.0, 0.5),
        Scripted([(0, 0.2, 0.8)]),
        Compose(Bernoulli(0.2), RandomOutages(2.0, 1.0), GilbertElliott(0.1, 0.3)),
    ]


RANDOM_MODELS = [m for m in all_models() if not isinstance(m, (Perfect, Scripted))]


@pytest.mark.parametrize("model", RANDOM_MODELS, ids=repr)
def test_same_seed_same_sequence_different_seed_differs(model):
    a = run(model, 40, 100, seed=123)
    b = run(model, 40, 100, seed=123)
    c = run(model, 40, 100, seed=124)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


@pytest.mark.parametrize("model", [Bernoulli(0.4), GilbertElliott.from_mean_loss_burst(0.4, 8.0),
                                   RandomOutages(1.5, 1.0)], ids=repr)
def test_robots_are_independent(model):
    n = 20000
    lost = run(model, n, 30, seed=12)[-1].astype(float)   # one instant, many robots
    x, y = lost[0::2], lost[1::2]
    corr = np.corrcoef(x, y)[0, 1]
    assert abs(corr) < Z / math.sqrt(n // 2)
    # The same check does see correlation where there is some (one host schedule).
    host = run(HostOutages(1.5, 1.0, initial="stationary"), 4, 200, seed=12)
    assert np.all(host[:, 0] == host[:, 1])


def test_no_global_rng(monkeypatch):
    reference = [run(m, 10, 60, rng=np.random.default_rng(99)) for m in all_models()]

    def forbidden(*args, **kwargs):
        raise AssertionError("global RNG used")

    for name in ("seed", "random", "random_sample", "rand", "randn", "randint", "uniform",
                 "normal", "exponential", "binomial", "geometric", "poisson", "choice",
                 "permutation", "shuffle", "standard_normal", "standard_exponential",
                 "default_rng", "get_state", "set_state"):
        monkeypatch.setattr(np.random, name, forbidden)
    for name in ("random", "seed", "uniform", "expovariate", "randint", "choice", "shuffle"):
        monkeypatch.setattr(random, name, forbidden)
    # default_rng is patched too: build the same generators by hand.
    rngs = [np.random.Generator(np.random.PCG64(99)) for _ in all_models()]
    again = [run(m, 10, 60, rng=r) for m, r in zip(all_models(), rngs)]
    for ref, new in zip(reference, again):
        assert np.array_equal(ref, new)


def test_rng_must_be_a_generator():
    with pytest.raises(ValueError, match="rng"):
        Bernoulli(0.2).reset(3, np.random.RandomState(0))
    state = Bernoulli(0.2).reset(3, np.random.default_rng(0))
    with pytest.raises(ValueError, match="rng"):
        Bernoulli(0.2).sample(state, 0, 0.0, 0.2, None)


# ----------------------------------------------------------------------------- factory, dicts
@pytest.mark.parametrize("model", all_models() + [
    Compose(Compose(Perfect(), Scripted([(1, 0.0, float("inf"))])), HostOutages(2.0, 0.1)),
], ids=repr)
def test_to_dict_round_trip(model):
    spec = model.to_dict()
    assert make_channel(spec) == model
    assert make_channel(json.loads(json.dumps(spec))) == model   # loggable as JSON


def test_make_channel_forms():
    assert make_channel(None) == Perfect()
    m = Bernoulli(0.2)
    assert make_channel(m) is m
    assert make_channel({"kind": "bernoulli", "p": 0.2}) == m
    assert make_channel({"kind": "gilbert_elliott", "p": 0.1, "r": 0.5}) == GilbertElliott(0.1, 0.5)
    assert make_channel({"kind": "compose", "models": [{"kind": "bernoulli", "p": 0.2}, None]}) \
        == Compose(m, Perfect())
    assert make_channel({"kind": "random_outages", "mean_gap": 5, "mean_duration": 2}) \
        == RandomOutages(5.0, 2.0)
    assert make_channel({"kind": "random_outages", "mean_gap": 5, "mean_duration": 2}) \
        != HostOutages(5.0, 2.0)


def test_default_is_resolved_by_make_channel():
    """``"default"`` stands for DEFAULT_CHANNEL (GE, 20 % loss in bursts of 5), ``None`` for a
    perfect link; another string is refused, quoted."""
    assert make_channel("default") == GilbertElliott.from_mean_loss_burst(0.2, 5.0)
    assert make_channel("default") == make_channel(comms.DEFAULT_CHANNEL)
    assert make_channel(None) == Perfect()
    with pytest.raises(ValueError, match="got 'perfect'"):
        make_channel("perfect")


@pytest.mark.parametrize("spec, needle", [
    ({"kind": "bernouli", "p": 0.2}, "bernouli"),
    ({"p": 0.2}, "kind"),
    ({"kind": "bernoulli", "p": 0.2, "burst": 3}, "burst"),
    ({"kind": "bernoulli"}, "'p'"),
    ({"kind": "gilbert_elliott", "mean_loss": 0.3, "mean_burst": 4, "p": 0.1}, "'p'"),
    ({"kind": "gilbert_elliott", "mean_loss": 0.3}, "mean_burst"),
    ({"kind": "gilbert_elliott", "p": 0.1, "r": 0.2, "loss": 0.1}, "'loss'"),
    ({"kind": "random_outages", "mean_gap": 1.0, "mean_duration": 1.0, "start": "x"}, "start"),
    ({"kind": "compose", "models": [{"kind": "nope"}]}, "nope"),
    ({"kind": "compose", "models": {"kind": "perfect"}}, "models"),
    ("bernoulli", "spec"),
])
def test_make_channel_errors_name_the_problem(spec, needle):
    with pytest.raises(ValueError, match=needle):
        make_channel(spec)


# ----------------------------------------------------------------------------- validation
@pytest.mark.parametrize("factory, name", [
    (lambda: Bernoulli(1.5), "p"),
    (lambda: Bernoulli(float("nan")), "p"),
    (lambda: Bernoulli("0.3"), "p"),
    (lambda: Bernoulli(True), "p"),
    (lambda: GilbertElliott(0.1, -0.2), "r"),
    (lambda: GilbertElliott(0.1, 0.2, loss_good=2.0), "loss_good"),
    (lambda: GilbertElliott(0.1, 0.2, loss_bad=-1.0), "loss_bad"),
    (lambda: GilbertElliott(0.0, 0.0), "p and r"),
    (lambda: RandomOutages(0.0, 1.0), "mean_gap"),
    (lambda: RandomOutages(1.0, float("inf")), "mean_duration"),
    (lambda: HostOutages(1.0, -1.0), "mean_duration"),
    (lambda: RandomOutages(1.0, 1.0, initial="warm"), "initial"),
    (lambda: Scripted([(0, 1.0, 0.5)]), r"schedule\[0\]"),
    (lambda: Scripted([(-1, 0.0, 0.5)]), "robot_index"),
    (lambda: Scripted([(0, 0.0)]), r"schedule\[0\]"),
    (lambda: Scripted([(0, float("nan"), 1.0)]), "t_start"),
    (lambda: Scripted(5), "schedule"),
    (lambda: Compose(), "at least one"),
    (lambda: Compose(Bernoulli(0.1), {"kind": "perfect"}), r"models\[1\]"),
])
def test_parameter_validation(factory, name):
    with pytest.raises(ValueError, match=name):
        factory()


def test_sample_argument_validation():
    rng = np.random.default_rng(0)
    model = Bernoulli(0.2)
    state = model.reset(3, rng)
    with pytest.raises(ValueError, match="state"):
        model.sample(GilbertElliott(0.1, 0.2).reset(3, rng), 0, 0.0, 0.2, rng)
    with pytest.raises(ValueError, match="k"):
        model.sample(state, -1, 0.0, 0.2, rng)
    with pytest.raises(ValueError, match="k"):
        model.sample(state, 1.0, 0.2, 0.2, rng)
    with pytest.raises(ValueError, match="dt"):
        model.sample(state, 0, 0.0, 0.0, rng)
    with pytest.raises(ValueError, match="t must be finite"):
        model.sample(state, 0, float("nan"), 0.2, rng)
    with pytest.raises(ValueError, match="n_robots"):
        model.reset(-1, rng)
    assert model.reset(0, rng).n_robots == 0
    assert model.sample(model.reset(0, rng), 0, 0.0, 0.2, rng)[1].shape == (0,)


@pytest.mark.parametrize("spec", [
    None, {"kind": "bernoulli", "p": 0.35},
    {"kind": "gilbert_elliott", "mean_loss": 0.3, "mean_burst": 6.0},
    {"kind": "gilbert_elliott", "p": 0.1, "r": 0.3, "loss_good": 0.05, "loss_bad": 0.8},
    {"kind": "random_outages", "mean_gap": 1.0, "mean_duration": 0.5},
    {"kind": "host_outages", "mean_gap": 1.0, "mean_duration": 0.5, "initial": "stationary"},
    {"kind": "scripted", "schedule": [(1, 0.3, 1.1)]},
    {"kind": "compose", "models": [{"kind": "bernoulli", "p": 0.2},
                                   {"kind": "gilbert_elliott", "mean_loss": 0.3, "mean_burst": 4.0},
                                   {"kind": "host_outages", "mean_gap": 1.0, "mean_duration": 0.5}]},
], ids=lambda s: "perfect" if s is None else s["kind"])
def test_sample_copies_is_sample_copy_by_copy(spec):
    """The vector env's batched sampling draws each copy's numbers from its own stream and
    gets what ``sample`` gets, bit for bit, copies at different periods included."""
    model = comms.make_channel(spec)
    copies, n, dt = 5, 3, 0.1
    rngs_a = [np.random.default_rng(100 + c) for c in range(copies)]
    rngs_b = [np.random.default_rng(100 + c) for c in range(copies)]
    states_a = [model.reset(n, r) for r in rngs_a]
    states_b = [model.reset(n, r) for r in rngs_b]
    k = np.array([0, 0, 3, 7, 1])  # copies restarted at different times
    for _ in range(60):
        t = k * dt
        states_a, got = model.sample_copies(states_a, k, t, dt, rngs_a)
        want = []
        for c in range(copies):
            states_b[c], d = model.sample(states_b[c], int(k[c]), float(t[c]), dt, rngs_b[c])
            want.append(d)
        np.testing.assert_array_equal(got, np.stack(want))
        k = k + 1
    assert [r.random() for r in rngs_a] == [r.random() for r in rngs_b]  # the same draws consumed
