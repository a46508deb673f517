"""patrol_v0: unicycle robots patrolling a testbed while their command packets are lost.

A central host sees every robot (motion capture) and, once per host period ``dt``, sends
each robot a packet ``(v, omega, safe_time)``. A lossy channel drops packets. A robot that
missed its packet keeps executing the last command it did receive until ``safe_time``
seconds after that packet's stamp, then stops (thesis section 4.3). Without a shield the
host writes ``safe_time = 0`` (stop on loss, the strategy the thesis argues against); wrap
the env in :class:`safetime_env.wrappers.SafeTimeShield` for the thesis's safe times.

This module wires the pieces; the data path runs one way::

    actions -> packets -> channel (comms) -> firmware -> pymunk sub-steps (world)
            -> contacts and poses -> observations (sensing), rewards, infos (metrics)

====================  ==================================================================
Import                ``from safetime_env import patrol_v0``
Actions               ``Box(-1, 1, (2,), float32)``: ``(v / v_max, omega / w_max)``
Parallel API          yes (``parallel_env``); AEC through ``env()`` / ``raw_env()``
Agents                ``robot_0 ... robot_{N-1}``, fixed for the episode
Observations          ``Box(-1, 1, (9 + 2 W + 7 K + R,), float32)`` (table below)
State                 ``Box(-1, 1, (8 N,), float32)`` (:meth:`PatrolEnv.state`)
Episode end           truncation at ``max_cycles`` steps; no termination
====================  ==================================================================

Actions outside [-1, 1] are clipped (counted in ``info["clipped"]``); NaN or inf, a shape
other than ``(2,)`` (also ``(2, 1)``), bool, complex or string values, an unknown or a
missing agent raise ``ValueError`` naming the agent. The AEC env (:func:`env`,
:func:`to_aec`) checks each action when it is given (:meth:`PatrolEnv.check_action`).

**Observations** (all scaled to [-1, 1]; only what the host knows: tracking and what it
sent, never whether a packet arrived, E7). ``D`` is the workspace diagonal, ``rho`` the
neighbour range, ``W = n_waypoints_obs``, ``K = n_neighbours``, ``R = n_rays``; the same
layout with named offsets is ``env.layout`` (:class:`safetime_env.sensing.ObservationLayout`):

=========  ================================================================================
index      meaning
=========  ================================================================================
0, 1       own position, ``2 (x - x_centre) / width``, ``2 (y - y_centre) / height``
2, 3       ``cos(phi)``, ``sin(phi)``
4, 5       tracked velocity ``v / v_max``, ``omega / w_max`` (finite difference of tracking)
6, 7       command sent last period ``v / v_max``, ``omega / w_max``
8          safe time sent last period ``/ L`` (``inf`` -> 1)
9 ..       next ``W`` waypoints in the robot frame, ``(dx, dy) / D`` each
then       ``K`` nearest neighbours within ``rho``, nearest first (exact ties: lower index
           first), 7 each: relative position in the robot frame ``/ rho`` (2), relative
           heading cos, sin (2), tracked ``v / v_max``, ``omega / w_max`` (2), mask (1 =
           present; padding is all zeros)
last R     distance to the nearest wall along ``R`` rays evenly spaced from the heading,
           ``/ ray_range`` (1 = nothing within range)
=========  ================================================================================

**Rewards**, per robot and step: ``progress + waypoint_bonus * reached -
collision_penalty * new_contacts``, where ``progress`` is the decrease of the distance to
the current waypoint in units of ``v_max dt`` (so about 1 per step at full speed on the
right course) and ``reached`` is 1 when the robot enters ``waypoint_radius`` of it.
``info[agent]["cost"]`` is the number of new contacts (robot-robot and robot-wall) this
step, as a safety-gymnasium cost.

**Infos**, per agent: ``link`` (packet received this step: channel truth, for metrics;
with delay: it arrives within the scenario's ``max_delay``), ``delay`` (seconds after its
stamp at which this step's packet arrives, ``inf`` if lost; 0 without a delaying channel),
``mode`` (``closed_loop`` / ``open_loop`` / ``stopped`` at the end of the step),
``safe_time`` (seconds sent this step), ``collisions``, ``wall_collisions``,
``collisions_open_loop`` (contacts while this robot ran open-loop: Theorem 3 promises 0),
``cost``, ``clipped`` (action was clipped), ``waypoints`` (reached this episode),
``stops`` (moving -> stopped transitions of the firmware: stop-and-go events),
``outage_time``, ``open_loop_time``, ``moving_outage_time`` (seconds).

**Arguments** of :func:`parallel_env` / :func:`env` / :func:`raw_env`:

=====================  ===================  ==============================================
argument               default              meaning
=====================  ===================  ==============================================
``scenario``           ``"corridor"``       a name (``corridor``, ``testbed``, ``arena``) or
                                            a :class:`~safetime_env.scenarios.Scenario`
``n_robots``           scenario default     team size
``channel``            GE 20 %, bursts 5    packet-loss model or spec for
                                            :func:`safetime_env.comms.make_channel`
                                            (``None`` = perfect link)
``max_cycles``         scenario default     steps per episode
``render_mode``        ``None``             ``"human"`` or ``"rgb_array"``
``render_routes``      ``"auto"``           what the picture shows of the routes:
                                            ``"next"`` (each robot's next waypoint),
                                            ``"all"`` (full routes too) or ``"auto"``
                                            (full routes unless the scene is crowded;
                                            :class:`safetime_env.render.Renderer`)
``render_fps``         ``None``             frame rate the frames will be played at (an
                                            integer); the picture's header then states
                                            the playback speed ``render_fps * dt`` ("2x
                                            real time"), and human mode plays at it
                                            (default: ``metadata["render_fps"]`` = 5)
``n_neighbours``       3                    K
``n_waypoints_obs``    2                    W
``n_rays``             8                    R
``ray_range``          1.0                  m
``neighbour_range``    2 L v_max            rho, m
``waypoint_radius``    0.15                 m
``waypoint_bonus``     1.0
``collision_penalty``  10.0
``team``               ``None``             a mixed team: ``{"radius": [...], "v_max": [...],
                                            "w_max": [...]}``, one value per robot, any key
                                            optional (:mod:`safetime_env.team`); the env
                                            keeps the team's bounding scenario
``**overrides``                             scenario fields (``v_max``, ``dt``, ...); an
                                            unknown name is a ``ValueError``
=====================  ===================  ==============================================

``reset(seed=..., options={"poses": (N, 3)})`` places the robots at given poses. Every
argument is checked before anything changes: a bad value is a ``ValueError`` naming it
(``True`` and ``"1"`` are not numbers, ``max_cycles`` is an integer, rewards are finite),
and a refused ``reset`` leaves the env as it was, RNG streams included. ``host_view()``,
``state()``, ``render()`` and ``step()`` before the first ``reset()`` are a
``RuntimeError``.

Pictures: :meth:`PatrolEnv.render_frame` fills a :class:`safetime_env.render.Frame` from
the current state (it only reads it: rendering never changes a trajectory). The header
states the fallback's meaning from :attr:`PatrolEnv.render_fallback`, a
:class:`safetime_env.render.Fallback`: ``Fallback("stop")`` for the bare env (it sends
safe time 0); :class:`~safetime_env.wrappers.SafeTimeShield` sets its own.

Size (about 750 lines): the PettingZoo API (parallel, AEC, spaces, state, render,
pickling), the argument checks and the host hooks; a sixth is this docstring. What the env
computes lives elsewhere (sensing, metrics, firmware, world, comms, render).

Version history: v0 (initial); v1: strict argument checks, :func:`to_aec`; v2: pictures
(``render_fallback``, ``render_routes``, ``render_fps``); v3: sensing and counters in their
own modules (:mod:`safetime_env.sensing`, :mod:`safetime_env.metrics`; same numbers),
``layout``; v4: :func:`vector_env`, mixed teams (``team``; without one, every trajectory
is bit for bit v3's).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import gymnasium
import numpy as np
from gymnasium.utils import seeding
from pettingzoo import AECEnv, ParallelEnv
from pettingzoo.utils import OrderEnforcingWrapper
from pettingzoo.utils.conversions import parallel_to_aec_wrapper

from . import comms, firmware
from ._checks import REAL_KINDS, as_int, as_real, as_real_array
from .comms import DEFAULT_CHANNEL  # re-exported: patrol_v0.DEFAULT_CHANNEL is the env's default
from .frame import ROUTE_MODES, Fallback
from .host import HostView
from .metrics import EpisodeCounters
from .planning import remaining_plan
from .plans import as_plans, poses_along_each
from .scenarios import Scenario, make_scenario
from .sensing import ObservationLayout, Sensing, estimate_velocity, track
from .team import Team
from .unicycle import chord
from .world import World

if TYPE_CHECKING:  # lazy at run time: pygame, and the vector env imports this module
    from .frame import Frame
    from .render import Renderer
    from .vector import PatrolVectorEnv

__all__ = ["EpisodeStart", "draw_episode", "vector_env", "PatrolEnv", "PatrolAECEnv", "to_aec", "env", "parallel_env",
           "raw_env", "DEFAULT_CHANNEL", "metadata"]


metadata: dict[str, Any] = {
    "render_modes": ["human", "rgb_array"],
    "name": "patrol_v0",
    "is_parallelizable": True,
    "render_fps": 5,
}

_PATH_POINTS = 24  # samples of the remaining open-loop path drawn for each robot
#: Columns of one robot in :meth:`PatrolEnv.state`: position (2), cos, sin (2), v, omega (2),
#: offset to its next waypoint (2).
STATE_WIDTH = 8


@dataclass(frozen=True, eq=False)
class EpisodeStart:
    """What a reset draws (:func:`draw_episode`): the channel's and the tracking noise's
    random streams, the starting ``poses`` (N, 3), ``routes`` (N, W, 2), ``next_waypoint``
    (N,) and the channel's initial state."""

    rng_channel: np.random.Generator
    rng_noise: np.random.Generator
    poses: np.ndarray
    routes: np.ndarray
    next_waypoint: np.ndarray
    channel_state: Any


