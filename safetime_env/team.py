"""Mixed teams: per-robot radius and speed limits.

``patrol_v0.parallel_env(..., team={"radius": [...], "v_max": [...], "w_max": [...]})``
gives robot ``i`` its own radius (m) and limits (m/s, rad/s); each list has ``n_robots``
finite positive numbers, any key may be left out to keep the scenario's value for every
robot, an unknown key is an error. :class:`Team` holds the three (N,) arrays.

What per-robot values mean elsewhere: the physics uses each robot's radius; actions are
``(v / v_max_i, omega / w_max_i)``; a robot's own velocity and command in its observation
are normalised by its own limits, a neighbour's velocity by the neighbour's; the safe-time
kernel builds each neighbour's reachable set from that neighbour's limits; the barrier
filter bounds each robot's command by its own. The scenario the env keeps is the team's
*bounding* scenario (:meth:`Team.bounding`: the largest radius and limits), so that every
derived distance (start spacing, neighbour range ``2 L v_max``, the shield's default
margin) is a sound bound for every robot.

Version history: v0 (initial).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ._checks import as_real_array
from .scenarios import Scenario

__all__ = ["TEAM_KEYS", "Team"]

TEAM_KEYS = ("radius", "v_max", "w_max")


@dataclass(frozen=True, eq=False)
class Team:
    """Per-robot ``radius``, ``v_max``, ``w_max``, each (N,) float (read-only arrays)."""

    radius: np.ndarray
    v_max: np.ndarray
    w_max: np.ndarray

    @classmethod
    def of(cls, scenario: Scenario, spec: Mapping[str, Any] | None) -> Team:
        """The team of ``scenario``'s ``n_robots`` robots: ``spec``'s lists where given,
        the scenario's scalars elsewhere (``spec=None``: a uniform team)."""
        n = scenario.n_robots
        if spec is None:
            spec = {}
        if not isinstance(spec, Mapping):
            raise ValueError(f"team must be a dict with keys among {TEAM_KEYS}, got {type(spec).__name__}")
        unknown = sorted(set(spec) - set(TEAM_KEYS))
        if unknown:
            raise ValueError(f"unknown team key(s) {unknown}; known: {list(TEAM_KEYS)}")
        values = {}
        for key in TEAM_KEYS:
            if key not in spec:
                values[key] = np.full(n, float(getattr(scenario, key)))
                continue
            a = as_real_array(f"team[{key!r}]", spec[key])
            if a.shape != (n,):
                raise ValueError(f"team[{key!r}] must have one value per robot ({n}), got shape {a.shape}")
            if not (np.isfinite(a).all() and (a > 0).all()):
                raise ValueError(f"team[{key!r}] must be finite and > 0, got {a.tolist()}")
            values[key] = a.astype(float)
        for a in values.values():
            a.setflags(write=False)
        return cls(**values)

    @property
    def uniform(self) -> bool:
        """All robots alike (then the env runs exactly as without a team)."""
        return all(bool((a == a[0]).all()) for a in (self.radius, self.v_max, self.w_max)) if len(self.radius) else True

    def bounding(self, scenario: Scenario) -> Scenario:
        """``scenario`` with the team's largest radius and limits (sound for every robot)."""
        if self.uniform and len(self.radius) and (
                self.radius[0], self.v_max[0], self.w_max[0]) == (scenario.radius, scenario.v_max, scenario.w_max):
            return scenario
        return scenario.replace(radius=float(self.radius.max()), v_max=float(self.v_max.max()),
                                w_max=float(self.w_max.max()))

    @property
    def limits(self) -> np.ndarray:
        """(N, 2) ``[v_max, w_max]`` per robot."""
        return np.stack((self.v_max, self.w_max), axis=1)
