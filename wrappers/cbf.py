"""Barrier-certificate filter on unicycle commands (Wang, Ames and Egerstedt 2017), sound
for sampled-data commands and robust to robots that secretly stopped (DESIGN E7, E8).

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
``v_max, w_max``       speed limits; the output always satisfies ``|v| <= v_max, |omega| <= w_max``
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
==========================  ========  ===============================================================

Returns ``(filtered (N, 2), FilterReport)``. ``FilterReport``: ``active`` (N,) the command
was changed; ``correction`` (N,) ``||(dv / v_max, domega / w_max)||``; ``failed`` (N,) the
robot's problem was infeasible (or the solver failed) and the defined fallback, stop, was
sent; ``n_constraints`` the number of barrier constraints assembled (a robot pair counts
twice, once per robot's half; a robot-wall pair once); ``clearance`` (N,) the smallest
``||p_i - p_j|| - D_ij`` or ``dist(p_i, wall) - D_w`` over the constraints found (m,
``inf`` if none).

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
   whenever the state is safe. It can only be infeasible when some ``h < 0`` already
   (tracking error, a bad start); then the robot gets the defined fallback, stop (its half
   of every rate is 0: it makes nothing worse), counted in ``FilterReport.failed``.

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
:func:`safetime_env.safetime.default_backend`) the ``"active_set"`` filter runs as one
compiled pass per robot (``wrappers/_cbf_jit.py``): the same barriers, the same rows in the
same order, the same candidates. Its output equals the NumPy path's bit for bit on the
tested states (``tests/test_cbf.py`` runs every test on both); ``"osqp"`` stays NumPy.

Version history: v0 (initial); v1: the compiled path, ``wall_radius``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from safetime_env._checks import as_walls
from safetime_env.safetime import _ALL_PAIRS, _JIT_BRUTE_N, _tree_pairs, default_backend

__all__ = ["BarrierParams", "FilterReport", "barrier_filter", "SOLVERS"]

SOLVERS = ("active_set", "osqp")

# Row feasibility tolerance in normalized units (rows are scaled so that |a| ~ v_max);
# a violation this small is far below any distance margin.
_TOL = 1e-13
# |h| (m^2) below which a negative barrier value is rounding, not a violation.
_H_ROUND = 1e-9
# Active-set solver: candidates per robot per chunk (memory), candidates per check block.
_CHUNK = 200_000
_BLOCK = 16


def _is_real(value) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool) \
        and bool(np.isfinite(value))


@dataclass(frozen=True)
class BarrierParams:
    """Parameters of :func:`barrier_filter` (see the module docstring)."""

    gamma: float = 2.5
    lookahead: float = 0.05
    safety_margin: float = 0.01
    wall_margin: float = 0.005
    neighbour_radius: float | None = None
    solver: str = "active_set"

    def __post_init__(self):
        for name in ("gamma", "lookahead"):
            value = getattr(self, name)
            if not (_is_real(value) and value > 0):
                raise ValueError(f"{name} must be a finite positive number, got {value!r}")
        for name in ("safety_margin", "wall_margin"):
            value = getattr(self, name)
            if not (_is_real(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if self.neighbour_radius is not None and not (
            _is_real(self.neighbour_radius) and self.neighbour_radius > 0
        ):
            raise ValueError(f"neighbour_radius must be None or positive, got {self.neighbour_radius!r}")
        if self.solver not in SOLVERS:
            raise ValueError(f"solver must be one of {SOLVERS}, got {self.solver!r}")

    @classmethod
    def from_dict(cls, d: dict) -> "BarrierParams":
        """Build from a mapping; unknown keys are an error that names them."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"unknown BarrierParams keys: {unknown} (known: {sorted(names)})")
        return cls(**d)

    def with_tracking_noise(self, position_std: float, heading_std: float = 0.0, sigmas: float = 3.0,
                            ) -> "BarrierParams":
        """Margins grown for tracking noise: ``e = sigmas (position_std + lookahead
        heading_std)`` bounds the error of a tracked look-ahead point (a heading off by d
        moves it by l d); ``safety_margin`` grows by ``2 e`` (both robots), ``wall_margin``
        by ``e``. Returns ``self`` when there is no noise."""
        extra = float(sigmas) * (float(position_std) + self.lookahead * float(heading_std))
        if extra == 0.0:
            return self
        return dataclasses.replace(self, safety_margin=self.safety_margin + 2.0 * extra,
                                   wall_margin=self.wall_margin + extra)

    def pair_distance(self, r_i, r_j):
        """``D_ij``: smallest look-ahead distance between two robots (m)."""
        return np.asarray(r_i) + np.asarray(r_j) + 2.0 * self.lookahead + self.safety_margin

    def wall_distance(self, r_i):
        """``D_w``: smallest look-ahead distance from a wall (m)."""
        return np.asarray(r_i) + self.lookahead + self.wall_margin

    def point_speed(self, v_max: float, w_max: float) -> float:
        """``s``: largest speed of the look-ahead point within the limits (m/s)."""
        return float(np.hypot(v_max, self.lookahead * w_max))

    def search_radius(self, r_max: float, v_max: float, w_max: float, dt: float) -> float:
        """The smallest sound neighbour radius ``D_max + 2 s dt``, or ``neighbour_radius``."""
        needed = float(self.pair_distance(r_max, r_max)) + 2.0 * self.point_speed(v_max, w_max) * dt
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


