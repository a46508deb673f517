"""patrol_v0.vector_env: ``num_envs`` independent copies of ``patrol_v0`` stepped together.

RL training runs many copies of an environment at once. Stepping them one by one through
Python costs the per-call overhead of every layer, copy after copy; here each stage runs
once per step over all copies' robots: the barrier filter and the safe-time kernel (one
call each, copies as independent scenes: no pair ever crosses copies), the firmware, the
physics (:class:`~safetime_env.batch_world.BatchWorld`, held to the pymunk World by tests),
the observations (:class:`~safetime_env.sensing.Sensing`) and the counters
(:class:`~safetime_env.metrics.EpisodeCounters`). The channel and the tracking noise draw
from each copy's own random streams, as the single env does.

Copy ``k`` equals the single env: ``vector_env(B, fallback=f, filter=g, ...)`` reset with
``seed`` and ``SafeTimeShield(parallel_env(...), fallback=f, filter=g)`` reset with ``seed +
k`` give the same observations, rewards, infos and contacts step for step (bit for bit;
tests hold it over hundreds of steps, across an autoreset, for every scenario, channel
kind, fallback and filter). ``fallback=None`` is the bare env (stop on loss).

==================  ==========================================================================
call                shapes (``B = num_envs``, ``N = n_robots``, ``D`` the observation size)
==================  ==========================================================================
``reset(seed)``     ``(obs (B, N, D) float32, infos)``; copy ``k`` seeded ``seed + k``
                    (``seed=None``: fresh entropy per copy)
``step(actions)``   ``actions (B, N, 2)`` in [-1, 1] (clipped beyond, as the env does; NaN
                    or a wrong shape raise) -> ``obs, rewards (B, N), terminations (B, N),
                    truncations (B, N), infos``
``infos``           a dict of arrays (B, N): the env's info keys (``mode`` as the
                    ``firmware`` codes: 0 closed loop, 1 open loop, 2 stopped) and, with a
                    fallback, the shield's (``filter_active``, ``filter_correction``,
                    ``filter_failed``, ``filter_recovering``, ``safe_time_limiter``)
==================  ==========================================================================

Autoreset (Gymnasium's vector API, ``AutoresetMode.SAME_STEP``): a copy whose episode ends
(truncation at ``max_cycles``; the env never terminates) is reset within the same
``step``, from its own random stream (as ``env.reset()`` without a seed); the returned
observation is the new episode's first, the last one of the finished episode is in
``infos["final_obs"]`` (B, N, D) and its infos in ``infos["final_info"]`` (a dict of
arrays), with ``infos["_final_obs"]`` (B,) marking the copies that finished this step.

No rendering (use ``patrol_v0.parallel_env`` for pictures). Needs numba (the ``fast``
extra) for the physics.

Mixed teams (``team=``, as ``parallel_env``): every copy has the same team.

Packet delay and inertia (a scenario with ``max_delay > 0``, a delaying channel, ``a_max`` or
``alpha_max``; :mod:`safetime_env.delay`), as the single env: each copy's channel draws its
delays (``sample_delays_copies``), a packet later than ``max_delay`` is lost, ``infos["delay"]``
is the channel's truth (``inf``: lost), the firmware runs with strict deadlines and per-robot
times, and the bare env's packets carry the window ``dt + D'``. The shield's side per copy:
the host's memory of what it sent (:class:`~safetime_env.delay.SentPackets`, read at each
copy's own time, a copy's rows forgotten at its reset), the tube, the guard
(:func:`~safetime_env.wrappers.safety.guard_packets`, ``infos["delay_guard"]``) and, for
rules that do not certify delay, at least ``dt + D'``. Copy ``k`` is the single env bit for
bit here too (tests/test_vector_delay.py). (The single env's motion counters skip a period
whose packets all arrived, although a robot waiting for a delayed packet may run open loop
then: copy ``k`` counts as its single env does.)

Version history: v0 (initial); v1: packet delay and inertia.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
from gymnasium.utils import seeding

from . import firmware
from ._checks import as_int
from .batch_world import BatchWorld
from .delay import SentPackets
from .host import HostView
from .metrics import EpisodeCounters
from .patrol_v0 import PatrolEnv, draw_episode
from .plans import single_arc
from .sensing import Sensing, estimate_velocity, track
from .wrappers.safety import SafeTimeShield, certify_packets, guard_packets

__all__ = ["PatrolVectorEnv", "vector_env", "AUTORESET_MODE"]

AUTORESET_MODE = "same_step"

_SHIELD_INFOS = ("filter_active", "filter_correction", "filter_failed", "filter_recovering", "safe_time_limiter",
                 "delay_guard")


class PatrolVectorEnv:
    """``num_envs`` copies of ``patrol_v0`` (see the module docstring)."""

    metadata = {"autoreset_mode": AUTORESET_MODE}

    def __init__(self, num_envs: int, *, scenario: Any = "corridor", n_robots: int | None = None,
                 fallback: str | float | None = None, filter: str | None = None, channel: Any = "default",
                 max_cycles: int | None = None, margin: float | None = None, filter_params: Any = None,
                 plan_horizon: float = 0.0, planner: Any = None, **env_kwargs: Any):
        self.num_envs = as_int("num_envs", num_envs, 1)
        if "neighbours" in env_kwargs:
            raise ValueError("the vector env's shield certifies against the neighbours' reachable sets only; "
                             "neighbours='sent' (commitments) needs one env per team: "
                             "SafeTimeShield(patrol_v0.parallel_env(...), neighbours='sent')")
        # One env of the copies parses and checks every argument: the same checks, the same
        # derived values (a vector env accepts exactly what parallel_env accepts).
        self.single = PatrolEnv(scenario=scenario, n_robots=n_robots, channel=channel, max_cycles=max_cycles,
                                **env_kwargs)
        sc = self.single.scenario
        # delay or inertia (E11, E12), as the single env: the firmware's delay path with strict
        # deadlines, and the bare env's packets run for the window dt + D' (else 0: stop)
        self._delayed = sc.max_delay > 0 or self.single.channel.has_delay or sc.accel is not None
        self._default_safe_time = (sc.dt + firmware.effective_delay(sc.max_delay, sc.dt / sc.substeps)
                                   if self._delayed else 0.0)
        if fallback is None:
            if (filter is not None or margin is not None or filter_params is not None or plan_horizon
                    or planner is not None):
                raise ValueError("filter, margin, filter_params, plan_horizon and planner need the shield: pass "
                                 "a fallback (e.g. fallback='stop') to use them")
            self.shield = None
        else:
            self.shield = SafeTimeShield(self.single, fallback=fallback, filter=filter, margin=margin,
                                         filter_params=filter_params, plan_horizon=plan_horizon, planner=planner)
        sc = self.scenario = self.single.scenario
        self.n_robots = n = sc.n_robots
        b = self.num_envs
        self.possible_agents = list(self.single.possible_agents)
        self.observation_space = self.single.observation_space(self.possible_agents[0])
        self.action_space = self.single.action_space(self.possible_agents[0])
        team, mixed = self.single.team, self.single.mixed_team
        # per robot for a mixed team (the copies' rows, consecutive), else the scenario's scalars
        self._limits = np.tile(team.limits, (b, 1)) if mixed else np.array([sc.v_max, sc.w_max])
        self._v_max = np.tile(team.v_max, b) if mixed else sc.v_max
        self._w_max = np.tile(team.w_max, b) if mixed else sc.w_max
        radii = team.radius.copy() if mixed else np.full(n, sc.radius)
        self._radii = np.tile(radii, b)
        self._walls = np.asarray(sc.walls, dtype=float).reshape(-1, 2, 2)
        self._world = BatchWorld(self._walls, radii, sc.wall_radius, b)
        self._sensing = Sensing(sc, self.single.layout, self.single.neighbour_range, self.single.ray_range,
                                limits=team.limits if mixed else None)
        self._agents_flat = tuple(f"env_{k}/{a}" for k in range(b) for a in self.possible_agents)
        self._rows = np.arange(b * n)
        self._wp_offsets = np.arange(max(self.single.n_waypoints_obs, 1))
        self._np_random: list[np.random.Generator] = [seeding.np_random(None)[0] for _ in range(b)]
        self._has_episode = False

    # ------------------------------------------------------------------ reset
    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        """Reset every copy: copy ``k`` with ``seed + k`` (``None``: fresh entropy)."""
        if options:
            raise ValueError(f"vector_env.reset takes no options, got {sorted(options)}")
        if seed is not None:
            seed = as_int("seed", seed, 0)
        b, n = self.num_envs, self.n_robots
        self._np_random = [seeding.np_random(None if seed is None else seed + k)[0] for k in range(b)]
        # (every copy's entry is drawn by _start below)
        self._channel_states: list[Any] = [None] * b
        self._rng_channel: list[Any] = [None] * b
        self._rng_noise: list[Any] = [None] * b
        self._routes = np.zeros((b, n) + self._route_shape())
        self._next_wp = np.zeros((b, n), dtype=np.int64)
        self._fw = firmware.initial_state(b * n)
        self._cycle = np.zeros(b, dtype=np.int64)
        self._sent_commands = np.zeros((b * n, 2))
        self._sent_safe_times = np.zeros(b * n)
        self._link = np.ones(b * n, dtype=bool)
        self._modes = np.full(b * n, firmware.STOPPED, dtype=np.int8)
        self._tracked = np.zeros((b * n, 3))
        self._tracked_vel = np.zeros((b * n, 2))
        self._metrics = EpisodeCounters(b * n)
        self._prev_dist = np.zeros(b * n)
        self._delay = np.zeros(b * n)
        # the host's memory of what it sent (delay or inertia, a rule that certifies it), as the
        # shield's: one row per robot of every copy, each copy's rows forgotten at its reset
        self._sent: SentPackets | None = None
        shield = self.shield
        host = self._host_view()
        if shield is not None and host.certifies_timing and shield.rule.certifies_delay:
            accel = None if host.a_max is None and host.alpha_max is None else (host.a_max, host.alpha_max)
            self._sent = SentPackets(b * n, host.dt, host.effect_delay, host.horizon, accel, host.dt / host.substeps,
                                     (float(np.max(host.v_max)), float(np.max(host.w_max))))
        self._start(np.arange(b))
        self._has_episode = True
        zero = np.zeros(b * n)
        return self._observations(), self._infos(zero, np.zeros(b * n, dtype=bool), self._shield_zero())

    def _route_shape(self) -> tuple[int, ...]:
        sc = self.scenario
        if sc.routes is not None:
            return sc.routes.shape[1:]
        return (sc.n_waypoints, 2)

    def _start(self, copies: np.ndarray) -> None:
        """New episodes for ``copies`` from their own streams (as the single env's reset)."""
        sc, n = self.scenario, self.n_robots
        starts = []
        for k in copies.tolist():
            start = draw_episode(sc, self.single.channel, self._np_random[k])
            self._rng_channel[k], self._rng_noise[k] = start.rng_channel, start.rng_noise
            self._channel_states[k] = start.channel_state
            self._routes[k] = start.routes
            self._next_wp[k] = start.next_waypoint
            starts.append(start.poses)
        self._world.reset(np.stack(starts), copies=copies)
        rows = (copies[:, None] * n + np.arange(n)).ravel()
        self._fw = _restart_firmware(self._fw, rows)
        self._cycle[copies] = 0
        self._sent_commands[rows] = 0.0
        self._sent_safe_times[rows] = 0.0
        self._link[rows] = True
        self._modes[rows] = firmware.STOPPED
        self._delay[rows] = 0.0
        if self._sent is not None:
            self._sent.reset(rows)
        poses = self._world.poses.reshape(-1, 3)
        for k in copies.tolist():
            part = slice(k * n, (k + 1) * n)
            self._tracked[part] = track(poses[part], sc.tracking_noise, sc.heading_noise, self._rng_noise[k])
        self._tracked_vel[rows] = 0.0
        self._metrics.reset(rows)
        self._update_waypoints_ahead()
        self._prev_dist[rows] = self._distance_to_target()[rows]

    def _update_waypoints_ahead(self) -> None:
        width = self._routes.shape[2]
        routes = self._routes.reshape(-1, width, 2)
        idx = (self._next_wp.reshape(-1)[:, None] + self._wp_offsets) % width
        self._wp_ahead = routes[self._rows[:, None], idx]

    def _distance_to_target(self) -> np.ndarray:
        d = self._wp_ahead[:, 0] - self._tracked[:, :2]
        return np.hypot(d[:, 0], d[:, 1])

    # ------------------------------------------------------------------ step
    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        if not self._has_episode:
            raise RuntimeError("step() called before reset(); call reset(seed=...) first")
        sc = self.scenario
        b, n = self.num_envs, self.n_robots
        raw = self._check_actions(actions)
        shield_infos = self._shield_zero()
        plans = None
        time = self._cycle * sc.dt
        t_robot = np.repeat(time, n)
        if self.shield is not None:
            raw, safe, plans, shield_infos = self._shield_step(raw, t_robot)
        else:
            safe = np.full(b * n, self._default_safe_time)
        clipped = (np.abs(raw) > 1.0).any(axis=1)
        commands = np.minimum(np.maximum(raw, -1.0), 1.0) * self._limits if clipped.any() else raw * self._limits
        packets = np.concatenate((commands, safe[:, None]), axis=1)

        # channel (each copy's own stream) -> firmware -> physics
        channel = self.single.channel
        delay = None
        if self._delayed and channel.has_delay:
            self._channel_states, delivered, delay = channel.sample_delays_copies(
                self._channel_states, self._cycle, time, sc.dt, self._rng_channel)
        else:
            self._channel_states, delivered = channel.sample_copies(
                self._channel_states, self._cycle, time, sc.dt, self._rng_channel)
        delivered = np.asarray(delivered, dtype=bool)
        if delivered.shape != (b, n):  # a custom channel model could get this wrong
            raise ValueError(f"the channel's delivered must have shape ({b}, {n}) (copies, robots), "
                             f"got {delivered.shape}")
        delivered = delivered.reshape(b * n)
        if self._delayed:
            if delay is None:  # inertia, or a bound without a delaying channel
                delay = np.where(delivered, 0.0, np.inf)
            else:
                delay = np.asarray(delay, dtype=float)
                if delay.shape != (b, n) or np.isnan(delay).any() or (delay < 0).any():
                    raise ValueError(f"the channel's delay must be ({b}, {n}) seconds >= 0 (copies, robots; "
                                     f"inf: lost), got shape {delay.shape}")
                delay = delay.reshape(b * n)
            # a packet later than max_delay is lost (the firmware drops it), as in the single env
            delay = np.where(delivered, delay, np.inf)
            delivered = delay <= sc.max_delay + firmware.TIME_RTOL * (np.abs(t_robot) + sc.substep_dt)
            self._delay = delay
        self._fw, sub_commands, sub_modes = firmware.step(self._fw, packets, delivered, t_robot, sc.dt,
                                                          sc.substeps, plans=plans, delay=delay,
                                                          max_delay=sc.max_delay, accel=sc.accel,
                                                          closed_loop=not self._delayed, check=False)
        contacts = self._world.run(sub_commands.reshape(sc.substeps, b, n, 2), sc.substep_dt)

        self._sent_commands = commands
        self._sent_safe_times = safe
        self._link = delivered
        self._modes = sub_modes[-1].astype(np.int8)
        self._cycle += 1

        rr, rw = contacts.robot_robot, contacts.robot_wall  # [copy, i, j, s] -> global robots
        rr = np.stack((rr[:, 0] * n + rr[:, 1], rr[:, 0] * n + rr[:, 2], rr[:, 3]), axis=1) if len(rr) else rr[:, 1:]
        rw = np.stack((rw[:, 0] * n + rw[:, 1], rw[:, 2], rw[:, 3]), axis=1) if len(rw) else rw[:, 1:]
        new_contacts = self._metrics.count_contacts(rr, rw, sub_modes)
        self._metrics.update_motion(delivered, sub_commands, sub_modes, sc.dt)

        previous = self._tracked
        poses = self._world.poses.reshape(-1, 3)
        if sc.tracking_noise > 0 or sc.heading_noise > 0:
            tracked = np.empty_like(poses)
            for k in range(b):
                part = slice(k * n, (k + 1) * n)
                tracked[part] = track(poses[part], sc.tracking_noise, sc.heading_noise, self._rng_noise[k])
            self._tracked = tracked
        else:
            self._tracked = poses
        self._tracked_vel = estimate_velocity(previous, self._tracked, sc.dt)

        dist = self._distance_to_target()
        progress = (self._prev_dist - dist) / (self._v_max * sc.dt)
        reached = dist < self.single.waypoint_radius
        if reached.any():
            width = self._routes.shape[2]
            flat = self._next_wp.reshape(-1)
            flat[reached] = (flat[reached] + 1) % width
            self._update_waypoints_ahead()
            self._metrics.counts["waypoints"][reached] += 1
            dist = self._distance_to_target()
        self._prev_dist = dist
        self._metrics.counts["clipped_total"] += clipped
        reward = progress + self.single.waypoint_bonus * reached - self.single.collision_penalty * new_contacts

        done = self._cycle >= self.single.max_cycles
        observations = self._observations()
        infos = self._infos(new_contacts, clipped, shield_infos)
        rewards = reward.reshape(b, n)
        terminations = np.zeros((b, n), dtype=bool)
        truncations = np.repeat(done[:, None], n, axis=1)
        if done.any():
            # same-step autoreset: the finished copies' last observation and infos move to
            # final_obs / final_info; what is returned for them is their new episode's start
            final_info = {key: value.copy() for key, value in infos.items()}
            finished = np.flatnonzero(done)
            final_obs = observations.copy()
            self._start(finished)
            fresh = self._observations()
            observations[finished] = fresh[finished]
            start = self._infos(np.zeros(b * n), np.zeros(b * n, dtype=bool), self._shield_zero())
            for key, value in start.items():
                infos[key][finished] = value[finished]
            infos.update(final_obs=final_obs, final_info=final_info, _final_obs=done.copy())
        return observations, rewards, terminations, truncations, infos

    def _check_actions(self, actions: Any) -> np.ndarray:
        """(B, N, 2) real actions -> float64 (B N, 2), unclipped; a ValueError naming what is wrong."""
        b, n = self.num_envs, self.n_robots
        a = np.asarray(actions)
        if a.shape != (b, n, 2):
            raise ValueError(f"actions must have shape ({b}, {n}, 2) (num_envs, n_robots, 2), got {a.shape}")
        if a.dtype.kind not in "iuf":
            raise ValueError(f"actions must be real numbers, got dtype {a.dtype}")
        raw = a.reshape(b * n, 2).astype(np.float64)
        if not np.isfinite(raw).all():
            bad = np.flatnonzero(~np.isfinite(raw).all(axis=1))
            raise ValueError(f"actions of {[self._agents_flat[i] for i in bad[:5]]} contain NaN or inf")
        return raw

    def _host_view(self) -> HostView:
        """The host's view of every copy's robots (one scene per copy)."""
        sc = self.scenario
        return HostView(
            agents=self._agents_flat, time=float("nan"), dt=sc.dt, poses=self._tracked,
            velocities=self._tracked_vel, last_commands=self._sent_commands,
            last_safe_times=self._sent_safe_times, radii=self._radii, walls=self._walls,
            bounds=np.asarray(sc.bounds, dtype=float), v_max=self._v_max, w_max=self._w_max, horizon=sc.horizon,
            routes=self._routes.reshape((-1,) + self._routes.shape[2:]), next_waypoint=self._next_wp.reshape(-1),
            tracking_noise=sc.tracking_noise, heading_noise=sc.heading_noise, wall_radius=sc.wall_radius,
            substeps=sc.substeps, waypoint_radius=self.single.waypoint_radius, max_delay=sc.max_delay,
            a_max=sc.a_max, alpha_max=sc.alpha_max)

    def _shield_step(self, raw: np.ndarray, times: np.ndarray,
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, dict]:
        """The shield's step (SafeTimeShield.step, every copy at once; ``times`` (B N,) each
        robot's copy's time): the filter's (and the delay guard's) commands (as float32
        actions, as the shield hands them to the env), the safe times of the rule and the
        plans (None without), with the shield's infos. The planner sees every copy's robots
        at once (rows of one host view)."""
        shield = self.shield
        assert shield is not None  # step() calls this only with a shield
        host = self._host_view()
        n = self.n_robots
        infos = self._shield_zero()
        commands = np.minimum(np.maximum(raw, -1.0), 1.0) * self._limits
        params = shield.filter_params
        if shield.filter == "cbf" and params is not None:  # (the shield sets params with cbf)
            from .wrappers.cbf import barrier_filter

            filtered, report = barrier_filter(
                host.poses, commands, radii=host.radii, walls=host.walls, v_max=host.v_max, w_max=host.w_max,
                dt=host.dt, wall_radius=host.wall_radius, scene_size=n,
                params=params.with_tracking_noise(host.tracking_noise, host.heading_noise))
            changed = report.active | report.failed
            # the shield keeps the caller's action where the filter left it alone, else
            # hands the env the filtered command as a float32 action
            raw = np.where(changed[:, None], (filtered / self._limits).astype(np.float32).astype(np.float64), raw)
            commands = np.minimum(np.maximum(raw, -1.0), 1.0) * self._limits
            infos.update(filter_active=report.active, filter_correction=report.correction,
                         filter_failed=report.failed, filter_recovering=report.recovering)
        plans = shield.packet_plans(host, commands)
        rule, margin, memory, tracking = shield.rule, shield.margin, self._sent, shield.tracking_for(host)
        sent = certify_packets(rule, host, commands, plans, margin, memory, times, scene_size=n, tracking=tracking)
        if memory is not None:
            limits = self._limits

            def to_commands(scaled: np.ndarray) -> np.ndarray:
                a = scaled.astype(np.float64)
                return np.minimum(np.maximum(a, -1.0), 1.0) * limits

            new, commands, plans, sent, guarded = guard_packets(
                host, raw.astype(np.float32), commands, plans, sent,
                lambda c, p: certify_packets(rule, host, c, p, margin, memory, times, scene_size=n,
                                             tracking=tracking), to_commands)
            raw = np.where(guarded[:, None], new.astype(np.float64), raw)
            infos["delay_guard"] = guarded
            memory.record(times, single_arc(commands) if plans is None else plans, sent.times)
        elif host.certifies_timing:
            # a rule that does not certify delay or inertia: at least the window dt + D' (as the shield)
            sent = replace(sent, times=np.maximum(sent.times, host.dt + host.effect_delay))
        if sent.report is not None:
            # the kernel names limiters by global row; each copy's infos name its own robots
            limiter = sent.limiter
            infos["safe_time_limiter"] = np.where(limiter >= 0, limiter % n, limiter)
        return raw, np.array(sent.times, dtype=float), plans, infos

    def _shield_zero(self) -> dict:
        if self.shield is None:
            return {}
        m = self.num_envs * self.n_robots
        return {"filter_active": np.zeros(m, dtype=bool), "filter_correction": np.zeros(m),
                "filter_failed": np.zeros(m, dtype=bool), "filter_recovering": np.zeros(m, dtype=bool),
                "safe_time_limiter": np.full(m, -1, dtype=np.intp), "delay_guard": np.zeros(m, dtype=bool)}

    # ------------------------------------------------------------------ outputs
    def _observations(self) -> np.ndarray:
        obs = self._sensing.observe(self._tracked, self._tracked_vel, self._sent_commands, self._sent_safe_times,
                                    self._wp_ahead, scene_size=self.n_robots)
        return obs.reshape(self.num_envs, self.n_robots, -1)

    def _infos(self, new_contacts: np.ndarray, clipped: np.ndarray, shield: dict) -> dict:
        b, n = self.num_envs, self.n_robots
        c, t = self._metrics.counts, self._metrics.times
        # channel truth: this period's packet's delay (inf: lost), as the single env
        delay = self._delay if self._delayed else np.where(self._link, 0.0, np.inf)
        out = {"link": self._link, "delay": delay,
               "mode": self._modes, "safe_time": self._sent_safe_times,
               "collisions": c["collisions"], "wall_collisions": c["wall_collisions"],
               "collisions_open_loop": c["collisions_open_loop"], "cost": new_contacts, "clipped": clipped,
               "waypoints": c["waypoints"], "stops": c["stops"], "outage_time": t["outage_time"],
               "open_loop_time": t["open_loop_time"], "moving_outage_time": t["moving_outage_time"]}
        if self.shield is not None:
            out["shield_fallback"] = np.full((b, n), self.shield.fallback_name)
            out.update(shield)
        return {key: (value.reshape(b, n).copy() if value.ndim == 1 else value) for key, value in out.items()}

    def close(self) -> None:
        self.single.close()


def _restart_firmware(state: firmware.FirmwareState, rows: np.ndarray) -> firmware.FirmwareState:
    """``state`` with ``rows`` back to "nothing received" (a copy's new episode)."""
    command, safe_time, stamp = state.command.copy(), state.safe_time.copy(), state.stamp.copy()
    command[rows] = 0.0
    safe_time[rows] = 0.0
    stamp[rows] = -np.inf
    plan = None
    if state.plan is not None:  # the rows hold the plan of "nothing received": [[0, 0, inf]]
        plan = state.plan.copy()
        plan[rows] = 0.0
        plan[rows, 0, 2] = np.inf
    in_flight = None
    if state.in_flight is not None:  # nothing in flight for the rows (empty slots: never taken into use)
        f = state.in_flight
        arrival, f_stamp, f_safe, f_plan = f.arrival.copy(), f.stamp.copy(), f.safe_time.copy(), f.plan.copy()
        arrival[rows] = np.inf
        f_stamp[rows] = -np.inf
        f_safe[rows] = 0.0
        f_plan[rows] = 0.0
        in_flight = firmware.InFlight(arrival, f_stamp, f_safe, f_plan)
    velocity = None
    if state.velocity is not None:  # standing still (inertia)
        velocity = state.velocity.copy()
        velocity[rows] = 0.0
    return firmware.FirmwareState(command, safe_time, stamp, plan, in_flight, velocity)


def vector_env(num_envs: int, **kwargs: Any) -> PatrolVectorEnv:
    """:class:`PatrolVectorEnv`; the arguments are those of ``patrol_v0.parallel_env`` plus
    ``fallback``, ``filter``, ``margin``, ``filter_params``, ``plan_horizon``, ``planner``
    (as ``SafeTimeShield``)."""
    return PatrolVectorEnv(num_envs, **kwargs)