def draw_episode(scenario: Scenario, channel: comms.ChannelModel, np_random: np.random.Generator,
                 poses: np.ndarray | None = None) -> EpisodeStart:
    """The random draws of a reset from the env's ``np_random`` (one copy of the vector env
    draws the same): three independent streams, so that the loss pattern does not depend
    on noise or team layout and every fallback of an ablation sees the same channel for
    the same seed; the scene from the first (drawn even when ``poses`` are given, so the
    routes and the streams after stay the same)."""
    entropy = np_random.integers(0, 2**63 - 1, size=3)
    rng_scene, rng_channel, rng_noise = (np.random.default_rng(int(e)) for e in entropy)
    drawn, routes, next_wp = scenario.initial_conditions(rng_scene)
    return EpisodeStart(rng_channel, rng_noise, drawn if poses is None else np.array(poses, dtype=float),
                        np.asarray(routes, dtype=float), np.asarray(next_wp, dtype=np.int64).copy(),
                        channel.reset(scenario.n_robots, rng_channel))


class PatrolEnv(ParallelEnv):
    """The parallel environment; see the module docstring for the tables."""

    metadata = metadata

    def __init__(
        self,
        scenario: str | Scenario = "corridor",
        n_robots: int | None = None,
        channel: Any = "default",
        max_cycles: int | None = None,
        render_mode: str | None = None,
        render_routes: str = "auto",
        render_fps: int | None = None,
        n_neighbours: int = 3,
        n_waypoints_obs: int = 2,
        n_rays: int = 8,
        ray_range: float = 1.0,
        neighbour_range: float | None = None,
        waypoint_radius: float = 0.15,
        waypoint_bonus: float = 1.0,
        collision_penalty: float = 10.0,
        team: Mapping[str, Any] | None = None,
        **overrides: Any,
    ):
        if isinstance(scenario, Scenario):
            if n_robots is not None:
                overrides["n_robots"] = n_robots
            self.scenario = scenario.replace(**overrides) if overrides else scenario
        elif isinstance(scenario, str):
            if n_robots is not None:
                overrides["n_robots"] = n_robots
            self.scenario = make_scenario(scenario, **overrides)
        else:
            raise ValueError(f"scenario must be a name or a Scenario, got {type(scenario).__name__}")
        # A mixed team: per-robot values, and the team's bounding scenario for every derived
        # distance (spacing, neighbour range, margins); a uniform team is a plain scenario.
        self.team = Team.of(self.scenario, team)
        self.scenario = self.team.bounding(self.scenario)
        self.mixed_team = not self.team.uniform
        sc = self.scenario
        if render_mode is not None and render_mode not in metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        # Every argument is checked before the channel or the world is built.
        self.n_neighbours = as_int("n_neighbours", n_neighbours, 0)
        self.n_waypoints_obs = as_int("n_waypoints_obs", n_waypoints_obs, 0)
        self.n_rays = as_int("n_rays", n_rays, 0)
        self.ray_range = as_real("ray_range", ray_range, low=0.0, low_open=True)
        self.waypoint_radius = as_real("waypoint_radius", waypoint_radius, low=0.0, low_open=True)
        self.max_cycles = int(sc.max_cycles) if max_cycles is None else as_int("max_cycles", max_cycles, 1)
        self.neighbour_range = (2.0 * sc.horizon * sc.v_max if neighbour_range is None
                                else as_real("neighbour_range", neighbour_range, low=0.0, low_open=True))
        if not np.isfinite(self.neighbour_range) or self.neighbour_range <= 0:  # from the scenario
            raise ValueError(f"neighbour_range 2 L v_max must be positive and finite, got {self.neighbour_range!r}")
        # Finite, else every reward of the episode is NaN or inf (any sign is a valid design).
        self.waypoint_bonus = as_real("waypoint_bonus", waypoint_bonus)
        self.collision_penalty = as_real("collision_penalty", collision_penalty)
        if render_routes not in ROUTE_MODES:
            raise ValueError(f"render_routes must be one of {ROUTE_MODES}, got {render_routes!r}")
        if render_fps is not None and (isinstance(render_fps, bool) or not isinstance(render_fps, (int, np.integer))
                                       or render_fps <= 0):
            raise ValueError(f"render_fps must be a positive integer or None, got {render_fps!r}")

        self.channel = comms.make_channel(channel)  # "default": comms.DEFAULT_CHANNEL
        if self.channel.has_delay and sc.max_delay == 0:
            raise ValueError(f"channel {self.channel.to_dict()} delays packets, but the scenario's max_delay is 0, "
                             "so the firmware would drop every delayed packet: pass max_delay=D (seconds, the "
                             "delay bound host and robots assume, e.g. the channel's mean + jitter)")
        # delay or inertia (E11, E12): the firmware's delay path with strict deadlines (the host
        # certifies every motion, safetime_env.delay); otherwise the v1 firmware, bit for bit
        self._delayed = sc.max_delay > 0 or self.channel.has_delay or sc.accel is not None
        h = sc.dt / sc.substeps
        #: a packet's safe time when none is set (the bare env: stop when the next packet is
        #: late): 0, or under delay or inertia the closed-loop window dt + D'
        self._default_safe_time = sc.dt + firmware.effective_delay(sc.max_delay, h) if self._delayed else 0.0
        self.render_mode = render_mode

        n = sc.n_robots
        self.possible_agents = [f"robot_{i}" for i in range(n)]
        self.agents: list[str] = []
        self._agent_set: frozenset[str] = frozenset()
        self._index = {agent: i for i, agent in enumerate(self.possible_agents)}
        self._radii = self.team.radius.copy() if self.mixed_team else np.full(n, sc.radius, dtype=float)
        self._walls = np.asarray(sc.walls, dtype=float).reshape(-1, 2, 2)
        self._bounds = np.asarray(sc.bounds, dtype=float)
        self._centre = 0.5 * (self._bounds[:2] + self._bounds[2:])
        self._half_extent = 0.5 * (self._bounds[2:] - self._bounds[:2])
        self._diag = float(np.hypot(*(self._bounds[2:] - self._bounds[:2])))
        # (2,) for a uniform team, (N, 2) per robot for a mixed one (broadcast alike)
        self._limits = self.team.limits if self.mixed_team else np.array([sc.v_max, sc.w_max])
        self._arange = np.arange(n)
        self._wp_offsets = np.arange(max(self.n_waypoints_obs, 1))  # the target at least
        self._speed_limit = self.team.v_max if self.mixed_team else sc.v_max
        self.layout = ObservationLayout(self.n_waypoints_obs, self.n_neighbours, self.n_rays)
        self._sensing = Sensing(sc, self.layout, self.neighbour_range, self.ray_range,
                                limits=self._limits if self.mixed_team else None)
        self._world = World(self._walls, self._radii, wall_radius=sc.wall_radius)
        self._renderer: Renderer | None = None
        self.render_routes = render_routes
        self.render_fps = None if render_fps is None else int(render_fps)
        if render_fps is not None:  # what wrappers that record videos read
            self.metadata = {**metadata, "render_fps": self.render_fps}
        self.render_title = ""  # appended to the frame title, e.g. the shield's name
        self.render_fallback = Fallback("stop")  # the bare env sends safe time 0
        self.np_random, self.np_random_seed = seeding.np_random(None)

        self._observation_space = gymnasium.spaces.Box(-1.0, 1.0, (self.layout.size,), np.float32)
        self._action_space = gymnasium.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.state_space = gymnasium.spaces.Box(-1.0, 1.0, (STATE_WIDTH * n,), np.float32)
        self._pending_safe_times: np.ndarray | None = None
        self._pending_ellipses: np.ndarray | None = None
        self._pending_limit_walls: np.ndarray | None = None
        self._pending_plans: np.ndarray | None = None
        self._has_episode = False  # set by the first reset(); host_view() etc. need one

    @property
    def render_fallback(self) -> Fallback:
        """What the picture says a robot does on packet loss (the shield sets it)."""
        return self._render_fallback

    @render_fallback.setter
    def render_fallback(self, value: Fallback) -> None:
        if not isinstance(value, Fallback):
            raise ValueError(f"render_fallback must be a safetime_env.render.Fallback, got {type(value).__name__}")
        self._render_fallback = value

    # ------------------------------------------------------------------ spaces
    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        self._check_agent(agent)
        return self._observation_space

    def action_space(self, agent: str) -> gymnasium.spaces.Box:
        self._check_agent(agent)
        return self._action_space

    def _check_agent(self, agent: str) -> None:
        if agent not in self._index:
            raise ValueError(f"unknown agent {agent!r}; agents are robot_0 ... robot_{len(self._index) - 1}")

    # ------------------------------------------------------------------ reset
    def reset(self, seed: int | None = None, options: dict | None = None,
              ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        # Every check comes before the first change: a refused reset leaves the env, its
        # RNG streams included, exactly as it was (the next step continues the old episode).
        if seed is not None and (isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer))
                                 or seed < 0):
            raise ValueError(f"seed must be None or an integer >= 0, got {seed!r}")
        if options is not None and not isinstance(options, dict):
            raise ValueError(f"options must be a dict or None, got {type(options).__name__}")
        options = dict(options or {})
        poses_option = options.pop("poses", None)
        sc = self.scenario
        n = sc.n_robots
        if poses_option is not None:
            given = as_real_array("options['poses']", poses_option)
            if given.shape != (n, 3) or not np.all(np.isfinite(given)):
                raise ValueError(f"options['poses'] must be a finite ({n}, 3) array, got shape {given.shape}")
        if options:
            # A warning, not an error: PettingZoo's own parallel_api_test resets with an
            # arbitrary options dict and requires the env to accept it.
            gymnasium.logger.warn(f"patrol_v0 ignores unknown reset options {sorted(options)}; known: ['poses']")
        if seed is not None or self.np_random is None:
            self.np_random, self.np_random_seed = seeding.np_random(int(seed) if seed is not None else None)
        start = draw_episode(sc, self.channel, self.np_random, given if poses_option is not None else None)
        self._rng_channel, self._rng_noise = start.rng_channel, start.rng_noise
        self._routes = start.routes
        self._next_wp = start.next_waypoint
        self._update_waypoints_ahead()
        self._world.reset(start.poses)
        self._channel_state = start.channel_state
        self._fw = firmware.initial_state(n)
        self._cycle = 0
        self._time = 0.0
        self.agents = list(self.possible_agents)
        self._agent_set = frozenset(self.agents)  # the key set of a complete action dict

        self._sent_commands = np.zeros((n, 2))
        self._sent_safe_times = np.zeros(n)
        self._link = np.ones(n, dtype=bool)
        self._delay: np.ndarray | None = None
        self._modes = np.full(n, firmware.STOPPED, dtype=np.int8)
        # Overlay attached to the last received packet of each robot (pictures only)
        self._ellipses_packet = np.full((n, 5), np.nan)
        self._limit_walls_packet = np.full(n, -1, dtype=np.int64)
        self._overlay_set = False  # some packet ever carried an overlay
        self._pending_safe_times = None
        self._pending_ellipses = None
        self._pending_limit_walls = None
        self._pending_plans = None
        self._tracked = track(self._world.poses, sc.tracking_noise, sc.heading_noise, self._rng_noise)
        self._tracked_vel = np.zeros((n, 2))
        self._prev_dist = self._distance_to_target()
        self._metrics = EpisodeCounters(n)

        self._has_episode = True
        observations = self._observations()
        infos = self._infos(np.zeros(n), np.zeros(n, dtype=bool))
        return observations, infos

    def _require_episode(self, method: str) -> None:
        if not self._has_episode:
            raise RuntimeError(f"{method}() called before reset(); call reset(seed=...) first")

    # ------------------------------------------------------------------ host side
    def set_safe_times(self, safe_times: Any, ellipses: Any = None, limit_walls: Any = None, *,
                       plans: Any = None, check: bool = True) -> None:
        """Write the safe times into the packets of the NEXT step only (the shield's hook).

        ``safe_times`` (N,) seconds, ``>= 0``, ``inf`` allowed ("hold"). For pictures
        only, what limits each packet's safe time: ``ellipses`` an optional (N, 5)
        ``[cx, cy, a, b, angle]`` of the limiting neighbour's set (NaN row: none),
        ``limit_walls`` an optional (N,) index of the limiting wall segment (-1: none).
        The overlay travels with its packet: a robot that runs a packet open-loop shows
        that packet's overlay. Without a call the host sends 0 (stop on loss).
        ``plans``: ``None`` (each packet carries its command) or (N, K, 3) arcs ``[v,
        omega, duration]`` (:mod:`safetime_env.plans`) whose first arcs must be the
        commands of the next step's actions (checked in :meth:`step`) and whose arcs keep
        each robot's limits; the firmware runs them from the packet's stamp, then stands
        still.
        ``check=False`` skips the checks, for a caller whose arrays are valid by
        construction and fresh every step (the shield: the kernel's output); it calls this
        every step, where the checks would cost ~10 us.
        """
        if not check:
            self._pending_safe_times = np.array(safe_times, dtype=float)  # the caller keeps its own
            self._pending_ellipses = ellipses
            self._pending_limit_walls = limit_walls
            self._pending_plans = plans
            return
        # Every argument is checked before any is kept: a refused call changes nothing.
        n = self.scenario.n_robots
        if plans is not None:
            plans = as_plans(plans, n, name="plans")  # (a copy)
            # every robot's safe time assumes its neighbours keep their limits
            limits = np.broadcast_to(self._limits, (n, 2))[:, None, :]
            if not np.all(np.abs(plans[:, :, :2]) <= limits):
                raise ValueError("plans must keep each robot's limits (|v| <= v_max, |omega| <= w_max): the "
                                 "other robots' safe times assume them")
        s = np.asarray(safe_times, dtype=float)
        if s.shape != (n,):
            raise ValueError(f"safe_times must have shape ({n},), got {s.shape}")
        if not (s >= 0).all():  # NaN fails the comparison too
            raise ValueError("safe_times must be >= 0 and not NaN (inf allowed)")
        e = None
        if ellipses is not None:
            e = np.array(ellipses, dtype=float)
            if e.shape != (n, 5):
                raise ValueError(f"ellipses must have shape ({n}, 5), got {e.shape}")
        w = None
        if limit_walls is not None:
            w = np.array(limit_walls)
            m = len(self._walls)
            if w.shape != (n,) or w.dtype.kind not in "iu":
                raise ValueError(f"limit_walls must be ({n},) integers, got shape {w.shape} dtype {w.dtype}")
            # (min / max: the shield calls this every step, and they are the cheap check)
            if n and (w.min() < -1 or w.max() >= m):
                raise ValueError(f"limit_walls must be -1 (none) or a wall index in [0, {m}), got {w.tolist()}")
        self._pending_safe_times = s.copy()
        self._pending_ellipses = e
        self._pending_limit_walls = w
        self._pending_plans = plans

    def host_view(self) -> HostView:
        """What the host knows before sending the next packets (E7); see :class:`HostView`."""
        self._require_episode("host_view")
        sc = self.scenario
        return HostView(
            agents=tuple(self.possible_agents),
            time=self._time,
            dt=sc.dt,
            poses=self._tracked.copy(),
            velocities=self._tracked_vel.copy(),
            last_commands=self._sent_commands.copy(),
            last_safe_times=self._sent_safe_times.copy(),
            radii=self._radii.copy(),
            walls=self._walls.copy(),
            bounds=self._bounds.copy(),
            v_max=self.team.v_max.copy() if self.mixed_team else sc.v_max,
            w_max=self.team.w_max.copy() if self.mixed_team else sc.w_max,
            horizon=sc.horizon,
            routes=self._routes.copy(),
            next_waypoint=self._next_wp.copy(),
            tracking_noise=sc.tracking_noise,
            heading_noise=sc.heading_noise,
            wall_radius=sc.wall_radius,
            substeps=sc.substeps,
            waypoint_radius=self.waypoint_radius,
            max_delay=sc.max_delay,
            a_max=sc.a_max,
            alpha_max=sc.alpha_max,
        )

    def check_action(self, agent: str, action: Any) -> np.ndarray:
        """One agent's action -> float64 ``(2,)``, unclipped; a ValueError naming the agent
        for anything but two real numbers: other shapes (also ``(2, 1)``, ``(1, 2)``),
        bool, complex, strings, objects. (Range and finiteness are checked by
        :meth:`actions_to_commands`, which clips and names every non-finite action.)"""
        self._check_agent(agent)
        # NumPy would turn [True, 0.5] into floats: look at the elements of a plain sequence
        if isinstance(action, (list, tuple)) and any(isinstance(x, (bool, np.bool_)) for x in action):
            raise ValueError(f"action of {agent} must be two real numbers, got {action!r}")
        try:
            a = np.asarray(action)
        except (TypeError, ValueError):
            raise ValueError(f"action of {agent} must be two real numbers, got {action!r}") from None
        if a.dtype.kind not in REAL_KINDS:
            raise ValueError(f"action of {agent} must be two real numbers, got dtype {a.dtype}")
        if a.shape != (2,):
            raise ValueError(f"action of {agent} must have shape (2,), got {a.shape}")
        return a.astype(np.float64)

    def actions_to_commands(self, actions: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
        """Validate a full action dict -> ``(commands (N, 2) in m/s and rad/s, clipped (N,) bool)``."""
        if not isinstance(actions, dict):
            raise ValueError(f"actions must be a dict {{agent: action}}, got {type(actions).__name__}")
        if len(actions) != len(self.agents) or actions.keys() != self._agent_set:
            for agent in actions:
                if agent not in self._index:
                    raise ValueError(f"unknown agent {agent!r} in actions")
            missing = [agent for agent in self.agents if agent not in actions]
            if missing:
                raise ValueError(f"missing actions for agents {missing}")
        n = self.scenario.n_robots
        raw = None
        if self.agents == self.possible_agents:  # the whole team, in index order
            values = [actions[agent] for agent in self.agents]
            # One conversion for the team when every action is a real (2,) array (what
            # policies return); anything else goes through check_action, which names the culprit.
            if all(type(a) is np.ndarray and a.shape == (2,) and a.dtype.kind in REAL_KINDS for a in values):
                raw = np.array(values, dtype=np.float64)
        if raw is None:
            raw = np.zeros((n, 2))
            for agent in self.agents:
                raw[self._index[agent]] = self.check_action(agent, actions[agent])
        if (np.abs(raw) <= 1.0).all():  # all in range (so finite): nothing to clip
            return raw * self._limits, np.zeros(n, dtype=bool)
        if not np.isfinite(raw).all():
            bad = [self.possible_agents[i] for i in np.flatnonzero(~np.all(np.isfinite(raw), axis=1))]
            raise ValueError(f"actions of {bad} contain NaN or inf")
        clipped = (np.abs(raw) > 1.0).any(axis=1)
        return np.minimum(np.maximum(raw, -1.0), 1.0) * self._limits, np.asarray(clipped)

    # ------------------------------------------------------------------ step
    def step(self, actions: dict[str, Any]) -> tuple[dict[str, np.ndarray], dict[str, float], dict[str, bool],
                                                  dict[str, bool], dict[str, dict[str, Any]]]:
        if not self.agents:
            when = "after the episode ended (truncation)" if self._has_episode else "before reset()"
            raise RuntimeError(f"step() called {when}; call reset() first")
        sc = self.scenario
        n = sc.n_robots
        commands, clipped = self.actions_to_commands(actions)
        safe = (self._pending_safe_times if self._pending_safe_times is not None
                else np.full(n, self._default_safe_time))
        packets = np.concatenate((commands, safe[:, None]), axis=1)
        plans = self._pending_plans
        if plans is not None and not np.array_equal(plans[:, 0, :2], commands):
            raise ValueError("the plans set by set_safe_times(plans=...) must start with the commands of "
                             "this step's actions (plans[:, 0, :2] == the actions as [v, omega])")

        # channel -> firmware -> physics
        delay = None
        if self._delayed and self.channel.has_delay:
            self._channel_state, delivered, delay = self.channel.sample_delays(
                self._channel_state, self._cycle, self._time, sc.dt, self._rng_channel)
            delay = np.asarray(delay, dtype=float)
        else:
            self._channel_state, delivered = self.channel.sample(self._channel_state, self._cycle, self._time,
                                                                 sc.dt, self._rng_channel)
        delivered = np.asarray(delivered, dtype=bool)
        if delivered.shape != (n,):  # a custom channel model could get this wrong
            raise ValueError(f"the channel's delivered must have shape ({n},), got {delivered.shape}")
        if self._delayed and delay is None:  # inertia, or a bound without a delaying channel
            delay = np.where(delivered, 0.0, np.inf)
        if delay is not None:
            if delay.shape != (n,) or np.isnan(delay).any() or (delay < 0).any():
                raise ValueError(f"the channel's delay must be (N,) seconds >= 0 (inf: lost), got {delay!r}")
            # a packet later than max_delay is lost (the firmware drops it): metrics count it so
            delay = np.where(delivered, delay, np.inf)
            delivered = delay <= sc.max_delay + firmware.TIME_RTOL * (abs(self._time) + sc.substep_dt)
        # The packets, delivery and times are valid by construction: skip step()'s checks.
        self._fw, sub_commands, sub_modes = firmware.step(self._fw, packets, delivered, self._time, sc.dt,
                                                          sc.substeps, plans=plans, delay=delay,
                                                          max_delay=sc.max_delay, accel=sc.accel,
                                                          closed_loop=not self._delayed, check=False)
        self._delay = delay
        contacts = self._world.run(sub_commands, sc.dt / sc.substeps, check=False)

        # bookkeeping of what the host sent (its memory, E7)
        self._sent_commands = commands
        self._sent_safe_times = safe
        # A delivered packet replaces its robot's overlay (none if it carried none); a lost
        # one leaves the overlay of the packet the robot keeps running.
        # (Without any overlay ever sent, e.g. the bare env, the rows stay empty: no work.)
        if self._pending_ellipses is not None or self._pending_limit_walls is not None or self._overlay_set:
            self._overlay_set = True
            self._ellipses_packet[delivered] = (np.nan if self._pending_ellipses is None
                                                else self._pending_ellipses[delivered])
            self._limit_walls_packet[delivered] = (-1 if self._pending_limit_walls is None
                                                   else self._pending_limit_walls[delivered])
        self._pending_safe_times = None
        self._pending_ellipses = None
        self._pending_limit_walls = None
        self._pending_plans = None
        self._link = delivered
        self._modes = sub_modes[-1].astype(np.int8)
        self._cycle += 1
        self._time = self._cycle * sc.dt

        new_contacts = self._metrics.count_contacts(contacts.robot_robot, contacts.robot_wall, sub_modes)
        self._metrics.update_motion(delivered, sub_commands, sub_modes, sc.dt)

        previous = self._tracked
        self._tracked = track(self._world.poses, sc.tracking_noise, sc.heading_noise, self._rng_noise)
        self._tracked_vel = estimate_velocity(previous, self._tracked, sc.dt)

        dist = self._distance_to_target()
        progress = (self._prev_dist - dist) / (self._speed_limit * sc.dt)
        reached = dist < self.waypoint_radius
        if reached.any():
            width = self._routes.shape[1]
            self._next_wp[reached] = (self._next_wp[reached] + 1) % width
            self._update_waypoints_ahead()
            self._metrics.counts["waypoints"][reached] += 1
            dist = self._distance_to_target()
        self._prev_dist = dist
        self._metrics.counts["clipped_total"] += clipped
        reward = progress + self.waypoint_bonus * reached - self.collision_penalty * new_contacts

        truncated = self._cycle >= self.max_cycles
        agents = self.agents
        observations = self._observations()
        infos = self._infos(new_contacts, clipped)
        if agents == self.possible_agents:
            rewards = dict(zip(agents, reward.tolist()))
        else:
            rewards = {a: float(reward[self._index[a]]) for a in agents}
        terminations = dict.fromkeys(agents, False)
        truncations = dict.fromkeys(agents, bool(truncated))
        if truncated:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    # ------------------------------------------------------------------ sensing
    def _update_waypoints_ahead(self) -> None:
        """Cache the next ``max(W, 1)`` waypoints of each robot (N, W, 2), the target first;
        they change only when a robot reaches its target."""
        width = self._routes.shape[1]
        idx = (self._next_wp[:, None] + self._wp_offsets) % width
        self._wp_ahead = self._routes[self._arange[:, None], idx]

    def _distance_to_target(self) -> np.ndarray:
        d = self._wp_ahead[:, 0] - self._tracked[:, :2]
        return np.hypot(d[:, 0], d[:, 1])

    def _observations(self) -> dict:
        obs = self._observation_array()
        if self.agents == self.possible_agents:
            return dict(zip(self.agents, obs))
        return {agent: obs[self._index[agent]] for agent in self.agents}

    def _observation_array(self) -> np.ndarray:
        return self._sensing.observe(self._tracked, self._tracked_vel, self._sent_commands,
                                     self._sent_safe_times, self._wp_ahead)

    def _infos(self, new_contacts: np.ndarray, clipped: np.ndarray) -> dict[str, dict[str, Any]]:
        names = firmware.MODE_NAMES
        c, t = self._metrics.counts, self._metrics.times
        agents = self.agents
        idx = None if agents == self.possible_agents else [self._index[a] for a in agents]

        def col(values: np.ndarray) -> list[Any]:  # Python scalars for the listed agents (tolist: bool, int, float)
            return (values if idx is None else values[idx]).tolist()

        link, safe, cost, clip = col(self._link), col(self._sent_safe_times), col(new_contacts), col(clipped)
        # channel truth: this period's packet's delay (inf: lost, also when later than max_delay)
        delay = col(np.where(self._link, 0.0, np.inf) if self._delay is None else self._delay)
        mode = [names[m] for m in col(self._modes)]
        coll, wall, coll_ol = col(c["collisions"]), col(c["wall_collisions"]), col(c["collisions_open_loop"])
        wps, stops = col(c["waypoints"]), col(c["stops"])
        outage, open_loop, moving = col(t["outage_time"]), col(t["open_loop_time"]), col(t["moving_outage_time"])
        return {
            agent: {
                "link": link[i],
                "delay": delay[i],
                "mode": mode[i],
                "safe_time": safe[i],
                "collisions": coll[i],
                "wall_collisions": wall[i],
                "collisions_open_loop": coll_ol[i],
                "cost": cost[i],
                "clipped": clip[i],
                "waypoints": wps[i],
                "stops": stops[i],
                "outage_time": outage[i],
                "open_loop_time": open_loop[i],
                "moving_outage_time": moving[i],
            }
            for i, agent in enumerate(agents)
        }

    # ------------------------------------------------------------------ state, render, close
    def state(self) -> np.ndarray:
        self._require_episode("state")
        sc = self.scenario
        n = sc.n_robots
        pose = self._world.poses
        target = self._routes[np.arange(n), self._next_wp]
        st = np.empty((n, STATE_WIDTH))
        st[:, 0:2] = (pose[:, :2] - self._centre) / self._half_extent
        st[:, 2] = np.cos(pose[:, 2])
        st[:, 3] = np.sin(pose[:, 2])
        st[:, 4:6] = self._world.velocities / self._limits
        st[:, 6:8] = (target - pose[:, :2]) / self._diag
        return np.clip(st.reshape(-1), -1.0, 1.0).astype(np.float32)

    def render_frame(self) -> Frame:
        """The :class:`safetime_env.render.Frame` of the current step (no pygame needed)."""
        self._require_episode("render_frame")
        from .render import Frame

        sc = self.scenario
        pose = self._world.poses
        remaining = firmware.open_loop_remaining(self._fw, self._time)
        moving = (~self._link) & (self._modes == firmware.OPEN_LOOP)
        # "hold" never stops: draw the next L seconds of its path, with no end ring.
        stops = np.isfinite(remaining)
        remaining = np.where(stops, remaining, sc.horizon)
        frac = np.linspace(0.0, 1.0, _PATH_POINTS)
        mu = remaining[:, None] * frac[None, :]  # (N, K)
        paths = np.full((sc.n_robots, _PATH_POINTS, 2), np.nan)
        idx = np.flatnonzero(moving)
        if idx.size and self._fw.plan is not None:
            # The rest of the plan it runs, from the current pose, to where its safe time ends.
            rest = remaining_plan(self._fw.plan[idx], self._time - self._fw.stamp[idx])
            paths[idx] = poses_along_each(pose[idx], rest, mu[idx])[..., :2]
        elif idx.size:
            cmd = self._fw.command[idx]
            # The remaining open-loop path from the current pose under the command it runs.
            dx, dy, _ = chord(pose[idx, 2:3], cmd[:, 0:1], cmd[:, 1:2], mu[idx])
            paths[idx, :, 0] = pose[idx, 0:1] + dx
            paths[idx, :, 1] = pose[idx, 1:2] + dy
        # The overlay travels with the packet: the set that limited the packet this robot
        # runs (set_safe_times), shown as long as it runs it open-loop.
        ellipses = np.where(moving[:, None], self._ellipses_packet, np.nan)
        limit_walls = np.where(moving, self._limit_walls_packet, -1)
        return Frame(
            bounds=tuple(float(b) for b in self._bounds),
            walls=self._walls,
            waypoints=np.zeros((0, 2)),  # the routes carry them
            poses=pose,
            radii=self._radii,
            link=self._link,
            modes=self._modes,
            # A robot without a link acts on the safe time of its last received packet.
            safe_times=np.where(self._link, self._sent_safe_times, self._fw.safe_time),
            paths=paths,
            path_ends=stops,
            ellipses=ellipses,
            limit_walls=limit_walls,
            time=self._time,
            title=f"patrol_v0 {sc.name}" + (f"  {self.render_title}" if self.render_title else ""),
            routes=self._routes,
            next_waypoint=self._next_wp,
            horizon=sc.horizon,
            fallback=self.render_fallback,
        )

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        if self._renderer is None:
            from .render import Renderer

            fps = int(self.metadata["render_fps"])
            # A window plays at fps; rgb_array frames only have a speed once we know their fps.
            speed = fps * self.scenario.dt if (self.render_fps is not None or self.render_mode == "human") else None
            self._renderer = Renderer(self.render_mode, fps=fps, routes=self.render_routes, playback_speed=speed)
        return self._renderer.render(self.render_frame())

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_renderer"] = None  # pygame surfaces do not pickle; a copy reopens its own
        return state


def parallel_env(**kwargs: Any) -> PatrolEnv:
    """The parallel environment (recommended)."""
    return PatrolEnv(**kwargs)


class PatrolAECEnv(parallel_to_aec_wrapper):
    """PettingZoo's AEC view of :class:`PatrolEnv` that checks each action when it is given.

    PettingZoo's converter buffers the actions of a cycle and steps the parallel env with the
    last one, so a bad action would only fail then, and stay in the buffer to fail again at
    every later step. Here :meth:`PatrolEnv.check_action` refuses it at once, naming the
    agent, and nothing is buffered: the same agent may act again with a valid action.
    """

    def step(self, action: Any) -> None:
        agent = self.agent_selection
        if not (self.terminations[agent] or self.truncations[agent]):  # dead steps take None
            self.env.unwrapped.check_action(agent, action)
        super().step(action)


def to_aec(parallel: ParallelEnv) -> OrderEnforcingWrapper:
    """The order-enforced AEC view (:class:`PatrolAECEnv`) of a ``patrol_v0`` parallel env,
    bare or wrapped: ``to_aec(SafeTimeShield(parallel_env()))`` is the shielded AEC env."""
    if isinstance(parallel, AECEnv):
        raise ValueError("to_aec needs a parallel env (patrol_v0.parallel_env(), possibly wrapped), "
                         f"got the AEC env {parallel}")
    if not isinstance(getattr(parallel, "unwrapped", None), PatrolEnv):
        raise ValueError(f"to_aec needs a patrol_v0 parallel env, got {type(parallel).__name__}")
    return OrderEnforcingWrapper(PatrolAECEnv(parallel))


def raw_env(**kwargs: Any) -> OrderEnforcingWrapper:
    """The AEC version: :func:`to_aec` of :class:`PatrolEnv` (order-enforced, as before)."""
    return to_aec(PatrolEnv(**kwargs))


def vector_env(num_envs: int, **kwargs: Any) -> PatrolVectorEnv:
    """``num_envs`` copies of this env stepped together, optionally shielded
    (:class:`safetime_env.vector.PatrolVectorEnv`; the copies' batched step composes the env
    with the host-side shield, so it lives a layer above this module)."""
    from .vector import PatrolVectorEnv

    return PatrolVectorEnv(num_envs, **kwargs)


def env(**kwargs: Any) -> OrderEnforcingWrapper:
    """The AEC version with PettingZoo's order-enforcing wrapper, as PettingZoo's ``env()``."""
    return raw_env(**kwargs)
