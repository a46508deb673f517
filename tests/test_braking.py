"""Braking (safetime_env.braking) and the kernel's own offset: the discs hold the firmware's
braking paths, the offset path is certified never late, and the braking certificate is
never late and tight against brute force (issue 14)."""

from __future__ import annotations

import numpy as np
import pytest
from test_delay import W, firmware_paths

from safetime_env.braking import cone_stage, known_stages
from safetime_env.plans import poses_along, single_arc
from safetime_env.reachability import in_reachable_set
from safetime_env.safetime import safe_times

from geometry import segment_distance

V_MAX, RADIUS = 0.254, 0.05
BOX = np.array([[[0, 0], [1.5, 0]], [[1.5, 0], [1.5, 1.5]], [[1.5, 1.5], [0, 1.5]], [[0, 1.5], [0, 0]]], dtype=float)


def _scene(rng: np.random.Generator, plan: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = int(rng.integers(2, 7))
    poses = np.c_[rng.uniform(0.2, 1.3, (n, 2)), rng.uniform(-np.pi, np.pi, n)]
    if plan:
        k = int(rng.integers(1, 4))
        commands = np.stack([rng.uniform(-0.25, 0.25, (n, k)), rng.uniform(-3, 3, (n, k)),
                             rng.uniform(0, 0.8, (n, k))], axis=-1)
    else:
        commands = np.c_[rng.uniform(-0.25, 0.25, n), rng.choice([0.0, 1.0], n) * rng.uniform(-3, 3, n)]
    offset = rng.uniform(-0.06, 0.06, (n, 2)) * rng.choice([0.0, 1.0], (n, 1))
    return poses, commands, offset


def braking_scene(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    side = 1.2
    poses = np.c_[rng.uniform(0.1, side - 0.1, (n, 2)), rng.uniform(-np.pi, np.pi, n)]
    commands = np.c_[rng.uniform(-0.254, 0.254, n), rng.choice([0.0, 1.0], n, p=[0.2, 0.8]) * rng.uniform(-W, W, n)]
    walls = np.array([[[0, 0], [side, 0]], [[side, 0], [side, side]], [[side, side], [0, side]], [[0, side], [0, 0]]],
                     dtype=float)
    return poses, commands, walls


def braking_path(pose: np.ndarray, v: float, w: float, a: float, alpha: float, h: float) -> np.ndarray:
    """The firmware's braking from ``pose`` at ``(v, w)``: positions at each sub-step end until
    v is 0 (turning in place after that leaves the centre where it is)."""
    from safetime_env.unicycle import chord

    points, (x, y, th) = [], pose
    while v != 0:
        v = np.sign(v) * max(abs(v) - a * h, 0.0)
        w = np.sign(w) * max(abs(w) - alpha * h, 0.0)
        dx, dy, dth = chord(th, v, w, h)
        x, y, th = x + dx, y + dy, th + dth
        points.append((x, y))
    return np.array(points).reshape(-1, 2)


def test_own_offset_zero_is_the_default_bit_for_bit_and_the_backends_agree() -> None:
    rng = np.random.default_rng(3)
    kw = dict(v_max=V_MAX, w_max=W, radius=RADIUS, horizon=2.0, walls=BOX, own_margin=0.01, own_time_shift=0.1)
    gap = 0.0
    for trial in range(60):
        poses, commands, offset = _scene(rng, plan=trial % 2 == 1)
        for backend in ("numpy", "numba"):
            plain = safe_times(poses, commands, backend=backend, **kw)
            assert (safe_times(poses, commands, own_offset=np.zeros((len(poses), 2)), backend=backend, **kw)
                    == plain).all()
        a = safe_times(poses, commands, own_offset=offset, backend="numpy", **kw)
        b = safe_times(poses, commands, own_offset=offset, backend="numba", **kw)
        gap = max(gap, float(np.abs(a - b).max()))
    assert gap < 1e-12
    # two copies of a scene (scene_size) each get what they get alone
    poses, commands, offset = _scene(rng, plan=False)
    n = len(poses)
    alone = safe_times(poses, commands, own_offset=offset, backend="numpy", **kw)
    both = safe_times(np.vstack([poses, poses]), np.vstack([commands, commands]), scene_size=n,
                      own_offset=np.vstack([offset, offset]), backend="numpy", **kw)
    assert (both == np.r_[alone, alone]).all()


def test_own_offset_is_refused_when_malformed() -> None:
    poses, commands = np.zeros((2, 3)), np.zeros((2, 2))
    poses[1, 0] = 1.0
    kw = dict(v_max=V_MAX, w_max=W, radius=RADIUS, horizon=2.0)
    with pytest.raises(ValueError, match="own_offset must be None or have shape"):
        safe_times(poses, commands, own_offset=np.zeros(2), **kw)
    with pytest.raises(ValueError, match="own_offset must be finite"):
        safe_times(poses, commands, own_offset=np.full((2, 2), np.nan), **kw)
    with pytest.raises(ValueError, match="takes no own_offset"):
        safe_times(poses, commands, own_offset=np.ones((2, 2)), method="thesis", **kw)


def _first_contact_of_the_offset_point(poses, commands, offset, margin, shift, horizon) -> np.ndarray:
    """Brute force: the first time on a 5 ms grid at which the point ``offset`` ahead of robot
    i (its body frame, from its own path) comes within ``r_i + r_j + margin`` of a
    neighbour's set at ``mu + shift``, or within ``r_i + margin`` of a wall."""
    n = len(poses)
    mu = np.arange(0.0, horizon + 1e-9, 0.005)
    path = poses_along(poses, commands if commands.ndim == 3 else single_arc(commands), mu)  # (T, n, 3)
    c, s = np.cos(path[..., 2]), np.sin(path[..., 2])
    q = np.stack((path[..., 0] + c * offset[:, 0] - s * offset[:, 1],
                  path[..., 1] + s * offset[:, 0] + c * offset[:, 1]), axis=-1)
    first = np.full(n, horizon)
    for i in range(n):
        hit = segment_distance(q[:, i], BOX).min(axis=1) <= RADIUS + margin
        for j in range(n):
            if j != i:
                hit |= in_reachable_set(q[:, i], mu + shift, V_MAX, W, pose=poses[j], inflate=2 * RADIUS + margin)
        if hit.any():
            first[i] = mu[np.argmax(hit)]
    return first


@pytest.mark.parametrize("plan", [False, True])
def test_the_offset_path_is_certified_never_late_and_ignoring_the_offset_is_late(plan: bool) -> None:
    rng = np.random.default_rng(5 if plan else 4)
    late = ignored_late = 0
    for _ in range(25):
        poses, commands, offset = _scene(rng, plan)
        margin, shift = 0.01, 0.1
        first = _first_contact_of_the_offset_point(poses, commands, offset, margin, shift, 2.0)
        kw = dict(v_max=V_MAX, w_max=W, radius=RADIUS, horizon=2.0, walls=BOX, own_margin=margin,
                  own_time_shift=shift)
        certified = safe_times(poses, commands, own_offset=offset, **kw)
        late += int((certified > first + 0.005).sum())
        ignored_late += int((safe_times(poses, commands, **kw) > first + 0.005).sum())
    assert late == 0
    assert ignored_late > 0  # (the test can fail: the robot's own path is not the point's)


def _inside(points: np.ndarray, pose: np.ndarray, offset: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """(T, n): each point within ``radius`` of the body-frame point ``offset`` of ``pose``."""
    c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
    cx = pose[:, 0] + c * offset[:, 0] - s * offset[:, 1]
    cy = pose[:, 1] + s * offset[:, 0] + c * offset[:, 1]
    return np.hypot(points[..., 0] - cx, points[..., 1] - cy) <= radius + 1e-12


@pytest.mark.parametrize("max_delay,accel", [(0.0, (0.3, None)), (0.0, (0.5, 4.0)), (0.1, (0.3, 3.0)),
                                             (0.05, (1.0, 20.0))])
def test_the_braking_discs_hold_the_firmware_s_braking_paths(max_delay: float, accel: tuple) -> None:
    """Through the real firmware (random histories and deliveries, then a packet run to its
    deadline L): the braking from the deadline stays in the cone's disc (any velocity of
    the box) until it stops, and, when the velocity is known by then (settle <= L), each of
    its points is in a stage that lasts until it (known_stages); a stage shorter by a
    sub-step misses some point (the test can fail)."""
    _, tube, _, _, _, (track, tau, nominal, width) = firmware_paths(11, max_delay, accel, False)
    cone = tube.braking
    assert cone is not None and cone.n_stages == 1
    moving = tau[:, None] <= tube.brake_time[None, :] + 1e-9
    held = _inside(track, nominal, cone.offset[:, 0], width + cone.radius[:, 0])
    assert (held | ~moving).all()
    known, settle = tube.known_braking, tube.settle
    assert known is not None and settle is not None
    ready = settle <= 2.0  # (the deadline: L = 2 s after the stamp)
    assert ready.sum() > 20

    braking = tau[:, None] <= known.time[None, :, -1] + 1e-9

    def covered(shorten: float) -> np.ndarray:
        ok = np.zeros(track.shape[:2], dtype=bool)
        for s in range(known.n_stages):
            lasts = tau[:, None] <= known.time[None, :, s] - shorten + 1e-9
            ok |= lasts & _inside(track, nominal, known.offset[:, s], width + known.radius[:, s])
        return ok | ~braking | ~ready[None, :]

    assert covered(0.0).all()
    assert not covered(0.02).all()
    # and once the last stage is over the robot stands where it ended
    k_end = np.clip(np.rint(known.time[:, -1] / 0.02).astype(int) - 1, 0, None)
    end = track[k_end, np.arange(track.shape[1])]
    still = np.hypot(*(track[..., :2] - end[None, :, :2]).transpose(2, 0, 1)) <= 1e-12
    assert (still | braking | ~ready[None, :]).all()


@pytest.mark.parametrize("alpha", [None, 4.0])
def test_the_cone_disc_holds_braking_from_any_velocity_of_the_box(alpha: float | None) -> None:
    """Braking (the firmware's recurrence, braking_path) from velocities drawn in
    random boxes, their corners included, from headings up to the error bound off: every
    point in the cone's disc; at 0.9 of its radius some point is out (it is tight)."""
    rng = np.random.default_rng(2)
    a_max, h, n = 0.4, 0.02, 400
    lo = rng.uniform(-0.3, 0.3, n) * rng.choice([0.0, 1.0], n)
    v_range = np.sort(np.c_[lo, lo + rng.uniform(0, 0.3, n) * rng.choice([0.0, 1.0], n)], axis=1)
    w_lo = rng.uniform(-4, 4, n) * rng.choice([0.0, 1.0], n)
    w_range = np.sort(np.c_[w_lo, w_lo + rng.uniform(0, 3, n) * rng.choice([0.0, 1.0], n)], axis=1)
    heading = rng.choice([0.0, 0.05, 0.3], n)
    speed = np.abs(v_range).max(axis=1)
    d_b, t_b = speed ** 2 / (2 * a_max), np.where(speed > 0, speed / a_max + h, 0.0)
    cone = cone_stage(d_b, t_b, v_range, w_range, heading, alpha, h)
    worst = 0.0
    for i in range(n):
        for _ in range(6):
            corner = rng.random() < 0.5
            v = v_range[i, rng.integers(0, 2)] if corner else rng.uniform(*v_range[i])
            w = w_range[i, rng.integers(0, 2)] if corner else rng.uniform(*w_range[i])
            off = rng.choice([-1.0, 1.0, rng.uniform(-1, 1)]) * heading[i]
            path = braking_path(np.array([0.0, 0.0, off]), v, w, a_max, 1e6 if alpha is None else alpha, h)
            if len(path) == 0:
                continue
            assert len(path) * h <= t_b[i] + 1e-9
            gap = np.hypot(path[:, 0] - cone.offset[i, 0, 0], path[:, 1] - cone.offset[i, 0, 1]).max()
            assert gap <= cone.radius[i, 0], (i, v, w, gap, cone.radius[i, 0])
            worst = max(worst, gap / cone.radius[i, 0])
    assert worst > 0.9


def test_braking_safe_times_are_never_late_and_tight_against_brute_force() -> None:
    """The braking certificate from a known velocity (known_stages, 4 stages) against brute
    force: the latest start on a 20 ms grid from which the firmware's braking path stays
    clear of every neighbour's set at each of its instants and of the walls. Never later
    (the grid's step); median ratio >= 0.95 over the starts brute force puts past 0.2 s
    (measured 0.967 here at a_max = 0.3, 0.98-0.99 over 40 scenes at 0.3-1.0 m/s^2:
    /tmp-style sweeps in the closing note). The bounds for any velocity of a box (the cone,
    one disc; the apex disc of radius d_b) are never late either, and looser: medians 0.90
    and 0.88 here."""
    rng = np.random.default_rng(11)
    a_max, alpha, h, horizon = 0.3, 8.0, 0.02, 2.0
    ratios: dict[str, list[float]] = {"known": [], "cone": [], "disc": []}
    late = dict.fromkeys(ratios, 0)
    for _ in range(14):
        n = int(rng.integers(2, 5))
        poses, commands, walls = braking_scene(rng, n)
        speed = np.abs(commands[:, 0])
        d_b = speed ** 2 / (2 * a_max)
        t_b = np.where(speed > 0, speed / a_max + h, 0.0)
        kw = dict(v_max=V_MAX, w_max=W, radius=RADIUS, horizon=horizon, walls=walls)
        pinned = np.c_[commands[:, 0], commands[:, 0]], np.c_[commands[:, 1], commands[:, 1]]
        found = {"disc": safe_times(poses, commands, own_margin=d_b, own_time_shift=t_b, **kw)}
        for name, stages in (("known", known_stages(commands, a_max, alpha, h, np.zeros(n))),
                             ("cone", cone_stage(d_b, t_b, *pinned, np.zeros(n), alpha, h))):
            found[name] = np.min([safe_times(poses, commands, own_margin=stages.radius[:, s],
                                             own_offset=stages.offset[:, s], own_time_shift=stages.time[:, s], **kw)
                                  for s in range(stages.n_stages)], axis=0)
        for i in range(n):
            latest = horizon
            for s in np.arange(0.0, horizon + 1e-9, h):
                start = poses_along(poses[i:i + 1], single_arc(commands[i:i + 1]), np.array(s))[0]
                path = np.vstack([start[None, :2], braking_path(start, *commands[i], a_max, alpha, h)])
                tau = s + np.arange(len(path)) * h
                hit = segment_distance(path[None], walls).min() <= RADIUS or any(
                    in_reachable_set(path, tau, V_MAX, W, pose=poses[j], inflate=2 * RADIUS).any()
                    for j in range(n) if j != i)
                if hit:
                    latest = s
                    break
            for name, times in found.items():
                late[name] += int(times[i] > latest + h)
                if latest > 0.2:
                    ratios[name].append(times[i] / latest)
    assert late == dict.fromkeys(ratios, 0)
    median = {name: float(np.median(r)) for name, r in ratios.items()}
    assert median["known"] >= 0.95, median
    assert median["known"] > median["cone"] >= median["disc"], median


def test_the_known_braking_is_that_of_the_arc_that_runs() -> None:
    """A plan whose first arc lasts 0 s runs its second arc (the firmware skips empty arcs):
    the known-velocity stages are braking from that arc's command (a review found them taken
    from the empty first arc, which claimed no braking at all)."""
    from safetime_env.delay import Tube

    plans = np.array([[[0.0, 0.0, 0.0], [0.1, 0.5, np.inf]], [[0.1, 0.5, np.inf], [0.0, 0.0, 0.0]]])
    tube = Tube.of(plans, np.zeros((2, 4)), 0.0, 0.3, 3.0, 0.02)
    known = tube.known_braking
    assert known is not None
    direct = known_stages(np.array([[0.1, 0.5]]), 0.3, 3.0, 0.02, tube.growth[:1] * 0.0)
    for robot in (0, 1):  # (the same path; the radius grown by the tube's heading error)
        np.testing.assert_allclose(known.offset[robot], direct.offset[0])
        np.testing.assert_allclose(known.time[robot], direct.time[0])
        assert (known.radius[robot] >= direct.radius[0]).all()
    assert known.time[0, -1] > 0.3  # braking from 0.1 m/s at 0.3 m/s^2 takes about 0.35 s
