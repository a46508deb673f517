"""Certified safe times for open-loop unicycle robots (thesis chapter 4, with E1-E5 in docs/errata.md).

When robot ``i`` loses its link it keeps running its last command ``(v_i, omega_i)`` along
the exact arc of Eq 41, ``p_i(mu) = z_i + chord(phi_i, v_i, omega_i, mu)``. Any other robot
``j`` may do anything with ``|v| <= v_max_j``, ``|omega| <= w_max_j`` (its own limits), so
its centre stays in

    S_j(mu) = z_j + Rot(phi_j) (E_j(mu) ∩ D(v_max_j mu))                            (Eq 9)

with ``E_j(mu)`` the *corrected* Theorem-1 ellipse of j's limits (:func:`~safetime_env.
reachability.reachable_ellipse`, E1) and ``D`` the reach disc (E5). With ``rho_ij = r_i +
r_j + margin``
(E3: robots have a radius, plus tracking error) the pairwise safe time ``s_ij`` is the
first ``mu`` at which the sound superset test fails, i.e. the first root of

    f_ij(mu) = max(dist(p_i(mu), E_j(mu)), dist(p_i(mu), D_j(mu))) - rho_ij

(the semi-axes are never grown by rho, which would be unsound, E3). A wall segment ``w``
(E4) gives ``s_iw``, the first ``mu`` with ``dist(p_i(mu), w) <= r_i + wall_radius + margin``
(a wall of half thickness ``wall_radius`` is a capsule around its segment), and

    s_i = min(horizon, min_j s_ij, min_w s_iw)                                       (Eq 48)

Public API
==========

====================================  =========================================================
``safe_times(poses, commands, ...)``  ``(N,)`` safe times in seconds, in ``[0, horizon]``
``safe_times_detailed(...)``          a :class:`SafeTimeReport` (times, limiting neighbour or
                                      wall, the limiting set's size: Figures 15/16)
``SafeTimeReport``                    frozen dataclass, see its docstring
``TOL``, ``MAX_ITER``                 default stopping tolerance (m) and iteration budget
``BACKENDS``, ``default_backend()``   the kernel's implementations and the default one
====================================  =========================================================

Arguments (keyword-only after ``commands``)
===========================================

==============  ==========================  ===================================================
argument        shape / type                meaning
==============  ==========================  ===================================================
``poses``       ``(N, 3)`` float            ``[x, y, phi]`` at the packet's time stamp, world frame
``commands``    ``(N, 2)`` or ``(N, K, 3)``  ``[v, omega]`` sent (need not respect the limits; the
                float                       open-loop path and its speed ``|v|`` use them as sent),
                                            or plans: rows ``[v, omega, duration]`` run one after
                                            another (see *Plans*)
``v_max``       float or ``(N,)`` > 0       speed bound of each robot (m/s); robot j's value
                                            makes j's reachable set (see *Per-robot limits*)
``w_max``       float or ``(N,)`` > 0       turn-rate bound of each robot (rad/s), likewise
``radius``      float or ``(N,)`` >= 0      robot radii (m)
``horizon``     finite float >= 0           the bound L on the safe time (s)
``walls``       ``None`` or ``(M, 2, 2)``   static segments ``[[x0, y0], [x1, y1]]``
``margin``      float >= 0                  extra clearance, e.g. tracking error (m)
``own_margin``  float or ``(N,)`` >= 0      extra clearance around robot i's *own* path, for
                                            robot i's safe time only (m), default 0: the
                                            uncertainty of where that path runs (see *Own
                                            margin*)
``own_time_shift`` float or ``(N,)`` >= 0  for robot i's safe time, every neighbour's set is
                                            taken at ``mu + own_time_shift[i]`` (s), default 0
                                            (see *Own time shift*; walls unaffected)
``own_offset``  ``None`` or ``(N, 2)``      robot i's own path is that of the point
                                            ``[forward, left]`` (m, body frame) ahead of
                                            it, for its safe time only (see *Own offset*)
``wall_radius`` float >= 0                  half thickness of the walls (m): a wall is the
                                            capsule of this radius around its segment
``method``      ``"certified"``/``"thesis"``  this module's kernel, or Def 17 as printed (baseline)
``tol``         float > 0                   stop a pair when ``f < tol`` (m), default ``TOL``
``max_iter``    int >= 1                    iteration budget per pair, default ``MAX_ITER``
``backend``     ``None``/``"numba"``/       the certified kernel's implementation: compiled
                ``"numpy"``                 (numba, the ``fast`` extra) or NumPy; ``None``:
                                            :func:`default_backend` (numba if it imports).
                                            Same function: they agree to ~1e-15 s
==============  ==========================  ===================================================

Bad input raises ``ValueError`` naming the argument (also an array of the wrong length);
``True``, ``"0.3"`` and complex values are not numbers here (``float()`` would take the
first two).

Plans (piecewise-arc paths)
===========================

``commands`` may be an ``(N, K, 3)`` array of plans (:mod:`safetime_env.plans`): robot i
runs arc k, ``(v_k, omega_k)`` for ``duration_k`` seconds (``>= 0``, finite or ``inf``;
an arc after an ``inf`` one is never reached), the arcs one after another from its pose
(exact chord form), and stands still after the plan's total duration. The safe time is
the first entry time of this piecewise path into a neighbour's reachable set or a wall's
capsule: the same sets, radii, margins, walls and limits as for one command. An ``(N,
2)`` command is the plan ``(N, 1, 3)`` with duration ``inf``, and that plan gives its
result bit for bit, report included (tested on both backends). ``method="thesis"``
refuses plans (ValueError: the printed method certifies one command). Bad plans (shape,
NaN, negative durations, non-finite ``v`` / ``omega``) raise a ValueError naming
``commands``. Why it stays never late, and the changes to the march:

* Each pair holds the index of its current arc, its start ``T_k`` and end ``T_k+1``
  (the float running sums of the durations); the arc is evaluated at its own time
  ``mu - T_k`` from its start pose (precomputed exactly per robot with the chord form, and
  put in the neighbour's frame for robot pairs), the neighbour's set at the absolute
  ``mu``. Within one arc the path is an exact arc, so every certificate of the march
  (the Lipschitz steps, the quadratic bounds with ``|v_k omega_k|``) holds there as for a
  single command; every step is clipped to the arc's end, ``mu_k+1 = min(mu + step,
  T_k+1, L)``, so ``f > 0`` on ``[mu, mu_k+1)`` still, and the first root is never stepped
  over. The ellipse's rate window is clipped to the arc's end too. A pair that reaches
  its arc's end moves to the next arc that runs (zero-duration arcs are skipped) and goes
  on from the same certified ``mu``; after the plan the stand-still arc ``(0, 0, inf)``.
* Iteration budget: the step that ends at an arc's end does not count, so a pair stops
  after ``max_iter`` steps *plus* its arc switches (K-aware: a plan of K arcs does not
  spend its budget on its boundaries; one infinite arc: the same steps as before).
* Certified starts. The disc bound along the path length: the path has moved at most
  ``length(mu)`` (the running integral of ``|v_k|``) from the pose, so robot j's disc
  cannot reach it while ``length(mu) + v_max[j] mu < d0 - rho``; its first crossing, on
  the arc where it happens, starts the pair (one arc: ``(d0 - rho) / (|v| + v_max[j])``,
  bit for bit). The circle bound holds only while the first arc runs: ``max(T0,
  min(t_circ, T_1))``. Walls likewise (``(d0 - c_i)`` against the path length), and a
  wall is pruned by the first arc's circle only if that arc runs to the horizon.
* The neighbour search and the disc-bound filter use the plan's largest ``|v|`` over the
  arcs that run for a positive time before the horizon.

Rounding: the boundary times are float sums (off by ``~1e-16 T``, a path offset below
``1e-15 m`` at these speeds) and the start poses are computed once; both are absorbed by the
rounding slack below.

Own margin (uncertainty of the robot's own path)
================================================

``own_margin`` (a scalar or an ``(N,)`` array, finite, ``>= 0``, default 0) is extra
clearance around robot i's *own* open-loop path, used for robot i's safe time only: for
robot i the pair contact distance is ``rho_ij = r_i + r_j + margin + own_margin[i]`` and
the wall clearance ``r_i + wall_radius + margin + own_margin[i]``. It is for the
uncertainty of where robot i's path runs, e.g. packet delay: a robot that starts its new
command up to ``max_delay`` late, from a pose the host does not know exactly, runs within
some distance of the path computed here, and its safe time must hold for every such path.
It is per robot because that uncertainty is (each robot's link has its own delay), and
one-sided because it is a property of the robot whose path is certified, not of the pair:
the neighbour j is anywhere in its reachable set already, so the pair ``(j, i)`` (robot
j's safe time, i the neighbour) uses ``own_margin[j]``, not ``own_margin[i]``. Growing r_i
by ``own_margin[i]`` would give robot i's row the same (up to the rounding of the sum,
tested) but would also shrink every neighbour's safe time against robot i. Every bound
that uses rho or the wall clearance uses the grown values (the disc-bound filter and
start, the circle bound, the pruning of walls, the march), and the neighbour search
radius grows by ``max(own_margin)``, so the kernel stays never late.
``own_wall_margin`` (default ``None``: the same as ``own_margin``) replaces it for the walls
only: a margin for what the neighbours can do meanwhile (e.g. while the robot brakes,
:mod:`safetime_env.delay`) has no part against a wall, which does not move.
With ``own_margin = 0`` (scalar or all-zero array) every output, report included, is the
one without it bit for bit, on both backends (tested): the margin is added last, and
``x + 0.0`` is ``x``. ``method="thesis"`` refuses a nonzero ``own_margin`` (ValueError:
the printed method has point robots).

Own time shift (the neighbours' sets taken later)
=================================================

``own_time_shift`` (a scalar or an ``(N,)`` array of seconds, finite, ``>= 0``, default 0)
takes, for robot i's safe time only, every neighbour j's set at ``mu + T_i`` (``T_i =
own_time_shift[i]``) instead of ``mu``: ``s_ij`` is the first ``mu`` with
``dist(p_i(mu), S_j(mu + T_i)) <= rho_ij``. The walls do not move and are unaffected; the
pair ``(j, i)`` uses ``T_j`` (one-sided, like ``own_margin``). It is for braking: a robot
with bounded deceleration that starts braking at ``mu`` stays within its braking distance
``d_b`` of ``p_i(mu)`` (pass ``d_b`` as ``own_margin``) and stops within ``t_b``; meanwhile
its neighbour is in ``S_j(mu + tau) ⊆ S_j(mu + t_b)`` for ``tau <= t_b`` (the sets are
nested, they grow with time), so checking ``p_i(mu)`` against ``S_j(mu + t_b)`` inflated by
``rho_ij + d_b`` certifies braking from every ``mu`` before the safe time. (Growing
``S_j(mu)`` by ``v_max[j] t_b`` instead contains it but is loose while ``S_j`` is a thin
ellipse.) What changes, and why it stays never late (with ``tau = mu + T_i``; the path, its
arcs' times, the steps' clipping and the horizon stay in ``mu``):

* The march: the disc gap is ``|u(mu)| - v_max[j] tau - rho``, the ellipse's axes and
  their rates are taken at ``t = w_max[j] tau`` and the test "the ellipse can bind" is
  ``tau < T_STAR / w_max[j]``; the rate windows ``[t, t + w_max[j] win]`` are in j's time
  too. Every certificate is a statement about ``d/dmu``, and ``d tau / d mu = 1``: the
  Lipschitz constants ``|v_i| + v_max[j]``, ``|v_i| + sqrt(2) v_max[j]``, the disc's
  derivative and the sups of the axis rates over the (shifted) window hold as they are.
* The starts: j's disc at ``mu`` has radius ``v_max[j] (mu + T_i)``, so contact needs
  ``length(mu) + v_max[j] mu >= d0 - rho - v_max[j] T_i``: the disc-bound start is
  ``(d0 - rho - v_max[j] T_i) / (|v_i| + v_max[j])`` (plans: :func:`_first_reach` with that
  gap), the circle bound ``(|c| - R - rho - v_max[j] T_i) / v_max[j]``, both clipped at 0.
* The filter: a pair is dropped when its shifted disc bound is ``>= L``,
  ``d0 - rho - v_max[j] T_i >= (|v_i| + v_max[j]) L``; so a kept pair has ``d0 < (max |v| +
  max v_max) L + max rho + max v_max max T``, and the neighbour search radius grows by
  ``v_max.max() * max(own_time_shift)``. The per-robot pruning (a pair whose certified mu
  passes robot i's best value) compares path times and is unchanged.
* The start is not special any more: ``S_j(T_i)`` is not the point ``z_j`` when ``T_i >
  0``, and robot i may already be within ``rho_ij`` of it at ``mu = 0``. Nothing assumes
  ``f(0) > 0``: then both starts are ``<= 0`` (``dist(p_i(0), D_j(T_i)) <= rho``) and the
  march starts at 0, where the gap is ``<= 0``, takes no step and stops: that robot's safe
  time is 0 (tested).
* The report: ``limiter_axes`` and ``limiter_disc`` are the limiting set's at j's time
  ``times[i] + T_i``.

With ``own_time_shift = 0`` (scalar or all-zero array) every output, report included, is
the one without it bit for bit, on both backends (tested): the NumPy march then runs
without the shift (the default's code), the compiled one adds ``0.0`` (``x + 0.0`` is
``x``). ``method="thesis"`` refuses a nonzero ``own_time_shift`` (ValueError: the printed
method has the sets at ``mu``).

Own offset (the path of a point ahead of the robot)
===================================================

``own_offset`` (None, default, or an ``(N, 2)`` array of finite metres ``o_i = [forward,
left]`` in robot i's body frame) makes robot i's own path, for its safe time only, that of
the point ``q_i = p_i + R(theta_i) o_i`` (robots and walls); its set, for every other
robot's safe time, stays round its centre ``p_i``. It is for braking: the braking path lies
in a cone ahead of the robot, whose enclosing disc is centred ahead of ``p_i``
(:mod:`safetime_env.braking`). On an arc ``(v, omega)`` the point moves at ``q' = R(theta)
(v - omega o_y, omega o_x)``: a unicycle of speed ``|(v - omega o_y, omega o_x)|``, the
same ``omega``, and heading ``theta + atan2(omega o_x, v - omega o_y)``, on the circle of
the robot's own centre of rotation. So the march runs unchanged on those arcs: each arc's
start pose is moved (from the robot's own start pose of that arc: the heading of ``q``
jumps where ``v / omega`` changes, the point does not), its speed replaced; the path
lengths, the plan's speed and the disc bounds follow from the new speeds. The neighbour
search runs on the poses, so its radius grows by ``max |o_i|``; the rounding slack's scale
covers both points. Rows of zero offset keep their arcs bit for bit, and with ``own_offset``
None or all zero every output is the one without it (tested); ``method="thesis"`` refuses
a nonzero one.

Per-robot limits (mixed teams)
==============================

``v_max``, ``w_max`` and ``radius`` are each a scalar (every robot alike) or an ``(N,)``
array, robot i's value at index i. Robot i's safe time certifies *its own* open-loop arc
(the command as sent; its own limits play no part in it) against every neighbour j
anywhere in *j's* reachable set, ``E_j ∩ D_j`` from ``v_max[j]``, ``w_max[j]``, at the
contact distance ``r_i + r_j + margin``; walls use ``r_i``. Every bound of the march is
per pair: the disc bound ``(d0 - rho_ij) / (|v_i| + v_max[j])``, the circle bound ``/
v_max[j]``, the Lipschitz constants ``|v_i| + v_max[j]`` and ``|v_i| + sqrt(2) v_max[j]``,
the axis rates scaled by ``v_max[j]`` over windows in ``t = w_max[j] mu``. Only the
neighbour search uses a bound over the team: the radius ``(max |v| + max v_max) L + max
rho`` (``max rho = 2 max r + margin + max own_margin``), plus ``max v_max max
own_time_shift``. Scalars are repeated to arrays, so a scalar and an array filled with it
give the same results bit for bit (tested). The pair ``(i, j)`` and the pair ``(j, i)``
are different problems: a slow robot next to a fast one gets the shorter safe time.

How the certified kernel works (and why it is never late, E2 in docs/errata.md)
====================================================================

*Neighbours.* A ``scipy.spatial.cKDTree`` lists the pairs within ``(max|v| + max v_max) L
+ max rho`` (Def 12 grown by the radii, E3); a pair whose disc bound ``T0 = (d0 - rho) /
(|v_i| + v_max_j)`` is ``>= L`` is dropped (below 48 robots all pairs are tested directly,
which is cheaper than building the tree and gives the same pairs). Cost is linear in N at
fixed density; walls are checked against every robot (O(N M), vectorized): a segment is
kept only if its distance ``d0`` to the robot is below ``|v_i| L + c_i`` (clearance
``c_i = r_i + wall_radius + margin + own_margin[i]``), and if the robot's whole circle
(centre c, radius R) comes within ``c_i`` of it (every point of the circle is ``>=
max(dmin - R, R - dmax)`` from the segment, ``dmin``/``dmax`` the nearest/farthest
distance of c to it); a kept pair starts at ``(d0 - c_i) / |v_i|`` (the path is
``|v_i|``-Lipschitz).

*One-sided Lipschitz bounds* (``v_max``, ``w_max`` here are the neighbour j's). The path
moves at speed ``|v_i|``; the disc radius grows at ``v_max``; in normalized units the
corrected semi-axes ``a = sqrt(2 (t^2 - alpha^2))``, ``b = sqrt(2) alpha`` satisfy ``0 <=
a', b' <= sqrt 2`` (``a'`` decreases from sqrt 2 to 0.586 on ``[0, t*]``, ``b' = sqrt 2
sin t`` up to pi/2, then sqrt 2; both are 1 on the disc after t*; the sets are nested),
and when the axes of a centred ellipse change by ``(da, db)`` its boundary moves by at
most ``max(|da|, |db|)``. So ``dist(., D)`` falls at most at ``|v_i| + v_max`` and
``dist(., E)`` at most at ``|v_i| + sqrt(2) v_max``: from a point with gap ``F > 0`` the
step ``F / Lip`` is certified (sphere tracing).

*Second-order (support-function) bounds.* For any unit ``n`` and convex ``K``,
``dist(p, K) >= n.p - h_K(n)`` (``h_K`` the support function): ``h_D(n) = v_max mu``,
``h_E(n) = sqrt(a^2 n_x^2 + b^2 n_y^2)`` in j's frame, which grows at most at ``v_max
sqrt(A^2 n_x^2 + B^2 n_y^2)`` over a window where ``A``, ``B`` bound the axis rates (a'
at the window's start, as it decreases; ``sqrt 2 sin`` at its end, as b' increases; the
disc rate 1 if the window passes t*). Along the arc ``n.p(mu + s) >= n.p(mu) + v_i (n.e(mu))
s - |v_i omega_i| s^2 / 2``. Each gives a quadratic lower bound of the gap whose first
positive root (closed form, no cancellation) is a certified step, Newton-like near a root.

*Certified starts.* ``T0`` above, and the circle bound: the arc stays on its circle
(centre c, radius R = |v_i / omega_i|), so the disc cannot reach it before
``(|c| - R - rho) / v_max`` (exact for a stationary robot; skipped for R > 1 km).

*Conservative advancement.* At each ``mu`` the kernel evaluates the disc gap exactly and a
lower bound of the ellipse gap (support function at the normal of a near-closest point:
Newton on the Lagrange multiplier; any normal is valid, the iteration only makes it
tight), and advances by the largest of the certified steps (Lipschitz and quadratic, for
E and for D: ``f > 0`` wherever *either* distance exceeds rho). So ``f > 0`` on
``[mu_k, mu_k+1)`` for every step and the first root is never stepped over. A pair stops
when its gap is below ``tol`` (it then returns ``mu + step``, still certified, within
``tol`` of contact), when it reaches the horizon, or after ``max_iter`` steps (it returns
its last certified ``mu``): always a lower bound of the first entry time, possibly early,
never late. Rounding is absorbed by raising every clearance by ``1e-12 m`` plus
``1e-14 x`` the coordinates' size. Walls use the same scheme with the exact
point-to-segment distance (the segment is static: speed ``|v_i|``). Pairs run vectorized
in lock-step over flat arrays, finished pairs are compacted away, and a pair whose
certified ``mu`` exceeds robot i's best finished value is dropped (it cannot lower the
minimum of Eq 48; ties finish, so the limiter is the smallest index attaining it). A
pair's result does not depend on the other pairs in the call.
*Bounded memory.* The march holds about 0.7 kB per pair, and robots stacked at one point
have N (N - 1) pairs (2.8 GB at N = 2,000 in one piece): beyond ``_PAIR_CHUNK`` pairs
(a cheap grid bound, then an exact count, decide) the pairs are generated and marched in
chunks of consecutive robots, folded into each robot's minimum and limiter, so that the
peak memory stays bounded (about 190 MB for 2,000 stacked robots) and the results are the
same (only ``n_iterations``, then the most of any chunk, may differ). The thesis method's
pairs are chunked the same way.
The compiled backend (``backend="numba"``, :mod:`safetime_env._safetime_jit`) runs the
same pairs, each robot's in the order of their certified starts, one at a time.

method="thesis" (baseline for ablations; unsound)
=================================================

Scalar limits only: the printed method has one set for all neighbours, so per-robot
``v_max`` / ``w_max`` arrays with different values raise a ``ValueError`` (an array whose
entries are all equal is taken as that scalar). As printed: Theorem 1's ellipse with
lateral semi-axis ``alpha`` (no disc), point robots (no radius, no margin), no walls,
neighbours ``||z_i - z_j|| < 2 L v_max`` (Def 12), and Def 17: descent on ``J_ij(mu) = Z^T
H_j(mu) Z`` from ``mu_0 = 1e-3 s`` (where ``J > 1``) with a central-difference gradient
and Armijo steps ``s beta^m``, ``s = L / |J'|`` (the first trial spans the horizon),
``beta = 1/2``, ``sigma = 1e-4``, up to 48 halvings, ``mu`` projected on ``[0, L]``; a
trial is accepted only if it keeps ``J > 1`` (the constraint of Eq 49). The loop stops
when no Armijo trial is feasible ("until J > 1" fails), at a stationary point (``J' >=
0``: the argmin of Eq 49), when the step is below ``1e-7 s`` or at ``L``; cap 100
iterations; ``s_ij`` is the last feasible iterate. The pairs run in lock-step and each
Armijo search evaluates its 48 trials at once (the same choice as sequential
backtracking). It is unsound: the printed ellipse excludes reachable points such as the
quarter-turn point ``(1, alpha)`` (E1); ``J`` is not convex in mu, so an Armijo step can
jump over the first entry into a later region with lower J (E2); robots have no size (E3);
walls are ignored (E4).

Size (about 1,400 lines, one concept): the certified first-entry march against robots and
walls, its validation, the per-scene dispatch and the printed method it is compared with
share the pair chunking, the minimum merging and :class:`SafeTimeReport`; split apart they
would need those private helpers across modules. The compiled twin is
:mod:`safetime_env._safetime_jit` (tests hold the two to 1e-15 s).

Version history: v0 (initial); v1: the compiled backend (numba), ``backend=``;
``wall_radius=`` (thick walls); v2: strict number checks, pairs in bounded chunks; v3:
per-robot limits (``v_max``, ``w_max`` scalar or ``(N,)``: each neighbour's set from its
own limits); v4: plans, ``commands`` ``(N, K, 3)`` (piecewise-arc paths; issue 15); v5:
``own_margin=`` (per-robot, one-sided clearance around a robot's own path, e.g. packet delay);
v6: ``own_time_shift=`` (per-robot, one-sided: the neighbours' sets at ``mu + T_i``, e.g. braking);
v7: ``own_offset=`` (per-robot: a point ahead of the robot runs its path, e.g. braking's disc).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial import cKDTree

from . import backend as kernel_backend
from ._checks import as_real, as_real_array, as_walls, is_real
from .backend import BACKENDS, default_backend
from .neighbours import BRUTE_FORCE_N, check_scene_size, scene_pairs
from .plans import arc_start_poses, arc_start_times, as_plans
from .reachability import T_STAR, reachable_ellipse, thesis_reachable_ellipse
from .unicycle import chord

__all__ = ["safe_times", "safe_times_detailed", "SafeTimeReport", "TOL", "MAX_ITER", "METHODS",
           "BACKENDS", "default_backend"]

#: Default stopping tolerance on ``f`` (metres): a pair stops within this distance of contact.
TOL = 1e-6
#: Default iteration budget per pair; on exhaustion the last certified ``mu`` is returned.
MAX_ITER = 64
#: Accepted values of ``method``.
METHODS = ("certified", "thesis")
_SQRT2 = float(np.sqrt(2.0))
_HALF_PI = 0.5 * np.pi
# Constants of the certified march, shared with its compiled twin (_safetime_jit):
#: Absolute slack (m) subtracted from every distance so that rounding cannot make a
#: certificate wrong; a relative term (``REL_SLACK * coordinate size``) is added per pair.
ABS_SLACK = 1e-12
REL_SLACK = 1e-14
#: Largest arc radius |v / omega| (m) for which the circle bounds are used (rounding of
#: |c| - R stays below 1e-13 m).
MAX_CIRCLE = 1e3
#: Newton steps for the near-closest point of an ellipse (tightness only, not soundness).
NEWTON_STEPS = 4

# Thesis (Def 17) gradient-descent parameters, see the module docstring.
_TH_MU0 = 1e-3
_TH_BETA = 0.5
_TH_SIGMA = 1e-4
_TH_HALVINGS = 48
_TH_GRAD_H = 1e-6
_TH_MIN_STEP = 1e-7
_TH_MAX_ITER = 100


@dataclass(frozen=True)
class SafeTimeReport:
    """Safe times with what limits them (enough to draw the thesis's Figures 15/16).

    ==================  ========  ==========================================================
    field               shape     meaning
    ==================  ========  ==========================================================
    ``times``           (N,)      safe times (s), in ``[0, horizon]``
    ``limiter``         (N,) int  index j of the neighbour that limits i; -1 = the horizon
                                  (nothing limits), -2 = a wall
    ``wall``            (N,) int  index of the limiting wall segment, else -1
    ``limiter_axes``    (N, 2)    semi-axes (a, b) (along j's heading, lateral) of the
                                  limiting neighbour's ellipse at ``mu = times[i]`` (the set
                                  that stops i, centred on ``poses[j]``, rotated by phi_j);
                                  NaN where ``limiter < 0``
    ``limiter_disc``    (N,)      radius ``v_max[j] * times[i]`` of the reach disc intersected
                                  with that ellipse (certified method; ``inf`` for the thesis
                                  method, which has no disc); NaN where ``limiter < 0``
    ``method``          str       ``"certified"`` or ``"thesis"``
    ``n_pairs``         int       robot-robot and robot-wall pairs examined
    ``n_iterations``    int       the most march steps any pair took (NumPy: lock-step
                                  iterations, the most of any chunk of pairs; numba, whose
                                  sorted schedule drops more pairs early, may report fewer
                                  for the same times)
    ==================  ========  ==========================================================
    """

    times: np.ndarray
    limiter: np.ndarray
    wall: np.ndarray
    limiter_axes: np.ndarray
    limiter_disc: np.ndarray
    method: str
    n_pairs: int
    n_iterations: int


# ----------------------------------------------------------------------------- validation


def _positive(name: str, x: object) -> float:
    # as_real refuses True, "0.3" and 1j, which float() would take as numbers
    return as_real(name, x, low=0.0, low_open=True)


def _nonneg(name: str, x: object) -> float:
    return as_real(name, x, low=0.0)


def _array(name: str, x: object, shape_tail: tuple[int, ...]) -> np.ndarray:
    a = as_real_array(name, x)
    if a.size == 0 and a.ndim <= 1 + len(shape_tail):
        a = a.reshape((0,) + shape_tail)  # [] or np.zeros((0, k)): no robots
    if a.ndim != 1 + len(shape_tail) or a.shape[1:] != shape_tail:
        want = "(N, " + ", ".join(map(str, shape_tail)) + ")"
        raise ValueError(f"{name} must have shape {want}, got {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} must be finite (no NaN or inf)")
    return a


def _per_robot(name: str, x: object, n: int, positive: bool) -> np.ndarray:
    """A scalar or an ``(n,)`` array of finite numbers (``> 0`` if ``positive``, else
    ``>= 0``) -> a float ``(n,)`` array (a scalar is repeated); ValueError naming ``name``."""
    if isinstance(x, (bool, np.bool_)):
        raise ValueError(f"{name} must be a number or an (N,) array, got the bool {x!r}")
    if is_real(x) or (isinstance(x, np.ndarray) and x.ndim == 0):
        value = as_real(name, x, low=0.0, low_open=positive)  # finite, and the sign
        return np.full(n, value)
    a = as_real_array(name, x)
    if a.shape != (n,):
        raise ValueError(f"{name} must be a float or have shape ({n},) (one value per robot), "
                         f"got {a.shape}")
    if not np.all(np.isfinite(a)) or np.any(a <= 0 if positive else a < 0):
        raise ValueError(f"{name} must be finite and {'> 0' if positive else '>= 0'}")
    return a


def _unchecked_per_robot(x: float | np.ndarray, n: int) -> np.ndarray:
    """``check=False``: a float (N,) array as it is, anything else repeated N times."""
    return x if isinstance(x, np.ndarray) and x.ndim == 1 else np.full(n, float(x))


def _scalar_limit(name: str, a: np.ndarray) -> float:
    """The thesis method's scalar limit: the common value of a per-robot array, else a
    ValueError (Def 17 has one set for all neighbours)."""
    if a.size and np.any(a != a[0]):
        raise ValueError(f"method='thesis' needs one {name} for all robots (the printed method has "
                         f"no per-robot limits); got different values per robot")
    return float(a[0]) if a.size else 1.0


def _is_plan(commands: object) -> bool:
    """An array-like of three dimensions (plans); anything else is checked as (N, 2)."""
    try:
        return bool(np.ndim(cast(ArrayLike, commands)) == 3)
    except (TypeError, ValueError):  # ragged: the (N, 2) check names it
        return False


def _validate(poses: object, commands: object, v_max: object, w_max: object, radius: object, horizon: object,
              walls: object, margin: object, method: object, tol: object, max_iter: object,
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, float, np.ndarray, float, str,
                         float, int]:
    poses = _array("poses", poses, (3,))
    n = poses.shape[0]
    if _is_plan(commands):  # plans (N, K, 3) [v, omega, duration]
        commands = as_plans(commands, n)
    else:
        commands = _array("commands", commands, (2,))
        if commands.shape[0] != n:
            raise ValueError(f"commands must have one row per pose: {commands.shape[0]} != {n}")
    v_max = _per_robot("v_max", v_max, n, positive=True)
    w_max = _per_robot("w_max", w_max, n, positive=True)
    horizon = _nonneg("horizon", horizon)
    margin = _nonneg("margin", margin)
    r = _per_robot("radius", radius, n, positive=False)
    walls = as_walls(walls)
    if not isinstance(method, str) or method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    tol = _positive("tol", tol)
    if isinstance(max_iter, bool) or not isinstance(max_iter, (int, np.integer)) or max_iter < 1:
        raise ValueError(f"max_iter must be an int >= 1, got {max_iter!r}")
    return poses, commands, v_max, w_max, r, horizon, walls, margin, method, tol, int(max_iter)


# ------------------------------------------------------------------------ certified pieces


def _taylor_root(g0: np.ndarray, g1: np.ndarray, g2: np.ndarray) -> np.ndarray:
    """First ``s > 0`` with ``g0 + g1 s - g2 s^2 / 2 = 0`` (``g2 >= 0``); 0 where ``g0 <= 0``,
    ``inf`` where the quadratic stays positive. Written without cancellation."""
    g0 = np.maximum(g0, 0.0)
    disc = np.sqrt(g1 * g1 + 2.0 * g2 * g0)
    neg = 2.0 * g0 / (disc - g1)          # g1 < 0: both terms of the denominator add
    pos = (g1 + disc) / g2                # g1 >= 0: root beyond the vertex (inf if g2 = 0)
    s = np.where(g1 < 0.0, neg, pos)
    return np.where(g0 > 0.0, s, 0.0)


def _ellipse_axes_and_rates(mu: np.ndarray, v_max: float | np.ndarray, w_max: float | np.ndarray,
                            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Corrected Theorem-1 semi-axes (metres) for ``0 <= mu < T_STAR / w_max`` (the formula
    of :func:`~safetime_env.reachability.reachable_ellipse`, without its input checks since
    this is the hot loop, and without its cancellation in ``1 - cos t`` at small t), and the
    normalized axis rates ``a'(t)`` (padded upwards) and ``b'(t) = sqrt 2 alpha'(t)``, with
    ``t = w_max mu``."""
    t = mu * w_max
    quarter = t <= _HALF_PI
    tc = np.minimum(t, _HALF_PI)
    sq = np.sin(0.5 * tc)
    # alpha = 1 - cos t written as 2 sin^2(t / 2): no cancellation at small t
    al = np.where(quarter, 2.0 * sq * sq, t - _HALF_PI + 1.0)
    dal = np.where(quarter, np.sin(tc), 1.0)
    an = np.sqrt(np.maximum(2.0 * (t - al) * (t + al), 0.0))
    unit = v_max / w_max
    ap = 2.0 * (t - al * dal) / an
    # a' -> sqrt 2 as t -> 0; the pad keeps the rounded value an upper bound
    ap = np.where(an > 0.0, np.minimum(ap * (1.0 + 1e-9), _SQRT2), _SQRT2)
    return an * unit, _SQRT2 * al * unit, ap, _SQRT2 * dal, t


def _window_rate_sup(ap0: np.ndarray, t1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sups of the normalized axis rates over ``[t0, t1]`` (``t0 < T_STAR``, ``ap0 = a'(t0)``):
    ``a'`` decreases on ``[0, T_STAR]`` and is 1 on the disc after; ``b' = sqrt 2 sin t`` on
    ``[0, pi/2]``, sqrt 2 up to ``T_STAR``, 1 after (checked in the tests)."""
    cross = t1 > T_STAR
    A = np.where(cross, np.maximum(ap0, 1.0), ap0)
    B = np.where(cross, _SQRT2,
                 np.minimum(_SQRT2 * np.sin(np.minimum(t1, _HALF_PI)) * (1.0 + 1e-12), _SQRT2))
    return A, B


def _ellipse_gap(ux: np.ndarray, uy: np.ndarray, a: np.ndarray, b: np.ndarray, iters: int = NEWTON_STEPS,
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Certified lower bound of ``dist((ux, uy), E(a, b))`` (axis-aligned, centred; negative
    inside) and the outward unit normal ``(nx, ny)`` it uses.

    The bound is ``n.p - h_E(n)``, valid for *any* unit n (support function); n is the
    normal at a near-closest boundary point ``q = (a^2 x / (a^2 + l), b^2 y / (b^2 + l))``
    whose multiplier l solves ``S(l) = (a x / (a^2 + l))^2 + (b y / (b^2 + l))^2 = 1``, found
    by Newton on ``S^(-1/2) - 1`` (exact for a circle), started from the larger of a lower
    bound of the root and the value that the radial projection of p suggests. The
    iteration only has to be good, not exact: it sets the tightness, not the soundness
    (4 steps: relative error of the distance ~1e-6, below 1e-3 in the worst cases seen).
    """
    px = np.abs(ux)
    py = np.abs(uy)
    a2 = a * a
    b2 = b * b
    ax = a * px
    by = b * py
    # radial estimate |p| (sqrt J - 1) / |(x / a^2, y / b^2)| and a lower bound of the root
    xa = px / a2
    yb = py / b2
    lam = np.hypot(px, py) * (np.sqrt(xa * px + yb * py) - 1.0) / np.hypot(xa, yb)
    lam = np.maximum(np.maximum(lam, np.hypot(ax, by) - a2),
                     np.maximum(np.maximum(by - b2, ax - a2), 0.0))
    floor = -0.999 * b2
    for _ in range(iters):
        A = a2 + lam
        B = b2 + lam
        tx = ax / A
        ty = by / B
        tx *= tx
        ty *= ty
        S = tx + ty
        # Newton on phi = S^(-1/2) - 1: the step is S (sqrt S - 1) / (tx / A + ty / B)
        lam = np.maximum(lam + S * (np.sqrt(S) - 1.0) / (tx / A + ty / B), floor)
    # normal at q is proportional to (q_x / a^2, q_y / b^2) = (x / (a^2 + l), y / (b^2 + l))
    nx = px / (a2 + lam)
    ny = py / (b2 + lam)
    nn = np.hypot(nx, ny)
    nx /= nn
    ny /= nn
    bad = ~np.isfinite(nx + ny)
    if bad.any():  # degenerate ellipse, point at the centre: the radial normal is valid
        pn = np.hypot(px[bad], py[bad])
        safe = pn > 0
        nx[bad] = np.where(safe, px[bad] / np.where(safe, pn, 1.0), 1.0)
        ny[bad] = np.where(safe, py[bad] / np.where(safe, pn, 1.0), 0.0)
    gap = nx * px + ny * py - np.sqrt(a2 * nx * nx + b2 * ny * ny)
    return gap, np.copysign(nx, ux), np.copysign(ny, uy)


#: Below this many robots the neighbour pairs are found by brute force (cheaper than
#: building a cKDTree); the pair set is the same.
_BRUTE_N = 48


#: Most ordered pairs that the NumPy kernels hold at once. The certified march keeps about
#: 0.7 kB per pair (its 16 state rows and the evaluator's temporaries), the thesis method
#: 48 Armijo trials per pair, so more pairs (robots stacked at one point have N (N - 1):
#: 2.8 GB at N = 2,000 in one piece) are generated and marched chunk by chunk, and the
#: peak memory stays bounded by the chunk whatever N. A pair's result does not depend on
#: the other pairs of its march, so the chunks give the same times and limiters.
_PAIR_CHUNK = 1 << 18
_THESIS_PAIR_CHUNK = 1 << 14


def _pair_count_bound(xy: np.ndarray, radius: float) -> int:
    """An upper bound of the ordered pairs ``i != j`` within ``radius`` of each other, in
    O(N): such a pair lies in the same or in adjacent cells of a grid of side ``>= radius``
    (coarsened to at most 4 N cells, so that spread-out robots cost no more)."""
    n = xy.shape[0]
    x, y = xy[:, 0], xy[:, 1]  # 1-D reductions: far cheaper than over axis 0 of a strided view
    x0, y0 = x.min(), y.min()
    ex, ey = x.max() - x0, y.max() - y0
    side = float(radius)
    while (ex // side + 1.0) * (ey // side + 1.0) > 4.0 * n:
        side *= 2.0
    w, h = int(ex // side) + 1, int(ey // side) + 1
    # (non-negative, so the truncation of astype is the floor; the minimum guards rounding)
    cx = np.minimum(((x - x0) / side).astype(np.int64), w - 1)
    cy = np.minimum(((y - y0) / side).astype(np.int64), h - 1)
    counts = np.bincount(cx * h + cy, minlength=w * h).reshape(w, h)
    padded = np.pad(counts, 1)
    around = sum(padded[1 + dx:1 + dx + w, 1 + dy:1 + dy + h] for dx in (-1, 0, 1) for dy in (-1, 0, 1))
    return int((counts * around).sum()) - n


def _pair_chunks(xy: np.ndarray, reach_radius: float, chunk: int, brute_n: int = _BRUTE_N,
                 ) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """Ordered pairs ``(I, J)``, ``i != j``, within ``reach_radius`` of each other, in
    chunks of at most ``chunk`` pairs (one chunk when they fit, as before chunking; a robot
    with more than ``chunk`` neighbours has its own chunk, linear in N). Up to ``brute_n``
    robots all pairs are tested directly (cheaper than a cKDTree, same pairs)."""
    n = xy.shape[0]
    if n <= brute_n:
        iu, ju = np.triu_indices(n, 1)
        ddx = xy[iu, 0] - xy[ju, 0]
        ddy = xy[iu, 1] - xy[ju, 1]
        hit = ddx * ddx + ddy * ddy <= reach_radius * reach_radius
        iu, ju = iu[hit], ju[hit]
        yield np.concatenate((iu, ju)), np.concatenate((ju, iu))
        return
    tree = cKDTree(xy)
    # Bounds of the count, cheapest first; the exact count (self pairs included) only when
    # both fail, i.e. when there are many pairs indeed.
    if (n * (n - 1) <= chunk or _pair_count_bound(xy, reach_radius) <= chunk
            or tree.count_neighbors(tree, reach_radius) - n <= chunk):
        pairs = tree.query_pairs(reach_radius, output_type="ndarray")
        if pairs.size == 0:
            e = np.zeros(0, dtype=np.intp)
            yield e, e
            return
        yield np.concatenate((pairs[:, 0], pairs[:, 1])), np.concatenate((pairs[:, 1], pairs[:, 0]))
        return
    # Too many pairs for one piece: blocks of consecutive robots with at most `chunk`
    # neighbours in all, each block's pairs found by a tree of its own against the whole
    # team (the same pairs: distance <= radius, as query_pairs).
    counts = tree.query_ball_point(xy, reach_radius, return_length=True) - 1
    ends = np.cumsum(counts)
    start = 0
    while start < n:
        stop = max(int(np.searchsorted(ends, (ends[start - 1] if start else 0) + chunk, side="right")),
                   start + 1)
        found = cKDTree(xy[start:stop]).sparse_distance_matrix(tree, reach_radius, output_type="ndarray")
        I = found["i"].astype(np.intp) + start
        J = found["j"].astype(np.intp)
        del found
        other = I != J
        yield I[other], J[other]
        start = stop


def _march(S: np.ndarray, rows: tuple[int, int, int], evaluate: _Evaluator, tol: float, horizon: float,
           max_iter: int, val: np.ndarray, best: np.ndarray) -> int:
    """Lock-step conservative advancement, shared by robot pairs and robot-wall pairs.

    ``S`` is the state (rows x pairs), ``rows = (MU, OWN, PID)``. ``evaluate(S)`` returns at
    each pair's ``mu`` the certified gap ``F`` (a lower bound of ``f``) and a certified step
    (``f > 0`` on ``[mu, mu + step)`` wherever ``F > 0``). A pair finishes when ``F < tol``
    (value: ``mu + step``, still certified), when ``mu`` reaches the horizon, or when its
    ``mu`` exceeds its robot's best finished value (dropped: it cannot lower the minimum of
    Eq 48; its ``val`` stays ``inf``; a pair that ties the minimum finishes, so the limiter,
    the smallest index attaining it, does not depend on the schedule). Finished pairs are
    compacted away.
    Returns the number of iterations.
    """
    MU, OWN, PID = rows
    it = 0
    while S.shape[1] and it < max_iter:
        it += 1
        F, step = evaluate(S)
        new_mu = np.minimum(S[MU] + step, horizon)
        own = S[OWN].astype(np.intp)
        done = (F < tol) | (new_mu >= horizon)
        if np.count_nonzero(done):
            val[S[PID, done].astype(np.intp)] = new_mu[done]
            np.minimum.at(best, own[done], new_mu[done])
        S[MU] = new_mu
        alive = ~done & (new_mu <= best[own])  # <=: ties finish (limiter rule)
        if np.count_nonzero(alive) < alive.size:
            S = S[:, alive]
    if S.shape[1]:  # budget exhausted: the last certified mu is a lower bound
        val[S[PID].astype(np.intp)] = S[MU]
        np.minimum.at(best, S[OWN].astype(np.intp), S[MU])
    return it


#: ``evaluate(S) -> (F, step)`` of :func:`_march`: certified gap and step of every pair.
_Evaluator = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
#: ``switch(S, cols)`` of :func:`_march_plan`: load the arc that runs at ``S[MU, cols]``.
_Switch = Callable[[np.ndarray, np.ndarray], None]


@dataclass(frozen=True)
class _Arcs:
    """Plans as the march uses them: every robot's last arc runs forever.

    ``plans`` (N, K', 3): the plans, with the stand-still arc ``(0, 0, inf)`` appended
    when some plan ends; arc k runs on ``[times[:, k], times[:, k + 1])`` (``times`` (N,
    K' + 1), float cumulative durations, last column ``inf``) from the pose ``poses[:, k]``
    (NaN if never reached; ``None`` for the compiled kernel, which has its own);
    ``length`` (N, K' + 1): the path length run by ``times[:, k]`` (where finite);
    ``speed`` (N,): the largest ``|v|`` of the arcs that run for a positive time before the
    horizon (the neighbour search's speed)."""

    plans: np.ndarray
    times: np.ndarray
    poses: np.ndarray | None
    length: np.ndarray
    speed: np.ndarray


def _plan_arcs(poses: np.ndarray, plans: np.ndarray, horizon: float, with_poses: bool = True) -> _Arcs:
    if np.any(np.isfinite(plans[:, :, 2].sum(axis=1))):  # some plan ends: then stands still
        stop = np.zeros((plans.shape[0], 1, 3))
        stop[:, 0, 2] = np.inf
        plans = np.concatenate((plans, stop), axis=1)
    k = plans.shape[1]
    times = arc_start_times(plans)
    times[:, k] = np.inf  # (it is already: the last arc is inf, or after an inf one)
    starts = None
    if with_poses:
        starts = arc_start_poses(poses, plans)[:, :k]
    speeds = np.abs(plans[:, :, 0])
    length = np.zeros((plans.shape[0], k + 1))
    with np.errstate(invalid="ignore"):  # 0 * inf: after an inf arc, never used
        np.cumsum(speeds * plans[:, :, 2], axis=1, out=length[:, 1:])
    runs = (plans[:, :, 2] > 0.0) & (times[:, :k] < horizon)
    speed = np.max(np.where(runs, speeds, 0.0), axis=1)
    return _Arcs(plans, times, starts, length, speed)


def _offset_start(start: np.ndarray, v: np.ndarray, w: np.ndarray, offset: np.ndarray,
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The arcs of the point ``offset`` (N, 2), ``[forward, left]`` in the body frame, of
    robots whose arcs start at ``start`` (N, K, 3) and run ``v``, ``w`` (N, K): that point is
    itself a unicycle on each arc (module docstring, *Own offset*), from the start pose
    ``(p + R(theta) o, theta + atan2(w o_x, v - w o_y))`` at speed ``|(v - w o_y, w o_x)|``
    with the same ``w``. Rows of zero offset are returned as they are (bit for bit)."""
    ox = offset[:, 0:1]
    oy = offset[:, 1:2]
    th = start[..., 2]
    c, s = np.cos(th), np.sin(th)
    bx = v - w * oy  # the point's velocity in the body frame
    by = w * ox
    speed = np.hypot(bx, by)
    moved = np.empty_like(start)
    moved[..., 0] = start[..., 0] + c * ox - s * oy
    moved[..., 1] = start[..., 1] + s * ox + c * oy
    moved[..., 2] = th + np.where(speed > 0.0, np.arctan2(by, bx), 0.0)
    keep = ~np.any(offset != 0.0, axis=1)
    moved[keep] = start[keep]
    return moved, np.where(keep[:, None], v, speed)


def _offset_arcs(arcs: _Arcs, start: np.ndarray, offset: np.ndarray, horizon: float,
                 ) -> tuple[_Arcs, np.ndarray]:
    """``arcs`` (start poses ``start`` (N, K, 3)) for the point ``offset`` ahead of each robot
    (:func:`_offset_start`): the arcs with the point's speeds, and its start poses."""
    moved, speed = _offset_start(start, arcs.plans[:, :, 0], arcs.plans[:, :, 1], offset)
    plans = arcs.plans.copy()
    plans[:, :, 0] = speed
    k = plans.shape[1]
    length = np.zeros((plans.shape[0], k + 1))
    with np.errstate(invalid="ignore"):  # 0 * inf: after an inf arc, never used
        np.cumsum(np.abs(speed) * plans[:, :, 2], axis=1, out=length[:, 1:])
    runs = (plans[:, :, 2] > 0.0) & (arcs.times[:, :k] < horizon)
    top = np.max(np.where(runs, np.abs(speed), 0.0), axis=1)
    return _Arcs(plans, arcs.times, moved if arcs.poses is not None else None, length, top), moved


def _first_reach(arcs: _Arcs, own: np.ndarray, vj: np.ndarray | float, gap: np.ndarray, divide: bool,
                 ) -> np.ndarray:
    """Certified start of pairs on plans: the first ``mu`` with ``length(mu) + vj mu >=
    gap`` (robot ``own``'s path has moved at most ``length(mu)``, the neighbour's disc
    grew by ``vj mu``; walls: ``vj = 0``), which is piecewise linear in mu: found on the arc
    where it crosses (``inf``-duration arcs: ``inf`` past their start). One arc from its
    start (time 0, length 0): ``gap / (|v| + vj)`` bit for bit (``divide``; else as ``gap *
    (1 / (|v| + vj))``, the robot pairs' form)."""
    t = arcs.times[own]
    c = arcs.length[own]
    vj_col = vj[:, None] if isinstance(vj, np.ndarray) else vj
    with np.errstate(invalid="ignore"):
        ends = np.where(np.isfinite(t[:, 1:]), c[:, 1:] + vj_col * t[:, 1:], np.inf)
    k = np.sum(ends < gap[:, None], axis=1)  # the first arc whose end reaches the gap
    rows = np.arange(own.size)
    tk = t[rows, k]
    rem = gap - c[rows, k] - vj * tk
    s = np.abs(arcs.plans[own, k, 0]) + vj
    return tk + (rem / s if divide else rem * (1.0 / s))


def _arc_at(arcs: _Arcs, own: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """Index of the arc of robot ``own`` that runs at ``mu`` (the first whose end is
    ``> mu``: zero-duration arcs are skipped)."""
    return np.sum(arcs.times[own, 1:] <= mu[:, None], axis=1)


def _march_plan(S: np.ndarray, rows: tuple[int, int, int, int, int], evaluate: _Evaluator, switch: _Switch,
                tol: float, horizon: float, max_iter: int, val: np.ndarray, best: np.ndarray) -> int:
    """:func:`_march` for piecewise paths: ``rows = (MU, OWN, PID, TE, SW)``, ``S[TE]`` the
    end of the pair's current arc, ``S[SW]`` its arc switches so far. Every step is clipped
    to the arc's end (the certificates hold along one arc); a pair that reaches it is moved
    to its next arc by ``switch``, and that step does not count against its budget: a pair
    stops after ``max_iter`` steps *plus* its switches. With one infinite arc the same
    steps, values and iteration count as :func:`_march`, bit for bit."""
    MU, OWN, PID, TE, SW = rows
    it = 0
    while S.shape[1]:
        it += 1
        F, step = evaluate(S)
        new_mu = np.minimum(np.minimum(S[MU] + step, S[TE]), horizon)
        own = S[OWN].astype(np.intp)
        done = (F < tol) | (new_mu >= horizon)
        if np.count_nonzero(done):
            val[S[PID, done].astype(np.intp)] = new_mu[done]
            np.minimum.at(best, own[done], new_mu[done])
        S[MU] = new_mu
        alive = ~done & (new_mu <= best[own])  # <=: ties finish (limiter rule)
        if np.count_nonzero(alive) < alive.size:
            S = S[:, alive]
        ends = np.flatnonzero(S[MU] >= S[TE])
        if ends.size:
            S[SW, ends] += 1.0
            switch(S, ends)
        out = it - S[SW] >= max_iter
        if np.count_nonzero(out):  # budget exhausted: the last certified mu is a lower bound
            val[S[PID, out].astype(np.intp)] = S[MU, out]
            np.minimum.at(best, S[OWN, out].astype(np.intp), S[MU, out])
            S = S[:, ~out]
    return it

# state rows of the robot-pair loop (_VJ, _WJ, _TSJ: the neighbour j's limits, T_STAR / w_max[j])
_UX, _UY, _CPSI, _SPSI, _V, _W, _RHO, _SP, _KAP, _ILD, _OWN, _PID, _MU, _VJ, _WJ, _TSJ = range(16)
# and for plans: the current arc's start and end times, the pair's arc switches, j
_TS, _TE, _SW, _JDX = range(16, 20)


def _arc_frame(S: np.ndarray, CP: int, SP: int, V: int, W: int, mu: np.ndarray,
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Position offset ``v mu sinc(w mu / 2) (cos, sin)(psi + w mu / 2)`` (Eq 41, chord form)
    and heading ``(cos, sin)(psi + w mu)``, with two trig calls (angle addition from the
    stored ``cos psi``, ``sin psi``); ``mu`` is the time since the arc's start."""
    half = 0.5 * S[W] * mu
    sh = np.sin(half)
    ch = np.cos(half)
    z = half == 0.0  # sinc(0) = 1 without np.where: (0 + 1) / (0 + 1); else sh / half exactly
    ln = S[V] * mu * ((sh + z) / (half + z))
    cp = S[CP]
    sp = S[SP]
    c2 = 1.0 - 2.0 * sh * sh
    s2 = 2.0 * sh * ch
    return ln * (cp * ch - sp * sh), ln * (sp * ch + cp * sh), cp * c2 - sp * s2, sp * c2 + cp * s2


def _robot_evaluator(horizon: float, plan: bool = False, shift_row: int | None = None) -> _Evaluator:
    """The certified gap and step of robot pairs; the neighbour j's limits are per pair
    (rows ``_VJ``, ``_WJ``; ``_TSJ = T_STAR / w_max[j]``, beyond which j's corrected
    ellipse is its disc: E = D). ``plan``: the arc started at ``S[_TS]`` (its local time
    ``mu - S[_TS]``; j's set at the absolute ``mu``) and ends at ``S[_TE]``, where the
    ellipse's window is clipped too. ``shift_row``: the row of robot i's own time shift
    ``T`` (j's set is taken at ``tau = mu + T``; ``None``: no shift, ``tau = mu``)."""

    def evaluate(S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        mu = S[_MU]
        vj = S[_VJ]
        # Own time shift: the path at mu, j's set at tau = mu + T. Only the set's size and
        # its rates move to tau (the disc radius vj tau, the axes and rates at w_max[j] tau,
        # the t* test); every rate is a d/dmu and T is a constant, so the Lipschitz constants
        # and the quadratic terms stay; the path, its arc times and the horizon stay in mu.
        tau = mu if shift_row is None else mu + S[shift_row]
        dx, dy, ex, ey = _arc_frame(S, _CPSI, _SPSI, _V, _W, mu - S[_TS] if plan else mu)
        ux = S[_UX] + dx
        uy = S[_UY] + dy
        d = np.sqrt(ux * ux + uy * uy)
        F = d - vj * tau - S[_RHO]                        # j's disc at tau: radius vj (mu + T)
        g1 = S[_V] * (ux * ex + uy * ey) / d - vj         # d/dmu of the disc gap
        step = np.maximum(np.maximum(F, 0.0) * S[_ILD], _taylor_root(F, g1, S[_KAP]))
        binding = np.flatnonzero(tau < S[_TSJ])           # the ellipse can bind before t* (at tau)
        idx: np.ndarray | slice
        if binding.size == mu.size:
            idx = slice(None)                             # all of them: views, not copies
        elif binding.size == 0:
            return F, step
        else:
            idx = binding
        me = mu[idx]
        ke = S[_KAP, idx]
        ve = vj[idx]
        we = S[_WJ, idx]
        # the axes and their rates at j's time tau (t0 = w_max[j] tau < T_STAR by `binding`),
        # so the window [t0, t0 + w_max[j] win] below is in j's (shifted) time too
        a, b, ap0, bp0, t0 = _ellipse_axes_and_rates(me if shift_row is None else tau[idx], ve, we)
        gap, nx, ny = _ellipse_gap(ux[idx], uy[idx], a, b)
        fE = gap - S[_RHO, idx]
        gp = S[_V, idx] * (nx * ex[idx] + ny * ey[idx])  # d/dmu of n.u (path term)
        nx *= nx
        ny *= ny
        # guess a window with the instantaneous support rate, then certify on it with
        # the sups of the axis rates over that window
        c0 = ve * np.sqrt(ap0 * ap0 * nx + bp0 * bp0 * ny)
        win = np.minimum(_taylor_root(fE, gp - c0, ke), horizon - me)
        if plan:  # the quadratic bound of the path holds up to the arc's end
            win = np.minimum(win, S[_TE, idx] - me)
        A1, B1 = _window_rate_sup(ap0, t0 + win * we)
        c1 = ve * np.sqrt(A1 * A1 * nx + B1 * B1 * ny)
        # j's ellipse boundary moves at most at sqrt(2) v_max[j] (its Lipschitz constant)
        sE = np.maximum(np.minimum(_taylor_root(fE, gp - c1, ke), win),
                        np.maximum(fE, 0.0) / (S[_SP, idx] + _SQRT2 * ve))
        F[idx] = np.maximum(F[idx], fE)
        step[idx] = np.maximum(step[idx], sE)
        return F, step

    return evaluate


def _certified_robots(poses: np.ndarray, commands: np.ndarray, radii: np.ndarray, v_max: np.ndarray,
                      w_max: np.ndarray, own_margin: np.ndarray, horizon: float, margin: float, tol: float,
                      max_iter: int, best: np.ndarray, detailed: bool = True, arcs: _Arcs | None = None,
                      own_time_shift: np.ndarray | None = None, own_poses: np.ndarray | None = None,
                      ) -> tuple[np.ndarray, np.ndarray, int, int]:
    """Pairwise safe times for robots; updates ``best`` (N,) in place. Returns
    ``(robot_best, limiter, n_pairs, n_iter)``: per robot the least certified pair value
    (``inf`` if none) and the smallest neighbour index attaining it (only if ``detailed``),
    the pairs examined and the most lock-step iterations of a chunk. ``arcs``: the robots
    run these plans (``commands`` is then unused). ``own_margin`` (N,): robot i's pairs use
    ``rho_ij = r_i + r_j + margin + own_margin[i]``; ``own_time_shift`` (N,) or ``None`` (no
    shift): robot i's pairs take j's set at ``mu + own_time_shift[i]``."""
    n = poses.shape[0]
    speed = np.abs(commands[:, 0]) if arcs is None else arcs.speed
    # a pair closer than its disc bound's reach (|v_i| + v_max[j]) L + rho_ij is within this
    reach = (speed.max() + v_max.max()) * horizon + 2.0 * radii.max() + margin + own_margin.max()
    cols = [poses[:, 0], poses[:, 1], poses[:, 2], radii, speed, np.abs(poses[:, :2]).max(axis=1), v_max, w_max,
            own_margin]
    if own_time_shift is not None:
        # Own time shift: a pair is kept while d0 - rho_ij - v_max[j] T_i < (|v_i| + v_max[j]) L
        # (the shifted disc bound below), so d0 < (max |v| + max v_max) L + max rho + max v_max
        # max T: the search radius grows by v_max.max() * max(own_time_shift)
        reach = reach + v_max.max() * own_time_shift.max()
        cols.append(own_time_shift)
    # per-robot columns gathered once for i and once for j (fewer numpy calls at small N)
    rob = np.stack(cols)
    rob_own = rob
    if own_poses is not None and own_poses is not poses:
        # own offset: robot i's path from its offset point (rows 0-2 of i's side); the search
        # runs on the poses, so it reaches |o| further; the rounding scale covers both points
        reach = reach + float(np.hypot(own_poses[:, 0] - poses[:, 0], own_poses[:, 1] - poses[:, 1]).max())
        rob[5] = np.maximum(rob[5], np.abs(own_poses[:, :2]).max(axis=1))
        rob_own = rob.copy()
        rob_own[0:3] = own_poses.T
    robot_best = np.full(n, np.inf)
    limiter = np.full(n, np.iinfo(np.intp).max, dtype=np.intp)
    n_pairs = it = 0
    for I, J in _pair_chunks(poses[:, :2], reach, _PAIR_CHUNK):
        I, J, val, it_c = _march_robot_pairs(I, J, rob, commands, horizon, margin, tol, max_iter, best, arcs,
                                             rob_own)
        n_pairs += I.size
        it = max(it, it_c)
        if detailed and I.size:
            _merge_minimum(robot_best, limiter, I, J, val)
    return robot_best, limiter, n_pairs, it


def _merge_minimum(best_val: np.ndarray, best_arg: np.ndarray, owner: np.ndarray, other: np.ndarray,
                   val: np.ndarray) -> None:
    """Fold the pairs ``(owner, other, val)`` into the per-robot minimum ``best_val`` and the
    smallest ``other`` attaining it ``best_arg`` (in place; chunk by chunk gives the same as
    all pairs at once)."""
    chunk_val = np.full(best_val.shape, np.inf)
    np.minimum.at(chunk_val, owner, val)
    chunk_arg = _argmin_index(best_val.size, owner, other, val, chunk_val)
    tie = chunk_val == best_val
    best_arg[tie] = np.minimum(best_arg[tie], chunk_arg[tie])
    lower = chunk_val < best_val
    best_arg[lower] = chunk_arg[lower]
    best_val[lower] = chunk_val[lower]


def _march_robot_pairs(I: np.ndarray, J: np.ndarray, rob: np.ndarray, commands: np.ndarray, horizon: float,
                       margin: float, tol: float, max_iter: int, best: np.ndarray, arcs: _Arcs | None = None,
                       rob_own: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """One chunk of ordered pairs: ``(I, J, val, n_iter)`` after the disc-bound filter,
    ``val`` = final certified value per pair (``inf`` where dropped). Robot i runs its
    command (or its plan, ``arcs``: ``rob[4]`` is then the plan's speed); the set is j's,
    from j's limits ``rob[6:8, J]``; the contact distance grows by i's own margin ``rob[8, I]``
    (one-sided: the pair (j, i) uses j's), and j's set is taken at ``mu + rob[9, I]``, i's own
    time shift, if ``rob`` has that row (one-sided likewise)."""
    if I.size == 0:
        return I, J, np.zeros(0), 0
    ri = (rob if rob_own is None else rob_own)[:, I]  # (rob_own: robot i's own offset path)
    rj = rob[:, J]
    dx = ri[0] - rj[0]
    dy = ri[1] - rj[1]
    rho = ri[3] + rj[3] + margin + ri[8]  # + own_margin[i] (0 adds nothing, bit for bit)
    d0 = np.sqrt(dx * dx + dy * dy)
    shifted = rob.shape[0] > 9  # robot i's own time shift T (rows only when some T > 0)
    if shifted:
        # Own time shift: j's disc at mu + T has radius v_max[j] (mu + T), so contact needs
        # length(mu) + v_max[j] mu >= d0 - rho - v_max[j] T; the pair is out if that gap is
        # not crossed before L (the shifted disc bound T0 >= L)
        lag = rj[6] * ri[9]
        keep = d0 - rho - lag < (ri[4] + rj[6]) * horizon
    else:
        keep = d0 - rho < (ri[4] + rj[6]) * horizon  # disc bound T0 < horizon
    if np.count_nonzero(keep) < keep.size:
        I, J, dx, dy, rho, d0 = I[keep], J[keep], dx[keep], dy[keep], rho[keep], d0[keep]
        ri = ri[:, keep]
        rj = rj[:, keep]
    P = I.size
    val = np.full(P, np.inf)
    if P == 0:
        return I, J, val, 0
    scale = np.maximum(ri[5], rj[5])  # the pair's coordinate size, for the rounding slack
    cj = np.cos(rj[2])
    sj = np.sin(rj[2])
    if arcs is None:
        v = commands[I, 0]
        w = commands[I, 1]
        sp = ri[4]
    else:  # the plan's first arc (its pose is the stamp's: the same rows as a command's)
        v = arcs.plans[I, 0, 0]
        w = arcs.plans[I, 0, 1]
        sp = np.abs(v)
    vj = rj[6]
    base = 16 if arcs is None else 20
    S = np.empty((base + 1 if shifted else base, P))
    shift_row = None
    if shifted:  # the last row: robot i's own time shift
        shift_row = base
        S[base] = ri[9]
    # j's frame: u(mu) = R(-phi_j) (z_i - z_j) + chord(phi_i - phi_j, v_i, omega_i, mu)
    S[_UX] = cj * dx + sj * dy
    S[_UY] = -sj * dx + cj * dy
    psi = ri[2] - rj[2]
    S[_CPSI] = np.cos(psi)
    S[_SPSI] = np.sin(psi)
    S[_V] = v
    S[_W] = w
    S[_RHO] = rho + (ABS_SLACK + REL_SLACK * scale)  # rounding slack folded into rho
    S[_SP] = sp
    S[_KAP] = np.abs(v * w)                            # |p''| along the arc
    S[_ILD] = 1.0 / (sp + vj)                          # 1 / Lipschitz constant of dist to D
    S[_VJ] = vj                                        # j's limits: its set, its rates
    S[_WJ] = rj[7]
    S[_TSJ] = T_STAR / rj[7]
    S[_OWN] = I
    S[_PID] = np.arange(P)
    # Certified starts: the disc bound T0 = (d0 - rho) / (|v_i| + v_max[j]); and, since the
    # arc stays on its circle (centre c, radius R = |v / omega|), |u(mu)| >= |c| - R, so j's
    # disc cannot reach it before (|c| - R - rho) / v_max[j] (skipped for huge R, where
    # |c| - R cancels and the bound is useless anyway).
    # (for a plan: the disc bound along its path length, the circle bound while its first
    # arc runs)
    # Own time shift T: j's disc radius at mu is v_max[j] (mu + T), i.e. both bounds hold with
    # the gap lowered by v_max[j] T: T0 = (d0 - rho - v_max[j] T) / (|v_i| + v_max[j]), t_circ =
    # (|c| - R - rho - v_max[j] T) / v_max[j]. Negative (the start already within rho of j's
    # set at T, which is not the point z_j when T > 0): the clip below starts the march at
    # mu = 0, where it finds f(0) <= 0 and stops with the value 0 (no step is taken at a gap
    # <= 0): the robot's safe time is 0.
    gap = d0 - S[_RHO] if not shifted else d0 - S[_RHO] - vj * S[base]
    t0 = gap * S[_ILD] if arcs is None else _first_reach(arcs, I, vj, gap, divide=False)
    R = v / w
    cx = S[_UX] - R * S[_SPSI]
    cy = S[_UY] + R * S[_CPSI]
    circle_gap = np.sqrt(cx * cx + cy * cy) - np.abs(R) - S[_RHO]
    if shifted:
        circle_gap = circle_gap - vj * S[base]
    t_circ = np.where(np.abs(R) <= MAX_CIRCLE, circle_gap / vj, 0.0)
    if arcs is None:
        S[_MU] = np.clip(np.maximum(t0, t_circ), 0.0, horizon)
        it = _march(S, (_MU, _OWN, _PID), _robot_evaluator(horizon, shift_row=shift_row), tol, horizon, max_iter,
                    val, best)
        return I, J, val, it
    S[_TS] = 0.0
    S[_TE] = arcs.times[I, 1]
    S[_SW] = 0.0
    S[_JDX] = J
    S[_MU] = np.clip(np.maximum(t0, np.minimum(t_circ, S[_TE])), 0.0, horizon)
    switch = _robot_switch(arcs, rob)
    later = np.flatnonzero(S[_MU] >= S[_TE])  # starts past its first arc
    if later.size:
        switch(S, later)
    it = _march_plan(S, (_MU, _OWN, _PID, _TE, _SW), _robot_evaluator(horizon, plan=True, shift_row=shift_row),
                     switch, tol, horizon, max_iter, val, best)
    return I, J, val, it


def _robot_switch(arcs: _Arcs, rob: np.ndarray) -> _Switch:
    """Move robot pairs ``cols`` to the arc of robot i that runs at their ``mu``: its start
    pose in j's frame, its command, its times (the rows of :func:`_march_robot_pairs`)."""

    def switch(S: np.ndarray, cols: np.ndarray) -> None:
        own = S[_OWN, cols].astype(np.intp)
        j = S[_JDX, cols].astype(np.intp)
        k = _arc_at(arcs, own, S[_MU, cols])
        p = cast(np.ndarray, arcs.poses)[own, k]
        rj = rob[:3, j]
        dx = p[:, 0] - rj[0]
        dy = p[:, 1] - rj[1]
        cj = np.cos(rj[2])
        sj = np.sin(rj[2])
        S[_UX, cols] = cj * dx + sj * dy
        S[_UY, cols] = -sj * dx + cj * dy
        psi = p[:, 2] - rj[2]
        S[_CPSI, cols] = np.cos(psi)
        S[_SPSI, cols] = np.sin(psi)
        v = arcs.plans[own, k, 0]
        w = arcs.plans[own, k, 1]
        sp = np.abs(v)
        S[_V, cols] = v
        S[_W, cols] = w
        S[_SP, cols] = sp
        S[_KAP, cols] = np.abs(v * w)
        S[_ILD, cols] = 1.0 / (sp + S[_VJ, cols])
        S[_TS, cols] = arcs.times[own, k]
        S[_TE, cols] = arcs.times[own, k + 1]

    return switch


# state rows of the robot-wall loop: per-robot rows, per-segment rows, per-pair rows
(_CPHI, _SPHI, _WV, _WHW, _CL, _WSP, _WKAP, _WOWN, _DX, _DY, _L2, _RX, _RY, _WPID,
 _WMU) = range(15)
# and for plans: the current arc's start and end times, the pair's arc switches, the wall
_WTS, _WTE, _WSW, _WIX = range(15, 19)


def _wall_evaluate(S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return _wall_gap(S, S[_WMU])


def _wall_evaluate_plan(S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return _wall_gap(S, S[_WMU] - S[_WTS])  # the arc's own time


def _wall_gap(S: np.ndarray, mu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    # _arc_frame and _taylor_root inlined with fewer numpy calls (this loop dominates the
    # cost at small N): the heading at mu is the half-angle direction turned by w mu / 2 again
    half = S[_WHW] * mu
    sh = np.sin(half)
    ch = np.cos(half)
    z = half == 0.0  # sinc(0) = 1 without np.where: (0 + 1) / (0 + 1); else sh / half exactly
    ln = S[_WV] * mu * ((sh + z) / (half + z))
    cp = S[_CPHI]
    sp = S[_SPHI]
    hx = cp * ch - sp * sh
    hy = sp * ch + cp * sh
    ex = hx * ch - hy * sh
    ey = hy * ch + hx * sh
    px = S[_RX] + ln * hx
    py = S[_RY] + ln * hy
    Dx, Dy = S[_DX], S[_DY]
    # S[_L2] holds 1 / |D|^2 (0 for a degenerate segment: t = 0, its single point)
    t = np.minimum(np.maximum((px * Dx + py * Dy) * S[_L2], 0.0), 1.0)
    qx = px - t * Dx      # from the closest point of the segment to the robot
    qy = py - t * Dy
    d = np.sqrt(qx * qx + qy * qy)
    F = d - S[_CL]
    g1 = S[_WV] * (qx * ex + qy * ey) / d
    g0 = np.maximum(F, 0.0)
    g2 = S[_WKAP]
    disc = np.sqrt(g1 * g1 + 2.0 * g2 * g0)
    # first positive root of g0 + g1 s - g2 s^2 / 2 (as _taylor_root, no cancellation)
    s = np.where(g1 < 0.0, 2.0 * g0 / (disc - g1), (g1 + disc) / g2)
    # static segment: |v|-Lipschitz (inf if v = 0); both steps are 0 where F <= 0
    step = np.where(F > 0.0, np.maximum(g0 / S[_WSP], s), 0.0)
    return F, step


def _certified_walls(poses: np.ndarray, commands: np.ndarray, radii: np.ndarray, own_margin: np.ndarray,
                     horizon: float, walls: np.ndarray, margin: float, tol: float, max_iter: int, best: np.ndarray,
                     arcs: _Arcs | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Robot-wall safe times; updates ``best`` in place. Returns ``(I, W, val, n_iter)``.
    ``arcs``: the robots run these plans (``commands`` is then unused). Robot i's clearance
    is ``r_i + margin + own_margin[i]`` (``margin``: the walls' margin, wall_radius included)."""
    n, m = poses.shape[0], walls.shape[0]
    e = np.zeros(0, dtype=np.intp)
    if m == 0 or n == 0:
        return e, e, np.zeros(0), 0
    A = walls[:, 0, :]
    D = walls[:, 1, :] - A
    Dx = D[:, 0]
    Dy = D[:, 1]
    len2 = Dx * Dx + Dy * Dy
    il2 = np.where(len2 > 0, 1.0 / np.where(len2 > 0, len2, 1.0), 0.0)  # 0: degenerate
    if arcs is None:
        v = commands[:, 0]
        w = commands[:, 1]
        speed = np.abs(v)
    else:  # the first arcs; the reach with the plans' speeds
        v = arcs.plans[:, 0, 0]
        w = arcs.plans[:, 0, 1]
        speed = arcs.speed
    clear = radii + margin + own_margin  # (every bound below uses it: prefilter, circle, start, march)
    rmax = np.abs(poses[:, :2]).max(axis=1)   # coordinate sizes, for the rounding slacks
    wmax = np.abs(walls).reshape(m, 4).max(axis=1)
    # static distance of every robot to every wall (O(N M)) to keep the reachable walls only
    rx = poses[:, None, 0] - A[None, :, 0]
    ry = poses[:, None, 1] - A[None, :, 1]
    tt = np.minimum(np.maximum((rx * Dx + ry * Dy) * il2, 0.0), 1.0)
    qx = rx - tt * Dx
    qy = ry - tt * Dy
    d0 = np.sqrt(qx * qx + qy * qy)
    # the march's clearance, rounding slack included (else a robot exactly at a segment,
    # d0 computed as 1e-17 with zero clearance, would be pruned as "never reached")
    gap0 = d0 - (clear[:, None] + (ABS_SLACK + REL_SLACK * np.maximum(rmax[:, None], wmax[None, :])))
    near = (gap0 < (speed * horizon)[:, None]) | (gap0 <= 0.0)
    # Circle bound: the arc stays on its circle (centre c, radius R = |v / omega|), and every
    # point of that circle is at least max(dmin - R, R - dmax) from the segment (dmin, dmax:
    # nearest and farthest distance of c to the segment), so a wall farther than the
    # clearance from the whole circle is never reached (skipped for huge R, as for robots;
    # the slack 1e-9 m + 1e-12 (|c| + R) is far above the rounding of c and of the bound).
    cphi = np.cos(poses[:, 2])
    sphi = np.sin(poses[:, 2])
    circ = (np.abs(w) > 0.0) & (np.abs(v) <= MAX_CIRCLE * np.abs(w))
    if arcs is not None:  # (a plan stays on its first circle only while its first arc runs)
        circ &= arcs.times[:, 1] >= horizon
    if circ.any() and near.any():
        R = np.where(circ, v / np.where(circ, w, 1.0), 0.0)
        cxr = rx - (R * sphi)[:, None]   # circle centre relative to end A
        cyr = ry + (R * cphi)[:, None]
        tc = np.minimum(np.maximum((cxr * Dx + cyr * Dy) * il2, 0.0), 1.0)
        ux = cxr - tc * Dx
        uy = cyr - tc * Dy
        dmin = np.sqrt(ux * ux + uy * uy)
        ux = cxr - Dx
        uy = cyr - Dy
        dmax = np.sqrt(np.maximum(cxr * cxr + cyr * cyr, ux * ux + uy * uy))
        aR = np.abs(R)
        aR = aR[:, None]
        big = 1e-9 + 2e-12 * (rmax[:, None] + wmax[None, :] + aR)  # per pair: no cross-talk
        near &= ~(circ[:, None] & (np.maximum(dmin - aR, aR - dmax) > clear[:, None] + big))
    I, W = np.nonzero(near)
    P = I.size
    val = np.full(P, np.inf)
    if P == 0:
        return I, W, val, 0
    rob = np.stack((cphi, sphi, v, 0.5 * w, clear, np.abs(v), np.abs(v * w),
                    np.arange(n, dtype=float)))
    S = np.concatenate((rob[:, I], np.stack((Dx, Dy, il2))[:, W],
                        np.stack((rx[I, W], ry[I, W], np.arange(P, dtype=float),
                                  d0[I, W]))))
    S[_CL] += ABS_SLACK + REL_SLACK * np.maximum(rmax[I], wmax[W])
    # Certified start: the path moves at speed |v| and the distance to a segment is
    # 1-Lipschitz, so contact needs at least (d0 - clearance) / |v| seconds (the first
    # Lipschitz step, taken here for free from the prefilter's distances; for a plan |v|
    # is its largest speed).
    if arcs is None:
        S[_WMU] = np.minimum(np.maximum((S[_WMU] - S[_CL]) / S[_WSP], 0.0), horizon)
        it = _march(S, (_WMU, _WOWN, _WPID), _wall_evaluate, tol, horizon, max_iter, val, best)
        return I, W, val, it
    S = np.concatenate((S, np.stack((np.zeros(P), arcs.times[I, 1], np.zeros(P), W.astype(float)))))
    S[_WMU] = np.minimum(np.maximum(_first_reach(arcs, I, 0.0, S[_WMU] - S[_CL], divide=True), 0.0), horizon)
    switch = _wall_switch(arcs, A)
    later = np.flatnonzero(S[_WMU] >= S[_WTE])  # starts past its first arc
    if later.size:
        switch(S, later)
    it = _march_plan(S, (_WMU, _WOWN, _WPID, _WTE, _WSW), _wall_evaluate_plan, switch, tol, horizon, max_iter,
                     val, best)
    return I, W, val, it


def _wall_switch(arcs: _Arcs, A: np.ndarray) -> _Switch:
    """Move robot-wall pairs ``cols`` to the arc of the robot that runs at their ``mu`` (the
    rows of :func:`_certified_walls`; ``A`` (M, 2) the segments' first ends)."""

    def switch(S: np.ndarray, cols: np.ndarray) -> None:
        own = S[_WOWN, cols].astype(np.intp)
        k = _arc_at(arcs, own, S[_WMU, cols])
        p = cast(np.ndarray, arcs.poses)[own, k]
        a = A[S[_WIX, cols].astype(np.intp)]
        S[_RX, cols] = p[:, 0] - a[:, 0]
        S[_RY, cols] = p[:, 1] - a[:, 1]
        S[_CPHI, cols] = np.cos(p[:, 2])
        S[_SPHI, cols] = np.sin(p[:, 2])
        v = arcs.plans[own, k, 0]
        w = arcs.plans[own, k, 1]
        S[_WV, cols] = v
        S[_WHW, cols] = 0.5 * w
        S[_WSP, cols] = np.abs(v)
        S[_WKAP, cols] = np.abs(v * w)
        S[_WTS, cols] = arcs.times[own, k]
        S[_WTE, cols] = arcs.times[own, k + 1]

    return switch


def _argmin_index(n: int, owner: np.ndarray, other: np.ndarray, val: np.ndarray, target: np.ndarray,
                  ) -> np.ndarray:
    """For each robot, the smallest ``other`` index among pairs with ``val == target[owner]``."""
    out = np.full(n, np.iinfo(np.intp).max, dtype=np.intp)
    if owner.size:
        hit = val <= target[owner]
        np.minimum.at(out, owner[hit], other[hit])
    return out


def _certified(poses: np.ndarray, commands: np.ndarray, radii: np.ndarray, v_max: np.ndarray, w_max: np.ndarray,
               own_margin: np.ndarray, own_wall_margin: np.ndarray, own_time_shift: np.ndarray, horizon: float,
               walls: np.ndarray, margin: float, wall_margin: float, tol: float, max_iter: int,
               detailed: bool = True, own_offset: np.ndarray | None = None) -> SafeTimeReport | np.ndarray:
    # inf / nan from 0-divisions are handled explicitly (np.where / comparisons)
    with np.errstate(all="ignore"):
        return _certified_impl(poses, commands, radii, v_max, w_max, own_margin, own_wall_margin, own_time_shift,
                               horizon, walls, margin, wall_margin, tol, max_iter, detailed, own_offset)


def _certified_impl(poses: np.ndarray, commands: np.ndarray, radii: np.ndarray, v_max: np.ndarray,
                    w_max: np.ndarray, own_margin: np.ndarray, own_wall_margin: np.ndarray,
                    own_time_shift: np.ndarray, horizon: float, walls: np.ndarray, margin: float,
                    wall_margin: float, tol: float, max_iter: int, detailed: bool,
                    own_offset: np.ndarray | None = None) -> SafeTimeReport | np.ndarray:
    n = poses.shape[0]
    best = np.full(n, horizon)   # Eq 48, updated as pairs finish
    arcs = _plan_arcs(poses, commands, horizon) if commands.ndim == 3 else None
    own_poses = poses
    if own_offset is not None:  # robot i's own path is its offset point's; its set stays at its pose
        if arcs is None:
            moved, speed = _offset_start(poses[:, None, :], commands[:, None, 0], commands[:, None, 1], own_offset)
            own_poses = moved[:, 0]
            commands = np.stack((speed[:, 0], commands[:, 1]), axis=1)
        else:
            arcs, moved = _offset_arcs(arcs, cast(np.ndarray, arcs.poses), own_offset, horizon)
            own_poses = moved[:, 0]
    # all-zero shifts: the march without the shift row (the default's code, bit for bit)
    shift = own_time_shift if np.any(own_time_shift != 0.0) else None
    robot_best, jr, n_robot_pairs, it_r = _certified_robots(
        poses, commands, radii, v_max, w_max, own_margin, horizon, margin, tol, max_iter, best, detailed, arcs,
        shift, own_poses)
    # the walls do not move: the own time shift plays no part there
    IW, W, wval, it_w = _certified_walls(own_poses, commands, radii, own_wall_margin, horizon, walls, wall_margin,
                                         tol, max_iter, best, arcs)
    if not detailed:
        return best
    wall_best = np.full(n, np.inf)
    if IW.size:
        np.minimum.at(wall_best, IW, wval)
    times = np.minimum(horizon, np.minimum(robot_best, wall_best))
    limiter = np.full(n, -1, dtype=np.intp)
    wall = np.full(n, -1, dtype=np.intp)
    by_robot = (robot_best <= wall_best) & (robot_best < horizon)
    by_wall = (wall_best < robot_best) & (wall_best < horizon)
    jw = _argmin_index(n, IW, W, wval, wall_best)
    limiter[by_robot] = jr[by_robot]
    limiter[by_wall] = -2
    wall[by_wall] = jw[by_wall]
    axes = np.full((n, 2), np.nan)
    disc = np.full(n, np.nan)
    if np.any(by_robot):
        j = jr[by_robot]  # the limiting neighbour's set, from its own limits
        # at j's time: times + own_time_shift (+ 0.0 is the unshifted value, bit for bit)
        at = times[by_robot] + own_time_shift[by_robot]
        a, b = reachable_ellipse(at, v_max[j], w_max[j])
        axes[by_robot, 0] = a
        axes[by_robot, 1] = b
        disc[by_robot] = v_max[j] * at
    return SafeTimeReport(times, limiter, wall, axes, disc, "certified", int(n_robot_pairs + IW.size),
                          int(max(it_r, it_w)))


# ---------------------------------------------------------------------------- thesis method


def _thesis_J(pair: Sequence[np.ndarray], mu: np.ndarray, v_max: float, w_max: float) -> np.ndarray:
    """Def 17's cost ``J = Z^T H_j(mu) Z`` with the printed ellipse; broadcasts over mu.
    ``pair`` is ``(ux0, uy0, psi, v, w)``: i's offset in j's frame, heading and command."""
    ux0, uy0, psi, v, w = pair
    dx, dy, _ = chord(psi, v, w, mu)
    zx = ux0 + dx
    zy = uy0 + dy
    a, b = thesis_reachable_ellipse(mu, v_max, w_max)
    with np.errstate(divide="ignore", invalid="ignore"):
        J = (zx / a) ** 2 + (zy / b) ** 2
    # mu = 0: the ellipse is the point z_j; J = inf outside it, 0 on it
    return np.where(np.isnan(J), 0.0, J)


def _thesis(poses: np.ndarray, commands: np.ndarray, v_max: float, w_max: float, horizon: float,
            ) -> SafeTimeReport:
    n = poses.shape[0]
    limiter = np.full(n, -1, dtype=np.intp)
    r_nb = 2.0 * horizon * v_max  # Def 12
    pair_best = np.full(n, np.inf)
    pair_arg = np.full(n, np.iinfo(np.intp).max, dtype=np.intp)
    P = it = 0
    if n > 1 and r_nb > 0:
        # the pairs come from the tree whatever N (brute_n=0), chunk by chunk
        for I, J in _pair_chunks(poses[:, :2], r_nb, _THESIS_PAIR_CHUNK, brute_n=0):
            I, J, s_ij, it_c = _thesis_pairs(I, J, poses, commands, v_max, w_max, horizon)
            P += I.size
            it = max(it, it_c)  # a pair's iterations do not depend on the others
            if I.size:
                _merge_minimum(pair_best, pair_arg, I, J, s_ij)
    times = np.minimum(pair_best, horizon)
    lim = times < horizon
    limiter[lim] = pair_arg[lim]
    axes = np.full((n, 2), np.nan)
    disc = np.full(n, np.nan)
    by = limiter >= 0
    if np.any(by):
        a, b = thesis_reachable_ellipse(times[by], v_max, w_max)
        axes[by, 0], axes[by, 1] = a, b
        disc[by] = np.inf
    return SafeTimeReport(times, limiter, np.full(n, -1, dtype=np.intp), axes, disc, "thesis",
                          int(P), int(it))


def _thesis_pairs(I: np.ndarray, J: np.ndarray, poses: np.ndarray, commands: np.ndarray, v_max: float,
                  w_max: float, horizon: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Def 17 on one chunk of ordered pairs: ``(I, J, s_ij, n_iter)`` for the pairs closer
    than ``2 L v_max`` (strictly, as printed)."""
    if I.size == 0:
        return I, J, np.zeros(0), 0
    dx = poses[I, 0] - poses[J, 0]
    dy = poses[I, 1] - poses[J, 1]
    keep = np.hypot(dx, dy) < 2.0 * horizon * v_max  # strict, as printed
    I, J, dx, dy = I[keep], J[keep], dx[keep], dy[keep]
    P = I.size
    it = 0
    if P == 0:
        return I, J, np.zeros(0), 0
    cj, sj = np.cos(poses[J, 2]), np.sin(poses[J, 2])
    prm = [cj * dx + sj * dy, -sj * dx + cj * dy, poses[I, 2] - poses[J, 2],
           commands[I, 0], commands[I, 1]]
    s_ij = np.zeros(P)
    mu0 = min(_TH_MU0, horizon)
    mu = np.full(P, mu0)
    Jmu = _thesis_J(prm, mu, v_max, w_max)
    act = np.flatnonzero(Jmu > 1.0)       # J(mu_0) <= 1: no feasible start, s_ij = 0
    mu, Jmu = mu[act], Jmu[act]
    halve = _TH_BETA ** np.arange(_TH_HALVINGS)
    while act.size and it < _TH_MAX_ITER:
        it += 1
        p = [x[act] for x in prm]
        lo = np.maximum(mu - _TH_GRAD_H, 0.0)
        hi = np.minimum(mu + _TH_GRAD_H, horizon)
        g = (_thesis_J(p, hi, v_max, w_max) - _thesis_J(p, lo, v_max, w_max)) / (hi - lo)
        # Armijo trial steps s beta^m with s = L / |J'|: the first trial spans the horizon
        gam = (horizon / np.maximum(np.abs(g), 1e-300))[:, None] * halve[None, :]
        trial = np.clip(mu[:, None] - gam * g[:, None], 0.0, horizon)
        pc = [x[:, None] for x in p]
        Jt = _thesis_J(pc, trial, v_max, w_max)
        ok = (Jt > 1.0) & (Jt <= Jmu[:, None] + _TH_SIGMA * g[:, None] * (trial - mu[:, None]))
        anyok = ok.any(axis=1)
        first = np.argmax(ok, axis=1)
        new = np.where(anyok, trial[np.arange(act.size), first], mu)
        Jnew = np.where(anyok, Jt[np.arange(act.size), first], Jmu)
        stop = ~anyok | (g >= 0.0) | (np.abs(new - mu) < _TH_MIN_STEP)
        mu = np.where(g >= 0.0, mu, new)
        Jmu = np.where(g >= 0.0, Jmu, Jnew)
        s_ij[act[stop]] = mu[stop]
        keep = ~stop
        act, mu, Jmu = act[keep], mu[keep], Jmu[keep]
    s_ij[act] = mu  # iteration cap
    return I, J, np.minimum(s_ij, horizon), it


# ----------------------------------------------------------------------- compiled backend


def _certified_jit(poses: np.ndarray, commands: np.ndarray, radii: np.ndarray, v_max: np.ndarray,
                   w_max: np.ndarray, own_margin: np.ndarray, own_wall_margin: np.ndarray,
                   own_time_shift: np.ndarray, horizon: float, walls: np.ndarray, margin: float,
                   wall_margin: float, tol: float, max_iter: int, detailed: bool = True,
                   scene_size: int | None = None, own_offset: np.ndarray | None = None,
                   ) -> SafeTimeReport | np.ndarray:
    jit = kernel_backend.compiled_kernel()
    n = poses.shape[0]
    if commands.ndim == 3:
        arcs = _plan_arcs(poses, commands, horizon, with_poses=False)
    else:  # one infinite arc per robot
        plans = np.empty((n, 1, 3))
        plans[:, 0, :2] = commands
        plans[:, 0, 2] = np.inf
        times = np.zeros((n, 2))
        times[:, 1] = np.inf
        arcs = _Arcs(plans, times, None, times, np.abs(commands[:, 0]))  # (length unused)
    if arcs.plans.shape[1] > 1:  # (compiled apart from the kernel, which then compiles faster)
        arc_poses = jit._start_poses(np.ascontiguousarray(poses, dtype=float), arcs.plans, arcs.times)
    else:
        arc_poses = poses[:, None, :]
    offset_reach = 0.0
    if own_offset is not None:  # robot i's own path is its offset point's (the kernel reads arc_poses)
        arcs, arc_poses = _offset_arcs(arcs, np.asarray(arc_poses, dtype=float), own_offset, horizon)
        offset_reach = float(np.hypot(own_offset[:, 0], own_offset[:, 1]).max())
    # Def 12's neighbour radius, grown by the radii and the own margins; scenes of at most
    # BRUTE_FORCE_N robots test all their pairs and do not use it (not computed: 4 reductions)
    size = n if scene_size is None else scene_size
    reach = 0.0
    if size > BRUTE_FORCE_N:
        reach = (arcs.speed.max() + v_max.max()) * horizon + 2.0 * radii.max() + margin + own_margin.max()
        # own time shift: the shifted disc bound keeps d0 < ... + v_max[j] T_i (_certified_robots)
        reach = reach + v_max.max() * own_time_shift.max()
        # own offset: the search runs on the robots' poses, each own path's point within |o| of them
        reach = reach + offset_reach
    pairs, lo, hi = scene_pairs(poses[:, :2], reach, size)
    # C-contiguous float64 and plain scalars: one compiled signature for every caller
    c = np.ascontiguousarray
    times, limiter, wall, axes, n_pairs, n_iter = jit._kernel(
        c(poses, dtype=float), c(arcs.plans, dtype=float), c(arcs.times, dtype=float),
        c(arcs.length, dtype=float), c(arc_poses, dtype=float), c(arcs.speed, dtype=float), c(radii, dtype=float),
        c(own_margin, dtype=float), c(own_wall_margin, dtype=float), c(own_time_shift, dtype=float),
        c(v_max, dtype=float),
        c(w_max, dtype=float), float(horizon), c(walls, dtype=float).reshape(-1, 2, 2), float(margin),
        float(wall_margin), float(tol), int(max_iter), T_STAR, c(pairs, dtype=np.intp), lo, hi)
    if not detailed:
        return times
    # the limiting set's disc at j's time, times + own_time_shift (+ 0.0: bit for bit)
    disc = np.where(limiter >= 0, v_max[np.maximum(limiter, 0)] * (times + own_time_shift), np.nan)
    return SafeTimeReport(times, limiter, wall, axes, disc, "certified", int(n_pairs), int(n_iter))


def _by_scene(kernel: Callable[..., Any], per_robot: tuple[np.ndarray, ...], *args: Any, scene_size: int,
              ) -> SafeTimeReport:
    """A NumPy kernel run on each scene alone (``kernel(*per_robot arrays of the scene,
    *args)``), the reports joined (limiter indices made global): what each scene gets on its
    own, bit for bit."""
    n = per_robot[0].shape[0]
    parts = [kernel(*(a[k:k + scene_size] for a in per_robot), *args) for k in range(0, n, scene_size)]
    limiter = np.concatenate([np.where(p.limiter >= 0, p.limiter + k * scene_size, p.limiter)
                              for k, p in enumerate(parts)])
    join = lambda field: np.concatenate([getattr(p, field) for p in parts])  # noqa: E731
    return SafeTimeReport(join("times"), limiter, join("wall"), join("limiter_axes"), join("limiter_disc"),
                          parts[0].method, sum(p.n_pairs for p in parts),
                          max(p.n_iterations for p in parts))


# ------------------------------------------------------------------------------ public API


def _run(poses: Any, commands: Any, v_max: Any, w_max: Any, radius: Any, horizon: Any, walls: Any, margin: Any,
         wall_radius: Any, method: Any, tol: Any, max_iter: Any, backend: str | None, detailed: bool,
         scene_size: int | None = None, check: bool = True, own_margin: Any = 0.0,
         own_wall_margin: Any = None, own_time_shift: Any = 0.0,
         own_offset: Any = None) -> SafeTimeReport | np.ndarray:
    # Any: checked here (check=True) or valid by the caller's construction (check=False)
    if check:
        (poses, commands, v_max, w_max, radii, horizon, walls, margin, method, tol,
         max_iter) = _validate(poses, commands, v_max, w_max, radius, horizon, walls, margin,
                               method, tol, max_iter)
        wall_margin = margin + _nonneg("wall_radius", wall_radius)  # walls are capsules (E4)
        own = _per_robot("own_margin", own_margin, poses.shape[0], positive=False)
        own_wall = (own if own_wall_margin is None
                    else _per_robot("own_wall_margin", own_wall_margin, poses.shape[0], positive=False))
        # (the default, the float 0.0, is valid: no checks, ~1.4 us at small N)
        shift = (np.zeros(poses.shape[0]) if type(own_time_shift) is float and own_time_shift == 0.0
                 else _per_robot("own_time_shift", own_time_shift, poses.shape[0], positive=False))
        offset = _own_offset(own_offset, poses.shape[0])
        scene_size = check_scene_size(scene_size, poses.shape[0])
        if backend is None:
            backend = default_backend()
        elif not isinstance(backend, str) or backend not in BACKENDS:
            raise ValueError(f"backend must be None or one of {BACKENDS}, got {backend!r}")
        elif backend == "numba":
            try:
                kernel_backend.compiled_kernel()
            except ImportError as err:
                raise ValueError(f"backend='numba' needs numba ({err}): pip install "
                                 "'safetime_env[fast]', or use backend='numpy'") from None
    else:
        n = poses.shape[0]
        radii, wall_margin = radius, margin + wall_radius
        v_max, w_max = _unchecked_per_robot(v_max, n), _unchecked_per_robot(w_max, n)
        own = _unchecked_per_robot(own_margin, n)
        own_wall = own if own_wall_margin is None else _unchecked_per_robot(own_wall_margin, n)
        shift = (np.zeros(n) if type(own_time_shift) is float and own_time_shift == 0.0
                 else _unchecked_per_robot(own_time_shift, n))
        offset = None if own_offset is None or not np.any(own_offset) else own_offset
        scene_size = n if scene_size is None else scene_size
        backend = default_backend() if backend is None else backend
    n = poses.shape[0]
    if method == "thesis" and np.ndim(commands) == 3:
        raise ValueError("method='thesis' takes (N, 2) commands only (the printed method certifies one "
                         "command per robot), got plans of shape (N, K, 3) in commands")
    if method == "thesis":  # one scalar limit pair (Def 17 has one set for all neighbours)
        v_max, w_max = _scalar_limit("v_max", v_max), _scalar_limit("w_max", w_max)
        if np.any(own != 0.0) or np.any(own_wall != 0.0):
            raise ValueError("method='thesis' takes no own_margin or own_wall_margin (the printed method has "
                             "point robots: no radii, no margins); got a nonzero one")
        if np.any(shift != 0.0):
            raise ValueError("method='thesis' takes no own_time_shift (the printed method certifies the "
                             "neighbours' sets at mu); got a nonzero one")
        if offset is not None:
            raise ValueError("method='thesis' takes no own_offset (the printed method certifies the robot's "
                             "own arc); got a nonzero one")
    if n == 0 or horizon == 0.0:
        return SafeTimeReport(np.full(n, horizon), np.full(n, -1, dtype=np.intp),
                              np.full(n, -1, dtype=np.intp), np.full((n, 2), np.nan),
                              np.full(n, np.nan), method, 0, 0)
    if method == "thesis":
        with np.errstate(all="ignore"):  # J = inf at mu -> 0 is part of the method
            if scene_size < n:  # (point robots: the radii are not the method's)
                return _by_scene(_thesis, (poses, commands), v_max, w_max, horizon, scene_size=scene_size)
            return _thesis(poses, commands, v_max, w_max, horizon)
    if backend == "numba":
        return _certified_jit(poses, commands, radii, v_max, w_max, own, own_wall, shift, horizon, walls, margin,
                              wall_margin, tol, max_iter, detailed, scene_size, offset)
    if scene_size < n:
        if offset is None:
            report = _by_scene(_certified, (poses, commands, radii, v_max, w_max, own, own_wall, shift), horizon,
                               walls, margin, wall_margin, tol, max_iter, True, scene_size=scene_size)
        else:  # (the offset last, as a per-robot array: each scene gets its rows)
            report = _by_scene(_certified_offset, (poses, commands, radii, v_max, w_max, own, own_wall, shift,
                                                   offset), horizon, walls, margin, wall_margin, tol, max_iter,
                               scene_size=scene_size)
        return report if detailed else report.times
    return _certified(poses, commands, radii, v_max, w_max, own, own_wall, shift, horizon, walls, margin,
                      wall_margin, tol, max_iter, detailed, offset)


def _certified_offset(poses: np.ndarray, commands: np.ndarray, radii: np.ndarray, v_max: np.ndarray,
                      w_max: np.ndarray, own_margin: np.ndarray, own_wall_margin: np.ndarray,
                      own_time_shift: np.ndarray, own_offset: np.ndarray, horizon: float, walls: np.ndarray,
                      margin: float, wall_margin: float, tol: float, max_iter: int) -> SafeTimeReport:
    """:func:`_certified` of one scene with its rows of the own offset (for :func:`_by_scene`)."""
    report = _certified(poses, commands, radii, v_max, w_max, own_margin, own_wall_margin, own_time_shift,
                        horizon, walls, margin, wall_margin, tol, max_iter, True,
                        own_offset if np.any(own_offset) else None)
    return cast(SafeTimeReport, report)


def _own_offset(x: object, n: int) -> np.ndarray | None:
    """None or an ``(n, 2)`` array of finite numbers -> None if it is all zero (the default
    path, bit for bit), else a float ``(n, 2)`` array; ValueError naming ``own_offset``."""
    if x is None:
        return None
    a = as_real_array("own_offset", x)
    if a.shape != (n, 2):
        raise ValueError(f"own_offset must be None or have shape ({n}, 2) (per robot, [forward, left] in "
                         f"metres in its body frame), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError("own_offset must be finite")
    return a if np.any(a) else None


def safe_times_detailed(poses: ArrayLike, commands: ArrayLike, *, v_max: float | np.ndarray,
                        w_max: float | np.ndarray, radius: float | np.ndarray, horizon: float,
                        walls: ArrayLike | None = None, margin: float = 0.0, wall_radius: float = 0.0,
                        method: str = "certified", tol: float = TOL, max_iter: int = MAX_ITER,
                        backend: str | None = None, scene_size: int | None = None,
                        check: bool = True, own_margin: float | np.ndarray = 0.0,
                        own_wall_margin: float | np.ndarray | None = None,
                        own_time_shift: float | np.ndarray = 0.0,
                        own_offset: np.ndarray | None = None) -> SafeTimeReport:
    """Safe times and what limits them, as a :class:`SafeTimeReport`.

    Same arguments as :func:`safe_times` (see the module docstring). ``times`` equals
    :func:`safe_times`'s result. ``check=False`` skips the input checks, for callers whose
    arrays are valid by construction (the shield: the env's host view and its own validated
    commands: float (N, 3) poses, (N, 2) commands, (N,) radii, (M, 2, 2) walls, finite
    scalars; ``v_max`` / ``w_max`` finite positive scalars or float (N,) arrays); anything
    else is then undefined behaviour (``own_margin`` must then be a finite float >= 0 or a
    float (N,) array of them; ``own_wall_margin`` likewise, or None; ``own_time_shift`` a finite
    float >= 0 or a float (N,) array of them). With ``own_time_shift``, ``limiter_axes`` and
    ``limiter_disc`` are the limiting set's at j's time ``times[i] + own_time_shift[i]``.
    """
    report = _run(poses, commands, v_max, w_max, radius, horizon, walls, margin, wall_radius, method,
                  tol, max_iter, backend, True, scene_size, check, own_margin, own_wall_margin, own_time_shift,
                  own_offset)
    return cast(SafeTimeReport, report)  # detailed=True: always the report


def safe_times(poses: ArrayLike, commands: ArrayLike, *, v_max: float | np.ndarray, w_max: float | np.ndarray,
               radius: float | np.ndarray, horizon: float, walls: ArrayLike | None = None, margin: float = 0.0,
               wall_radius: float = 0.0, method: str = "certified", tol: float = TOL, max_iter: int = MAX_ITER,
               backend: str | None = None, scene_size: int | None = None,
               own_margin: float | np.ndarray = 0.0,
               own_wall_margin: float | np.ndarray | None = None,
               own_time_shift: float | np.ndarray = 0.0,
               own_offset: ArrayLike | None = None) -> np.ndarray:
    """Safe time of every robot (Eq 48), ``(N,)`` seconds in ``[0, horizon]``.

    ``method="certified"`` (default) returns a certified lower bound of the first time robot
    i's open-loop arc (or plan: ``commands`` ``(N, K, 3)`` rows ``[v, omega, duration]``,
    the module docstring's *Plans*) comes within ``r_i + r_j + margin`` of the set that robot j can reach
    (corrected ellipse ∩ disc, from j's own ``v_max[j]``, ``w_max[j]``), or within ``r_i +
    wall_radius + margin`` of a wall segment. ``v_max``, ``w_max``, ``radius``: scalars or
    ``(N,)`` arrays (per-robot limits, module docstring). ``method="thesis"`` is Def 17 as
    printed (unsound baseline; scalar limits only, ValueError for mixed ones). ``backend`` picks the
    certified kernel's implementation (``None``: :func:`default_backend`). ``scene_size``:
    robots ``k S ... (k + 1) S - 1`` form independent scenes sharing the walls (the copies
    of a vector env): each gets exactly what it would get alone. ``own_margin`` (scalar or
    ``(N,)``, default 0): extra clearance around robot i's own path for robot i's safe time
    only (its contact distances above grow by ``own_margin[i]``; module docstring, *Own
    margin*); ``own_wall_margin`` (None: the same) the clearance it adds to the walls' instead.
    ``own_time_shift`` (scalar or ``(N,)`` seconds >= 0, default 0): robot i's safe time
    checks its path at ``mu`` against each neighbour's set at ``mu + own_time_shift[i]``
    (module docstring, *Own time shift*; walls are unaffected). ``own_offset`` (None or
    ``(N, 2)`` metres ``[forward, left]`` in robot i's body frame): robot i's own path, for
    its safe time only (robots and walls), is that of the point so far ahead of its centre;
    its set, for the other robots, stays round its centre (module docstring, *Own offset*).
    See the module docstring.
    """
    out = _run(poses, commands, v_max, w_max, radius, horizon, walls, margin, wall_radius, method,
               tol, max_iter, backend, False, scene_size, True, own_margin, own_wall_margin, own_time_shift,
               own_offset)
    return out.times if isinstance(out, SafeTimeReport) else out
