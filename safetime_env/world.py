"""World: the pymunk physics of the robots and the static walls.

Robots are dynamic pymunk circles driven kinematically. Before every physics sub-step of
``h`` seconds each body's velocity is set to the *chord velocity* of its command (docs/errata.md
E9), so that with no contact it lands on the exact arc of Eq 41 at the end of the sub-step::

    (vx, vy) = v * sinc(omega h / 2) * (cos(phi + omega h / 2), sin(phi + omega h / 2))
    x(t + h) = x(t) + vx h,   y(t + h) = y(t) + vy h,   phi(t + h) = phi(t) + omega h

which is ``unicycle.arc_pose(pose, (v, omega), h)`` up to rounding (about 1e-16 m per
sub-step). There is no gravity and no damping, and nothing else moves a free body.

Contacts. pymunk finds them (broad and narrow phase) and reports every *begin* of one
(two shapes that did not overlap after the previous sub-step and overlap now) through
``space.on_collision`` (pymunk 7's replacement of ``add_collision_handler``). The World
then resolves them itself, in the same sub-step, by a Jacobi position projection over the
pairs pymunk found (each overlapping pair is pushed apart along its normal, robot-robot
half each, robot-wall all on the robot, corrections averaged over a body's contacts):
inelastic and frictionless (elasticity 0, friction 0), and robots are never turned by a
contact, so ``phi`` is always exactly ``phi + omega h``. Why not pymunk's own solver:
it corrects overlap through a per-body "bias velocity" applied at the *next* step, which
pymunk cannot read or pickle, so an unpickled copy diverges whenever a contact is being
corrected; the projection leaves no hidden state (poses are the whole state), happens
within the sub-step (no lag: a single contact is reported at ``COLLISION_SLOP`` overlap;
in a pushing crowd the bounded Jacobi sweeps leave a little more, under 0.1 r at 21
robots/m^2, and a body pushed into a third one is separated from it at the next
sub-step), and it is independent of pymunk's internal pair order (pairs are sorted
first), so identical inputs give bit-identical poses. The pushed-out pair keeps
``COLLISION_SLOP`` (0.1 mm) of overlap, so that a robot that keeps pushing stays in one
contact (one begin event), not one per sub-step. A robot that keeps driving into an
obstacle therefore stays against it and slides along it with the tangential part of its
motion.

==================  ===========================================================
Argument            Meaning
==================  ===========================================================
``walls``           (M, 2, 2) static segments ``[[x0, y0], [x1, y1]]`` in metres (M >= 0)
``radii``           (N,) robot radii in metres (> 0, N >= 1)
``wall_radius``     radius (half thickness) of the wall segments, >= 0, default 0.005 m:
                    robot i touches wall m when its centre is closer than
                    ``r_i + wall_radius`` to the segment (safety margins must include it)
==================  ===========================================================

``reset(poses)`` (N, 3) builds a fresh pymunk Space with the robots at rest (so neither
bodies nor cached contacts nor spatial-index state leak from one episode into the next).
``run(sub_commands, h)`` takes ``(S, N, 2)`` commands ``[v, omega]`` (m/s, rad/s), one per
sub-step (the World does not clip them: limits are the firmware's job), and returns a
:class:`StepContacts` with

* ``robot_robot`` (K, 3) int64 rows ``[i, j, s]``, ``i < j``: robots i and j began to touch
  in sub-step s (0-based within this call);
* ``robot_wall`` (K, 3) int64 rows ``[i, m, s]``: robot i began to touch wall m in sub-step s;
* ``poses`` (S, N, 3): the poses at the end of every sub-step (after contact resolution).

Rows are sorted by ``(s, i, j)`` / ``(s, i, m)``.

``poses`` (property) is (N, 3) ``[x, y, phi]``; ``phi`` is pymunk's body angle, *unwrapped*
(it accumulates ``omega h``; wrap it if you need (-pi, pi]). ``velocities`` is (N, 2)
``[v, omega]`` measured from the displacement of the last sub-step, as a tracking system
would: ``omega = dphi / h`` and ``v = (dp . u(phi + dphi/2)) / (h sinc(dphi/2))``, which is
the commanded ``v`` for a free body and the achieved progress along the heading when a
contact held it back.

Bulk reads and writes go through ``pymunk.batch`` (one C call per sub-step for all bodies,
no per-robot Python loop). The World pickles with pickle and cloudpickle and the copy
continues bit-identically, contact events included. For that the Space forgets a contact
as soon as it ends (``collision_persistence = 1``): pymunk 7.4 restores a pickled ended
contact as an active one, and the copy would then miss the begin of its next touch.

Cost (what a :meth:`World.run` does, so that one env step stays cheap for a few robots):
the headings of all sub-steps are known before stepping (contacts never turn a robot:
``phi_(s+1) = phi_s + omega_s h``, summed in pymunk's order, bit for bit its angle), so all
chord velocities are one vectorized call; the positions of a free sub-step are the same
sums pymunk makes (``p + v h``, bit for bit on IEEE doubles), so per sub-step the World
only sets the velocities and steps. It asks pymunk for its contacts only after a sub-step
in which one began (a begin event) or one was held after the previous sub-step (with
``collision_persistence = 1`` there can be no other), and reads pymunk's poses, the
truth, once at the end of the call. A few contacts (up to ``_FEW_PAIRS``) are projected in
Python floats with the same IEEE operations and summation order as the vectorized
projection (the same result bit for bit, for a fraction of numpy's per-call cost); more
use the vectorized one.

Size (about 800 lines, one concept): the pymunk World and the contact resolution it needs
(the projection, the event bookkeeping, the pickling of a Space); its batched twin for the
vector env is :mod:`safetime_env.batch_world`, held to it by tests.

Version history: v0 (initial).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, cast

import numpy as np
import pymunk
import pymunk.batch as pmb
from numpy.typing import ArrayLike

from ._checks import as_walls
from .unicycle import chord_velocity, sinc

__all__ = ["World", "StepContacts", "ROBOT_COLLISION_TYPE", "WALL_COLLISION_TYPE",
           "COLLISION_SLOP", "PROJECTION_ITERATIONS", "wall_geometry"]

#: pymunk collision types of the robot circles and the wall segments.
ROBOT_COLLISION_TYPE = 1
WALL_COLLISION_TYPE = 2
#: Overlap (m) left after a contact is resolved: small against the robots, non-zero so that
#: a body that keeps pushing stays in contact (no begin/separate flicker).
COLLISION_SLOP = 1e-4
#: Jacobi sweeps of the contact projection per sub-step (stops early when resolved).
PROJECTION_ITERATIONS = 10
# Overlap beyond the slop below which a pair counts as resolved (rounding noise).
_RESOLVED_TOL = 1e-12
_X_AXIS = np.array([1.0, 0.0])
_NO_EVENTS = np.empty((0, 3), dtype=np.int64)  # shared by every run without a new contact
_NO_EVENTS.setflags(write=False)
# Up to this many contacts in a sub-step are projected in Python floats (_project_few),
# more with the vectorized sweep (_project); the results are the same.
_FEW_PAIRS = 8

_GET_FIELDS = pmb.BodyFields.BODY_ID | pmb.BodyFields.ANGLE | pmb.BodyFields.POSITION
_VEL_FIELDS = pmb.BodyFields.VELOCITY | pmb.BodyFields.ANGULAR_VELOCITY
_POS_FIELDS = pmb.BodyFields.POSITION
_ARB_FIELDS = pmb.ArbiterFields.BODY_A_ID | pmb.ArbiterFields.BODY_B_ID
_GET_LAYOUT = pmb.get_body_layout(_GET_FIELDS)
_VEL_LAYOUT = pmb.get_body_layout(_VEL_FIELDS)
_POS_LAYOUT = pmb.get_body_layout(_POS_FIELDS)
# Columns are queried, not hard-coded: pymunk documents the batch layout as experimental.
_COL_ANGLE = _GET_LAYOUT[pmb.BodyFields.ANGLE][0]
_COL_POS = _GET_LAYOUT[pmb.BodyFields.POSITION][0]
_COL_VEL = _VEL_LAYOUT[pmb.BodyFields.VELOCITY][0]
_COL_ANGVEL = _VEL_LAYOUT[pmb.BodyFields.ANGULAR_VELOCITY][0]
_COL_SETPOS = _POS_LAYOUT[pmb.BodyFields.POSITION][0]
_POSE_COLS = np.array([_COL_POS, _COL_POS + 1, _COL_ANGLE])
_GET_STRIDE = _GET_LAYOUT.float_stride
_VEL_STRIDE = _VEL_LAYOUT.float_stride
_POS_STRIDE = _POS_LAYOUT.float_stride


# pymunk.batch builds a C argument block, and looks its iterator up, on every call: for a
# few bodies that costs more than the copy itself. _batch_call makes the same C call (the
# iterators pymunk.batch uses, from the cffi module it imports) with the block made once;
# if this pymunk is laid out differently, it calls the public pymunk.batch functions.
try:
    from pymunk._chipmunk_cffi import ffi as _ffi
    from pymunk._chipmunk_cffi import lib as _lib

    _ITERATORS: dict[str, tuple[Any, Any]] | None = {
        "get_bodies": (_lib.cpSpaceEachBody,
                       _ffi.addressof(_lib, "pmSpaceBodyGetIteratorFuncBatched")),
        "set_bodies": (_lib.cpSpaceEachBody,
                       _ffi.addressof(_lib, "pmSpaceBodySetIteratorFuncBatched")),
        "get_arbiters": (_lib.cpSpaceEachCachedArbiter,
                         _ffi.addressof(_lib, "pmSpaceArbiterIteratorFuncBatched")),
    }
except (ImportError, AttributeError):  # pragma: no cover - depends on the pymunk build
    _ITERATORS = None
_PUBLIC_BATCH: dict[str, Callable[..., None]] = {
    "get_bodies": pmb.get_space_bodies, "set_bodies": pmb.set_space_bodies, "get_arbiters": pmb.get_space_arbiters}


def _batch_call(kind: str, space: pymunk.Space, fields: pmb.BodyFields | pmb.ArbiterFields, buffer: pmb.Buffer,
                ) -> Callable[[], None]:
    """A no-argument callable doing ``pymunk.batch.<kind>(space, fields, buffer)``, kind
    ``get_bodies``, ``set_bodies`` or ``get_arbiters``; a getter clears ``buffer`` first
    (so it holds this call's data only), a setter reads all of it."""
    if _ITERATORS is None:
        public = _PUBLIC_BATCH[kind]
        if kind == "set_bodies":
            return lambda: public(space, fields, buffer)

        def get_public() -> None:
            buffer.clear()
            public(space, fields, buffer)
        return get_public
    each, iterator = _ITERATORS[kind]
    cspace = space._space
    data = _ffi.new("pmBatchedData *")
    data.fields = fields.value
    data.floatArray = buffer._float_arr
    data.intArray = buffer._int_arr
    if kind == "set_bodies":
        records = buffer._float_arr

        def set_() -> None:
            # As pymunk.batch.set_space_bodies: the iterator reads the records from the start.
            num, records.num = records.num, 0
            each(cspace, iterator, data)
            records.num = num
        return set_
    clear = buffer.clear

    def get() -> None:
        clear()
        each(cspace, iterator, data)
    return get


@dataclass(frozen=True)
class StepContacts:
    """Contact *begin* events of one :meth:`World.run` call and the sub-step poses.

    ``robot_robot`` (K, 3) int64 ``[i, j, s]`` with ``i < j``; ``robot_wall`` (K, 3) int64
    ``[i, m, s]``; ``poses`` (S, N, 3) float, the poses at the end of each sub-step.
    """

    robot_robot: np.ndarray
    robot_wall: np.ndarray
    poses: np.ndarray

    @property
    def any(self) -> bool:
        """True when at least one contact began."""
        return bool(len(self.robot_robot) or len(self.robot_wall))

    def robots_in_contact(self, n_robots: int) -> np.ndarray:
        """(n_robots,) bool: the robots that began at least one contact in this call."""
        hit = np.zeros(n_robots, dtype=bool)
        hit[self.robot_robot[:, 0]] = True
        hit[self.robot_robot[:, 1]] = True
        hit[self.robot_wall[:, 0]] = True
        return hit


class _ContactRecorder:
    """Begin callbacks for ``space.on_collision``; a module-level class so that it pickles."""

    def __init__(self) -> None:
        self.substep = 0
        self.robot_robot: list[tuple[int, int, int]] = []
        self.robot_wall: list[tuple[int, int, int]] = []

    def begin_robot_robot(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        a, b = arbiter.shapes
        i, j = a.robot_index, b.robot_index
        self.robot_robot.append((min(i, j), max(i, j), self.substep))
        # The World resolves the contact itself (module doc); pymunk only reports it.
        arbiter.process_collision = False

    def begin_robot_wall(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        a, b = arbiter.shapes
        if a.collision_type == WALL_COLLISION_TYPE:  # pymunk orders them as registered
            a, b = b, a
        self.robot_wall.append((a.robot_index, b.wall_index, self.substep))
        arbiter.process_collision = False

    def take(self) -> tuple[np.ndarray, np.ndarray]:
        if not (self.robot_robot or self.robot_wall):  # the usual step: nothing began
            return _NO_EVENTS, _NO_EVENTS
        rr = np.array(self.robot_robot, dtype=np.int64).reshape(-1, 3)
        rw = np.array(self.robot_wall, dtype=np.int64).reshape(-1, 3)
        self.robot_robot.clear()
        self.robot_wall.clear()
        # pymunk reports in its internal pair order; sort by (sub-step, i, j).
        rr = rr[np.lexsort((rr[:, 1], rr[:, 0], rr[:, 2]))]
        rw = rw[np.lexsort((rw[:, 1], rw[:, 0], rw[:, 2]))]
        return rr, rw


def wall_geometry(walls: np.ndarray) -> tuple[np.ndarray, ...]:
    """Per-wall constants of the projection: ``a``, ``ab = b - a``, ``|ab|^2``, the divisor
    (``|ab|^2``, or 1 for a degenerate segment) and the unit normal used when a centre lies
    exactly on the segment. Computed once per World, indexed per contact."""
    a, ab = walls[:, 0].copy(), walls[:, 1] - walls[:, 0]
    len2 = np.einsum("ij,ij->i", ab, ab)
    safe_len2 = np.where(len2 > 0, len2, 1.0)
    seg_n = np.stack((-ab[:, 1], ab[:, 0]), axis=1)
    seg_nl = np.hypot(seg_n[:, 0], seg_n[:, 1])
    seg_n = np.where(seg_nl[:, None] > 0, seg_n / np.where(seg_nl > 0, seg_nl, 1.0)[:, None],
                     np.array([1.0, 0.0]))
    return a, ab, len2, safe_len2, seg_n


def _unit(d, dist, fallback):
    """``d / dist`` row-wise, ``fallback`` where ``dist == 0`` (coincident points)."""
    if (dist > 0).all():  # the usual case: skip the masked division
        return d / dist[:, None]
    return np.where(dist[:, None] > 0, d / np.where(dist > 0, dist, 1.0)[:, None], fallback)


def _project(pos, radii, rr, rw, geometry, wall_radius):
    """Jacobi projection of overlapping pairs back to ``COLLISION_SLOP`` overlap.

    ``pos`` (N, 2) is updated in place; ``rr`` (P, 2) robot pairs, ``rw`` (Q, 2) [robot,
    wall], both sorted (so the float sums do not depend on pymunk's pair order);
    ``geometry`` is :func:`wall_geometry` of all walls. Returns True when some body moved.

    The first sweep doubles as the check: a pair pymunk reports but that is already within
    the slop (a held contact) costs one distance evaluation. When no body is in two of the
    pairs (the usual single contact), one sweep resolves every pair exactly (each push
    leaves its pair at the slop, and moving along the normal keeps the closest point), so
    the pushes are applied directly and no confirming sweep is run; the result is the
    Jacobi update's bit for bit (a count of 1 divides by 1).
    """
    moved = False
    n_rr, n_rw = rr.shape[0], rw.shape[0]
    if n_rr:
        ri, rj = rr[:, 0], rr[:, 1]
        r_sum = radii[ri] + radii[rj]
    if n_rw:
        wi, wm = rw[:, 0], rw[:, 1]
        a, ab, len2, safe_len2, seg_n = (g[wm] for g in geometry)
        degenerate = not (len2 > 0).all()
        r_wall = radii[wi] + wall_radius
    if n_rr + n_rw == 1:
        isolated = True
    else:
        bodies = np.concatenate((rr.ravel(), rw[:, 0]))
        isolated = np.bincount(bodies).max() <= 1
    n_bodies = pos.shape[0]
    for _ in range(PROJECTION_ITERATIONS):
        push = push_w = None
        if n_rr:
            # robot-robot: each moves half of the excess overlap along the centre line.
            d = pos[rj] - pos[ri]
            dist = np.hypot(d[:, 0], d[:, 1])
            excess = r_sum - dist - COLLISION_SLOP
            act = excess > _RESOLVED_TOL
            if act.any():
                push = 0.5 * excess[act][:, None] * _unit(d[act], dist[act], _X_AXIS)
        if n_rw:
            # robot-wall: the robot moves all of it, away from the closest point.
            p = pos[wi]
            t = np.minimum(np.maximum(np.einsum("ij,ij->i", p - a, ab) / safe_len2, 0.0), 1.0)
            if degenerate:
                t = np.where(len2 > 0, t, 0.0)
            d = p - (a + t[:, None] * ab)
            dist = np.hypot(d[:, 0], d[:, 1])
            excess_w = r_wall - dist - COLLISION_SLOP
            act_w = excess_w > _RESOLVED_TOL
            if act_w.any():
                push_w = excess_w[act_w][:, None] * _unit(d[act_w], dist[act_w], seg_n[act_w])
        if push is None and push_w is None:
            break
        moved = True
        if isolated:  # distinct bodies: no sums, no averaging, and nothing left to sweep
            if push is not None:
                pos[ri[act]] -= push
                pos[rj[act]] += push
            if push_w is not None:
                pos[wi[act_w]] += push_w
            break
        delta, count = np.zeros_like(pos), np.zeros(n_bodies)
        if push is not None:
            i, j = ri[act], rj[act]
            np.add.at(delta, i, -push)
            np.add.at(delta, j, push)
            np.add.at(count, i, 1.0)
            np.add.at(count, j, 1.0)
        if push_w is not None:
            i = wi[act_w]
            np.add.at(delta, i, push_w)
            np.add.at(count, i, 1.0)
        # Averaging over a body's contacts keeps Jacobi from over-pushing.
        pos += delta / np.maximum(count, 1.0)[:, None]
    return moved


def _project_one(pos: np.ndarray, radii: Sequence[float], i: int, j: int, n_robots: int,
                 wall_geometry: Sequence[tuple[float, ...]], wall_radius: float) -> bool:
    """:func:`_project` of a single pair, robot ``i`` with robot ``j < n_robots`` or with
    wall ``j - n_robots``, in Python floats: the same IEEE operations in the same order as
    the vectorized sweep (so bit for bit its result), without numpy's per-call cost, which
    dominates for the usual single contact. ``radii`` is a list of floats and
    ``wall_geometry`` the rows of :func:`wall_geometry` as tuples of floats."""
    xi, yi = pos[i].tolist()
    if j < n_robots:
        xj, yj = pos[j].tolist()
        dx, dy = xj - xi, yj - yi
        dist = float(np.hypot(dx, dy))  # numpy's hypot: math.hypot rounds differently
        excess = radii[i] + radii[j] - dist - COLLISION_SLOP
        if not excess > _RESOLVED_TOL:
            return False
        nx, ny = (dx / dist, dy / dist) if dist > 0 else (1.0, 0.0)
        half = 0.5 * excess
        px, py = half * nx, half * ny
        pos[i, 0], pos[i, 1] = xi - px, yi - py
        pos[j, 0], pos[j, 1] = xj + px, yj + py
        return True
    a0, a1, ab0, ab1, len2, safe_len2, sn0, sn1 = wall_geometry[j - n_robots]
    t = min(max(((xi - a0) * ab0 + (yi - a1) * ab1) / safe_len2, 0.0), 1.0) if len2 > 0 else 0.0
    dx, dy = xi - (a0 + t * ab0), yi - (a1 + t * ab1)
    dist = float(np.hypot(dx, dy))
    excess = radii[i] + wall_radius - dist - COLLISION_SLOP
    if not excess > _RESOLVED_TOL:
        return False
    nx, ny = (dx / dist, dy / dist) if dist > 0 else (sn0, sn1)
    pos[i, 0], pos[i, 1] = xi + excess * nx, yi + excess * ny
    return True


def _project_few(pos: np.ndarray, radii: Sequence[float], pairs: Sequence[tuple[int, int]], n_robots: int,
                 wall_geometry: Sequence[tuple[float, ...]], wall_radius: float) -> bool:
    """:func:`_project` of a few pairs ``pairs`` (sorted ``(i, j)``, robot ``i`` with robot
    ``j < n_robots`` or with wall ``j - n_robots``), in Python floats: the same Jacobi sweeps
    with the same IEEE operations and summation order (so its result bit for bit), one numpy
    call per sweep (the hypot), where the vectorized sweep costs some twenty. A robot pushed
    into a corner (two walls, a shared body) runs all the sweeps, every sub-step."""
    rr = [(i, j) for i, j in pairs if j < n_robots]
    rw = [(i, j - n_robots) for i, j in pairs if j >= n_robots]
    seen = [b for i, j in rr for b in (i, j)] + [i for i, _ in rw]
    bodies = sorted(set(seen))
    isolated = len(bodies) == len(seen)
    xy = dict(zip(bodies, pos[bodies].tolist()))  # body -> [x, y]
    r_sum = [radii[i] + radii[j] for i, j in rr]
    walls = [wall_geometry[m] for _, m in rw]
    r_wall = [radii[i] + wall_radius for i, _ in rw]
    moved = False
    for _ in range(PROJECTION_ITERATIONS):
        dxs, dys = [], []
        for i, j in rr:
            (xi, yi), (xj, yj) = xy[i], xy[j]
            dxs.append(xj - xi)
            dys.append(yj - yi)
        for (i, _), (a0, a1, ab0, ab1, len2, safe_len2, _, _) in zip(rw, walls):
            xi, yi = xy[i]
            t = (min(max(((xi - a0) * ab0 + (yi - a1) * ab1) / safe_len2, 0.0), 1.0)
                 if len2 > 0 else 0.0)
            dxs.append(xi - (a0 + t * ab0))
            dys.append(yi - (a1 + t * ab1))
        dists = np.hypot(dxs, dys).tolist()  # numpy's hypot: math.hypot rounds differently
        pushes = []  # (body, px, py, sign) in the order np.add.at would apply them
        later = []   # the robot-robot pushes on j, which the vectorized sweep adds second
        for k, (i, j) in enumerate(rr):
            excess = r_sum[k] - dists[k] - COLLISION_SLOP
            if excess > _RESOLVED_TOL:
                dist, dx, dy = dists[k], dxs[k], dys[k]
                nx, ny = (dx / dist, dy / dist) if dist > 0 else (1.0, 0.0)
                half = 0.5 * excess
                px, py = half * nx, half * ny
                pushes.append((i, -px, -py))
                later.append((j, px, py))
        pushes += later
        for k, (i, _) in enumerate(rw):
            q = len(rr) + k
            excess = r_wall[k] - dists[q] - COLLISION_SLOP
            if excess > _RESOLVED_TOL:
                dist, dx, dy = dists[q], dxs[q], dys[q]
                nx, ny = (dx / dist, dy / dist) if dist > 0 else walls[k][6:8]
                pushes.append((i, excess * nx, excess * ny))
        if not pushes:
            break
        moved = True
        if isolated:  # distinct bodies: each moves once, and nothing is left to sweep
            for b, px, py in pushes:
                x, y = xy[b]
                xy[b] = [x + px, y + py]
            break
        delta: dict[int, tuple[float, float]] = {}
        count: dict[int, float] = {}
        for b, px, py in pushes:
            dx, dy = delta.get(b, (0.0, 0.0))
            delta[b] = (dx + px, dy + py)
            count[b] = count.get(b, 0.0) + 1.0
        for b, (dx, dy) in delta.items():  # averaged over the body's contacts
            x, y = xy[b]
            c = count[b]
            xy[b] = [x + dx / c, y + dy / c]
    if moved:
        pos[bodies] = [xy[b] for b in bodies]
    return moved


class World:
    """pymunk world of N circular robots and M static wall segments (see module doc)."""

    def __init__(self, walls: ArrayLike | None, radii: ArrayLike, wall_radius: float = 0.005) -> None:
        self._walls = as_walls(walls)
        r = np.asarray(radii, dtype=float)
        if r.ndim != 1 or r.shape[0] < 1:
            raise ValueError(f"radii must have shape (N,) with N >= 1, got {r.shape}")
        if not np.all(np.isfinite(r)) or np.any(r <= 0):
            raise ValueError("radii must be finite and > 0")
        self._radii = r
        wall_radius = float(wall_radius)
        if not np.isfinite(wall_radius) or wall_radius < 0:
            raise ValueError(f"wall_radius must be finite and >= 0, got {wall_radius}")
        self._wall_radius = wall_radius
        self._wall_geometry = wall_geometry(self._walls)
        # The same constants as Python floats, for the single-contact path.
        self._wall_geometry_rows = [tuple(row) for row in np.column_stack(
            self._wall_geometry).tolist()] if self.n_walls else []
        self._radii_list = self._radii.tolist()
        self._space: pymunk.Space | None = None
        self._recorder = _ContactRecorder()
        self._bodies: list[pymunk.Body] = []
        self._wall_bodies: list[pymunk.Body] = []
        self._pose = np.zeros((self.n_robots, 3))
        self._prev_pose = np.zeros((self.n_robots, 3))
        self._in_contact = False
        self._last_h = 0.0

    # ------------------------------------------------------------------ properties
    @property
    def n_robots(self) -> int:
        return int(self._radii.shape[0])

    @property
    def n_walls(self) -> int:
        return int(self._walls.shape[0])

    @property
    def radii(self) -> np.ndarray:
        return self._radii.copy()

    @property
    def walls(self) -> np.ndarray:
        return self._walls.copy()

    @property
    def wall_radius(self) -> float:
        return self._wall_radius

    @property
    def space(self) -> pymunk.Space:
        """The current pymunk Space (rebuilt by every :meth:`reset`)."""
        return self._require_reset()

    @property
    def poses(self) -> np.ndarray:
        """(N, 3) ``[x, y, phi]``, ``phi`` unwrapped (pymunk body angle)."""
        self._require_reset()
        return self._pose.copy()

    @property
    def velocities(self) -> np.ndarray:
        """(N, 2) ``[v, omega]`` measured over the last sub-step (zeros before any)."""
        self._require_reset()
        if self._last_h == 0.0:
            return np.zeros((self.n_robots, 2))
        h = self._last_h
        d = self._pose - self._prev_pose
        omega = d[:, 2] / h
        mid = self._prev_pose[:, 2] + 0.5 * d[:, 2]
        along = d[:, 0] * np.cos(mid) + d[:, 1] * np.sin(mid)
        s = sinc(0.5 * d[:, 2])
        # sinc vanishes only for a whole turn per sub-step; fall back to the plain chord.
        v = along / (h * np.where(np.abs(s) > 1e-12, s, 1.0))
        return np.stack((v, omega), axis=1)

    # ------------------------------------------------------------------ lifecycle
    def reset(self, poses: ArrayLike) -> None:
        """Build a fresh Space with the robots at ``poses`` (N, 3), at rest."""
        p = np.asarray(poses, dtype=float)
        if p.shape != (self.n_robots, 3):
            raise ValueError(f"poses must have shape ({self.n_robots}, 3), got {p.shape}")
        if not np.all(np.isfinite(p)):
            raise ValueError("poses must be finite")
        space = pymunk.Space()
        space.gravity = (0.0, 0.0)
        space.damping = 1.0         # pymunk's convention: 1 keeps all velocity
        space.collision_bias = 1.0  # 1 = pymunk corrects no overlap (we project)
        space.collision_slop = COLLISION_SLOP
        space.iterations = 1        # its velocity solver has nothing to do
        # Forget a contact as soon as it ends: the arbiters are then exactly the pairs that
        # overlap now (a function of the poses alone, which the projection relies on), and
        # no ended contact is left for pickling (pymunk 7.4 would restore one as active,
        # and the copy would miss the begin of its next touch).
        space.collision_persistence = 1
        bodies: list[pymunk.Body] = []
        wall_bodies: list[pymunk.Body] = []
        items: list[pymunk.Body | pymunk.Shape] = []
        for i in range(self.n_robots):  # construction only; the hot path is batched
            r = float(self._radii[i])
            body = pymunk.Body(1.0, pymunk.moment_for_circle(1.0, 0.0, r),
                               body_type=pymunk.Body.DYNAMIC)
            body.position = (float(p[i, 0]), float(p[i, 1]))
            body.angle = float(p[i, 2])
            shape = pymunk.Circle(body, r)
            shape.elasticity = 0.0
            shape.friction = 0.0
            shape.collision_type = ROBOT_COLLISION_TYPE
            shape.robot_index = i
            bodies.append(body)
            items += [body, shape]
        for m, ((x0, y0), (x1, y1)) in enumerate(self._walls):
            # One static body per wall, so that a contact's body ids name the wall.
            wb = pymunk.Body(body_type=pymunk.Body.STATIC)
            seg = pymunk.Segment(wb, (x0, y0), (x1, y1), self._wall_radius)
            seg.elasticity = 0.0
            seg.friction = 0.0
            seg.collision_type = WALL_COLLISION_TYPE
            seg.wall_index = m
            wall_bodies.append(wb)
            items += [wb, seg]
        space.add(*items)
        rec = self._recorder = _ContactRecorder()
        space.on_collision(ROBOT_COLLISION_TYPE, ROBOT_COLLISION_TYPE,
                           begin=rec.begin_robot_robot)
        space.on_collision(ROBOT_COLLISION_TYPE, WALL_COLLISION_TYPE,
                           begin=rec.begin_robot_wall)
        self._space, self._bodies, self._wall_bodies = space, bodies, wall_bodies
        self._in_contact = False  # pymunk held an arbiter after the last sub-step
        self._make_buffers()
        self._pose = self._read()
        self._prev_pose = self._pose.copy()
        self._last_h = 0.0

    def run(self, sub_commands: ArrayLike, h: float, *, check: bool = True) -> StepContacts:
        """Run ``S`` sub-steps of ``h`` seconds; ``sub_commands`` (S, N, 2) ``[v, omega]``.
        ``check=False`` skips the argument checks, for callers whose sub-commands are valid
        by construction (the env: a finite float (S, N, 2) array from the firmware)."""
        if not check:
            return self._run_trusted(cast(np.ndarray, sub_commands), h)
        self._require_reset()
        c = np.asarray(sub_commands, dtype=float)
        n = self._radii.shape[0]
        if c.ndim != 3 or c.shape[1:] != (n, 2):
            raise ValueError(
                f"sub_commands must have shape (S, {n}, 2), got {c.shape}")
        if not np.isfinite(c).all():
            raise ValueError("sub_commands must be finite")
        h = float(h)
        if not math.isfinite(h) or h <= 0:
            raise ValueError(f"h must be finite and > 0, got {h}")
        return self._run_trusted(c, h)

    def _run_trusted(self, c: np.ndarray, h: float) -> StepContacts:
        """:meth:`run` after its argument checks."""
        n = self._radii.shape[0]
        n_sub = c.shape[0]
        if n_sub == 0:
            rr, rw = self._recorder.take()
            return StepContacts(robot_robot=rr, robot_wall=rw, poses=np.empty((0, n, 3)))
        # states[s + 1] is the pose after sub-step s (states[0] the pose now); it starts as
        # [pose, (vx_0 h, vy_0 h, omega_0 h), (vx_1 h, ...), ...] and becomes the poses by
        # running sums, which is how pymunk integrates a free body (p + v h, a + omega h: bit
        # for bit on IEEE doubles), so its state need not be read back but once at the end.
        states = np.empty((n_sub + 1, n, 3))
        states[0] = self._pose
        omega = c[:, :, 1]
        # Contacts never turn a robot (frictionless, and the projection only moves
        # centres), so all the headings are known in advance, and all sub-steps' chord
        # velocities are one vectorized call.
        phi = states[:, :, 2]
        np.multiply(omega, h, out=phi[1:])
        np.add.accumulate(phi, axis=0, out=phi)
        # The velocity records of every sub-step, one batch buffer each (the static bodies'
        # records stay 0).
        records, buffers = self._velocity_buffers(n_sub)
        rows = self._robot_rows
        if isinstance(rows, slice):  # the chord velocities straight into the records
            chord_velocity(phi[:-1], c[:, :, 0], omega, h,
                           out=(records[:, rows, _COL_VEL], records[:, rows, _COL_VEL + 1]))
        else:
            vx, vy = chord_velocity(phi[:-1], c[:, :, 0], omega, h)
            records[:, rows, _COL_VEL] = vx
            records[:, rows, _COL_VEL + 1] = vy
        records[:, rows, _COL_ANGVEL] = omega
        track = states[:, :, :2]
        np.multiply(records[:, rows, _COL_VEL:_COL_VEL + 2], h, out=track[1:])  # (vx h, vy h)
        rec, space = self._recorder, self._space
        assert space is not None  # reset() made it (checked by run())
        rr_list, rw_list = rec.robot_robot, rec.robot_wall
        n_begun = len(rr_list) + len(rw_list)
        known = 0  # track[:known + 1] holds positions (after sub-step known - 1)
        for s in range(n_sub):
            buffers[s]()  # this sub-step's velocities
            rec.substep = s
            space.step(h)
            # A contact held after this sub-step either began in it (a begin event) or was
            # held after the previous one (collision_persistence = 1 forgets the others):
            # with neither, pymunk holds no arbiter and there is nothing to ask it.
            count = len(rr_list) + len(rw_list)
            began, n_begun = count != n_begun, count
            if not (began or self._in_contact):
                continue
            arbiters = self._arbiters()
            self._in_contact = arbiters.size > 0
            if self._in_contact:
                if known == s:  # one sub-step since the last known positions
                    np.add(track[s], track[s + 1], out=track[s + 1])
                else:
                    segment = track[known:s + 2]
                    np.add.accumulate(segment, axis=0, out=segment)
                known = s + 1  # track[known]: the positions pymunk holds now
                self._resolve(arbiters, track[known])  # projected in place, written back
        segment = track[known:]
        np.add.accumulate(segment, axis=0, out=segment)
        out = states[1:]
        self._prev_pose = states[-2].copy()
        self._pose = self._read()
        out[-1] = self._pose
        self._last_h = h
        rr, rw = rec.take()
        return StepContacts(robot_robot=rr, robot_wall=rw, poses=out)

    # ------------------------------------------------------------------ internals
    def _require_reset(self) -> pymunk.Space:
        if self._space is None:
            raise RuntimeError("World.reset(poses) must be called first")
        return self._space

    def _make_buffers(self) -> None:
        """Batch buffers and the map robot -> batch record (rebuilt, never pickled)."""
        space = self._require_reset()
        self._get_buf = pmb.Buffer()
        self._arb_buf = pmb.Buffer()
        self._get_poses = _batch_call("get_bodies", space, _GET_FIELDS, self._get_buf)
        self._get_arbiters = _batch_call("get_arbiters", space, _ARB_FIELDS, self._arb_buf)
        self._get_poses()
        ids = np.frombuffer(self._get_buf.int_buf(), dtype=np.uintp).copy()
        self._all_id_bytes = ids.tobytes()  # the batch order of all bodies, as read
        # The batch visits every body of the space, the static wall bodies included, and
        # the setter reads one record per body: the buffers must hold them all.
        self._n_records = ids.shape[0]
        where = {int(b): k for k, b in enumerate(ids)}
        self._ids = np.array([b.id for b in self._bodies], dtype=np.uintp)
        self._rows = np.array([where[int(b)] for b in self._ids], dtype=np.intp)
        # pymunk lists the bodies in the order they were added, robots first: a slice
        # then picks their records (basic indexing, no gather).
        n = self.n_robots
        self._robot_rows = (slice(0, n) if np.array_equal(self._rows, np.arange(n))
                            else self._rows)
        # The robots' [x, y, phi] in the getter's records, as one index.
        self._pose_index = ((self._robot_rows, _POSE_COLS) if isinstance(self._robot_rows, slice)
                            else (self._rows[:, None], _POSE_COLS))
        # body id -> global index (robots 0..N-1, walls N..N+M-1), by binary search.
        all_ids = np.concatenate(
            (self._ids, np.array([b.id for b in self._wall_bodies], dtype=np.uintp)))
        self._id_sorter = np.argsort(all_ids)
        self._id_index = {b: k for k, b in enumerate(all_ids.tolist())}
        self._sorted_ids = all_ids[self._id_sorter]
        # (records (S, n_records, stride), S setters), made on demand
        self._vel_buffers: tuple[np.ndarray, list[Callable[[], None]]] | None = None
        # Static bodies sit at the origin (segments carry world coordinates).
        self._pos_rec = np.zeros((self._n_records, _POS_STRIDE))
        self._pos_buf = pmb.Buffer()
        self._pos_buf.set_float_buf(self._pos_rec)
        self._set_positions = _batch_call("set_bodies", space, _POS_FIELDS, self._pos_buf)

    def _velocity_buffers(self, n_sub: int) -> tuple[np.ndarray, list[Callable[[], None]]]:
        """Velocity records for ``n_sub`` sub-steps and, per sub-step, the batch call that
        sets its slice; kept between calls (rebuilt when ``n_sub`` changes)."""
        cached = self._vel_buffers
        if cached is None or cached[0].shape[0] != n_sub:
            records = np.zeros((n_sub, self._n_records, _VEL_STRIDE))
            space = self._require_reset()
            setters = []
            for s in range(n_sub):
                buf = pmb.Buffer()
                buf.set_float_buf(records[s])
                setters.append(_batch_call("set_bodies", space, _VEL_FIELDS, buf))
            cached = self._vel_buffers = (records, setters)
        return cached

    def _read(self) -> np.ndarray:
        """(N, 3) poses read from pymunk (one batch call)."""
        buf = self._get_buf
        self._get_poses()
        if buf.int_buf()[:] != self._all_id_bytes:
            # pymunk only reorders its body array on removals or sleeping (neither is used
            # here), but the batch order is not a documented guarantee: re-map and retry.
            self._make_buffers()
            return self._read()
        rec = np.frombuffer(buf.float_buf(), dtype=float).reshape(self._n_records, _GET_STRIDE)
        return rec[self._pose_index]

    def _arbiters(self) -> np.ndarray:
        """Body ids (flat, two per arbiter) of the contacts pymunk holds after a step."""
        buf = self._arb_buf
        self._get_arbiters()
        return np.frombuffer(buf.int_buf(), dtype=np.uintp)

    def _resolve(self, arbiter_ids: np.ndarray, pos: np.ndarray) -> None:
        """Project the overlapping pairs pymunk found apart (``pos`` (N, 2) the positions it
        holds, updated in place) and write the positions back when some body moved."""
        n = self._radii.shape[0]
        if arbiter_ids.shape[0] == 2:  # one contact: scalar path, same result
            a, b = arbiter_ids.tolist()
            i, j = self._id_index[a], self._id_index[b]
            if i > j:
                i, j = j, i
            if _project_one(pos, self._radii_list, i, j, n, self._wall_geometry_rows,
                            self._wall_radius):
                self._write_positions(pos)
            return
        if arbiter_ids.shape[0] <= 2 * _FEW_PAIRS:  # a few contacts: scalar path, same result
            index = self._id_index
            ids = [index[b] for b in arbiter_ids.tolist()]
            pairs = sorted((min(a, b), max(a, b)) for a, b in zip(ids[::2], ids[1::2]))
            if _project_few(pos, self._radii_list, pairs, n, self._wall_geometry_rows,
                            self._wall_radius):
                self._write_positions(pos)
            return
        idx = self._id_sorter[np.searchsorted(self._sorted_ids, arbiter_ids)].reshape(-1, 2)
        idx.sort(axis=1)  # robot first; robot pairs i < j
        if idx.shape[0] > 1:
            # One arbiter per shape pair, so no duplicates; sort by (i, partner) to fix the
            # summation order (robots sort before walls, whose indices are >= n).
            idx = idx[np.argsort(idx[:, 0] * (n + self._walls.shape[0]) + idx[:, 1])]
        robot_pair = idx[:, 1] < n
        rr = idx[robot_pair]
        rw = idx[~robot_pair]
        rw[:, 1] -= n
        if _project(pos, self._radii, rr, rw, self._wall_geometry, self._wall_radius):
            self._write_positions(pos)

    def _write_positions(self, pos: np.ndarray) -> None:
        """Set the robots' positions in pymunk to ``pos`` (N, 2) (one batch call)."""
        self._pos_rec[self._robot_rows, _COL_SETPOS:_COL_SETPOS + 2] = pos
        self._set_positions()

    def __getstate__(self) -> dict[str, Any]:
        d = self.__dict__.copy()
        for k in ("_get_buf", "_arb_buf", "_vel_buffers", "_pos_buf", "_pos_rec", "_get_poses",
                  "_get_arbiters", "_set_positions",
                  "_rows", "_robot_rows", "_pose_index", "_ids", "_all_id_bytes", "_n_records",
                  "_id_sorter",
                  "_sorted_ids", "_id_index"):
            d.pop(k, None)
        return d

    def __setstate__(self, d: dict[str, Any]) -> None:
        self.__dict__.update(d)
        if self._space is not None:
            self._make_buffers()