# ----------------------------------------------------------------------------- inputs


def _as_array(value, name, shape_tail, n=None):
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


def _check_inputs(poses, commands, radii, walls, v_max, w_max, dt, params):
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
    for name, value in (("v_max", v_max), ("w_max", w_max), ("dt", dt)):
        if not (_is_real(value) and value > 0):
            raise ValueError(f"{name} must be a finite positive scalar, got {value!r}")
    if not isinstance(params, BarrierParams):
        raise ValueError(f"params must be a BarrierParams, got {type(params).__name__}")
    if params.gamma * dt > 1.0 + 1e-12:
        raise ValueError(
            f"gamma * dt = {params.gamma * dt:.3g} > 1: the discrete-time barrier condition "
            f"h(k+1) >= (1 - gamma dt) h(k) needs gamma <= 1 / dt = {1.0 / dt:.3g}"
        )
    return poses, commands, r, walls


# ------------------------------------------------------------------------- assembly


def _barriers(poses, r, walls, v_max, w_max, dt, params, wall_radius=0.0):
    """Every barrier constraint as (owner, d, dist, h, share), vectorized.

    ``d`` points from the other robot (or the wall's closest point) to the owner's
    look-ahead point.
    """
    n = poses.shape[0]
    l = params.lookahead
    heading = np.stack((np.cos(poses[:, 2]), np.sin(poses[:, 2])), axis=1)
    p = poses[:, :2] + l * heading
    reach = params.point_speed(v_max, w_max) * dt  # look-ahead travel per period, at most

    owners, ds, hs, shares = [], [], [], []
    if n > 1:
        radius = params.search_radius(float(r.max()), v_max, w_max, dt)
        pairs = cKDTree(p).query_pairs(radius, output_type="ndarray")
        if len(pairs):
            i, j = pairs[:, 0], pairs[:, 1]
            d = p[i] - p[j]
            dist = np.hypot(d[:, 0], d[:, 1])
            big_d = params.pair_distance(r[i], r[j])
            h = dist * dist - big_d * big_d
            owners += [i, j]
            ds += [d, -d]
            hs += [h, h]
            shares += [np.full(len(i), 0.5)] * 2
    if len(walls) and n:
        a = walls[:, 0]
        ab = walls[:, 1] - a
        ab2 = np.einsum("mk,mk->m", ab, ab)
        rel = p[:, None, :] - a[None]
        t = np.einsum("nmk,mk->nm", rel, ab) / np.where(ab2 > 0, ab2, 1.0)
        t = np.clip(np.where(ab2 > 0, t, 0.0), 0.0, 1.0)
        d = rel - t[..., None] * ab[None]
        dist = np.hypot(d[..., 0], d[..., 1])
        big_d = params.wall_distance(r)[:, None] + wall_radius  # a thick wall is a capsule
        iw, mw = np.nonzero(dist < big_d + reach)
        dw = d[iw, mw]
        hw = dist[iw, mw] ** 2 - big_d[iw, 0] ** 2
        owners.append(iw)
        ds.append(dw)
        hs.append(hw)
        shares.append(np.ones(len(iw)))
    if not owners:
        return (np.zeros(0, int), np.zeros((0, 2)), np.zeros(0), np.zeros(0), np.zeros(0), heading)
    owner = np.concatenate(owners)
    d = np.concatenate(ds)
    h = np.concatenate(hs)
    share = np.concatenate(shares)
    dist = np.hypot(d[:, 0], d[:, 1])
    return owner, d, dist, h, share, heading


