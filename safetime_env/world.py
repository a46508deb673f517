"""World: the pymunk physics of the robots and the static walls.

Robots are dynamic pymunk circles driven kinematically. Before every physics sub-step of
``h`` seconds each body's velocity is set to the *chord velocity* of its command (DESIGN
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
first), so identical inputs give bit-identical poses. The pushed-out pair keeps ``COLLISION_SLOP`` (0.1 mm) of
overlap, so that a robot that keeps pushing stays in one contact (one begin event), not
one per sub-step. A robot that keeps driving into an obstacle therefore stays against it
and slides along it with the tangential part of its motion.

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

Version history: v0 (initial).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pymunk
import pymunk.batch as pmb

from .unicycle import chord_velocity, sinc

__all__ = ["World", "StepContacts", "ROBOT_COLLISION_TYPE", "WALL_COLLISION_TYPE",
           "COLLISION_SLOP", "PROJECTION_ITERATIONS"]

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
_GET_STRIDE = _GET_LAYOUT.float_stride
_VEL_STRIDE = _VEL_LAYOUT.float_stride
_POS_STRIDE = _POS_LAYOUT.float_stride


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

    def begin_robot_robot(self, arbiter, space, data) -> None:
        a, b = arbiter.shapes
        i, j = a.robot_index, b.robot_index
        self.robot_robot.append((min(i, j), max(i, j), self.substep))
        # The World resolves the contact itself (module doc); pymunk only reports it.
        arbiter.process_collision = False

    def begin_robot_wall(self, arbiter, space, data) -> None:
        a, b = arbiter.shapes
        if a.collision_type == WALL_COLLISION_TYPE:  # pymunk orders them as registered
            a, b = b, a
        self.robot_wall.append((a.robot_index, b.wall_index, self.substep))
        arbiter.process_collision = False

    def take(self) -> tuple[np.ndarray, np.ndarray]:
        rr = np.array(self.robot_robot, dtype=np.int64).reshape(-1, 3)
        rw = np.array(self.robot_wall, dtype=np.int64).reshape(-1, 3)
        self.robot_robot.clear()
        self.robot_wall.clear()
        # pymunk reports in its internal pair order; sort by (sub-step, i, j).
        rr = rr[np.lexsort((rr[:, 1], rr[:, 0], rr[:, 2]))]
        rw = rw[np.lexsort((rw[:, 1], rw[:, 0], rw[:, 2]))]
        return rr, rw


def _as_walls(walls) -> np.ndarray:
    w = np.asarray(walls, dtype=float)
    if w.size == 0:
        w = w.reshape(0, 2, 2)
    if w.ndim != 3 or w.shape[1:] != (2, 2):
        raise ValueError(f"walls must have shape (M, 2, 2), got {w.shape}")
    if not np.all(np.isfinite(w)):
        raise ValueError("walls must be finite")
    return w


def _project(pos, radii, rr, rw, walls, wall_radius):
    """Jacobi projection of overlapping pairs back to ``COLLISION_SLOP`` overlap.

    ``pos`` (N, 2) is updated in place; ``rr`` (P, 2) robot pairs, ``rw`` (Q, 2) [robot,
    wall], both sorted (so the float sums do not depend on pymunk's pair order). Returns
    True when some body moved.
    """
    moved = False
    a, b = walls[rw[:, 1], 0], walls[rw[:, 1], 1]
    ab = b - a
    len2 = np.einsum("ij,ij->i", ab, ab)
    safe_len2 = np.where(len2 > 0, len2, 1.0)
    # Normal used if a centre lies exactly on the segment (or two centres coincide).
    seg_n = np.stack((-ab[:, 1], ab[:, 0]), axis=1)
    seg_nl = np.hypot(seg_n[:, 0], seg_n[:, 1])
    seg_n = np.where(seg_nl[:, None] > 0, seg_n / np.where(seg_nl > 0, seg_nl, 1.0)[:, None],
                     np.array([1.0, 0.0]))
    r_sum = radii[rr[:, 0]] + radii[rr[:, 1]]
    r_wall = radii[rw[:, 0]] + wall_radius
    n_bodies = pos.shape[0]
    for _ in range(PROJECTION_ITERATIONS):
        delta = np.zeros_like(pos)
        count = np.zeros(n_bodies)
        # robot-robot: each moves half of the excess overlap along the centre line.
        d = pos[rr[:, 1]] - pos[rr[:, 0]]
        dist = np.hypot(d[:, 0], d[:, 1])
        excess = r_sum - dist - COLLISION_SLOP
        act = excess > _RESOLVED_TOL
        if np.any(act):
            i, j = rr[act, 0], rr[act, 1]
            dd, di = d[act], dist[act]
            n = np.where(di[:, None] > 0, dd / np.where(di > 0, di, 1.0)[:, None],
                         np.array([1.0, 0.0]))
            push = 0.5 * excess[act][:, None] * n
            np.add.at(delta, i, -push)
            np.add.at(delta, j, push)
            np.add.at(count, i, 1.0)
            np.add.at(count, j, 1.0)
        # robot-wall: the robot moves all of it, away from the closest point.
        p = pos[rw[:, 0]]
        t = np.clip(np.einsum("ij,ij->i", p - a, ab) / safe_len2, 0.0, 1.0)
        t = np.where(len2 > 0, t, 0.0)
        d = p - (a + t[:, None] * ab)
        dist = np.hypot(d[:, 0], d[:, 1])
        excess_w = r_wall - dist - COLLISION_SLOP
        act_w = excess_w > _RESOLVED_TOL
        if np.any(act_w):
            i = rw[act_w, 0]
            dd, di = d[act_w], dist[act_w]
            n = np.where(di[:, None] > 0, dd / np.where(di > 0, di, 1.0)[:, None],
                         seg_n[act_w])
            np.add.at(delta, i, excess_w[act_w][:, None] * n)
            np.add.at(count, i, 1.0)
        if not (np.any(act) or np.any(act_w)):
            break
        # Averaging over a body's contacts keeps Jacobi from over-pushing.
        pos += delta / np.maximum(count, 1.0)[:, None]
        moved = True
    return moved


class World:
    """pymunk world of N circular robots and M static wall segments (see module doc)."""

    def __init__(self, walls, radii, wall_radius: float = 0.005):
        self._walls = _as_walls(walls)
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
        self._space: pymunk.Space | None = None
        self._recorder = _ContactRecorder()
        self._bodies: list[pymunk.Body] = []
        self._wall_bodies: list[pymunk.Body] = []
        self._pose = np.zeros((self.n_robots, 3))
        self._prev_pose = np.zeros((self.n_robots, 3))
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
        self._require_reset()
        return self._space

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
    def reset(self, poses) -> None:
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
        bodies, wall_bodies, items = [], [], []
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
        self._make_buffers()
        self._read()
        self._prev_pose = self._pose.copy()
        self._last_h = 0.0

    def run(self, sub_commands, h: float) -> StepContacts:
        """Run ``S`` sub-steps of ``h`` seconds; ``sub_commands`` (S, N, 2) ``[v, omega]``."""
        self._require_reset()
        c = np.asarray(sub_commands, dtype=float)
        if c.ndim != 3 or c.shape[1:] != (self.n_robots, 2):
            raise ValueError(
                f"sub_commands must have shape (S, {self.n_robots}, 2), got {c.shape}")
        if not np.all(np.isfinite(c)):
            raise ValueError("sub_commands must be finite")
        h = float(h)
        if not np.isfinite(h) or h <= 0:
            raise ValueError(f"h must be finite and > 0, got {h}")
        n_sub = c.shape[0]
        out = np.empty((n_sub, self.n_robots, 3))
        rec, space, rows, vel = self._recorder, self._space, self._rows, self._vel_rec
        for s in range(n_sub):
            vx, vy = chord_velocity(self._pose[:, 2], c[s, :, 0], c[s, :, 1], h)
            vel[rows, _COL_VEL] = vx
            vel[rows, _COL_VEL + 1] = vy
            vel[rows, _COL_ANGVEL] = c[s, :, 1]
            pmb.set_space_bodies(space, _VEL_FIELDS, self._vel_buf)
            rec.substep = s
            self._prev_pose = self._pose
            space.step(h)
            self._read()
            self._resolve()
            out[s] = self._pose
        if n_sub:
            self._last_h = h
        rr, rw = rec.take()
        return StepContacts(robot_robot=rr, robot_wall=rw, poses=out)

    # ------------------------------------------------------------------ internals
    def _require_reset(self) -> None:
        if self._space is None:
            raise RuntimeError("World.reset(poses) must be called first")

    def _make_buffers(self) -> None:
        """Batch buffers and the map robot -> batch record (rebuilt, never pickled)."""
        self._get_buf = pmb.Buffer()
        self._arb_buf = pmb.Buffer()
        pmb.get_space_bodies(self._space, _GET_FIELDS, self._get_buf)
        ids = np.frombuffer(self._get_buf.int_buf(), dtype=np.uintp).copy()
        # The batch visits every body of the space, the static wall bodies included, and
        # the setter reads one record per body: the buffers must hold them all.
        self._n_records = ids.shape[0]
        where = {int(b): k for k, b in enumerate(ids)}
        self._ids = np.array([b.id for b in self._bodies], dtype=np.uintp)
        self._rows = np.array([where[int(b)] for b in self._ids], dtype=np.intp)
        # body id -> global index (robots 0..N-1, walls N..N+M-1), by binary search.
        all_ids = np.concatenate(
            (self._ids, np.array([b.id for b in self._wall_bodies], dtype=np.uintp)))
        self._id_sorter = np.argsort(all_ids)
        self._sorted_ids = all_ids[self._id_sorter]
        self._vel_rec = np.zeros((self._n_records, _VEL_STRIDE))
        self._vel_buf = pmb.Buffer()
        self._vel_buf.set_float_buf(self._vel_rec)
        # Static bodies sit at the origin (segments carry world coordinates).
        self._pos_rec = np.zeros((self._n_records, _POS_STRIDE))
        self._pos_buf = pmb.Buffer()
        self._pos_buf.set_float_buf(self._pos_rec)

    def _read(self) -> None:
        buf = self._get_buf
        buf.clear()
        pmb.get_space_bodies(self._space, _GET_FIELDS, buf)
        ids = np.frombuffer(buf.int_buf(), dtype=np.uintp)
        if ids.shape[0] != self._n_records or not np.array_equal(ids[self._rows], self._ids):
            # pymunk only reorders its body array on removals or sleeping (neither is used
            # here), but the batch order is not a documented guarantee: re-map and retry.
            self._make_buffers()
            return self._read()
        rec = np.frombuffer(buf.float_buf(), dtype=float).reshape(
            self._n_records, _GET_STRIDE)[self._rows]
        pose = np.empty((self.n_robots, 3))
        pose[:, 0] = rec[:, _COL_POS]
        pose[:, 1] = rec[:, _COL_POS + 1]
        pose[:, 2] = rec[:, _COL_ANGLE]
        self._pose = pose

    def _resolve(self) -> None:
        """Project the overlapping pairs pymunk found apart and write the positions back."""
        buf = self._arb_buf
        buf.clear()
        pmb.get_space_arbiters(self._space, _ARB_FIELDS, buf)
        ids = np.frombuffer(buf.int_buf(), dtype=np.uintp)
        if ids.size == 0:
            return
        idx = self._id_sorter[np.searchsorted(self._sorted_ids, ids)].reshape(-1, 2)
        idx.sort(axis=1)  # robot first; robot pairs i < j
        n = self.n_robots
        # One arbiter per shape pair, so no duplicates; sort to fix the summation order.
        rr = idx[idx[:, 1] < n]
        rw = idx[idx[:, 1] >= n] - [0, n]
        rr = rr[np.lexsort((rr[:, 1], rr[:, 0]))]
        rw = rw[np.lexsort((rw[:, 1], rw[:, 0]))]
        pos = self._pose[:, :2].copy()
        if not _project(pos, self._radii, rr, rw, self._walls, self._wall_radius):
            return
        self._pos_rec[self._rows, _COL_SETPOS] = pos[:, 0]
        self._pos_rec[self._rows, _COL_SETPOS + 1] = pos[:, 1]
        pmb.set_space_bodies(self._space, _POS_FIELDS, self._pos_buf)
        self._pose = np.concatenate((pos, self._pose[:, 2:]), axis=1)

    def __getstate__(self):
        d = self.__dict__.copy()
        for k in ("_get_buf", "_arb_buf", "_vel_buf", "_vel_rec", "_pos_buf", "_pos_rec",
                  "_rows", "_ids", "_n_records", "_id_sorter", "_sorted_ids"):
            d.pop(k, None)
        return d

    def __setstate__(self, d):
        self.__dict__.update(d)
        if self._space is not None:
            self._make_buffers()
