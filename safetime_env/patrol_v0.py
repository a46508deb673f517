"""patrol_v0: unicycle robots patrolling a testbed while their command packets are lost.

A central host sees every robot (motion capture) and, once per host period ``dt``, sends
each robot a packet ``(v, omega, safe_time)``. A lossy channel drops packets. A robot that
missed its packet keeps executing the last command it did receive until ``safe_time``
seconds after that packet's stamp, then stops (thesis section 4.3). Without a shield the
host writes ``safe_time = 0`` (stop on loss, the strategy the thesis argues against); wrap
the env in :class:`safetime_env.wrappers.SafeTimeShield` for the thesis's safe times.

This module only wires the pieces; the data path runs one way::

    actions -> packets -> channel (comms) -> firmware -> pymunk sub-steps (world)
            -> contacts and poses -> observations, rewards, infos

====================  ==================================================================
Import                ``from safetime_env import patrol_v0``
Actions               ``Box(-1, 1, (2,), float32)``: ``(v / v_max, omega / w_max)``
Parallel API          yes (``parallel_env``); AEC through ``env()`` / ``raw_env()``
Agents                ``robot_0 ... robot_{N-1}``, fixed for the episode
Observations          ``Box(-1, 1, (9 + 2 W + 7 K + R,), float32)`` (table below)
State                 ``Box(-1, 1, (8 N,), float32)`` (:meth:`PatrolEnv.state`)
Episode end           truncation at ``max_cycles`` steps; no termination
====================  ==================================================================

Actions outside [-1, 1] are clipped (counted in ``info["clipped"]``); NaN or inf, a wrong
shape, an unknown or a missing agent raise ``ValueError`` naming the agent.

**Observations** (all scaled to [-1, 1]; only what the host knows: tracking and what it
sent, never whether a packet arrived, E7). ``D`` is the workspace diagonal, ``rho`` the
neighbour range, ``W = n_waypoints_obs``, ``K = n_neighbours``, ``R = n_rays``:

=========  ================================================================================
index      meaning
=========  ================================================================================
0, 1       own position, ``2 (x - x_centre) / width``, ``2 (y - y_centre) / height``
2, 3       ``cos(phi)``, ``sin(phi)``
4, 5       tracked velocity ``v / v_max``, ``omega / w_max`` (finite difference of tracking)
6, 7       command sent last period ``v / v_max``, ``omega / w_max``
8          safe time sent last period ``/ L`` (``inf`` -> 1)
9 ..       next ``W`` waypoints in the robot frame, ``(dx, dy) / D`` each
then       ``K`` nearest neighbours within ``rho``, nearest first, 7 each: relative position
           in the robot frame ``/ rho`` (2), relative heading cos, sin (2), tracked
           ``v / v_max``, ``omega / w_max`` (2), mask (1 = present; padding is all zeros)
last R     distance to the nearest wall along ``R`` rays evenly spaced from the heading,
           ``/ ray_range`` (1 = nothing within range)
=========  ================================================================================

**Rewards**, per robot and step: ``progress + waypoint_bonus * reached -
collision_penalty * new_contacts``, where ``progress`` is the decrease of the distance to
the current waypoint in units of ``v_max dt`` (so about 1 per step at full speed on the
right course) and ``reached`` is 1 when the robot enters ``waypoint_radius`` of it.
``info[agent]["cost"]`` is the number of new contacts (robot-robot and robot-wall) this
step, as a safety-gymnasium cost.

**Infos**, per agent: ``link`` (packet received this step: channel truth, for metrics),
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
``n_neighbours``       3                    K
``n_waypoints_obs``    2                    W
``n_rays``             8                    R
``ray_range``          1.0                  m
``neighbour_range``    2 L v_max            rho, m
``waypoint_radius``    0.15                 m
``waypoint_bonus``     1.0
``collision_penalty``  10.0
``**overrides``                             scenario fields (``v_max``, ``dt``, ...); an
                                            unknown name is a ``ValueError``
=====================  ===================  ==============================================

``reset(seed=..., options={"poses": (N, 3)})`` places the robots at given poses.

Version history: v0 (initial).
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv
from pettingzoo.utils import OrderEnforcingWrapper, parallel_to_aec

from . import comms, firmware
from .host import HostView
from .scenarios import Scenario, make_scenario
from .unicycle import chord
from .world import World

__all__ = ["PatrolEnv", "env", "parallel_env", "raw_env", "DEFAULT_CHANNEL", "metadata"]

#: The default dropout: Gilbert-Elliott bursts, 20 % of packets lost, mean burst 5 packets.
DEFAULT_CHANNEL = {"kind": "gilbert_elliott", "mean_loss": 0.2, "mean_burst": 5.0}

metadata = {
    "render_modes": ["human", "rgb_array"],
    "name": "patrol_v0",
    "is_parallelizable": True,
    "render_fps": 5,
}

_PATH_POINTS = 24  # samples of the remaining open-loop path drawn for each robot


def _wrap(angle):
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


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
        n_neighbours: int = 3,
        n_waypoints_obs: int = 2,
        n_rays: int = 8,
        ray_range: float = 1.0,
        neighbour_range: float | None = None,
        waypoint_radius: float = 0.15,
        waypoint_bonus: float = 1.0,
        collision_penalty: float = 10.0,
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
        sc = self.scenario
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        for name, value in (("n_neighbours", n_neighbours), ("n_waypoints_obs", n_waypoints_obs), ("n_rays", n_rays)):
            if int(value) != value or value < 0:
                raise ValueError(f"{name} must be a non-negative integer, got {value!r}")
        for name, value in (("ray_range", ray_range), ("waypoint_radius", waypoint_radius)):
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"{name} must be positive and finite, got {value!r}")
        if max_cycles is not None and (int(max_cycles) != max_cycles or max_cycles < 1):
            raise ValueError(f"max_cycles must be a positive integer, got {max_cycles!r}")

        self.channel = comms.make_channel(DEFAULT_CHANNEL if channel == "default" else channel)
        self.render_mode = render_mode
        self.max_cycles = int(max_cycles if max_cycles is not None else sc.max_cycles)
        self.n_neighbours = int(n_neighbours)
        self.n_waypoints_obs = int(n_waypoints_obs)
        self.n_rays = int(n_rays)
        self.ray_range = float(ray_range)
        self.neighbour_range = float(neighbour_range if neighbour_range is not None else 2.0 * sc.horizon * sc.v_max)
        if not np.isfinite(self.neighbour_range) or self.neighbour_range <= 0:
            raise ValueError(f"neighbour_range must be positive and finite, got {neighbour_range!r}")
        self.waypoint_radius = float(waypoint_radius)
        self.waypoint_bonus = float(waypoint_bonus)
        self.collision_penalty = float(collision_penalty)

        n = sc.n_robots
        self.possible_agents = [f"robot_{i}" for i in range(n)]
        self.agents = []
        self._index = {agent: i for i, agent in enumerate(self.possible_agents)}
        self._radii = np.full(n, sc.radius, dtype=float)
        self._walls = np.asarray(sc.walls, dtype=float).reshape(-1, 2, 2)
        self._bounds = np.asarray(sc.bounds, dtype=float)
        self._centre = 0.5 * (self._bounds[:2] + self._bounds[2:])
        self._half_extent = 0.5 * (self._bounds[2:] - self._bounds[:2])
        self._diag = float(np.hypot(*(self._bounds[2:] - self._bounds[:2])))
        self._limits = np.array([sc.v_max, sc.w_max])
        self._ray_angles = np.arange(self.n_rays) * (2.0 * np.pi / max(self.n_rays, 1))
        self._world = World(self._walls, self._radii, wall_radius=sc.wall_radius)
        self._renderer = None
        self.render_title = ""  # appended to the frame title, e.g. the shield's fallback
        self.np_random, self.np_random_seed = seeding.np_random(None)

        obs_dim = 9 + 2 * self.n_waypoints_obs + 7 * self.n_neighbours + self.n_rays
        self._observation_space = gymnasium.spaces.Box(-1.0, 1.0, (obs_dim,), np.float32)
        self._action_space = gymnasium.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.state_space = gymnasium.spaces.Box(-1.0, 1.0, (8 * n,), np.float32)
        self._pending_safe_times = None
        self._pending_ellipses = None

    # ------------------------------------------------------------------ spaces
    def observation_space(self, agent):
        self._check_agent(agent)
        return self._observation_space

    def action_space(self, agent):
        self._check_agent(agent)
        return self._action_space

    def _check_agent(self, agent):
        if agent not in self._index:
            raise ValueError(f"unknown agent {agent!r}; agents are robot_0 ... robot_{len(self._index) - 1}")

    # ------------------------------------------------------------------ reset
    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None or self.np_random is None:
            self.np_random, self.np_random_seed = seeding.np_random(seed)
        options = dict(options or {})
        poses_option = options.pop("poses", None)
        if options:
            # A warning, not an error: PettingZoo's own parallel_api_test resets with an
            # arbitrary options dict and requires the env to accept it.
            gymnasium.logger.warn(f"patrol_v0 ignores unknown reset options {sorted(options)}; known: ['poses']")
        # Independent streams: the loss pattern does not depend on noise or team layout,
        # so every fallback of an ablation sees the same channel for the same seed.
        entropy = self.np_random.integers(0, 2**63 - 1, size=3)
        self._rng_scene, self._rng_channel, self._rng_noise = (np.random.default_rng(int(e)) for e in entropy)

        sc = self.scenario
        n = sc.n_robots
        poses, routes, next_wp = sc.initial_conditions(self._rng_scene)
        if poses_option is not None:
            poses = np.array(poses_option, dtype=float)
            if poses.shape != (n, 3) or not np.all(np.isfinite(poses)):
                raise ValueError(f"options['poses'] must be a finite ({n}, 3) array, got shape {poses.shape}")
        self._routes = np.asarray(routes, dtype=float)
        self._next_wp = np.asarray(next_wp, dtype=np.int64).copy()
        self._world.reset(poses)
        self._channel_state = self.channel.reset(n, self._rng_channel)
        self._fw = firmware.initial_state(n)
        self._cycle = 0
        self._time = 0.0
        self.agents = list(self.possible_agents)

        self._sent_commands = np.zeros((n, 2))
        self._sent_safe_times = np.zeros(n)
        self._link = np.ones(n, dtype=bool)
        self._modes = np.full(n, firmware.STOPPED, dtype=np.int8)
        self._ellipses_packet = np.full((n, 5), np.nan)  # overlay attached to the last received packet
        self._pending_safe_times = None
        self._pending_ellipses = None
        self._tracked = self._track(self._world.poses)
        self._tracked_vel = np.zeros((n, 2))
        self._prev_dist = self._distance_to_target()
        self._counters = {
            key: np.zeros(n, dtype=np.int64)
            for key in ("collisions", "wall_collisions", "collisions_open_loop", "waypoints", "stops", "clipped_total")
        }
        self._times = {key: np.zeros(n) for key in ("outage_time", "open_loop_time", "moving_outage_time")}
        self._was_moving = np.zeros(n, dtype=bool)

        observations = self._observations()
        infos = self._infos(np.zeros(n), np.zeros(n, dtype=bool))
        return observations, infos

    # ------------------------------------------------------------------ host side
    def set_safe_times(self, safe_times, ellipses=None) -> None:
        """Write the safe times into the packets of the NEXT step only (the shield's hook).

        ``safe_times`` (N,) seconds, ``>= 0``, ``inf`` allowed ("hold"); ``ellipses`` an
        optional (N, 5) ``[cx, cy, a, b, angle]`` of the set that limits each robot, drawn
        by the renderer. Without a call the host sends 0 (stop on loss).
        """
        s = np.asarray(safe_times, dtype=float)
        n = self.scenario.n_robots
        if s.shape != (n,):
            raise ValueError(f"safe_times must have shape ({n},), got {s.shape}")
        if np.any(np.isnan(s)) or np.any(s < 0):
            raise ValueError("safe_times must be >= 0 and not NaN (inf allowed)")
        self._pending_safe_times = s.copy()
        if ellipses is not None:
            e = np.asarray(ellipses, dtype=float)
            if e.shape != (n, 5):
                raise ValueError(f"ellipses must have shape ({n}, 5), got {e.shape}")
            self._pending_ellipses = e.copy()

    def host_view(self) -> HostView:
        """What the host knows before sending the next packets (E7); see :class:`HostView`."""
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
            v_max=sc.v_max,
            w_max=sc.w_max,
            horizon=sc.horizon,
            routes=self._routes.copy(),
            next_waypoint=self._next_wp.copy(),
            tracking_noise=sc.tracking_noise,
        )

    def actions_to_commands(self, actions) -> tuple[np.ndarray, np.ndarray]:
        """Validate a full action dict -> ``(commands (N, 2) in m/s and rad/s, clipped (N,) bool)``."""
        if not isinstance(actions, dict):
            raise ValueError(f"actions must be a dict {{agent: action}}, got {type(actions).__name__}")
        for agent in actions:
            if agent not in self._index:
                raise ValueError(f"unknown agent {agent!r} in actions")
        missing = [agent for agent in self.agents if agent not in actions]
        if missing:
            raise ValueError(f"missing actions for agents {missing}")
        n = self.scenario.n_robots
        raw = np.zeros((n, 2))
        for agent in self.agents:
            a = np.asarray(actions[agent], dtype=np.float64)
            if a.size != 2:
                raise ValueError(f"action of {agent} must have shape (2,), got {a.shape}")
            raw[self._index[agent]] = a.reshape(2)
        if not np.all(np.isfinite(raw)):
            bad = [self.possible_agents[i] for i in np.flatnonzero(~np.all(np.isfinite(raw), axis=1))]
            raise ValueError(f"actions of {bad} contain NaN or inf")
        clipped = np.any(np.abs(raw) > 1.0, axis=1)
        return np.clip(raw, -1.0, 1.0) * self._limits, clipped

    # ------------------------------------------------------------------ step
    def step(self, actions):
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        sc = self.scenario
        n = sc.n_robots
        commands, clipped = self.actions_to_commands(actions)
        safe = self._pending_safe_times if self._pending_safe_times is not None else np.zeros(n)
        packets = np.concatenate((commands, safe[:, None]), axis=1)

        # channel -> firmware -> physics
        self._channel_state, delivered = self.channel.sample(self._channel_state, self._cycle, self._time, sc.dt, self._rng_channel)
        delivered = np.asarray(delivered, dtype=bool)
        self._fw, sub_commands, sub_modes = firmware.step(self._fw, packets, delivered, self._time, sc.dt, sc.substeps)
        contacts = self._world.run(sub_commands, sc.dt / sc.substeps)

        # bookkeeping of what the host sent (its memory, E7)
        self._sent_commands = commands
        self._sent_safe_times = safe
        if self._pending_ellipses is not None:
            self._ellipses_packet[delivered] = self._pending_ellipses[delivered]
        else:
            self._ellipses_packet[delivered] = np.nan
        self._pending_safe_times = None
        self._pending_ellipses = None
        self._link = delivered
        self._modes = sub_modes[-1].astype(np.int8)
        self._cycle += 1
        self._time = self._cycle * sc.dt

        new_contacts = self._count_contacts(contacts, sub_modes)
        self._update_motion_metrics(delivered, sub_commands, sub_modes)

        previous = self._tracked
        self._tracked = self._track(self._world.poses)
        self._tracked_vel = self._estimate_velocity(previous, self._tracked)

        dist = self._distance_to_target()
        progress = (self._prev_dist - dist) / (sc.v_max * sc.dt)
        reached = dist < self.waypoint_radius
        if np.any(reached):
            width = self._routes.shape[1]
            self._next_wp[reached] = (self._next_wp[reached] + 1) % width
            self._counters["waypoints"][reached] += 1
            dist = self._distance_to_target()
        self._prev_dist = dist
        self._counters["clipped_total"] += clipped
        reward = progress + self.waypoint_bonus * reached - self.collision_penalty * new_contacts

        truncated = self._cycle >= self.max_cycles
        agents = self.agents
        observations = self._observations()
        infos = self._infos(new_contacts, clipped)
        rewards = {a: float(reward[self._index[a]]) for a in agents}
        terminations = {a: False for a in agents}
        truncations = {a: bool(truncated) for a in agents}
        if truncated:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    def _count_contacts(self, contacts, sub_modes) -> np.ndarray:
        n = self.scenario.n_robots
        new = np.zeros(n)
        rr = np.asarray(contacts.robot_robot, dtype=np.int64).reshape(-1, 3)
        rw = np.asarray(contacts.robot_wall, dtype=np.int64).reshape(-1, 3)
        c = self._counters
        if len(rr):
            i, j, s = rr[:, 0], rr[:, 1], rr[:, 2]
            np.add.at(c["collisions"], i, 1)
            np.add.at(c["collisions"], j, 1)
            np.add.at(new, i, 1.0)
            np.add.at(new, j, 1.0)
            np.add.at(c["collisions_open_loop"], i, sub_modes[s, i] == firmware.OPEN_LOOP)
            np.add.at(c["collisions_open_loop"], j, sub_modes[s, j] == firmware.OPEN_LOOP)
        if len(rw):
            i, s = rw[:, 0], rw[:, 2]
            np.add.at(c["wall_collisions"], i, 1)
            np.add.at(new, i, 1.0)
            np.add.at(c["collisions_open_loop"], i, sub_modes[s, i] == firmware.OPEN_LOOP)
        return new

    def _update_motion_metrics(self, delivered, sub_commands, sub_modes) -> None:
        h = self.scenario.dt / self.scenario.substeps
        moving_sub = np.any(sub_commands != 0.0, axis=2)  # (S, N)
        lost = ~delivered
        self._times["outage_time"] += lost * self.scenario.dt
        self._times["open_loop_time"] += np.sum(sub_modes == firmware.OPEN_LOOP, axis=0) * h
        self._times["moving_outage_time"] += lost * np.sum(moving_sub, axis=0) * h
        # A stop-and-go event: the firmware halts a robot that was moving (loss of link).
        stopped_now = sub_modes[-1] == firmware.STOPPED
        self._counters["stops"] += self._was_moving & stopped_now
        self._was_moving = moving_sub[-1]

    # ------------------------------------------------------------------ sensing
    def _track(self, poses) -> np.ndarray:
        sigma = self.scenario.tracking_noise
        if sigma <= 0:
            return poses.copy()
        noise = self._rng_noise.normal(0.0, sigma, size=(len(poses), 2))
        tracked = poses.copy()
        tracked[:, :2] += noise
        return tracked

    def _estimate_velocity(self, previous, current) -> np.ndarray:
        dt = self.scenario.dt
        d = current[:, :2] - previous[:, :2]
        mid = 0.5 * (previous[:, 2] + current[:, 2])
        v = (d[:, 0] * np.cos(mid) + d[:, 1] * np.sin(mid)) / dt
        omega = (current[:, 2] - previous[:, 2]) / dt
        return np.stack((v, omega), axis=1)

    def _distance_to_target(self) -> np.ndarray:
        n = self.scenario.n_robots
        target = self._routes[np.arange(n), self._next_wp]
        return np.hypot(*(target - self._tracked[:, :2]).T)

    def _observations(self) -> dict:
        obs = self._observation_array()
        return {agent: obs[self._index[agent]] for agent in self.agents}

    def _observation_array(self) -> np.ndarray:
        sc = self.scenario
        n = sc.n_robots
        pose = self._tracked
        c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
        own = np.empty((n, 9))
        own[:, 0:2] = (pose[:, :2] - self._centre) / self._half_extent
        own[:, 2] = c
        own[:, 3] = s
        own[:, 4:6] = self._tracked_vel / self._limits
        own[:, 6:8] = self._sent_commands / self._limits
        own[:, 8] = np.minimum(self._sent_safe_times / sc.horizon, 1.0)

        def to_frame(d):  # world displacement (..., 2) -> robot frame, broadcasting over robots
            cc = c.reshape((n,) + (1,) * (d.ndim - 2))
            ss = s.reshape((n,) + (1,) * (d.ndim - 2))
            return np.stack((cc * d[..., 0] + ss * d[..., 1], -ss * d[..., 0] + cc * d[..., 1]), axis=-1)

        parts = [own]
        if self.n_waypoints_obs:
            width = self._routes.shape[1]
            idx = (self._next_wp[:, None] + np.arange(self.n_waypoints_obs)[None, :]) % width
            wp = self._routes[np.arange(n)[:, None], idx]  # (N, W, 2)
            parts.append((to_frame(wp - pose[:, None, :2]) / self._diag).reshape(n, -1))
        if self.n_neighbours:
            parts.append(self._neighbour_features(pose, to_frame))
        if self.n_rays:
            parts.append(self._ray_distances(pose))
        return np.clip(np.concatenate(parts, axis=1), -1.0, 1.0).astype(np.float32)

    def _neighbour_features(self, pose, to_frame) -> np.ndarray:
        n = self.scenario.n_robots
        k = self.n_neighbours
        out = np.zeros((n, k, 7))
        if n > 1:
            from scipy.spatial import cKDTree

            kk = min(k + 1, n)
            dist, idx = cKDTree(pose[:, :2]).query(pose[:, :2], k=kk, distance_upper_bound=self.neighbour_range)
            dist, idx = dist.reshape(n, kk)[:, 1:], idx.reshape(n, kk)[:, 1:]  # drop self
            present = np.isfinite(dist)
            idx = np.where(present, idx, 0)
            rel = to_frame(pose[idx, :2] - pose[:, None, :2]) / self.neighbour_range
            dphi = pose[idx, 2] - pose[:, None, 2]
            feats = np.concatenate(
                (rel, np.cos(dphi)[..., None], np.sin(dphi)[..., None], self._tracked_vel[idx] / self._limits, np.ones_like(dphi)[..., None]),
                axis=-1,
            )
            out[:, : kk - 1] = np.where(present[..., None], feats, 0.0)
        return out.reshape(n, -1)

    def _ray_distances(self, pose) -> np.ndarray:
        n = len(pose)
        if len(self._walls) == 0:
            return np.ones((n, self.n_rays))
        angles = pose[:, 2:3] + self._ray_angles[None, :]  # (N, R)
        d = np.stack((np.cos(angles), np.sin(angles)), axis=-1)[:, :, None, :]  # (N, R, 1, 2)
        a = self._walls[None, None, :, 0, :]  # (1, 1, M, 2)
        e = self._walls[None, None, :, 1, :] - a
        p = pose[:, None, None, :2]
        # Solve p + t d = a + u e: t = cross(a - p, e) / cross(d, e), u = cross(a - p, d) / cross(d, e).
        denom = d[..., 0] * e[..., 1] - d[..., 1] * e[..., 0]
        ap = a - p
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (ap[..., 0] * e[..., 1] - ap[..., 1] * e[..., 0]) / denom
            u = (ap[..., 0] * d[..., 1] - ap[..., 1] * d[..., 0]) / denom
        hit = (np.abs(denom) > 1e-12) & (t >= 0) & (u >= 0) & (u <= 1)
        t = np.where(hit, t, np.inf).min(axis=2)
        return np.minimum(t / self.ray_range, 1.0)

    def _infos(self, new_contacts, clipped) -> dict:
        names = firmware.MODE_NAMES
        c, t = self._counters, self._times
        infos = {}
        for agent in self.agents:
            i = self._index[agent]
            infos[agent] = {
                "link": bool(self._link[i]),
                "mode": names[self._modes[i]],
                "safe_time": float(self._sent_safe_times[i]),
                "collisions": int(c["collisions"][i]),
                "wall_collisions": int(c["wall_collisions"][i]),
                "collisions_open_loop": int(c["collisions_open_loop"][i]),
                "cost": float(new_contacts[i]),
                "clipped": bool(clipped[i]),
                "waypoints": int(c["waypoints"][i]),
                "stops": int(c["stops"][i]),
                "outage_time": float(t["outage_time"][i]),
                "open_loop_time": float(t["open_loop_time"][i]),
                "moving_outage_time": float(t["moving_outage_time"][i]),
            }
        return infos

    # ------------------------------------------------------------------ state, render, close
    def state(self) -> np.ndarray:
        sc = self.scenario
        n = sc.n_robots
        pose = self._world.poses
        target = self._routes[np.arange(n), self._next_wp]
        st = np.empty((n, 8))
        st[:, 0:2] = (pose[:, :2] - self._centre) / self._half_extent
        st[:, 2] = np.cos(pose[:, 2])
        st[:, 3] = np.sin(pose[:, 2])
        st[:, 4:6] = self._world.velocities / self._limits
        st[:, 6:8] = (target - pose[:, :2]) / self._diag
        return np.clip(st.reshape(-1), -1.0, 1.0).astype(np.float32)

    def render_frame(self):
        """The :class:`safetime_env.render.Frame` of the current step (no pygame needed)."""
        from .render import Frame

        sc = self.scenario
        pose = self._world.poses
        remaining = firmware.open_loop_remaining(self._fw, self._time)
        moving = (~self._link) & (self._modes == firmware.OPEN_LOOP)
        frac = np.linspace(0.0, 1.0, _PATH_POINTS)
        mu = remaining[:, None] * frac[None, :]  # (N, K)
        paths = np.full((sc.n_robots, _PATH_POINTS, 2), np.nan)
        if np.any(moving):
            idx = np.flatnonzero(moving)
            cmd = self._fw.command[idx]
            # The remaining open-loop path from the current pose under the command it runs.
            dx, dy, _ = chord(pose[idx, 2:3], cmd[:, 0:1], cmd[:, 1:2], mu[idx])
            paths[idx, :, 0] = pose[idx, 0:1] + dx
            paths[idx, :, 1] = pose[idx, 1:2] + dy
        ellipses = np.where(moving[:, None], self._ellipses_packet, np.nan)
        waypoints = np.unique(self._routes.reshape(-1, 2), axis=0)
        return Frame(
            bounds=tuple(float(b) for b in self._bounds),
            walls=self._walls,
            waypoints=waypoints,
            poses=pose,
            radii=self._radii,
            link=self._link,
            modes=self._modes,
            safe_times=self._sent_safe_times,
            paths=paths,
            ellipses=ellipses,
            time=self._time,
            title=f"patrol_v0 {sc.name}" + (f"  {self.render_title}" if self.render_title else ""),
        )

    def render(self):
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        if self._renderer is None:
            from .render import Renderer

            self._renderer = Renderer(self.render_mode, fps=self.metadata["render_fps"])
        return self._renderer.render(self.render_frame())

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_renderer"] = None  # pygame surfaces do not pickle; a copy reopens its own
        return state


def parallel_env(**kwargs) -> PatrolEnv:
    """The parallel environment (recommended)."""
    return PatrolEnv(**kwargs)


def raw_env(**kwargs):
    """The AEC version (``parallel_to_aec`` of :class:`PatrolEnv`, order-enforced)."""
    return parallel_to_aec(PatrolEnv(**kwargs))


def env(**kwargs):
    """The AEC version with PettingZoo's order-enforcing wrapper, as PettingZoo's ``env()``."""
    aec = raw_env(**kwargs)
    return aec if isinstance(aec, OrderEnforcingWrapper) else OrderEnforcingWrapper(aec)