def _kappa(w_max: float, dt: float) -> float:
    """``min sinc(theta)`` over ``theta in [0, w_max dt]`` (sinc falls until 4.4934, its minimum)."""
    theta = w_max * dt
    if theta <= 4.493409457909064:
        return float(np.sinc(theta / np.pi))
    return float(np.sinc(4.493409457909064 / np.pi))


def _arc_terms(ne, nperp, l, v_max, w_max, dt):
    """``kappa`` and ``c`` of the sampled-data bound ``n . Delta p / tau >= min(y, kappa y)
    - c |x2|`` (module docstring): what a held arc costs over the continuous condition."""
    c = (np.maximum(ne, 0.0) * l * w_max + np.abs(nperp) * v_max) * (0.5 * w_max * dt)
    return _kappa(w_max, dt), c


def _rows(owner, d, dist, h, share, heading, v_max, w_max, dt, params):
    """Four linear rows ``a . x >= b`` per barrier, in normalized-command coordinates.

    ``min(y, kappa y) - c |x2| >= -gamma share h / (2 ||d||)`` with ``y = n . u`` (see the
    module docstring), written as the 4 rows it is the intersection of.
    Returns rows (4K, 2), rhs (4K,), row owners (4K,), degenerate owners (d = 0).
    """
    l = params.lookahead
    safe = dist > 1e-12
    nrm = np.where(safe[:, None], d / np.where(safe, dist, 1.0)[:, None], 0.0)
    e = heading[owner]
    ne = nrm[:, 0] * e[:, 0] + nrm[:, 1] * e[:, 1]
    nperp = -nrm[:, 0] * e[:, 1] + nrm[:, 1] * e[:, 0]
    a0 = v_max * ne
    a1 = l * w_max * nperp
    kappa, c = _arc_terms(ne, nperp, l, v_max, w_max, dt)
    # A robot held exactly on a barrier ends up with h ~ -1e-12 from rounding; read that
    # as 0 so that stopping stays feasible (the distance error is ~1e-9 m, inside margins).
    h = np.where(h > -_H_ROUND, np.maximum(h, 0.0), h)
    b = -params.gamma * share * h / (2.0 * np.where(safe, dist, 1.0))
    rows = np.concatenate((
        np.stack((a0, a1 - c), 1), np.stack((a0, a1 + c), 1),
        np.stack((kappa * a0, kappa * a1 - c), 1), np.stack((kappa * a0, kappa * a1 + c), 1),
    ))
    rhs = np.tile(b, 4)
    row_owner = np.tile(owner, 4)
    # Rows that every point of the box satisfies cannot bind: drop them.
    binding = rhs > -(np.abs(rows[:, 0]) + np.abs(rows[:, 1])) + _TOL
    degenerate = np.unique(owner[~safe])
    return rows[binding], rhs[binding], row_owner[binding], degenerate


def _box_rows():
    return np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]]), -np.ones(4)


def _padded(rows, rhs, row_owner, robots, n):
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


def _active_set(a, b, x0):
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


def _vertices(a, b, x0, viol, an2):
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


def _compiled_filter():
    """``_cbf_jit.filter_commands`` when the safe-time kernel's default backend is numba
    (the ``fast`` extra, :func:`safetime_env.safetime.default_backend`), else ``None``."""
    global _JIT_FILTER
    if _JIT_FILTER is False or default_backend() != "numba":
        return None
    if _JIT_FILTER is None:
        from ._cbf_jit import filter_commands

        _JIT_FILTER = filter_commands
    return _JIT_FILTER


_JIT_FILTER = None  # the compiled filter once imported; False forces NumPy (tests)


def _filter_compiled(filter_commands, poses, commands, r, walls, v_max, w_max, dt, params, wall_radius):
    """barrier_filter's assembly and QP in one compiled pass (``_cbf_jit.filter_commands``):
    the same barriers, rows and solver, robot by robot. Returns ``(filtered, failed,
    clearance, n_constraints)``."""
    n = poses.shape[0]
    radius = params.search_radius(float(r.max()), v_max, w_max, dt)
    if n <= _JIT_BRUTE_N:
        pairs = _ALL_PAIRS
    else:  # look-ahead points within the search radius
        p = poses[:, :2] + params.lookahead * np.stack((np.cos(poses[:, 2]), np.sin(poses[:, 2])), axis=1)
        pairs = _tree_pairs(p, radius)
    c = np.ascontiguousarray  # one compiled signature
    return filter_commands(
        c(poses, dtype=float), c(commands, dtype=float), c(r, dtype=float), c(walls, dtype=float).reshape(-1, 2, 2),
        c(pairs, dtype=np.intp), float(v_max), float(w_max), float(dt), float(params.gamma),
        float(params.lookahead), float(params.safety_margin), float(params.wall_margin),
        float(wall_radius), float(radius),
        float(params.point_speed(v_max, w_max) * dt), _kappa(w_max, dt), _TOL, _H_ROUND)


