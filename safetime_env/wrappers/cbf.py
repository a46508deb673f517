"""Barrier-certificate filter on unicycle commands (Wang, Ames and Egerstedt 2017), sound
for sampled-data commands and robust to robots that secretly stopped (E7 in docs/errata.md, E8).

The thesis assumes (Definition 15, Eqs 43-44) that the host's controller keeps robots that
do receive their commands clear of each other, of stopped robots and of walls. A learned
policy does not; this filter makes any command meet it. It is a pure function of what the
host knows (E7): tracked poses, the commands about to be sent, radii, walls, limits.

=====================  =======================================================================
argument               meaning
=====================  =======================================================================
``poses``              (N, 3) tracked ``[x, y, phi]`` at the sample time ``t_k``
``commands``           (N, 2) nominal ``[v, omega]`` (m/s, rad/s), to be held for ``dt``
``radii``              scalar or (N,) robot radii (m)
``walls``              ``None`` or (M, 2, 2) static segments ``[[x0, y0], [x1, y1]]``
``wall_radius``        half thickness of the walls (m, default 0): each wall is the capsule
                       of this radius around its segment, added to ``D_w``
``v_max, w_max``       speed limits, scalars or (N,) (robot i's at index i: mixed teams, below); the
                       output always satisfies ``|v_i| <= v_max_i, |omega_i| <= w_max_i``
``dt``                 host period (s): the command is held as a constant arc for this long
``params``             :class:`BarrierParams`
=====================  =======================================================================

==========================  ========  ===============================================================
:class:`BarrierParams`      default   meaning
==========================  ========  ===============================================================
``gamma``                   2.5       class-K gain (1/s); needs ``gamma * dt <= 1``
``lookahead``               0.05      ``l``: look-ahead distance (m) of the controlled point
``safety_margin``           0.01      extra centre distance (m) between robots (tracking error, ...)
``wall_margin``             0.005     extra centre distance (m) from walls
``neighbour_radius``        ``None``  look-ahead pairs within this distance get constraints
                                      (cKDTree); ``None``: the smallest sound value,
                                      ``D_max + 2 s dt`` (a smaller one is refused)
``solver``                  "active   ``"active_set"`` (exact 2-variable solver below) or ``"osqp"``
                            _set"``
``body_rate``               0.5       ``beta`` in (0, 1): share of its clearance a robot outside the
                                      safe set may use up per period (point 6)
``body_margin``             1e-6      centre distance (m) the body rows keep beyond the radii
``position_error``          0         bound (m) on a tracked position's error (point 6; set by
                                      ``with_tracking_noise``)
``heading_error``           0         bound (rad) on a tracked heading's error (likewise)
==========================  ========  ===============================================================

Returns ``(filtered (N, 2), FilterReport)``. ``FilterReport``: ``active`` (N,) the command
was changed; ``correction`` (N,) ``||(dv / v_max_i, domega / w_max_i)||``; ``failed`` (N,) the
robot's problem was infeasible (or the solver failed) and the defined fallback, stop, was
sent; ``n_constraints`` the number of barrier constraints assembled (a robot pair counts
twice, once per robot's half; a robot-wall pair once); ``clearance`` (N,) the smallest
``||p_i - p_j|| - D_ij`` or ``dist(p_i, wall) - D_w`` over the constraints found (m,
``inf`` if none); ``recovering`` (N,) the robot started the period outside the safe set
(some ``h < 0``: its body rows applied, points 6-7).

Formulation
-----------
Look-ahead point ``p_i = z_i + l e(phi_i)``, ``e = (cos, sin)``, ``e_perp = (-sin, cos)``.
Its velocity is ``u_i = v e + l omega e_perp`` (so ``v = u . e``, ``omega = u . e_perp / l``:
the unicycle -> single-integrator map of Wang, Ames and Egerstedt);
the decision variable is the normalized command ``x = (v / v_max, omega / w_max)`` in the box
``[-1, 1]^2`` (the speed limits, linear), and the objective is ``||x - x_nom||^2``.

Barriers: ``h_ij = ||p_i - p_j||^2 - D_ij^2`` with ``D_ij = r_i + r_j + 2 l + safety_margin``
(the look-ahead disc of radius ``r + l`` covers the robot), and for a wall segment with
closest point ``c``: ``h_iw = ||p_i - c||^2 - D_w^2``, ``D_w = r_i + l + wall_margin +
wall_radius``.

Split responsibility (E7): the host cannot know whether robot j executes its command, is
stopped, or runs an old one, so robot i alone must keep its own share of every barrier,
``sigma = 1/2`` for a robot pair (each takes its half) and ``1`` for a wall. With
``d = p_i - p_j`` (or ``p_i - c``), ``n = d / ||d||`` and ``Delta p_i(tau)`` the true motion
of ``p_i`` over ``tau`` seconds of the held command, the requirement is

    (S)   2 d . Delta p_i(tau) / tau  >=  -gamma sigma h      for every tau in (0, dt].

Each robot's problem is then separate: 2 variables, the 4 box rows and 4 rows per barrier
(below). All of them are still solved in one vectorized call.

Discrete-time soundness (the continuous CBF condition at ``t_k`` is not enough)
---------------------------------------------------------------------------------
Commands are held for ``dt`` as constant arcs (Eq 41), not fed back continuously; at
``omega = 2 pi`` rad/s the heading turns 72 degrees in one 0.2 s period.

1. Exact motion. Under a constant ``(v, omega)`` the look-ahead point moves by
   ``Delta p(tau) = tau sinc(a) R(a) u`` with ``a = omega tau / 2`` (the chord form of
   :mod:`safetime_env.unicycle`, applied to ``p``). Writing ``R(a) u = cos(a) u + sin(a) J u``
   (``J`` the quarter turn, ``J u = -l omega e + v e_perp``) and ``y = n . u``:

       n . Delta p / tau = sinc(2a) y  -  (n . e) l (2 / tau) sin(a)^2  +  (n . e_perp) v sin(a)^2 / a.

2. Linear lower bound. ``sinc(2a)`` lies in ``[kappa, 1]`` with ``kappa = sinc(w_max dt)``
   (sinc decreases up to 4.49 rad), so the first term is ``>= min(y, kappa y)``; the second
   is ``>= 0`` if the obstacle is ahead (``n . e <= 0``), otherwise ``>= -(n . e) l w_max
   (dt / 2) |omega|`` as ``sin(a)^2 <= a^2``; ``|sin(a)^2 / a| <= |a|`` bounds the third by
   ``|n . e_perp| v_max (dt / 2) |omega|``. Hence, for every ``tau in (0, dt]``,

       n . Delta p / tau  >=  min(y, kappa y) - c |omega / w_max|,
       c = (max(n . e, 0) l w_max + |n . e_perp| v_max) w_max dt / 2,

   a concave function of ``x``: requiring it ``>= -gamma sigma h / (2 ||d||)`` is exactly 4
   linear rows, and implies (S). (A robot turning in place with the obstacle straight
   ahead pays nothing: the true motion moves ``p`` away.)

3. Invariance over the whole period. Dropping a square, ``h(t_k + tau) = ||d + Delta p_i -
   Delta p_j||^2 - D^2 >= h + 2 d . Delta p_i - 2 d . Delta p_j >= (1 - gamma tau) h`` by (S)
   for both robots; this is ``>= 0`` for every ``tau in [0, dt]`` when ``h >= 0`` and
   ``gamma dt <= 1`` (the discrete-time CBF ``h(k+1) >= (1 - gamma dt) h(k)``, holding
   between samples too). If j secretly stopped, ``Delta p_j = 0`` and i's half alone gives
   ``h(t_k + tau) >= (1 - gamma tau / 2) h >= 0``. For a wall, the segment lies in the
   half-plane behind ``c`` with normal ``n``, so the distance to it after the move is at
   least ``||d|| + n . Delta p`` and the same bound follows with ``sigma = 1``.

4. Robots. ``||z_i - z_j|| >= ||p_i - p_j|| - 2 l >= r_i + r_j + safety_margin`` and the wall
   distance of ``z_i`` is ``>= r_i + wall_margin`` at every instant, not only at samples.

5. Pruning and feasibility. Look-ahead points move at most ``s dt`` per period, ``s =
   sqrt(v_max^2 + l^2 w_max^2)``, so pairs farther apart than ``D + 2 s dt`` (walls: ``D_w +
   s dt``) keep ``h > 0`` and are skipped (a smaller ``neighbour_radius`` is refused).
   Stopping (``x = 0``) satisfies every row whose ``h >= 0``: the problem is feasible
   whenever the state is in the safe set ``{h >= 0}``.

Outside the safe set (E10: the composition with open-loop runs)
----------------------------------------------------------------
Points 3-4 need ``h >= 0`` at the sample. The rest of the loop does not promise it: a robot
whose packets are lost runs open-loop under its safe time, which keeps its *body* clear of
every set its neighbours can reach, not its look-ahead point (a robot may end an open-loop
run with its look-ahead point inside ``D_w`` of a wall); tracking error and starts do the
same. From ``h < 0`` the rows above only ask ``h`` to grow at rate ``gamma``; they say
nothing about the bodies (the look-ahead point can move away while the body, turning,
moves in) and may be infeasible. So every barrier with ``h < 0`` adds two guarantees of its
own, on the robots' centres ``z``:

6. Body rows. Let ``b = z_i - z_j`` (a wall: ``z_i`` minus its segment's point closest to
   ``z_i``), ``m = b / ||b||``, ``B`` the centre distance to keep (``r_i + r_j +
   body_margin + 2 position_error``; a wall: ``r_i + wall_radius + body_margin +
   position_error``) and ``c = max(||b|| - B, 0)`` the clearance beyond it. Over ``tau``
   seconds of the held arc the centre moves by ``Delta z = v tau sinc(a) R(a) e`` (``a =
   omega tau / 2``): its direction is within ``A = w_max dt / 2 + heading_error`` (at
   most pi) of the tracked heading ``e``, its length at most ``|v| tau``. With ``theta``
   the angle between ``m`` and ``e``, forward motion approaches at most at ``v q_f``,
   ``q_f = max(0, -cos(min(pi, theta + A)))``, backward motion at ``|v| q_b``, ``q_b =
   max(0, cos(max(0, theta - A)))``. The rows

       -beta sigma c / (dt q_b)  <=  v  <=  beta sigma c / (dt q_f)      (beta = body_rate < 1)

   give ``m . Delta z_i(tau) >= -beta sigma c`` for every ``tau in (0, dt]``. Since
   ``||x|| >= m . x`` for any unit ``m``, ``||b + Delta z_i - Delta z_j|| >= ||b|| + m .
   Delta z_i - m . Delta z_j >= B + (1 - beta) c`` when both robots keep their halves
   (``sigma = 1/2``), and more if j secretly stopped; a wall lies behind the half-plane
   through its closest point, so the same bound holds with ``sigma = 1``. The bodies keep
   more than ``B`` at every instant, from every collision-free state, whatever the
   look-ahead points do; the clearance beyond ``B`` shrinks at most by the factor ``1 -
   beta`` per period, so it never reaches ``body_margin`` by rounding. Turning in place
   (``v = 0``) always meets them: a robot can always turn its way out. A tracked position
   off by ``position_error`` changes ``||b||`` by at most that much per robot (in ``B``),
   and ``m`` may be any unit vector in the bound; a tracked heading off by
   ``heading_error`` is in ``A``.

7. Two problems. First the full problem: every row above, with the rate rows of a
   violated barrier written for the distance instead of ``h`` (``-gamma sigma h / (2
   ||d||)`` grows without bound as ``||d|| -> 0``): ``n . Delta p / tau >= min(gamma sigma
   (D + 1 mm - ||d||), sigma s / 4)``, so that the look-ahead point gets back over ``D`` in
   finitely many periods at no more than a quarter of its top speed ``s`` (the command
   closest to the nominal that leads back into the safe set). If it is infeasible (boxed
   in on two sides) or a violated barrier has coincident look-ahead points (no normal),
   the relaxed problem: the violated barriers keep their body rows only (safety needs no
   more; a rate row "do not get deeper" would forbid a queue of robots closer than ``D``
   to creep on, since each must assume the one ahead may have stopped). ``x = 0`` meets
   every row of the relaxed problem, so it is always feasible: no robot is frozen by an
   infeasible filter, and the stop fallback (``FilterReport.failed``) is left for a
   solver that fails. Robots that start a period outside the safe set are reported in
   ``FilterReport.recovering``.

8. Two speed bands. Point 2 bounds the bilinear term ``(n . e_perp) v sin(a)^2 / a`` by
   ``|n . e_perp| v_max |a|``; at a large ``w_max dt`` (2.2 rad at ``dt = 0.35`` s) that
   bound exceeds what turning gains, and a robot whose look-ahead point is at a wall's
   barrier, asked to turn away from it, is held still although turning in place is
   safe. Restricted to ``|v| <= SLOW v_max`` (``SLOW = 0.1``) the same derivation gives
   ``c`` with ``SLOW v_max`` in place of ``v_max``: a second sound problem whose feasible
   set contains slow turns. Each problem is solved over both bands (the band's box
   ``|x1| <= SLOW`` is two more rows); the command closest to the nominal wins (the full
   band on a tie), and a nominal that meets either band is kept as it is.

9. Per-robot limits (mixed teams). Robot i's problem is its own (split responsibility),
   so everything in it is robot i's: the box ``|v| <= v_max_i``, ``|omega| <= w_max_i``
   (``x`` normalized by them), ``kappa_i = sinc(w_max_i dt)`` and ``c`` of point 2 with
   ``v_max_i``, ``w_max_i``, the body rows' ``v_max_i`` and sweep ``A_i = w_max_i dt / 2 +
   heading_error`` (point 6), the recovery speed ``s_i / 4`` (point 7). Nothing in it
   depends on robot j's limits: points 3 and 6 only need each robot to keep its own half,
   which j's own problem does with j's limits. Only the pruning looks at both: a pair's
   look-ahead points close at most by ``(s_i + s_j) dt`` per period, so the neighbour
   search uses ``D_max + 2 max_k s_k dt`` (the team's largest ``s``) and a wall is kept
   within ``D_w + s_i dt`` of robot i. Scalars are repeated per robot, with the derived
   values computed by the scalar formulas, so a scalar and an array filled with it give
   the same output bit for bit (tested, both paths).

Solvers. ``"osqp"`` stacks the robots whose nominal command violates a row into ONE
block-diagonal sparse QP, built from index arrays, and calls OSQP (if the joint problem
fails, e.g. one robot is infeasible, those robots are re-solved alone to isolate them).
``"active_set"`` solves the same problems exactly, all robots at once: the minimizer of a
strictly convex quadratic over a polygon is the projection onto one row or a vertex of two
(the nominal is infeasible), and one of its active rows is violated by the nominal, so it
builds those candidates, sorts them by distance and returns the first feasible one. It was
written by hand because it is faster and exact: at N = 20 robots in a crowded box it takes
a fraction of OSQP's time (``benchmarks/bench_shield.py`` measures both, ``tests/test_cbf.py``
cross-checks them; compiled with numba when the ``fast`` extra is installed), and
OSQP, iterative, fails to converge on the tiny feasible cones of robots wedged at a barrier
(it then falls back to stop; the active set returns the true, nearly-stopped optimum).
Robots whose nominal command satisfies every row are returned bit for bit.

Compiled path. With numba installed (the ``fast`` extra; ``SAFETIME_BACKEND`` picks, see
:func:`safetime_env.backend.default_backend`) the ``"active_set"`` filter runs as one
compiled pass per robot (``wrappers/_cbf_jit.py``): the same barriers, the same rows in the
same order, the same candidates. Its output equals the NumPy path's bit for bit on the
tested states (``tests/test_cbf.py`` runs every test on both); ``"osqp"`` stays NumPy.

Size (about 1,000 lines, one concept): a quarter of it is the derivation above, the rest the
rows of one QP (robot pairs, walls, body rows, recovery rows), its relaxations and the
NumPy solver that the compiled twin (:mod:`safetime_env.wrappers._cbf_jit`) must match
bit for bit; the rows are only meaningful together.

Version history: v0 (initial); v1: the compiled path, ``wall_radius``; v2: sound and
feasible from every collision-free state (body rows and the relaxed problem, points 6-7;
``FilterReport.recovering``; ``failed`` only when a solver fails), two speed bands (point 8),
``scene_size``; v3: per-robot limits (``v_max``, ``w_max`` scalar or (N,), point 9).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Literal, NamedTuple, TypeGuard

import numpy as np
from numpy.typing import ArrayLike

from safetime_env._checks import as_real_array, as_walls, fields_from_dict, is_real
from safetime_env.backend import default_backend
from safetime_env.host import TRACKING_SIGMAS
from safetime_env.neighbours import check_scene_size, scene_pairs, scene_tree_pairs

__all__ = ["BarrierParams", "FilterReport", "barrier_filter", "SOLVERS"]

SOLVERS = ("active_set", "osqp")

# Row feasibility tolerance in normalized units (rows are scaled so that |a| ~ v_max);
# a violation this small is far below any distance margin.
_TOL = 1e-13
# |h| (m^2) below which a negative barrier value is rounding, not a violation.
_H_ROUND = 1e-9
# How far (m) beyond D a robot outside the safe set aims its look-ahead point, and the
# largest recovery speed asked of it, as a fraction of the point's top speed (point 7).
_OVERSHOOT = 1e-3
_RECOVERY_SPEED = 0.25
# The slow band |v| <= _SLOW v_max (point 8): where a large w_max dt makes the full band's
# bound on the bilinear v omega term block turning, the slow band still lets a robot turn.
_SLOW = 0.1
# Active-set solver: candidates per robot per chunk (memory), candidates per check block.
_CHUNK = 200_000
_BLOCK = 16


def _is_finite_real(value: object) -> TypeGuard[float]:
    return is_real(value) and math.isfinite(value)


@dataclass(frozen=True)
class BarrierParams:
    """Parameters of :func:`barrier_filter` (see the module docstring)."""

    gamma: float = 2.5
    lookahead: float = 0.05
    safety_margin: float = 0.01
    wall_margin: float = 0.005
    neighbour_radius: float | None = None
    solver: str = "active_set"
    body_rate: float = 0.5
    body_margin: float = 1e-6
    position_error: float = 0.0
    heading_error: float = 0.0

    def __post_init__(self) -> None:
        for name in ("gamma", "lookahead"):
            value = getattr(self, name)
            if not (_is_finite_real(value) and value > 0):
                raise ValueError(f"{name} must be a finite positive number, got {value!r}")
        for name in ("safety_margin", "wall_margin", "body_margin", "position_error", "heading_error"):
            value = getattr(self, name)
            if not (_is_finite_real(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if not (_is_finite_real(self.body_rate) and 0.0 < self.body_rate < 1.0):
            raise ValueError(f"body_rate must be a number in (0, 1), got {self.body_rate!r}")
        if self.neighbour_radius is not None and not (
            _is_finite_real(self.neighbour_radius) and self.neighbour_radius > 0
        ):
            raise ValueError(f"neighbour_radius must be None or positive, got {self.neighbour_radius!r}")
        if self.solver not in SOLVERS:
            raise ValueError(f"solver must be one of {SOLVERS}, got {self.solver!r}")

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> BarrierParams:
        """Build from a mapping; unknown keys are an error that names them."""
        return fields_from_dict(cls, d)

    def with_tracking_noise(self, position_std: float, heading_std: float = 0.0, sigmas: float = TRACKING_SIGMAS,
                            ) -> BarrierParams:
        """Margins grown for tracking noise: ``e = sigmas (position_std + lookahead
        heading_std)`` bounds the error of a tracked look-ahead point (a heading off by d
        moves it by l d); ``safety_margin`` grows by ``2 e`` (both robots), ``wall_margin``
        by ``e``; the recovery rows' error bounds ``position_error`` and ``heading_error``
        grow by ``sigmas position_std`` and ``sigmas heading_std``. Returns ``self`` when
        there is no noise."""
        position, heading = float(sigmas) * float(position_std), float(sigmas) * float(heading_std)
        extra = position + self.lookahead * heading
        if extra == 0.0:
            return self
        return dataclasses.replace(self, safety_margin=self.safety_margin + 2.0 * extra,
                                   wall_margin=self.wall_margin + extra,
                                   position_error=self.position_error + position,
                                   heading_error=self.heading_error + heading)

    def pair_distance(self, r_i: ArrayLike, r_j: ArrayLike) -> np.ndarray:
        """``D_ij``: smallest look-ahead distance between two robots (m)."""
        return np.asarray(r_i) + np.asarray(r_j) + 2.0 * self.lookahead + self.safety_margin

    def wall_distance(self, r_i: ArrayLike) -> np.ndarray:
        """``D_w``: smallest look-ahead distance from a wall (m)."""
        return np.asarray(r_i) + self.lookahead + self.wall_margin

    def body_pair_distance(self, r_i: ArrayLike, r_j: ArrayLike) -> np.ndarray:
        """Smallest centre distance the recovery rows keep between two robots (m):
        ``r_i + r_j + body_margin + 2 position_error``."""
        return np.asarray(r_i) + np.asarray(r_j) + (self.body_margin + 2.0 * self.position_error)

    def body_wall_distance(self, r_i: ArrayLike, wall_radius: float = 0.0) -> np.ndarray:
        """Smallest centre distance the recovery rows keep from a wall segment (m):
        ``r_i + wall_radius + body_margin + position_error``."""
        return np.asarray(r_i) + (wall_radius + self.body_margin + self.position_error)

    def heading_sweep(self, w_max: float, dt: float) -> float:
        """``A``: how far (rad) the direction of a robot's displacement can turn from its
        tracked heading within one period: ``w_max dt / 2`` (the chord of an arc turns by
        half the arc's angle) plus ``heading_error``, at most pi."""
        return min(math.pi, 0.5 * w_max * dt + self.heading_error)

    def point_speed(self, v_max: float, w_max: float) -> float:
        """``s``: largest speed of the look-ahead point within the limits (m/s)."""
        return float(np.hypot(v_max, self.lookahead * w_max))

    def search_radius(self, r_max: float, v_max: float, w_max: float, dt: float) -> float:
        """The smallest sound neighbour radius ``D_max + 2 s dt``, or ``neighbour_radius``."""
        return self.search_radius_for_speed(r_max, self.point_speed(v_max, w_max), dt)

    def search_radius_for_speed(self, r_max: float, speed: float, dt: float) -> float:
        """:meth:`search_radius` with ``s`` given: for per-robot limits the largest look-ahead
        point speed of the team (a pair within ``D_ij + (s_i + s_j) dt`` is within ``D_max + 2
        max(s) dt``)."""
        needed = float(self.pair_distance(r_max, r_max)) + 2.0 * speed * dt
        if self.neighbour_radius is None:
            return needed
        if self.neighbour_radius < needed - 1e-12:
            raise ValueError(
                f"neighbour_radius {self.neighbour_radius} is below the sound minimum {needed:.4f} "
                "(D_max + 2 s dt): a pair outside it could collide within one period"
            )
        return float(self.neighbour_radius)


@dataclass(frozen=True)
class FilterReport:
    """What :func:`barrier_filter` did, per robot."""

    active: np.ndarray
    correction: np.ndarray
    failed: np.ndarray
    n_constraints: int
    clearance: np.ndarray
    recovering: np.ndarray


# ----------------------------------------------------------------------------- inputs


def _as_array(value: object, name: str, shape_tail: tuple[int, ...], n: int | None = None) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric array, got {type(value).__name__}") from exc
    if arr.ndim != 1 + len(shape_tail) or arr.shape[1:] != shape_tail:
        raise ValueError(f"{name} must have shape (N, {', '.join(map(str, shape_tail))}), got {arr.shape}")
    if n is not None and arr.shape[0] != n:
        raise ValueError(f"{name} has {arr.shape[0]} rows, expected {n} (one per robot)")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    return arr


def _limit_array(name: str, value: object, n: int) -> np.ndarray:
    """A speed limit: a finite positive scalar (repeated) or an (N,) array of them."""
    if _is_finite_real(value):
        if not value > 0:
            raise ValueError(f"{name} must be a finite positive scalar or an (N,) array, got {value!r}")
        return np.full(n, float(value))
    if isinstance(value, (bool, np.bool_, str)) or value is None:
        raise ValueError(f"{name} must be a finite positive scalar or an (N,) array, got {value!r}")
    arr = as_real_array(name, value)  # refuses bool, complex, string and object data
    if arr.ndim == 0:
        return _limit_array(name, float(arr), n)
    if arr.shape != (n,):
        raise ValueError(f"{name} must be a scalar or have shape ({n},) (one value per robot), got {arr.shape}")
    if not np.all(np.isfinite(arr) & (arr > 0)):
        raise ValueError(f"{name} must be finite and > 0")
    return arr


def _check_inputs(poses: object, commands: object, radii: object, walls: object, v_max: object, w_max: object,
                  dt: float, params: object,
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    poses = _as_array(poses, "poses", (3,))
    n = poses.shape[0]
    commands = _as_array(commands, "commands", (2,), n)
    r = np.asarray(radii, dtype=float)
    if r.ndim == 0:
        r = np.full(n, float(r))
    if r.shape != (n,):
        raise ValueError(f"radii must be a scalar or have shape ({n},), got {r.shape}")
    if not np.all(np.isfinite(r) & (r >= 0)):
        raise ValueError("radii must be finite and >= 0")
    walls = as_walls(walls)
    v_max = _limit_array("v_max", v_max, n)
    w_max = _limit_array("w_max", w_max, n)
    if not (_is_finite_real(dt) and dt > 0):
        raise ValueError(f"dt must be a finite positive scalar, got {dt!r}")
    if not isinstance(params, BarrierParams):
        raise ValueError(f"params must be a BarrierParams, got {type(params).__name__}")
    if params.gamma * dt > 1.0 + 1e-12:
        raise ValueError(
            f"gamma * dt = {params.gamma * dt:.3g} > 1: the discrete-time barrier condition "
            f"h(k+1) >= (1 - gamma dt) h(k) needs gamma <= 1 / dt = {1.0 / dt:.3g}"
        )
    return poses, commands, r, walls, v_max, w_max


class _Limits(NamedTuple):
    """Each robot's limits and what the rows derive from them, (N,) each: its own box, its
    own look-ahead point speed ``s_i``, arc factor ``kappa_i`` and heading sweep ``A_i``."""

    v: np.ndarray  # v_max of the robot
    w: np.ndarray  # w_max of the robot
    speed: np.ndarray  # s_i = sqrt(v_max_i^2 + l^2 w_max_i^2)
    kappa: np.ndarray  # sinc bound of w_max_i dt (point 2)
    cos_a: np.ndarray  # cos / sin of A_i = w_max_i dt / 2 + heading_error (point 6)
    sin_a: np.ndarray


@functools.lru_cache(maxsize=64)
def _scalar_limits(v_max: float, w_max: float, dt: float, params: BarrierParams) -> tuple[float, ...]:
    """``(s, kappa, cos A, sin A)`` of one robot kind (the scalar formulas), cached: a team
    keeps its limits, its period and its parameters from call to call."""
    sweep = params.heading_sweep(w_max, dt)
    return params.point_speed(v_max, w_max), _kappa(w_max, dt), math.cos(sweep), math.sin(sweep)


def _robot_limits(v_max: np.ndarray, w_max: np.ndarray, dt: float, params: BarrierParams, uniform: bool = False,
                  ) -> _Limits:
    """:class:`_Limits` of (N,) ``v_max``, ``w_max`` (``uniform``: known to be one kind). A
    team of one kind gets the scalar formulas (so equal limits give the scalar filter's
    numbers bit for bit); a mixed team the same formulas vectorized. Both filter paths read
    the same :class:`_Limits`."""
    n = v_max.shape[0]
    if n and (uniform or (np.all(v_max == v_max[0]) and np.all(w_max == w_max[0]))):
        derived = _scalar_limits(float(v_max[0]), float(w_max[0]), dt, params)
        return _Limits(v_max, w_max, *(np.full(n, x) for x in derived))
    sweep = np.minimum(math.pi, 0.5 * w_max * dt + params.heading_error)  # BarrierParams.heading_sweep
    return _Limits(v_max, w_max, np.hypot(v_max, params.lookahead * w_max),  # BarrierParams.point_speed
                   np.sinc(np.minimum(w_max * dt, _SINC_LOW) / np.pi), np.cos(sweep), np.sin(sweep))


# ------------------------------------------------------------------------- assembly

#: ``(rows (K, 2), rhs (K,), row owners (K,), extra)`` of a set of linear rows ``a . x >= b``:
#: extra is the degenerate owners (:func:`_rows`) or ``recovering`` (:func:`_recovery_rows`).
_Rows = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
#: ``(filtered, failed, clearance, n_constraints, recovering)`` of one filter pass.
_Filtered = tuple[np.ndarray, np.ndarray, np.ndarray, int, np.ndarray]


class _Barriers(NamedTuple):
    """Every barrier of a call, one row each (``owner`` the robot that keeps it)."""

    owner: np.ndarray  # (K,) int
    d: np.ndarray  # (K, 2) from the other robot's look-ahead point (or the wall) to the owner's
    dist: np.ndarray  # (K,) ||d||
    h: np.ndarray  # (K,) ||d||^2 - D^2
    big: np.ndarray  # (K,) D
    share: np.ndarray  # (K,) 1/2 for a robot pair, 1 for a wall
    heading: np.ndarray  # (N, 2) e(phi) of every robot
    body_d: np.ndarray  # (K, 2) from the other robot's centre (or the wall's closest point) to the owner's
    body_big: np.ndarray  # (K,) the centre distance the recovery rows keep


def _barriers(poses: np.ndarray, r: np.ndarray, walls: np.ndarray, lim: _Limits, dt: float, params: BarrierParams,
              wall_radius: float = 0.0, scene_size: int | None = None) -> _Barriers:
    """Every barrier constraint, vectorized.

    ``d`` points from the other robot (or the wall's closest point) to the owner's
    look-ahead point; ``body_d`` the same between the robots' centres (for a wall: from the
    segment's point closest to the owner's centre).
    """
    n = poses.shape[0]
    l = params.lookahead
    heading = np.stack((np.cos(poses[:, 2]), np.sin(poses[:, 2])), axis=1)
    z = poses[:, :2]
    p = z + l * heading
    reach = lim.speed * dt  # each robot's look-ahead travel per period, at most

    owners, ds, hs, bigs, shares, body_ds, body_bigs = [], [], [], [], [], [], []
    if n > 1:
        radius = params.search_radius_for_speed(float(r.max()), float(lim.speed.max()), dt)
        pairs = scene_tree_pairs(p, radius, n if scene_size is None else scene_size)
        if len(pairs):
            i, j = pairs[:, 0], pairs[:, 1]
            d = p[i] - p[j]
            dist = np.hypot(d[:, 0], d[:, 1])
            big_d = params.pair_distance(r[i], r[j])
            h = dist * dist - big_d * big_d
            dz = z[i] - z[j]
            body_big = params.body_pair_distance(r[i], r[j])
            owners += [i, j]
            ds += [d, -d]
            hs += [h, h]
            bigs += [big_d, big_d]
            shares += [np.full(len(i), 0.5)] * 2
            body_ds += [dz, -dz]
            body_bigs += [body_big, body_big]
    if len(walls) and n:
        a = walls[:, 0]
        ab = walls[:, 1] - a
        ab2 = np.einsum("mk,mk->m", ab, ab)
        d, dist = _to_segments(p, a, ab, ab2)
        big_d = params.wall_distance(r)[:, None] + wall_radius  # a thick wall is a capsule
        iw, mw = np.nonzero(dist < big_d + reach[:, None])
        dw = d[iw, mw]
        hw = dist[iw, mw] ** 2 - big_d[iw, 0] ** 2
        body_dw, _ = _to_segments(z[iw], a[mw], ab[mw], ab2[mw], paired=True)
        owners.append(iw)
        ds.append(dw)
        hs.append(hw)
        bigs.append(big_d[iw, 0])
        shares.append(np.ones(len(iw)))
        body_ds.append(body_dw)
        body_bigs.append(params.body_wall_distance(r[iw], wall_radius))
    if not owners:
        empty = np.zeros(0)
        return _Barriers(np.zeros(0, int), np.zeros((0, 2)), empty, empty, empty, empty, heading,
                         np.zeros((0, 2)), empty)
    d = np.concatenate(ds)
    return _Barriers(np.concatenate(owners), d, np.hypot(d[:, 0], d[:, 1]), np.concatenate(hs), np.concatenate(bigs),
                     np.concatenate(shares), heading, np.concatenate(body_ds), np.concatenate(body_bigs))


def _to_segments(points: np.ndarray, a: np.ndarray, ab: np.ndarray, ab2: np.ndarray, paired: bool = False,
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Vectors from the closest points of segments ``a + t ab`` to ``points`` and their
    lengths: all (N, M) combinations, or row by row with ``paired`` (N points, N segments)."""
    rel = points - a if paired else points[:, None, :] - a[None]
    # written out as the compiled filter computes it (same operations, same rounding)
    t = (rel[..., 0] * ab[..., 0] + rel[..., 1] * ab[..., 1]) / np.where(ab2 > 0, ab2, 1.0)
    t = np.clip(np.where(ab2 > 0, t, 0.0), 0.0, 1.0)
    d = rel - t[..., None] * ab
    return d, np.hypot(d[..., 0], d[..., 1])


#: Where sinc(theta) = sin(theta) / theta has its minimum (it falls on [0, _SINC_LOW]).
_SINC_LOW = 4.493409457909064


def _kappa(w_max: float, dt: float) -> float:
    """``min sinc(theta)`` over ``theta in [0, w_max dt]`` (sinc falls until 4.4934, its minimum)."""
    theta = w_max * dt
    if theta <= _SINC_LOW:
        return float(np.sinc(theta / np.pi))
    return float(np.sinc(_SINC_LOW / np.pi))


def _arc_terms(ne: np.ndarray, nperp: np.ndarray, l: float, v_max: np.ndarray, w_max: np.ndarray, dt: float,
               kappa: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``kappa`` and ``c`` of the sampled-data bound ``n . Delta p / tau >= min(y, kappa y)
    - c |x2|`` (module docstring): what a held arc costs over the continuous condition.
    ``v_max``, ``w_max``, ``kappa`` (``_kappa(w_max, dt)``): the owner's, per barrier."""
    c = (np.maximum(ne, 0.0) * l * w_max + np.abs(nperp) * v_max) * (0.5 * w_max * dt)
    return kappa, c


def _rows(bars: _Barriers, lim: _Limits, dt: float, params: BarrierParams, relaxed: bool = False,
          slow: float = 1.0) -> _Rows:
    """Four linear rows ``a . x >= b`` per barrier, in normalized-command coordinates.

    ``min(y, kappa y) - c |x2| >= -gamma share h / (2 ||d||)`` with ``y = n . u`` (see the
    module docstring), written as the 4 rows it is the intersection of; ``slow`` < 1: the
    rows of the slow band ``|x1| <= slow`` (``c`` with ``slow v_max``, point 2). A violated
    barrier (``h < 0``) asks for a distance rate instead (point 7); ``relaxed``: violated
    barriers have no rate rows (their body rows stay). Each barrier's rows use its owner's
    limits (its own box, its own arc terms).
    Returns rows (4K, 2), rhs (4K,), row owners (4K,), degenerate owners (d = 0).
    """
    owner, d, dist, h, share = bars.owner, bars.d, bars.dist, bars.h, bars.share
    v_max, w_max = lim.v[owner], lim.w[owner]
    l = params.lookahead
    safe = dist > 1e-12
    nrm = np.where(safe[:, None], d / np.where(safe, dist, 1.0)[:, None], 0.0)
    e = bars.heading[owner]
    ne = nrm[:, 0] * e[:, 0] + nrm[:, 1] * e[:, 1]
    nperp = -nrm[:, 0] * e[:, 1] + nrm[:, 1] * e[:, 0]
    a0 = v_max * ne
    a1 = l * w_max * nperp
    kappa, c = _arc_terms(ne, nperp, l, slow * v_max, w_max, dt, lim.kappa[owner])
    # A robot held exactly on a barrier ends up with h ~ -1e-12 from rounding; read that
    # as 0 so that stopping stays feasible (the distance error is ~1e-9 m, inside margins).
    h = np.where(h > -_H_ROUND, np.maximum(h, 0.0), h)
    b = -params.gamma * share * h / (2.0 * np.where(safe, dist, 1.0))
    # Outside the barrier (h < 0) the rate is asked of the distance instead, which stays
    # finite as ||d|| -> 0: ||d|| grows at gamma share (D + overshoot - ||d||), at most at a
    # quarter of the look-ahead point's top speed (share), so it gets back over D in
    # finitely many periods (point 7).
    cap = _RECOVERY_SPEED * lim.speed[owner]
    recover = np.minimum(params.gamma * share * ((bars.big - dist) + _OVERSHOOT), share * cap)
    b = np.where(h < 0.0, recover, b)
    rows = np.concatenate((
        np.stack((a0, a1 - c), 1), np.stack((a0, a1 + c), 1),
        np.stack((kappa * a0, kappa * a1 - c), 1), np.stack((kappa * a0, kappa * a1 + c), 1),
    ))
    rhs = np.tile(b, 4)
    row_owner = np.tile(owner, 4)
    # Rows that every point of the box satisfies cannot bind: drop them.
    binding = rhs > -(np.abs(rows[:, 0]) + np.abs(rows[:, 1])) + _TOL
    if relaxed:
        binding &= np.tile(h >= 0.0, 4)
    degenerate = np.unique(owner[~safe])
    return rows[binding], rhs[binding], row_owner[binding], degenerate


def _recovery_rows(bars: _Barriers, n: int, lim: _Limits, dt: float, params: BarrierParams) -> _Rows:
    """The body rows of the robots outside the safe set (some ``h < 0``): bounds on
    ``x1 = v / v_max`` that keep every body clear over the period (module docstring,
    "Outside the safe set"; the owner's own ``v_max``, heading sweep). Returns rows, rhs, row
    owners (as :func:`_rows`; at most two rows per robot: the lower bound, then the upper)
    and ``recovering`` (N,) bool."""
    out = bars.h <= -_H_ROUND
    owner = bars.owner[out]
    recovering = np.zeros(n, bool)
    recovering[owner] = True
    if not len(owner):
        return np.zeros((0, 2)), np.zeros(0), np.zeros(0, int), recovering
    bd = bars.body_d[out]
    bdist = np.hypot(bd[:, 0], bd[:, 1])
    allow = params.body_rate * bars.share[out] * np.maximum(bdist - bars.body_big[out], 0.0) / (dt * lim.v[owner])
    safe = bdist > 1e-12
    nz = np.where(safe[:, None], bd / np.where(safe, bdist, 1.0)[:, None], 0.0)
    e = bars.heading[owner]
    ce = np.minimum(np.maximum(nz[:, 0] * e[:, 0] + nz[:, 1] * e[:, 1], -1.0), 1.0)
    se = np.sqrt(1.0 - ce * ce)
    cos_a, sin_a = lim.cos_a[owner], lim.sin_a[owner]
    # worst approach rate per unit of forward / backward speed over the heading sweep
    fwd = np.where(ce <= -cos_a, 1.0, np.maximum(se * sin_a - ce * cos_a, 0.0))
    bwd = np.where(ce >= cos_a, 1.0, np.maximum(ce * cos_a + se * sin_a, 0.0))
    hi = np.where(safe, np.where(fwd > 0.0, allow / np.where(fwd > 0.0, fwd, 1.0), np.inf), 0.0)
    lo = np.where(safe, np.where(bwd > 0.0, -allow / np.where(bwd > 0.0, bwd, 1.0), -np.inf), 0.0)
    upper = np.full(n, np.inf)
    lower = np.full(n, -np.inf)
    np.minimum.at(upper, owner, hi)
    np.maximum.at(lower, owner, lo)
    robots = np.flatnonzero(recovering)
    # row (1, 0) . x >= lower, then (-1, 0) . x >= -upper, per robot; non-binding ones dropped
    rows = np.tile(np.array([[1.0, 0.0], [-1.0, 0.0]]), (len(robots), 1))
    rhs = np.stack((lower[robots], -upper[robots]), 1).ravel()
    row_owner = np.repeat(robots, 2)
    binding = rhs > -1.0 + _TOL
    return rows[binding], rhs[binding], row_owner[binding], recovering


def _box_rows() -> tuple[np.ndarray, np.ndarray]:
    return np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]]), -np.ones(4)


