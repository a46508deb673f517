"""Commitments (safetime_env.commitments): packets certified against what the host sent.

The oracle plays the host and the channel on random scenes: every period it certifies
random plans (aimed at the other robots, so that they conflict) in rounds, sends a
continuation where none is certified, delivers each packet or not at random, and follows
every robot's true motion (the last packet it received, from its pose at the stamp, until
its safe time, then standing). It then checks, on a 1 ms grid and with no slack at all:

* the true motions never bring two discs into contact;
* the invariant itself: every pair of commitments the host still holds (any two robots,
  any packets) keeps the discs apart at every later time, standing tails included.

Both checks fail for the unsafe variants (no standing tails; every packet assumed
delivered; one period's packets not checked against each other), so they can fail.
"""

from __future__ import annotations

import numpy as np
import pytest

from safetime_env.commitments import Commitments
from safetime_env.plans import poses_along_each
from safetime_env.wrappers.sent import _rounds  # noqa: PLC2701 (the rounds under test)

DT, SUBSTEPS = 0.2, 5
W_MAX = 3.0  # (the random plans' turn rates stay within it)
FINE = 1e-3


class _NoTails(Commitments):
    """Unsafe: stopping is taken to be free (no standing tails)."""

    @staticmethod
    def _tail_clear(a: np.ndarray, b: np.ndarray, clearance: np.ndarray, upto: np.ndarray) -> np.ndarray:
        return np.ones(a.shape[:2], dtype=bool)


class _AssumeDelivered(Commitments):
    """Unsafe: the host assumes every packet arrives (E7 ignored): a new packet replaces its
    robot's other commitments."""

    def record(self, time: float, poses: np.ndarray, plans: np.ndarray, times: np.ndarray,
               new: np.ndarray) -> None:
        self._keep(~new[self.owner])
        super().record(time, poses, plans, times, new)

    def observe(self, time: float, poses: np.ndarray) -> np.ndarray:
        newest = np.full(self.n, -1)
        newest[self.owner] = np.arange(self.owner.size)
        return newest


