"""The thesis's patrol controller: go to the next waypoint, avoid collisions (Definition 15).

Centralized: it reads only the host's view (:class:`~safetime_env.host.HostView`, E7 in docs/errata.md).
Each robot follows its waypoint loop (the env advances ``next_waypoint``). By default
(``steering="pursuit"``) the command is the pure-pursuit arc through a carrot 0.4 m ahead on
the route: a robot that loses its packets keeps running its last command (Def. 13), and
this command is then still a plan along the corridor, which is what lets safe times keep
the patrol moving (the thesis's claim 1). A robot that the filter constrained at the
previous step, and ``steering="point"`` for all, use a position controller on the
look-ahead point ``p_i = z_i + l e(phi_i)``::

    u_i = sat_{v_max}( k (target_i - p_i) )            single integrator, |u_i| <= v_max
    v_i = u_i . e(phi_i),   omega_i = u_i . e_perp(phi_i) / l,   clipped to the limits

then the barrier-certificate filter (:func:`safetime_env.wrappers.cbf.barrier_filter`)
makes the commands meet Definition 15: collision avoidance among the robots that receive
their commands, with robots that are stopped (split constraints: each robot keeps its own
half, so a robot that secretly stopped is never hit) and with walls, over the whole
sampling period.

Deadlock. A barrier filter stalls a robot whose nominal velocity points straight at a
constraint (head-on, or into a crowd): the projection has no tangential part, and in open
space a crowd crossing one point gridlocks (before v2: 10-19 of 20 robots of the arena
stood still for more than 10 s at a stretch). Two remedies from the field act on the
nominal of a robot that the filter constrained at the previous step (the filter itself,
hence safety, never depends on them):

* The right-hand rule (``circulate``): round every neighbour whose look-ahead point is
  within ``D_ij + circulate_range``, a velocity ``circulate v_max w`` tangent to it, so
  that both robots of a pair keep the other on their left and pass on the right (the
  traffic rule that turns a gridlock into a roundabout), weighted by the cosine of the
  neighbour's bearing from the robot's goal direction (0 for a neighbour behind: nobody
  needs to go round a follower), plus ``radial`` times ``circulate v_max w`` away from
  every such neighbour (the crowd spreads). ``w`` grows linearly from 0 at the edge of
  the range to 1 at ``D_ij``. Where a wall leaves no lane on the right of the neighbour
  (a wall within ``D_w`` of a point ``D_ij / 2`` or ``D_ij`` that way) the robot passes
  on the left; where neither side has a lane (a robot across a narrow corridor) it only
  queues. A neighbour that already drives the way the robot wants to go is followed, not
  overtaken (its tangent is weighted by one minus its speed along the robot's goal
  direction, over ``v_max``), and the whole rule fades out near walls (from 1 where the
  look-ahead point has ``D_ij + 2 D_w`` of room to 0 at ``D_w``): in a corridor packed
  with robots its pushes would wedge them two abreast (the testbed with 20 robots
  gridlocked).
* Keep right (``bias``): the goal term is rotated clockwise by ``bias`` radians; with
  ``max_bias > bias`` the rotation of a robot that stays stalled (filtered speed below a
  quarter of its nominal speed) grows by ``bias`` per step up to ``max_bias`` (off by
  default: it can wedge a queue against a corridor's outer wall).

Pure pursuit turns in place towards a carrot more than ``spin_angle`` off the heading:
the arc through a carrot near 90 degrees off has ``v = v_max cos(alpha)`` and ``omega = v
kappa`` both near 0, a crawl that never turns (a robot placed beside its route started
so). In the 0.5 m corridor a robot frozen on the centreline cannot be passed with sound
margins (``D_ij + D_w = 0.315 m > 0.25 m``): the others queue behind it, without touching
it, and resume when it moves; one frozen near a wall is passed on the other side.

=================  ============  ==========================================================
argument           default       meaning
=================  ============  ==========================================================
``gain``           1.5           ``k`` (1/s) of the look-ahead position controller
``lookahead``      ``None``      ``l`` (m) of the nominal; ``None``: the barrier's
``barrier``        ``None``      :class:`~safetime_env.wrappers.cbf.BarrierParams`;
                                 ``None``: its defaults
``avoid``          ``True``      run the barrier filter (``False``: nominal only, unsafe)
``bias``           0.3           rightward rotation (rad) of a constrained robot's nominal
``max_bias``       ``None``      cap of the growing rotation of a stalled robot (rad, at
                                 most pi); ``None``: ``bias`` (no growth)
``noise_sigmas``   4.0           margins grow by this many sigmas of the tracked
                                 look-ahead point (``host.tracking_noise`` plus
                                 ``lookahead * host.heading_noise``; twice for a robot
                                 pair, once for a wall)
``steering``       ``pursuit``   ``pursuit``: pure pursuit of a carrot on the route (the
                                 command is the arc through it, a good open-loop plan
                                 when packets are lost); ``point``: the look-ahead-point
                                 controller above (sharp heading corrections, whose
                                 open-loop continuation spins the robot off its route)
``carrot``         0.4           pursuit: distance (m) of the carrot along the route
``overshoot``      0.1           pursuit: how far (m) past the next waypoint it may reach
``spin_angle``     pi / 3        pursuit: turn in place to a carrot farther off (rad)
``circulate``      2.0           right-hand rule strength (fraction of ``v_max``; 0: off)
``circulate_       0.15          range (m) beyond ``D_ij`` where neighbours count
range``
``radial``         0.5           share of the right-hand rule pushing away from neighbours
``plan_arcs``      8             arcs of the route plan :meth:`plan` returns
=================  ============  ==========================================================

``act(observations, host)`` returns the env's normalized actions; ``commands(host)``
returns ``[v, omega]`` (N, 2); ``plan(host, start, horizon)`` is the route ahead as a plan
for packets (a :data:`~safetime_env.planning.Planner`: ``SafeTimeShield(env,
plan_horizon=L, planner=PatrolController().plan)``); ``last_report`` holds the last
:class:`~safetime_env.wrappers.cbf.FilterReport` (``None`` before the first call or with
``avoid=False``), for infos and metrics.

Version history: v0 (initial); v1: the right-hand rule (``circulate``, ``radial``,
``circulate_range``), turning in place beyond ``spin_angle``; v2: :meth:`plan` (the route
ahead for plans in packets), ``plan_arcs``.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy.spatial import cKDTree

from safetime_env.host import TRACKING_SIGMAS, HostView
from safetime_env.unicycle import arc_pose
from safetime_env.wrappers.cbf import BarrierParams, FilterReport, barrier_filter

__all__ = ["PatrolController", "STEERING"]

STEERING = ("pursuit", "point")


class PatrolController:
    """Waypoint patrol with barrier certificates (see the module docstring)."""

    def __init__(self, gain: float = 1.5, lookahead: float | None = None,
                 barrier: BarrierParams | None = None, avoid: bool = True, bias: float = 0.3,
                 max_bias: float | None = None, noise_sigmas: float = TRACKING_SIGMAS,
                 steering: str = "pursuit", carrot: float = 0.4, overshoot: float = 0.1,
                 circulate: float = 2.0, circulate_range: float = 0.15, radial: float = 0.5,
                 spin_angle: float = np.pi / 3, plan_arcs: int = 8):
        if isinstance(plan_arcs, bool) or not isinstance(plan_arcs, (int, np.integer)) or plan_arcs < 1:
            raise ValueError(f"plan_arcs must be an int >= 1, got {plan_arcs!r}")
        self.plan_arcs = int(plan_arcs)
        if steering not in STEERING:
            raise ValueError(f"steering must be one of {STEERING}, got {steering!r}")
        if not (isinstance(carrot, (int, float, np.number)) and np.isfinite(carrot) and carrot > 0):
            raise ValueError(f"carrot must be a positive distance (m), got {carrot!r}")
        self.steering = steering
        self.carrot = float(carrot)
        if not (isinstance(overshoot, (int, float, np.number)) and 0 <= overshoot <= carrot):
            raise ValueError(f"overshoot must be in [0, carrot] m, got {overshoot!r}")
        self.overshoot = float(overshoot)
        for name, value in (("circulate", circulate), ("radial", radial)):
            if not (isinstance(value, (int, float, np.number)) and np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if not (isinstance(circulate_range, (int, float, np.number)) and np.isfinite(circulate_range)
                and circulate_range > 0):
            raise ValueError(f"circulate_range must be a positive distance (m), got {circulate_range!r}")
        if not (isinstance(spin_angle, (int, float, np.number)) and 0.0 < spin_angle <= np.pi / 2):
            raise ValueError(f"spin_angle must be in (0, pi/2] rad, got {spin_angle!r}")
        self.spin_angle = float(spin_angle)
        self.circulate = float(circulate)
        self.circulate_range = float(circulate_range)
        self.radial = float(radial)
        if max_bias is None:
            max_bias = bias
        for name, value in (("gain", gain), ("bias", bias), ("max_bias", max_bias),
                            ("noise_sigmas", noise_sigmas)):
            if not (isinstance(value, (int, float, np.number)) and np.isfinite(value)):
                raise ValueError(f"{name} must be a finite number, got {value!r}")
        if gain <= 0:
            raise ValueError(f"gain must be positive, got {gain!r}")
        if not 0.0 <= bias <= max_bias:
            raise ValueError(f"bias must be in [0, max_bias] rad, got {bias!r}")
        if not max_bias <= np.pi:
            raise ValueError(f"max_bias must be at most pi rad, got {max_bias!r}")
        if noise_sigmas < 0:
            raise ValueError(f"noise_sigmas must be >= 0, got {noise_sigmas!r}")
        if barrier is None:
            barrier = BarrierParams()
        if not isinstance(barrier, BarrierParams):
            raise ValueError(f"barrier must be a BarrierParams or None, got {type(barrier).__name__}")
        if lookahead is not None and not (np.isfinite(lookahead) and lookahead > 0):
            raise ValueError(f"lookahead must be None or positive, got {lookahead!r}")
        self.gain = float(gain)
        self._lookahead = None if lookahead is None else float(lookahead)
        self.barrier = barrier
        self.avoid = bool(avoid)
        self.bias = float(bias)
        self.max_bias = float(max_bias)
        self.noise_sigmas = float(noise_sigmas)
        self.last_report: FilterReport | None = None
        self._turn: np.ndarray | None = None

    @property
    def lookahead(self) -> float:
        return self.barrier.lookahead if self._lookahead is None else self._lookahead

    def reset(self, seed: int | None = None) -> None:
        # Deterministic controller: the seed is accepted for the Policy protocol.
        self.last_report = None
        self._turn = None

    def nominal(self, host: HostView) -> np.ndarray:
        """The waypoint controller's ``[v, omega]`` (N, 2), before the filter.

        With ``steering="pursuit"`` a robot that the filter constrained at the previous
        step uses the look-ahead-point law (with the keep-right bias) instead: its sharp
        heading corrections are what gets a robot out of a tight spot next to another one.
        """
        point = self._point(host)
        if self.steering == "point":
            return point
        if self._turn is None or len(self._turn) != host.n_robots:
            return self._pursuit(host)
        return np.where((self._turn > 0)[:, None], point, self._pursuit(host))

    def _point(self, host: HostView) -> np.ndarray:
        poses = np.asarray(host.poses, dtype=float)
        l = self.lookahead
        c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
        p = poses[:, :2] + l * np.stack((c, s), axis=1)
        u = self.gain * (np.asarray(host.targets, dtype=float) - p)
        norm = np.hypot(u[:, 0], u[:, 1])
        u *= np.minimum(1.0, host.v_max / np.maximum(norm, 1e-300))[:, None]
        if self.bias > 0 and self._turn is not None and len(self._turn) == len(u):
            # Keep right: rotate the constrained robots' nominal clockwise.
            cb, sb = np.cos(-self._turn), np.sin(-self._turn)
            u = np.stack((cb * u[:, 0] - sb * u[:, 1], sb * u[:, 0] + cb * u[:, 1]), axis=1)
        if self.circulate > 0 and len(u) > 1:
            u = u + self._circulation(p, u, host)
            norm = np.hypot(u[:, 0], u[:, 1])
            u *= np.minimum(1.0, host.v_max / np.maximum(norm, 1e-300))[:, None]
        v = u[:, 0] * c + u[:, 1] * s
        w = (-u[:, 0] * s + u[:, 1] * c) / l
        return np.stack((np.clip(v, -host.v_max, host.v_max), np.clip(w, -host.w_max, host.w_max)), axis=1)

    def _circulation(self, p: np.ndarray, u: np.ndarray, host: HostView) -> np.ndarray:
        """The right-hand rule (N, 2): for every other look-ahead point closer than
        ``D_ij + circulate_range``, a velocity of ``circulate v_max w`` round it
        counter-clockwise (so both robots of a pair keep it on their left: they pass on the
        right) plus ``radial`` times that away from it, ``w`` growing linearly from 0 at the
        edge of the range to 1 at ``D_ij``."""
        radii = np.asarray(host.radii, dtype=float)
        reach = float(self.barrier.pair_distance(radii.max(), radii.max())) + self.circulate_range
        pairs = cKDTree(p).query_pairs(reach, output_type="ndarray")
        out = np.zeros_like(p)
        if not len(pairs):
            return out
        i, j = pairs[:, 0], pairs[:, 1]
        d = p[i] - p[j]
        dist = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-12)
        n = d / dist[:, None]  # from j to i
        big = self.barrier.pair_distance(radii[i], radii[j])
        w = np.clip((big + self.circulate_range - dist) / self.circulate_range, 0.0, 1.0)
        # i goes round j along J n (a quarter turn of n), j round i along J (-n), unless a
        # wall is in the way on that side and not on the other (a corridor: pass where
        # there is room)
        tangent = np.stack((-n[:, 1], n[:, 0]), axis=1)
        side_i = self._free_side(p[j], tangent, big, host)
        side_j = self._free_side(p[i], -tangent, big, host)
        # Go round a neighbour only if it is ahead (towards where the robot is going: the
        # cosine of its bearing, 0 behind) and does not already move that way (following a
        # robot that drives on is better than overtaking it: two abreast jam a corridor);
        # keep away from every neighbour (radial).
        speed = np.maximum(np.hypot(u[:, 0], u[:, 1]), 1e-12)
        goal = u / speed[:, None]
        poses = np.asarray(host.poses, dtype=float)
        heading = np.stack((np.cos(poses[:, 2]), np.sin(poses[:, 2])), axis=1)
        v_max = np.broadcast_to(np.asarray(host.v_max, dtype=float), (len(p),))  # per robot (mixed teams)
        going = np.asarray(host.velocities, dtype=float)[:, 0:1] * heading / v_max[:, None]  # (N, 2)
        follow_i = np.clip((going[j] * goal[i]).sum(axis=1), 0.0, 1.0)
        follow_j = np.clip((going[i] * goal[j]).sum(axis=1), 0.0, 1.0)
        ahead_i = np.maximum(-(n * goal[i]).sum(axis=1), 0.0) * (1.0 - follow_i)
        ahead_j = np.maximum((n * goal[j]).sum(axis=1), 0.0) * (1.0 - follow_j)
        strength = w * self.circulate  # of each robot's own v_max
        scale_i = (strength * v_max[i])[:, None]
        scale_j = (strength * v_max[j])[:, None]
        open_ = self._openness(p, host)
        np.add.at(out, i, (scale_i * open_[i, None]) * ((ahead_i * side_i)[:, None] * tangent + self.radial * n))
        np.add.at(out, j, -(scale_j * open_[j, None]) * ((ahead_j * side_j)[:, None] * tangent + self.radial * n))
        return out

    def _openness(self, p: np.ndarray, host: HostView) -> np.ndarray:
        """(N,) how much room the look-ahead points ``p`` have for the right-hand rule: 0 at
        a wall's barrier distance ``D_w``, growing linearly to 1 at ``D_w + D_ij + D_w``
        (room for a robot to pass between it and the wall). In a corridor packed with
        robots the rule's pushes would wedge them two abreast; there they only queue."""
        walls = np.asarray(host.walls, dtype=float).reshape(-1, 2, 2)
        if not len(walls):
            return np.ones(len(p))
        r_max = float(np.max(host.radii))
        d_w = float(self.barrier.wall_distance(r_max)) + host.wall_radius
        d_ij = float(self.barrier.pair_distance(r_max, r_max))
        return np.clip((_wall_distance(p, walls) - d_w) / (d_ij + d_w), 0.0, 1.0)

    def _free_side(self, obstacle: np.ndarray, tangent: np.ndarray, big: np.ndarray,
                   host: HostView) -> np.ndarray:
        """(K,) +1 to pass the look-ahead points ``obstacle`` along ``tangent``, -1 where a
        wall leaves no lane on that side (a wall closer than ``D_w`` to a point ``D_ij / 2``
        or ``D_ij`` that way) but does on the other side, 0 where neither side has a lane
        (a robot across a narrow corridor: queue behind it)."""
        walls = np.asarray(host.walls, dtype=float).reshape(-1, 2, 2)
        side = np.ones(len(obstacle))
        if not len(walls):
            return side
        reach = float(self.barrier.wall_distance(np.max(host.radii))) + host.wall_radius

        def blocked(direction: np.ndarray) -> np.ndarray:
            return np.logical_or.reduce([
                _wall_distance(obstacle + (f * big)[:, None] * direction, walls) < reach for f in (0.5, 1.0)])

        right, left = blocked(tangent), blocked(-tangent)
        return np.where(right, np.where(left, 0.0, -1.0), side)

    def carrots(self, host: HostView) -> np.ndarray:
        """(N, 2) the point ``carrot`` metres ahead along each robot's route: from the
        robot's projection on the segment (previous -> next waypoint), continued onto the
        following segment when the next waypoint is nearer than that, but by at most
        ``overshoot`` metres, so that the arc still passes within the env's waypoint
        radius of the waypoint (the waypoint must be visited to count)."""
        n = host.n_robots
        routes = np.asarray(host.routes, dtype=float)
        width = routes.shape[1]
        rows = np.arange(n)
        k = np.asarray(host.next_waypoint)
        nxt, prev, after = routes[rows, k], routes[rows, (k - 1) % width], routes[rows, (k + 1) % width]
        pos = np.asarray(host.poses, dtype=float)[:, :2]
        seg = nxt - prev
        seg_len = np.maximum(np.hypot(seg[:, 0], seg[:, 1]), 1e-12)
        t = np.clip(np.sum((pos - prev) * seg, axis=1) / seg_len**2, 0.0, 1.0)
        proj = prev + t[:, None] * seg
        remaining = np.hypot(*(nxt - proj).T)
        beyond = np.minimum(np.maximum(self.carrot - remaining, 0.0), self.overshoot)
        nseg = after - nxt
        nseg_len = np.maximum(np.hypot(nseg[:, 0], nseg[:, 1]), 1e-12)
        ahead = np.minimum(self.carrot, remaining)
        point = proj + (ahead / seg_len)[:, None] * seg
        return np.where((beyond > 0)[:, None], nxt + (np.minimum(beyond, nseg_len) / nseg_len)[:, None] * nseg, point)

    def _pursuit(self, host: HostView) -> np.ndarray:
        """Pure pursuit: the constant-curvature arc from the robot's pose through its carrot.

        A robot that misses its next packets keeps running exactly this arc (Def. 13), so
        the command is chosen to be a good open-loop plan as well as a feedback law: on a
        straight leg it is a straight line along the corridor, at a corner the arc that
        turns into the next leg. Curvature ``kappa = 2 sin(alpha) / d`` (``alpha`` the
        bearing of the carrot, ``d`` its distance); ``v = v_max cos(alpha)`` (no reverse),
        scaled down when ``|v kappa|`` would exceed ``w_max``; a carrot behind the robot
        (``|alpha| > pi/2``) turns it in place.
        """
        poses = np.asarray(host.poses, dtype=float)
        d = self.carrots(host) - poses[:, :2]
        bearing = np.arctan2(d[:, 1], d[:, 0]) - poses[:, 2]
        alpha = (bearing + np.pi) % (2.0 * np.pi) - np.pi
        dist = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-9)
        kappa = 2.0 * np.sin(alpha) / dist
        v = host.v_max * np.maximum(np.cos(alpha), 0.0)
        w = v * kappa
        scale = np.minimum(1.0, host.w_max / np.maximum(np.abs(w), 1e-300))
        v, w = v * scale, w * scale
        spin = np.abs(alpha) > self.spin_angle
        w = np.where(spin, np.clip(self.gain * alpha, -host.w_max, host.w_max), w)
        return np.stack((v, w), axis=1)

    def plan(self, host: HostView, start: np.ndarray, horizon: float) -> np.ndarray:
        """The route ahead as a plan (a :data:`safetime_env.planning.Planner`): from the
        poses ``start`` (N, 3), ``plan_arcs`` arcs of ``horizon / plan_arcs`` seconds each,
        every one the pure-pursuit arc (:meth:`_pursuit`) from where the previous one
        ends, with the next waypoint advanced as the env does (within
        ``host.waypoint_radius``). Neighbours play no part: the safe time certifies the
        plan against them. Returns (N, plan_arcs, 3) arcs ``[v, omega, duration]``."""
        n = host.n_robots
        k = self.plan_arcs
        arc_time = float(horizon) / k
        poses = np.array(start, dtype=float)
        nxt = np.array(host.next_waypoint)
        routes = np.asarray(host.routes, dtype=float)
        rows = np.arange(n)
        width = routes.shape[1]
        arcs = np.empty((n, k, 3))
        arcs[:, :, 2] = arc_time
        for a in range(k):  # over arcs, vectorized over robots
            gap = routes[rows, nxt] - poses[:, :2]
            nxt = np.where(np.hypot(gap[:, 0], gap[:, 1]) < host.waypoint_radius, (nxt + 1) % width, nxt)
            command = self._pursuit(replace(host, poses=poses, next_waypoint=nxt))
            arcs[:, a, :2] = command
            poses = arc_pose(poses, command, arc_time)
        return arcs

    def filter_params(self, host: HostView) -> BarrierParams:
        """The barrier parameters with margins grown for the host's tracking noise
        (:meth:`BarrierParams.with_tracking_noise`, ``noise_sigmas`` sigmas)."""
        return self.barrier.with_tracking_noise(host.tracking_noise, host.heading_noise, self.noise_sigmas)

    def commands(self, host: HostView) -> np.ndarray:
        """Filtered ``[v, omega]`` (N, 2) for every robot of the host view."""
        nominal = self.nominal(host)
        if not self.avoid:
            self.last_report = None
            return nominal
        filtered, report = barrier_filter(
            host.poses, nominal, radii=host.radii, walls=host.walls, v_max=host.v_max,
            w_max=host.w_max, dt=host.dt, params=self.filter_params(host),
            wall_radius=host.wall_radius,
        )
        self.last_report = report
        self._update_turn(nominal, filtered, report)
        return filtered

    def _update_turn(self, nominal: np.ndarray, filtered: np.ndarray, report: FilterReport) -> None:
        """Rightward rotation of next step's nominal: ``bias`` for a constrained robot,
        growing by ``bias`` per step while it stays stalled (its filtered speed below a
        quarter of its nominal speed), up to ``max_bias``; 0 once unconstrained."""
        n = len(nominal)
        turn = np.zeros(n) if self._turn is None or len(self._turn) != n else self._turn
        constrained = report.active | report.failed
        stalled = constrained & (np.abs(filtered[:, 0]) < 0.25 * np.abs(nominal[:, 0]))
        grown = np.minimum(np.maximum(turn, self.bias) + self.bias, self.max_bias)
        self._turn = np.where(stalled, grown, np.where(constrained, self.bias, 0.0))

    def act(self, observations: dict[str, np.ndarray], host: HostView) -> dict[str, np.ndarray]:
        if host is None:
            raise ValueError("host must be a HostView: the patrol controller is centralized")
        actions = host.commands_to_actions(self.commands(host))
        if observations is None:
            return actions
        return {agent: actions[agent] for agent in observations}

    __call__ = act


def _wall_distance(points: np.ndarray, walls: np.ndarray) -> np.ndarray:
    """(K,) distance from each point (K, 2) to the nearest wall segment (M, 2, 2)."""
    a = walls[:, 0]
    ab = walls[:, 1] - a
    rel = points[:, None, :] - a[None]
    ab2 = np.maximum(np.sum(ab * ab, axis=1), 1e-300)
    t = np.clip(np.sum(rel * ab, axis=2) / ab2, 0.0, 1.0)
    d = rel - t[..., None] * ab
    return np.hypot(d[..., 0], d[..., 1]).min(axis=1)