def _padded(rows: np.ndarray, rhs: np.ndarray, row_owner: np.ndarray, robots: np.ndarray, n: int,
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-robot padded constraint stacks (S, m, 2), (S, m) incl. the 4 box rows.

    Padding rows are ``0 . x >= -1`` (always true).
    """
    s = len(robots)
    local = np.full(n, -1)
    local[robots] = np.arange(s)
    sel = local[row_owner] >= 0
    ro = local[row_owner[sel]]
    order = np.argsort(ro, kind="stable")
    ro = ro[order]
    counts = np.bincount(ro, minlength=s)
    starts = np.cumsum(counts) - counts
    rank = np.arange(len(ro)) - starts[ro]
    m = 4 + (int(counts.max()) if s else 0)
    a = np.zeros((s, m, 2))
    b = np.full((s, m), -1.0)
    box_a, box_b = _box_rows()
    a[:, :4] = box_a
    b[:, :4] = box_b
    a[ro, 4 + rank] = rows[sel][order]
    b[ro, 4 + rank] = rhs[sel][order]
    return a, b, counts + 4


# -------------------------------------------------------------------------- solvers


def _active_set(a: np.ndarray, b: np.ndarray, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact minimizer of ``||x - x0||^2`` s.t. ``a x >= b`` for many 2-D problems.

    a (S, m, 2), b (S, m), x0 (S, 2) with x0 infeasible -> x (S, 2), feasible (S,).
    The optimum is the projection onto one row or a vertex of two, and at least one of its
    active rows is violated at x0 (otherwise x0 would satisfy its active rows and be the
    optimum). (1) A feasible projection onto a violated row is the optimum (it is optimal
    for that half-plane alone, which contains the polygon). (2) Otherwise the optimum is a
    vertex with a violated row: those are built, sorted by distance and checked in
    blocks, and the first feasible one is the optimum.
    """
    s, m, _ = a.shape
    a0, a1 = a[..., 0], a[..., 1]
    x, y = x0[:, :1], x0[:, 1:]
    an2 = a0 * a0 + a1 * a1
    slack0 = b - (a0 * x + a1 * y)
    viol = (slack0 > 0.0) & (an2 > 1e-300)
    t = slack0 / np.where(an2 > 0, an2, 1.0)
    px, py = x + t * a0, y + t * a1  # (S, m): projections onto each row's line
    resid = px[:, :, None] * a0[:, None, :] + py[:, :, None] * a1[:, None, :] - b[:, None, :]
    feas = viol & np.all(resid >= -_TOL, axis=2)
    d2 = np.where(feas, t * t * an2, np.inf)
    best = np.argmin(d2, axis=1)
    out = np.stack((px[np.arange(s), best], py[np.arange(s), best]), axis=1)
    found = np.isfinite(d2[np.arange(s), best])
    rest = np.flatnonzero(~found)
    if len(rest):
        out[rest], found[rest] = _vertices(a[rest], b[rest], x0[rest], viol[rest], an2[rest])
    return out, found


def _vertices(a: np.ndarray, b: np.ndarray, x0: np.ndarray, viol: np.ndarray, an2: np.ndarray,
              ) -> tuple[np.ndarray, np.ndarray]:
    """Step (2) of :func:`_active_set`: the closest feasible vertex with a violated row."""
    s, m, _ = a.shape
    a0, a1 = a[..., 0], a[..., 1]
    x, y = x0[:, :1], x0[:, 1:]
    p_idx, q_idx = np.triu_indices(m, 1)
    ap0, ap1, aq0, aq1 = a0[:, p_idx], a1[:, p_idx], a0[:, q_idx], a1[:, q_idx]
    bp, bq = b[:, p_idx], b[:, q_idx]
    det = ap0 * aq1 - ap1 * aq0
    vert_ok = (viol[:, p_idx] | viol[:, q_idx]) & (
        np.abs(det) > 1e-12 * np.sqrt(an2[:, p_idx] * an2[:, q_idx]) + 1e-300
    )
    safe_det = np.where(vert_ok, det, 1.0)
    cx = (bp * aq1 - bq * ap1) / safe_det
    cy = (ap0 * bq - aq0 * bp) / safe_det
    dist2 = np.where(vert_ok, (cx - x) ** 2 + (cy - y) ** 2, np.inf)
    order = np.argsort(dist2, axis=1, kind="stable")
    out = np.zeros((s, 2))
    found = np.zeros(s, bool)
    pending = np.arange(s)
    for start in range(0, dist2.shape[1], _BLOCK):
        if not len(pending):
            break
        idx = order[pending, start : start + _BLOCK]
        rows = pending[:, None]
        bx, by, bd = cx[rows, idx], cy[rows, idx], dist2[rows, idx]
        resid = (bx[:, :, None] * a0[pending, None, :] + by[:, :, None] * a1[pending, None, :]
                 - b[pending, None, :])
        feas = np.all(resid >= -_TOL, axis=2) & np.isfinite(bd)
        hit = feas.any(axis=1)
        first = np.argmax(feas, axis=1)
        done = pending[hit]
        out[done, 0] = bx[hit, first[hit]]
        out[done, 1] = by[hit, first[hit]]
        found[done] = True
        # Candidates are sorted: a robot whose block ended on inf has no feasible point.
        pending = pending[~hit & np.isfinite(bd[:, -1])]
    return out, found


def _compiled_filter() -> Callable[..., Any] | None:
    """``_cbf_jit.filter_commands`` when the safe-time kernel's default backend is numba
    (the ``fast`` extra, :func:`safetime_env.backend.default_backend`), else ``None``."""
    global _JIT_FILTER
    if _JIT_FILTER is False or default_backend() != "numba":
        return None
    if _JIT_FILTER is None:
        from ._cbf_jit import filter_commands

        _JIT_FILTER = filter_commands
    return _JIT_FILTER


#: the compiled filter once imported; False forces NumPy (tests)
_JIT_FILTER: Callable[..., Any] | Literal[False] | None = None


def _filter_compiled(filter_commands: Callable[..., Any], poses: np.ndarray, commands: np.ndarray, r: np.ndarray,
                     walls: np.ndarray, lim: _Limits, dt: float, params: BarrierParams, wall_radius: float,
                     scene_size: int) -> _Filtered:
    """barrier_filter's assembly and QP in one compiled pass (``_cbf_jit.filter_commands``):
    the same barriers, rows and solver, robot by robot. Returns ``(filtered, failed,
    clearance, n_constraints, recovering)``."""
    radius = params.search_radius_for_speed(float(r.max()), float(lim.speed.max()), dt)
    # look-ahead points within the search radius, or all pairs of small scenes
    p = poses[:, :2] + params.lookahead * np.stack((np.cos(poses[:, 2]), np.sin(poses[:, 2])), axis=1)
    pairs, lo, hi = scene_pairs(p, radius, scene_size)
    c = np.ascontiguousarray  # one compiled signature
    return filter_commands(
        c(poses, dtype=float), c(commands, dtype=float), c(r, dtype=float), c(walls, dtype=float).reshape(-1, 2, 2),
        c(pairs, dtype=np.intp), c(lim.v, dtype=float), c(lim.w, dtype=float), float(dt), float(params.gamma),
        float(params.lookahead), float(params.safety_margin), float(params.wall_margin),
        float(wall_radius), float(radius),
        c(lim.speed * dt), c(lim.kappa), _TOL, _H_ROUND, _OVERSHOOT,
        c(_RECOVERY_SPEED * lim.speed),
        float(params.body_rate), float(params.body_pair_distance(0.0, 0.0)),
        float(params.body_wall_distance(0.0, wall_radius)), c(lim.cos_a), c(lim.sin_a), lo, hi, _SLOW)


def _filter_numpy(poses: np.ndarray, commands: np.ndarray, r: np.ndarray, walls: np.ndarray, lim: _Limits,
                  dt: float, params: BarrierParams, wall_radius: float, scene_size: int) -> _Filtered:
    """barrier_filter in NumPy, all robots at once: ``(filtered, failed, clearance,
    n_constraints, recovering)``."""
    n = poses.shape[0]
    limits = np.stack((lim.v, lim.w), axis=1)  # each robot's own box
    bars = _barriers(poses, r, walls, lim, dt, params, wall_radius, scene_size)
    clearance = np.full(n, np.inf)
    if len(bars.owner):
        big_d = np.sqrt(np.maximum(bars.dist * bars.dist - bars.h, 0.0))
        np.minimum.at(clearance, bars.owner, bars.dist - big_d)
    body = _recovery_rows(bars, n, lim, dt, params)
    recovering = body[3]

    def problem(relaxed: bool, slow: float) -> _Rows:
        rows, rhs, row_owner, degenerate = _rows(bars, lim, dt, params, relaxed, slow)
        parts = [(rows, rhs, row_owner), body[:3]]
        if slow < 1.0:  # the band's own box, |x1| <= slow
            parts.append((np.tile(np.array([[1.0, 0.0], [-1.0, 0.0]]), (n, 1)), np.full(2 * n, -slow),
                          np.repeat(np.arange(n), 2)))
        return (np.concatenate([q[0] for q in parts]), np.concatenate([q[1] for q in parts]),
                np.concatenate([q[2] for q in parts]), degenerate)

    x_nom = commands / limits
    filtered = commands.copy()
    failed = np.zeros(n, bool)
    solve = _solve_osqp if params.solver == "osqp" else _solve_active_set
    # First the full problem (robots outside the safe set must recover), then, where that
    # is infeasible, the relaxed one (x = 0 always meets it); each over two sound bands,
    # |x1| <= 1 and |x1| <= SLOW, the command closest to the nominal of either (point 8).
    todo = np.arange(n)
    for relaxed in (False, True):
        bands = [problem(relaxed, slow) for slow in (1.0, _SLOW)]
        degenerate = bands[0][3]
        # Robots whose nominal command already satisfies every row of a band keep it bit
        # for bit.
        ok_nom = np.zeros(len(todo), bool)
        for rows, rhs, row_owner, _ in bands:
            ok_nom |= _feasible(rows, rhs, row_owner, x_nom, _TOL)[todo] if n else np.zeros(0, bool)
        if not relaxed:
            ok_nom[np.isin(todo, degenerate)] = False
        todo = todo[~ok_nom]
        if not relaxed:  # look-ahead points that coincide have no rate rows: relax at once
            todo, skip = todo[~np.isin(todo, degenerate)], todo[np.isin(todo, degenerate)]
        if len(todo):
            best = np.full(len(todo), np.inf)
            choice = np.zeros((len(todo), 2))
            for rows, rhs, row_owner, _ in bands:
                x, ok = solve(rows, rhs, row_owner, todo, x_nom[todo], n)
                x = np.clip(x, -1.0, 1.0)
                d2 = np.where(ok, np.sum((x - x_nom[todo]) ** 2, axis=1), np.inf)
                better = d2 < best  # ties: the first band (full speed range)
                choice[better] = x[better]
                best[better] = d2[better]
            found = np.isfinite(best)
            filtered[todo[found]] = choice[found] * limits[todo[found]]
            todo = todo[~found]
        if not relaxed:
            todo = np.sort(np.concatenate((todo, skip)))
        if not len(todo):
            break
    # Defined fallback: stop (the relaxed problem failed only if the solver did).
    filtered[todo] = 0.0
    failed[todo] = True
    return filtered, failed, clearance, int(len(bars.owner)), recovering


def _solve_active_set(rows: np.ndarray, rhs: np.ndarray, row_owner: np.ndarray, robots: np.ndarray, x0: np.ndarray,
                      n: int) -> tuple[np.ndarray, np.ndarray]:
    a, b, counts = _padded(rows, rhs, row_owner, robots, n)
    x = np.zeros((len(robots), 2))
    ok = np.zeros(len(robots), bool)
    # Chunks of similar size keep the (S, candidates) arrays small.
    order = np.argsort(counts, kind="stable")
    m_sorted = counts[order]
    cost = m_sorted * (m_sorted + 1) // 2
    start = 0
    while start < len(order):
        # Sorted ascending, so a chunk's cost is its size times its last robot's cost.
        span = cost[start:] * np.arange(1, len(order) - start + 1)
        stop = start + max(1, int(np.searchsorted(span, _CHUNK, side="right")))
        idx = order[start:stop]
        m_hi = int(m_sorted[stop - 1])
        x[idx], ok[idx] = _active_set(a[idx, :m_hi], b[idx, :m_hi], x0[idx])
        start = stop
    return x, ok


def _osqp_block(a_rows: np.ndarray, b_rows: np.ndarray, owner_local: np.ndarray, x0: np.ndarray,
                ) -> tuple[np.ndarray, bool]:
    """One block-diagonal OSQP problem; returns (x, status_ok)."""
    import osqp
    from scipy import sparse

    s = len(x0)
    k = len(b_rows)
    nvar = 2 * s
    # Barrier rows then the box (identity rows with bounds [-1, 1]).
    r_idx = np.concatenate((np.repeat(np.arange(k), 2), k + np.arange(nvar)))
    c_idx = np.concatenate(((2 * owner_local[:, None] + np.arange(2)).ravel(), np.arange(nvar)))
    vals = np.concatenate((a_rows.ravel(), np.ones(nvar)))
    big_a = sparse.csc_matrix((vals, (r_idx, c_idx)), shape=(k + nvar, nvar))
    lo = np.concatenate((b_rows, -np.ones(nvar)))
    hi = np.concatenate((np.full(k, np.inf), np.ones(nvar)))
    solver = osqp.OSQP()
    solver.setup(
        sparse.identity(nvar, format="csc"), -x0.ravel(), big_a, lo, hi,
        verbose=False, eps_abs=1e-9, eps_rel=1e-9, polishing=True, max_iter=4000,
    )
    res = solver.solve(raise_error=False)
    status = str(res.info.status).lower()
    if res.x is None or not np.all(np.isfinite(res.x)) or "infeasible" in status:
        return np.zeros((s, 2)), False
    # "solved", or inaccurate / out of iterations (degenerate, nearly parallel rows): the
    # caller keeps the answer only if it passes the feasibility check.
    return np.asarray(res.x).reshape(s, 2), True


def _feasible(rows: np.ndarray, rhs: np.ndarray, row_owner_local: np.ndarray, x: np.ndarray, tol: float,
              ) -> np.ndarray:
    """(S,) every row of each robot holds at x (and the box)."""
    inbox = np.all(np.abs(x) <= 1.0 + tol, axis=1)
    if len(rhs) == 0:
        return inbox
    resid = np.einsum("rk,rk->r", rows, x[row_owner_local]) - rhs
    bad = np.zeros(len(x), bool)
    np.logical_or.at(bad, row_owner_local, resid < -tol)
    return inbox & ~bad


def _solve_osqp(rows: np.ndarray, rhs: np.ndarray, row_owner: np.ndarray, robots: np.ndarray, x0: np.ndarray,
                n: int) -> tuple[np.ndarray, np.ndarray]:
    local = np.full(n, -1)
    local[robots] = np.arange(len(robots))
    sel = local[row_owner] >= 0
    rows, rhs, lo = rows[sel], rhs[sel], local[row_owner[sel]]
    x, solved = _osqp_block(rows, rhs, lo, x0)
    ok = _feasible(rows, rhs, lo, x, 1e-7) if solved else np.zeros(len(x0), bool)
    if not ok.all():
        # The joint problem failed (an infeasible robot makes the whole QP infeasible):
        # isolate the culprits by solving those robots one at a time (rare path).
        for s_idx in np.flatnonzero(~ok):
            mine = lo == s_idx
            xs, good = _osqp_block(rows[mine], rhs[mine], np.zeros(int(mine.sum()), int), x0[s_idx : s_idx + 1])
            if good and _feasible(rows[mine], rhs[mine], np.zeros(int(mine.sum()), int), xs, 1e-7)[0]:
                x[s_idx], ok[s_idx] = xs[0], True
    # OSQP's polished answer may sit a hair outside the box.
    return np.clip(x, -1.0, 1.0), ok


# ------------------------------------------------------------------------------ API


def barrier_filter(poses: ArrayLike, commands: ArrayLike, *, radii: ArrayLike, walls: ArrayLike | None = None,
                   v_max: float | np.ndarray, w_max: float | np.ndarray, dt: float,
                   params: BarrierParams = BarrierParams(), wall_radius: float = 0.0,
                   scene_size: int | None = None) -> tuple[np.ndarray, FilterReport]:
    """Filter nominal unicycle commands so that Definition 15 holds over the next period.

    See the module docstring for the constraints and the discrete-time argument.
    ``v_max``, ``w_max``: scalars or (N,) arrays (each robot's own box and rows, point 9).
    ``scene_size``: robots ``k S ... (k + 1) S - 1`` form independent scenes that share the
    walls and never meet (the copies of a vector env); each gets what it would get alone
    (:mod:`safetime_env.neighbours`) when the scenes share their largest radius and
    look-ahead point speed (copies of one team: the neighbour search radius is the
    batch's). Returns ``(filtered (N, 2), FilterReport)``.
    """
    uniform = _is_finite_real(v_max) and _is_finite_real(w_max)  # scalar limits: one kind of robot
    poses, commands, r, walls, v_max, w_max = _check_inputs(poses, commands, radii, walls, v_max, w_max, dt,
                                                            params)
    scene_size = check_scene_size(scene_size, poses.shape[0])
    if not (_is_finite_real(wall_radius) and wall_radius >= 0):
        raise ValueError(f"wall_radius must be a finite number >= 0, got {wall_radius!r}")
    wall_radius = float(wall_radius)
    lim = _robot_limits(v_max, w_max, float(dt), params, uniform)
    jit = _compiled_filter() if params.solver == "active_set" and len(poses) else None
    if jit is not None:
        filtered, failed, clearance, n_constraints, recovering = _filter_compiled(
            jit, poses, commands, r, walls, lim, dt, params, wall_radius, scene_size)
    else:
        filtered, failed, clearance, n_constraints, recovering = _filter_numpy(
            poses, commands, r, walls, lim, dt, params, wall_radius, scene_size)
    diff = (filtered - commands) / np.stack((v_max, w_max), axis=1)
    report = FilterReport(
        active=np.any(filtered != commands, axis=1),
        correction=np.hypot(diff[:, 0], diff[:, 1]),
        failed=failed,
        n_constraints=n_constraints,
        clearance=clearance,
        recovering=recovering,
    )
    return filtered, report
