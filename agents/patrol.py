"""The thesis's patrol controller: go to the next waypoint, avoid collisions (Definition 15).

Centralized: it reads only the host's view (:class:`~safetime_env.host.HostView`, DESIGN E7).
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

Deadlock. A barrier filter can stall a robot whose nominal velocity points straight at
a constraint (head-on, or behind a stopped robot exactly in its path): the projection has
no tangential part. The standard fix used here: a robot that the filter constrained at the
previous step gets its nominal ``u_i`` rotated clockwise by ``bias`` radians (a rightward
bias, the "keep right" rule), so the projection slides it round the obstacle (two robots
head-on both keep right and pass). With ``max_bias > bias`` the rotation of a robot that
stays stalled (filtered speed below a quarter of its nominal speed) grows by ``bias`` per
step up to ``max_bias``; that untangles dense crossings in open space (four robots
swapping through one point need about pi/2) but can wedge a queue against a corridor's
outer wall, so it is off by default (``max_bias = bias``). The bias changes the nominal
only, never the filter, so safety does not depend on it. In the 0.5 m corridor a robot
frozen on the centreline cannot be passed with sound margins (``D_ij + D_w = 0.315 m >
0.25 m``): the others queue behind it, without touching it, and resume when it moves; one
frozen near a wall is passed on the other side.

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
``noise_sigmas``   3.0           margins grow by this many sigmas of the tracked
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
=================  ============  ==========================================================

``act(observations, host)`` returns the env's normalized actions; ``commands(host)``
returns ``[v, omega]`` (N, 2); ``last_report`` holds the last
:class:`~safetime_env.wrappers.cbf.FilterReport` (``None`` before the first call or with
``avoid=False``), for infos and metrics.

Version history: v0 (initial).
"""

from __future__ import annotations

import numpy as np

from safetime_env.host import HostView
from safetime_env.wrappers.cbf import BarrierParams, FilterReport, barrier_filter

__all__ = ["PatrolController", "STEERING"]

STEERING = ("pursuit", "point")


class PatrolController:
    """Waypoint patrol with barrier certificates (see the module docstring)."""

    def __init__(self, gain: float = 1.5, lookahead: float | None = None,
                 barrier: BarrierParams | None = None, avoid: bool = True, bias: float = 0.3,
                 max_bias: float | None = None, noise_sigmas: float = 3.0,
                 steering: str = "pursuit", carrot: float = 0.4, overshoot: float = 0.1):
        if steering not in STEERING:
            raise ValueError(f"steering must be one of {STEERING}, got {steering!r}")
        if not (isinstance(carrot, (int, float, np.number)) and np.isfinite(carrot) and carrot > 0):
            raise ValueError(f"carrot must be a positive distance (m), got {carrot!r}")
        self.steering = steering
        self.carrot = float(carrot)
        if not (isinstance(overshoot, (int, float, np.number)) and 0 <= overshoot <= carrot):
            raise ValueError(f"overshoot must be in [0, carrot] m, got {overshoot!r}")
        self.overshoot = float(overshoot)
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
        constrained = self._turn is not None and len(self._turn) == host.n_robots
        pursuit = self._pursuit(host)
        if not constrained:
            return pursuit
        return np.where((self._turn > 0)[:, None], point, pursuit)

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
        v = u[:, 0] * c + u[:, 1] * s
        w = (-u[:, 0] * s + u[:, 1] * c) / l
        return np.stack((np.clip(v, -host.v_max, host.v_max), np.clip(w, -host.w_max, host.w_max)), axis=1)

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
        spin = np.abs(alpha) > 0.5 * np.pi
        w = np.where(spin, np.clip(self.gain * alpha, -host.w_max, host.w_max), w)
        return np.stack((v, w), axis=1)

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

    def _update_turn(self, nominal, filtered, report):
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