def _scene(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    radii = rng.uniform(0.04, 0.1, n)
    poses = np.zeros((n, 3))
    for i in range(n):  # separated starts in a 1.6 m square
        while True:
            p = rng.uniform(0.0, 1.6, 2)
            if all(np.hypot(*(p - poses[j, :2])) > radii[i] + radii[j] + 0.05 for j in range(i)):
                break
        poses[i] = (p[0], p[1], rng.uniform(-np.pi, np.pi))
    return poses, radii, rng.uniform(0.2, 0.4, n)


def _plans(rng: np.random.Generator, poses: np.ndarray, v_max: np.ndarray, horizon: float) -> np.ndarray:
    """Random plans of 1-4 arcs, each robot's first arc mostly aimed at another robot."""
    n = poses.shape[0]
    k = int(rng.integers(1, 5))
    plans = np.zeros((n, k, 3))
    for i in range(n):
        j = (i + int(rng.integers(1, n))) % n
        aim = np.arctan2(*(poses[j, 1::-1] - poses[i, 1::-1]))
        turn = np.angle(np.exp(1j * (aim - poses[i, 2])))
        plans[i, :, 0] = v_max[i] * rng.uniform(0.3, 1.0, k) * rng.choice([1.0, 1.0, -1.0], k)
        plans[i, :, 1] = rng.uniform(-2.0, 2.0, k)
        plans[i, 0, 1] = np.clip(turn / DT, -3.0, 3.0) if rng.random() < 0.7 else plans[i, 0, 1]
        plans[i, :, 2] = np.round(rng.dirichlet(np.ones(k)) * horizon * rng.uniform(0.5, 1.2) / (DT / SUBSTEPS)) \
            * (DT / SUBSTEPS)
    return plans


def _pad(plans: np.ndarray, width: int) -> np.ndarray:
    return np.concatenate((plans, np.zeros((plans.shape[0], width - plans.shape[1], 3))), axis=1)


def _positions(start: np.ndarray, plans: np.ndarray, stamps: np.ndarray, times: np.ndarray) -> np.ndarray:
    t = np.maximum(times[None, :] - stamps[:, None], 0.0)
    return poses_along_each(start, plans, t)[..., :2]


def _history(cls: type[Commitments], seed: int, n: int, steps: int, horizon: float,
             rounds: bool = True) -> tuple[float, float]:
    """Play one random history; returns (least true gap, least gap between commitments)."""
    rng = np.random.default_rng(seed)
    poses, radii, v_max = _scene(rng, n)
    record = cls(n, dt=DT, substeps=SUBSTEPS, horizon=horizon, radii=radii, v_max=v_max, w_max=W_MAX)
    record.reset(0.0, poses)
    # what each robot truly runs: start pose, stamp, plan cut at its safe time
    run_start, run_stamp = poses.copy(), np.zeros(n)
    run_plan = np.zeros((n, 1, 3))
    fine = np.arange(0.0, DT, FINE)
    least_true = np.inf
    pair_r = radii[:, None] + radii[None, :]
    np.fill_diagonal(pair_r, -np.inf)
    for k in range(steps):
        time = k * DT
        now = _positions(run_start, run_plan, run_stamp, np.array([time]))[:, 0]
        heading = poses_along_each(run_start, run_plan, np.maximum(time - run_stamp, 0.0)[:, None])[:, 0, 2]
        tracked = np.column_stack((now, heading))
        running = record.observe(time, tracked)
        plans = _plans(rng, tracked, v_max, horizon)
        layer = _rounds(record.interacting(record.sample(tracked, plans))) if rounds else np.zeros(n, dtype=np.intp)
        times = np.zeros(n)
        certified = np.zeros(n, dtype=bool)
        for r in range(int(layer.max()) + 1):
            mask = layer == r
            cert = record.certify(time, tracked, plans[None], robots=mask)
            ok = mask & (cert.times[0] >= DT - 1e-9)
            times[ok] = cert.times[0, ok]
            certified |= ok
            record.record(time, tracked, plans, times, ok)
        # the channel: each packet arrives or not; a continuation makes the robot run the
        # commitment it continues (the nearest the host holds), from where it is
        delivered = rng.random(n) < rng.uniform(0.2, 0.9)
        cont_plans, _ = record.continuation(time, running)
        width = max(run_plan.shape[1], plans.shape[1], cont_plans.shape[1])
        run_plan = _pad(run_plan, width)
        new_plan = _pad(plans, width)
        ends = np.minimum(np.cumsum(new_plan[:, :, 2], axis=1), times[:, None])
        new_plan[:, :, 2] = np.diff(np.concatenate((np.zeros((n, 1)), ends), axis=1), axis=1)
        cont = _pad(cont_plans, width)
        take_new = delivered & certified
        take_cont = delivered & ~certified
        run_plan[take_new] = new_plan[take_new]
        run_plan[take_cont] = cont[take_cont]
        run_start[delivered] = tracked[delivered]
        run_stamp[delivered] = time
        xy = _positions(run_start, run_plan, run_stamp, time + fine)                   # (N, F, 2)
        gap = np.hypot(xy[:, None, :, 0] - xy[None, :, :, 0], xy[:, None, :, 1] - xy[None, :, :, 1])
        least_true = min(least_true, float(np.min(gap - pair_r[..., None])))
    # the invariant over what the host holds now, from now on (the last sample stands)
    end = steps * DT
    record.observe(end, np.column_stack((
        _positions(run_start, run_plan, run_stamp, np.array([end]))[:, 0],
        poses_along_each(run_start, run_plan, np.maximum(end - run_stamp, 0.0)[:, None])[:, 0, 2])))
    later = end + np.arange(0.0, horizon + DT, FINE)
    xy = _positions(record.start, record.plans, record.stamp, later)                    # (C, F, 2)
    own = record.owner
    least_held = np.inf
    for c in range(own.size):
        other = own != own[c]
        gap = np.hypot(xy[other, :, 0] - xy[c, None, :, 0], xy[other, :, 1] - xy[c, None, :, 1])
        least_held = min(least_held, float(np.min(gap - (radii[own[other]] + radii[own[c]])[:, None],
                                                  initial=np.inf)))
    return least_true, least_held


SEEDS = range(40)


@pytest.mark.parametrize("horizon", [1.0, 4.0])
def test_robots_never_touch_and_every_pair_of_commitments_stays_apart(horizon):
    worst = []
    for seed in SEEDS:
        true_gap, held_gap = _history(Commitments, seed, n=4, steps=12, horizon=horizon)
        worst.append(min(true_gap, held_gap))
    assert min(worst) > 0.0, f"touching in {sum(w <= 0 for w in worst)} of {len(worst)} histories"


@pytest.mark.parametrize("variant, rounds", [(_NoTails, True), (_AssumeDelivered, True), (Commitments, False)],
                         ids=["no standing tails", "every packet assumed delivered", "one period unchecked"])
def test_the_unsafe_variants_touch(variant, rounds):
    worst = [min(_history(variant, seed, n=4, steps=12, horizon=4.0, rounds=rounds)) for seed in SEEDS]
    assert min(worst) < 0.0  # the oracle can fail


def test_the_certificate_is_not_trivially_short():
    """Liveness: most plans get a safe time of at least a period, many the whole horizon."""
    rng = np.random.default_rng(3)
    full = short = 0
    for _ in range(30):
        poses, radii, v_max = _scene(rng, 4)
        record = Commitments(4, dt=DT, substeps=SUBSTEPS, horizon=4.0, radii=radii, v_max=v_max, w_max=W_MAX)
        record.reset(0.0, poses)
        cert = record.certify(0.0, poses, _plans(rng, poses, v_max, 4.0)[None])
        full += int(np.sum(cert.times >= 4.0 - 1e-9))
        short += int(np.sum(cert.times < DT))
    assert full >= 30 and short <= 60, (full, short)


def test_a_continuation_runs_the_commitment_it_continues():
    rng = np.random.default_rng(1)
    poses, radii, v_max = _scene(rng, 3)
    record = Commitments(3, dt=DT, substeps=SUBSTEPS, horizon=4.0, radii=radii, v_max=v_max, w_max=W_MAX)
    record.reset(0.0, poses)
    plans = _plans(rng, poses, v_max, 4.0)
    record.record(0.0, poses, plans, np.array([4.0, 1.0, 0.6]), np.ones(3, dtype=bool))
    for time in (0.4, 1.2, 3.0):
        index = np.arange(3, 6)
        arcs, left = record.continuation(time, index)
        here = record.predicted(time)[index]
        later = np.arange(0.0, 4.0, 0.01)
        a = poses_along_each(here, arcs, np.broadcast_to(later, (3, later.size)))
        b = record.positions(time, later)[index]
        assert np.max(np.abs(a - b)) < 1e-12
        stop = np.minimum(np.array([4.0, 1.0, 0.6]), plans[:, :, 2].sum(axis=1))  # the safe time, or the plan's end
        assert np.allclose(left, np.maximum(stop - time, 0.0))


def test_a_robot_at_no_commitment_is_an_error_naming_it():
    record = Commitments(2, dt=DT, substeps=SUBSTEPS, horizon=2.0, radii=np.full(2, 0.05), v_max=np.full(2, 0.3),
                         w_max=np.full(2, W_MAX))
    poses = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    record.reset(0.0, poses)
    moved = poses.copy()
    moved[1, 0] += 0.01
    with pytest.raises(RuntimeError, match="robot 1 .* no packet the host sent it"):
        record.observe(0.2, moved)


def test_both_backends_find_the_same_standing_tails(monkeypatch):
    import safetime_env.commitments as commitments

    rng = np.random.default_rng(7)
    a = rng.uniform(0.0, 1.0, (40, 60, 2))
    b = rng.uniform(0.0, 1.0, (40, 60, 2))
    clearance = rng.uniform(0.01, 0.12, 40)
    upto = rng.integers(0, 61, 40)
    compiled = commitments.Commitments._tail_clear(a, b, clearance, upto)
    monkeypatch.setattr(commitments, "default_backend", lambda: "numpy")
    reference = commitments.Commitments._tail_clear(a, b, clearance, upto)
    assert compiled.any() and not compiled.all()
    assert np.array_equal(compiled, reference)
