"""Where a braking robot can be (E12, issue 14): discs in its body frame that hold its
braking path, stage by stage, for the safe-time kernel's ``own_offset`` / ``own_margin`` /
``own_time_shift`` (:func:`safetime_env.safetime.safe_times`).

With bounded acceleration (the scenario's ``a_max``, ``alpha_max``; the firmware's
*Inertia*) a robot that stops brakes: from a velocity ``(v, omega)`` its speed falls by
``a_max h`` per sub-step of length ``h`` (and its turn rate by ``alpha_max h``, or at once
without ``alpha_max``), each sub-step run on a chord arc, until ``v = 0``. The safe time
means *the time by which braking must start* (:mod:`safetime_env.delay`, point 3). A stage
of braking is a disc, centre ``offset`` (m, ``[forward, left]`` in the body frame of the
pose where braking starts) and ``radius``, that holds every point of the braking path up to
``time`` seconds after braking began. The certificate of a stage checks the point
``offset`` ahead of the robot's path at ``mu``, inflated by ``radius``, against each
neighbour's set at ``mu + time`` (the sets grow with time, so that set holds the neighbour
at every moment of the stage); braking from any ``mu`` before the smallest of the stages'
safe times is then clear.

Two bounds:

* :func:`cone_stage`, for any velocity the robot may have (the host does not know which
  packet arrived, E7: a box of velocities, 0 included). If no velocity of the box moves
  backwards, every step of the path heads within ``[theta, theta + Phi]`` of the heading
  ``theta`` at the braking start (``Phi``: the most it turns while it still moves; the
  sign of ``omega`` if the box has one), so the path lies in the cone of those directions,
  at most the braking distance ``d_b = V^2 / (2 a)`` from its apex (it moves along a path of
  that length at most; a sum of vectors in a convex cone stays in it). With a heading error
  ``b`` (the tube's) the cone's half-angle is ``gamma = Phi / 2 + b`` (``Phi + b`` round
  ``theta`` if ``omega``'s sign is unknown); the disc of centre ``delta = d_b / (2 cos
  gamma)`` along its axis and radius ``delta`` holds the cone's sector of radius ``d_b``
  (its apex and both ends of its arc are ``delta`` away) for ``gamma < 90 deg``; from
  ``gamma = 60 deg`` on it is no smaller than the disc of radius ``d_b`` round the apex,
  which is used instead. Backwards, the same behind. One stage, until
  ``t_b = V / a + h``; no tighter than the apex disc of radius ``d_b`` for a robot moving
  away from a neighbour (a slow robot brakes near its apex, while the neighbour's set grows
  for ``t_b``).
* :func:`known_stages`, for a robot whose velocity at the braking start is known (a single
  command whose ramp has ended, :attr:`safetime_env.delay.Tube.settle`): the host computes
  the firmware's braking path itself, sub-step by sub-step, cuts it into ``STAGES`` pieces
  of consecutive sub-steps and encloses each: the piece's sub-step ends, plus half a
  sub-step's chord (a point of a chord arc is within half its length of an end), in the
  disc round the middle of their bounding box; with a heading error ``b`` every disc
  grows by ``2 |c| sin(b / 2)`` (turning it by up to ``b`` moves its centre by at most
  that). A stage ends with its last sub-step. Braking starts at a sub-step start, so the
  ``k``-th braking sub-step ends ``k h`` after it.

Version history: v0 (initial, issue 14).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["STAGES", "BrakingStages", "cone_stage", "known_stages"]

#: The pieces :func:`known_stages` cuts a braking path into (each one more kernel call).
STAGES = 4

#: Slack added to every radius (m): the host's arithmetic is not the firmware's, bit for bit.
RADIUS_SLACK = 1e-9


@dataclass(frozen=True)
class BrakingStages:
    """Per robot, ``m`` discs that hold its braking path: stage ``s`` up to ``time[:, s]``
    seconds after braking starts, within ``radius[:, s]`` (m) of the point ``offset[:, s]``
    (m, ``[forward, left]`` in the body frame of the braking start's nominal pose)."""

    offset: np.ndarray  # (N, m, 2)
    radius: np.ndarray  # (N, m)
    time: np.ndarray    # (N, m)

    @property
    def n_stages(self) -> int:
        """m, the number of stages."""
        return int(self.radius.shape[1])


def cone_stage(brake_distance: np.ndarray, brake_time: np.ndarray, v_range: np.ndarray, w_range: np.ndarray,
               heading: np.ndarray, alpha_max: float | None, h: float) -> BrakingStages:
    """One stage for any velocity in the ranges (module docstring): ``brake_distance``,
    ``brake_time`` (N,) from the fastest one; ``v_range``, ``w_range`` (N, 2) ``[lo, hi]``
    of the velocities the robot may run when braking starts; ``heading`` (N,) rad, the
    error bound of its heading about the nominal's; ``alpha_max`` (None: the turn rate
    drops to 0 at once); ``h`` the sub-step (s)."""
    turn = np.maximum(np.abs(w_range[:, 0]), np.abs(w_range[:, 1]))
    if alpha_max is None:
        phi = np.zeros_like(turn)  # (the first braking sub-step already runs omega = 0)
    else:
        # it turns at most |omega| - alpha_max tau while it moves (tau <= t_b)
        phi = np.minimum(turn * brake_time, turn * turn / (2.0 * alpha_max))
    forward = v_range[:, 0] >= 0.0
    backward = v_range[:, 1] <= 0.0
    one_way = forward | backward
    w_sign = np.where(w_range[:, 0] >= 0.0, 1.0, np.where(w_range[:, 1] <= 0.0, -1.0, 0.0))
    half = np.where(w_sign != 0.0, 0.5 * phi, phi) + heading
    axis = w_sign * 0.5 * phi
    cone = one_way & (half < math.pi / 3.0)
    cos_half = np.cos(np.where(cone, half, 0.0))
    delta = np.where(cone, brake_distance / (2.0 * cos_half), 0.0)
    radius = np.where(cone, delta, brake_distance) + np.where(brake_distance > 0.0, RADIUS_SLACK, 0.0)
    direction = np.where(backward & ~forward, -1.0, 1.0) * delta
    offset = np.stack((direction * np.cos(axis), direction * np.sin(axis)), axis=1)
    return BrakingStages(offset[:, None, :], radius[:, None], brake_time[:, None].copy())


def known_stages(commands: np.ndarray, a_max: float, alpha_max: float | None, h: float, heading_error: np.ndarray,
                 stages: int = STAGES) -> BrakingStages:
    """``stages`` stages of the firmware's braking from the velocities ``commands`` (N, 2)
    exactly (module docstring), with the heading error bound ``heading_error`` (N,) rad; ``a_max``
    > 0, ``alpha_max`` (None: omega drops to 0 at once), ``h`` the sub-step (s). A robot
    that does not move (v = 0) has zero stages (it stays where it is)."""
    n = commands.shape[0]
    v = commands[:, 0].astype(float)
    w = commands[:, 1].astype(float)
    speed = np.abs(v)
    n_sub = int(math.ceil(float(speed.max(initial=0.0)) / (a_max * h) * (1.0 + 1e-12))) + 1
    # the braking path in the body frame at the sub-step ends, as the firmware runs it: the
    # k-th braking sub-step at |v| - k a h (and |omega| - k alpha h, or 0), on its chord arc
    k = np.arange(1, n_sub + 1)[None, :]
    vk = np.sign(v)[:, None] * np.maximum(speed[:, None] - k * (a_max * h), 0.0)              # (N, M)
    if alpha_max is None:
        wk = np.zeros_like(vk)
    else:
        wk = np.sign(w)[:, None] * np.maximum(np.abs(w)[:, None] - k * (alpha_max * h), 0.0)
    half = 0.5 * wk * h
    chord = vk * h * np.sinc(half / math.pi)
    heading = np.cumsum(wk * h, axis=1) - wk * h                                                # before each
    x = np.zeros((n, n_sub + 1))
    y = np.zeros((n, n_sub + 1))
    x[:, 1:] = np.cumsum(chord * np.cos(heading + half), axis=1)
    y[:, 1:] = np.cumsum(chord * np.sin(heading + half), axis=1)
    # braking sub-steps until v = 0 (the last one runs at 0: it ends where the one before did)
    steps = np.where(speed > 0.0, np.count_nonzero(vk != 0.0, axis=1) + 1, 0)
    offset = np.zeros((n, stages, 2))
    radius = np.zeros((n, stages))
    time = np.zeros((n, stages))
    index = np.arange(n_sub + 1)[None, :]
    chord_slack = 0.5 * speed * h
    for s in range(stages):
        lo = (s * steps) // stages
        hi = -((-(s + 1) * steps) // stages)  # ceil
        inside = (index >= lo[:, None]) & (index <= hi[:, None])
        x_lo = np.where(inside, x, np.inf).min(axis=1)
        x_hi = np.where(inside, x, -np.inf).max(axis=1)
        y_lo = np.where(inside, y, np.inf).min(axis=1)
        y_hi = np.where(inside, y, -np.inf).max(axis=1)
        cx, cy = 0.5 * (x_lo + x_hi), 0.5 * (y_lo + y_hi)
        far = np.where(inside, np.hypot(x - cx[:, None], y - cy[:, None]), 0.0).max(axis=1)
        turned = 2.0 * np.hypot(cx, cy) * np.sin(np.minimum(heading_error, math.pi) / 2.0)
        moves = steps > 0
        offset[:, s, 0] = np.where(moves, cx, 0.0)
        offset[:, s, 1] = np.where(moves, cy, 0.0)
        radius[:, s] = np.where(moves, far + chord_slack + turned + RADIUS_SLACK, 0.0)
        time[:, s] = np.where(moves, hi * h, 0.0)
    return BrakingStages(offset, radius, time)
