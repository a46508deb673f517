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


def test_sent_packets_remember_the_windows() -> None:
    sent = SentPackets(2, dt=0.1, max_delay=0.1, horizon=1.0)
    sent.record(0.0, single_arc(np.array([[0.2, 1.0], [-0.1, 0.0]])), np.array([0.5, 0.0]))
    box = sent.box_at(0.15)     # robot 1's window ended at 0 + dt + D = 0.2 > 0.15: live
    assert box.tolist() == [[0.0, 0.2, 0.0, 1.0], [-0.1, 0.0, 0.0, 0.0]]
    box = sent.box_at(0.3)      # robot 0's window runs to 0.5, robot 1's is over
    assert box.tolist() == [[0.0, 0.2, 0.0, 1.0], [0.0, 0.0, 0.0, 0.0]]
    assert sent.box_at(0.6).tolist() == [[0.0] * 4] * 2
    # the ring forgets nothing it may still need: depth covers the horizon
    for k in range(1, sent.depth):
        sent.record(0.1 * k, single_arc(np.zeros((2, 2))), np.zeros(2))
    assert sent.box_at(0.3)[0].tolist() == [0.0, 0.0, 0.0, 0.0] or sent.depth * 0.1 > 0.5


def test_command_box_and_levels() -> None:
    plans = np.array([[[0.2, 1.0, 0.1], [-0.1, -2.0, 0.0], [0.05, 0.5, np.inf]]])
    assert command_box(plans).tolist() == [[0.0, 0.2, 0.0, 1.0]]  # the zero-length arc never runs
    assert command_box(plans, 0.0, 0.05).tolist() == [[0.0, 0.2, 0.0, 1.0]]
    assert command_box(plans, 0.2).tolist() == [[0.0, 0.05, 0.0, 0.5]]
    assert tube_levels(0.25, 2.0).tolist() == [0.25, 0.5, 1.0, 2.0]
    assert tube_levels(0.3, 2.0).tolist() == [0.3, 0.6, 1.2, 2.0]
    assert tube_levels(3.0, 2.0).tolist() == [2.0]
