"""The clearance that covers tracking error, as it grows along a certified path.

The host certifies from tracked poses, each off by at most ``e_p = TRACKING_SIGMAS
tracking_noise`` in position (the error's length, :func:`safetime_env.sensing.track`) and
``e_h = TRACKING_SIGMAS heading_noise`` in heading. Robot i's true open-loop path is its
nominal one moved by the position error and turned by the heading error about its start,
and a point the robot reaches within ``mu`` seconds (braking included) lies within ``v_i mu
+ d_b`` of that start (``v_i`` its top speed, ``d_b = v_i^2 / (2 a_max)`` its braking
distance, 0 in the instant model); a turn by ``e`` moves it by at most ``e`` times that. A
neighbour j's set, taken up to ``t_b = v_i / a_max + h`` later (the robot's braking time),
has radius at most ``v_j (mu + t_b)`` about j's position and turns with j's heading error.
So at ``mu`` seconds into the path the clearances

* from a robot:  ``2 e_p + e_h (v_i mu + d_b) + e_h v_j (mu + t_b)``
* from a wall:   ``e_p + e_h (v_i mu + d_b)``  (walls are where the map says)

cover the error; the kernel takes one clearance per robot for all its neighbours, so ``v_j``
is the team's fastest ``v_max`` (a mixed team's slower neighbours get the same).
:attr:`safetime_env.scenarios.Scenario.shield_margin` (v0 of the default
margin) is the first at ``mu = L`` for the fastest robot, used for every ``mu`` and for walls
too. The shield's default certifies it instead by levels ``T`` (the tube's of
:mod:`safetime_env.delay`, point 1: ``S = max_T min(S_T, T)``, each ``S_T`` with the
clearance at ``mu = T``), which grows the safe times where the error matters, short paths
next to a wall: on the testbed with 0.02 rad of heading noise the constant margin takes
0.144 m of its 0.16 m wall clearance from every path.

A :class:`TrackingMargin` splits the clearances as the kernel takes them: around the
robot's own path (pairs and walls) ``own_offset + own_growth mu``; round the neighbours' sets
(pairs only) ``set_offset + set_growth mu``.

Example::

    >>> from safetime_env import patrol_v0
    >>> env = patrol_v0.parallel_env(scenario="testbed", heading_noise=0.02)
    >>> _ = env.reset(seed=0)
    >>> margin = TrackingMargin.of(env.host_view())
    >>> bool(np.isclose(margin.pairs(3.0)[0], env.unwrapped.scenario.shield_margin))  # at mu = L
    True
    >>> round(float(margin.walls(0.5)[0]), 4)  # from a wall, half a second into the path
    0.012
    >>> exact = patrol_v0.parallel_env(scenario="testbed")
    >>> _ = exact.reset(seed=0)
    >>> TrackingMargin.of(exact.host_view()) is None  # exact tracking
    True
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .host import HostView
from .scenarios import TRACKING_SIGMAS

__all__ = ["TrackingMargin"]


@dataclass(frozen=True)
class TrackingMargin:
    """Clearances (m) at ``mu`` seconds into robot i's path: around its own path
    ``own_offset[i] + own_growth[i] mu``, round its neighbours' sets ``set_offset[i] +
    set_growth mu`` (module docstring)."""

    own_offset: np.ndarray
    own_growth: np.ndarray
    set_offset: np.ndarray
    set_growth: float

    @classmethod
    def of(cls, host: HostView) -> TrackingMargin | None:
        """The host's tracking error bound as clearances; None with exact tracking."""
        if host.tracking_noise <= 0.0 and host.heading_noise <= 0.0:
            return None
        n = host.n_robots
        e_p = TRACKING_SIGMAS * host.tracking_noise
        e_h = TRACKING_SIGMAS * host.heading_noise
        speed = np.broadcast_to(np.asarray(host.v_max, dtype=float), (n,))
        fastest = float(np.max(speed))
        if host.a_max is None:
            brake_distance = brake_time = np.zeros(n)
        else:
            brake_distance = speed ** 2 / (2.0 * host.a_max)
            brake_time = speed / host.a_max + host.dt / host.substeps
        return cls(own_offset=e_p + e_h * brake_distance, own_growth=e_h * speed,
                   set_offset=e_p + e_h * fastest * brake_time, set_growth=e_h * fastest)

    def walls(self, mu: float | np.ndarray) -> np.ndarray:
        """(N,) the clearance from walls at ``mu`` s, or (len(mu), N) for a 1-d ``mu``."""
        mu = np.asarray(mu, dtype=float)[..., None]
        return self.own_offset + self.own_growth * mu

    def pairs(self, mu: float | np.ndarray) -> np.ndarray:
        """(N,) the clearance from other robots at ``mu`` s, or (len(mu), N)."""
        mu = np.asarray(mu, dtype=float)[..., None]
        return self.walls(mu[..., 0]) + self.set_offset + self.set_growth * mu