def _filter_numpy(poses, commands, r, walls, v_max, w_max, dt, params, wall_radius):
    """barrier_filter in NumPy, all robots at once: ``(filtered, failed, clearance,
    n_constraints)``."""
    n = poses.shape[0]
    limits = np.array([v_max, w_max], dtype=float)
    owner, d, dist, h, share, heading = _barriers(poses, r, walls, v_max, w_max, dt, params, wall_radius)
    clearance = np.full(n, np.inf)
    if len(owner):
        big_d = np.sqrt(np.maximum(dist * dist - h, 0.0))
        np.minimum.at(clearance, owner, dist - big_d)
    rows, rhs, row_owner, degenerate = _rows(owner, d, dist, h, share, heading, v_max, w_max, dt, params)

    x_nom = commands / limits
    # Robots whose nominal command already satisfies every row keep it bit for bit.
    ok_nom = _feasible(rows, rhs, row_owner, x_nom, _TOL) if n else np.zeros(0, bool)
    ok_nom[degenerate] = False
    todo = np.flatnonzero(~ok_nom)
    filtered = commands.copy()
    failed = np.zeros(n, bool)
    if len(todo):
        solve = _solve_osqp if params.solver == "osqp" else _solve_active_set
        x, ok = solve(rows, rhs, row_owner, todo, x_nom[todo], n)
        ok &= ~np.isin(todo, degenerate)
        # Defined fallback: stop. Its half of every barrier rate is 0, safe whenever h >= 0.
        x = np.where(ok[:, None], np.clip(x, -1.0, 1.0), 0.0)
        filtered[todo] = x * limits
        failed[todo] = ~ok
    return filtered, failed, clearance, int(len(owner))


def _solve_active_set(rows, rhs, row_owner, robots, x0, n):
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


def _osqp_block(a_rows, b_rows, owner_local, x0):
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


def _feasible(rows, rhs, row_owner_local, x, tol):
    """(S,) every row of each robot holds at x (and the box)."""
    inbox = np.all(np.abs(x) <= 1.0 + tol, axis=1)
    if len(rhs) == 0:
        return inbox
    resid = np.einsum("rk,rk->r", rows, x[row_owner_local]) - rhs
    bad = np.zeros(len(x), bool)
    np.logical_or.at(bad, row_owner_local, resid < -tol)
    return inbox & ~bad


def _solve_osqp(rows, rhs, row_owner, robots, x0, n):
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


def barrier_filter(poses, commands, *, radii, walls=None, v_max, w_max, dt, params=BarrierParams(),
                   wall_radius=0.0):
    """Filter nominal unicycle commands so that Definition 15 holds over the next period.

    See the module docstring for the constraints and the discrete-time argument.
    Returns ``(filtered (N, 2), FilterReport)``.
    """
    poses, commands, r, walls = _check_inputs(poses, commands, radii, walls, v_max, w_max, dt, params)
    if not (_is_real(wall_radius) and wall_radius >= 0):
        raise ValueError(f"wall_radius must be a finite number >= 0, got {wall_radius!r}")
    wall_radius = float(wall_radius)
    jit = _compiled_filter() if params.solver == "active_set" and len(poses) else None
    if jit is not None:
        filtered, failed, clearance, n_constraints = _filter_compiled(
            jit, poses, commands, r, walls, v_max, w_max, dt, params, wall_radius)
    else:
        filtered, failed, clearance, n_constraints = _filter_numpy(
            poses, commands, r, walls, v_max, w_max, dt, params, wall_radius)
    diff = (filtered - commands) / np.array([v_max, w_max], dtype=float)
    report = FilterReport(
        active=np.any(filtered != commands, axis=1),
        correction=np.hypot(diff[:, 0], diff[:, 1]),
        failed=failed,
        n_constraints=n_constraints,
        clearance=clearance,
    )
    return filtered, report
