"""The host-side view of the testbed: everything the central host knows, nothing more (E7).

The host sees every robot through motion capture and remembers what it sent. It does
not know which packets arrived (UDP, no acknowledgement), so nothing here comes from
the channel's truth. Shields, barrier filters and centralized controllers read only this.

=====================  ==========  ======================================================
field                  shape       meaning
=====================  ==========  ======================================================
``agents``             (N,)        agent names, ``robot_0 ... robot_{N-1}``
``time``               scalar      stamp ``t_k`` of the packet about to be sent (s)
``dt``                 scalar      host period (s)
``poses``              (N, 3)      tracked ``[x, y, phi]`` at ``t_k`` (with tracking noise)
``velocities``         (N, 2)      ``[v, omega]`` estimated from the last two tracked poses
``last_commands``      (N, 2)      ``[v, omega]`` sent at ``t_(k-1)`` (zeros before the first)
``last_safe_times``    (N,)        safe times sent at ``t_(k-1)`` (s)
``radii``              (N,)        robot radii (m)
``walls``              (M, 2, 2)   static wall segments ``[[x0, y0], [x1, y1]]``
``bounds``             (4,)        ``xmin, ymin, xmax, ymax`` of the workspace
``v_max, w_max``       scalars     speed limits (m/s, rad/s); (N,) arrays for a mixed team
                                   (:mod:`safetime_env.team`), ``limits`` both as (N, 2)
``horizon``            scalar      L, the cap on safe times (s)
``routes``             (N, W, 2)   each robot's waypoint loop
``next_waypoint``      (N,)        index into ``routes`` of each robot's next waypoint
``tracking_noise``     scalar      std of the tracked position (m), a margin for shields
``heading_noise``      scalar      std of the tracked heading (rad), a margin for shields
``wall_radius``        scalar      half thickness of the walls (m): safe times and barriers
                                   keep ``r_i + wall_radius`` from each segment
``substeps``           int         the firmware's sub-steps per period: it switches a plan's
                                   arcs at sub-step starts (``dt / substeps`` grid)
``waypoint_radius``    scalar      a robot reaches its waypoint within this distance (m)
                                   (the env's rule; planners advance along the route by it)
``max_delay``          scalar      D, the packet delay bound (s, :mod:`safetime_env.delay`):
                                   a packet takes effect up to D after its stamp, or never
``a_max, alpha_max``   scalars     the robots' acceleration bounds (m/s^2, rad/s^2; None:
                                   no bound, the instant model): stopping is braking
=====================  ==========  ======================================================

Version history: v0 (initial); v1: :meth:`HostView.actions_to_commands` checks each action;
v2: per-robot limits (mixed teams), :attr:`HostView.limits`; v3: ``substeps``,
``waypoint_radius`` (for plans in packets); v4: ``max_delay``, ``a_max``, ``alpha_max``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from ._checks import as_real_array
from .scenarios import TRACKING_SIGMAS  # the bound on tracking error the host's margins assume

__all__ = ["HostView", "HostedEnv", "TRACKING_SIGMAS"]


@dataclass(frozen=True)
class HostView:
    agents: tuple[str, ...]
    time: float
    dt: float
    poses: np.ndarray
    velocities: np.ndarray
    last_commands: np.ndarray
    last_safe_times: np.ndarray
    radii: np.ndarray
    walls: np.ndarray
    bounds: np.ndarray
    v_max: float | np.ndarray
    w_max: float | np.ndarray
    horizon: float
    routes: np.ndarray
    next_waypoint: np.ndarray
    tracking_noise: float = 0.0
    heading_noise: float = 0.0
    wall_radius: float = 0.0
    substeps: int = 1
    waypoint_radius: float = 0.15
    max_delay: float = 0.0
    a_max: float | None = None
    alpha_max: float | None = None

    @property
    def n_robots(self) -> int:
        return len(self.agents)

    @property
    def effect_delay(self) -> float:
        """The latest a packet takes effect after its stamp (s): ``max_delay`` rounded up to
        the firmware's sub-step grid (:func:`safetime_env.firmware.effective_delay`)."""
        from .firmware import effective_delay

        return effective_delay(self.max_delay, self.dt / self.substeps)

    @property
    def certifies_timing(self) -> bool:
        """Delay or inertia: the shield certifies the tube and guards the closed-loop
        window (:mod:`safetime_env.delay`)."""
        return self.max_delay > 0 or self.a_max is not None or self.alpha_max is not None

    @property
    def targets(self) -> np.ndarray:
        """(N, 2) position of each robot's next waypoint."""
        return self.routes[np.arange(self.n_robots), self.next_waypoint]

    @property
    def limits(self) -> np.ndarray:
        """``[v_max, w_max]``: (2,) for a uniform team, (N, 2) per robot for a mixed one."""
        if np.ndim(self.v_max) == 0 and np.ndim(self.w_max) == 0:
            return np.array([self.v_max, self.w_max])
        v, w = np.broadcast_arrays(np.asarray(self.v_max, dtype=float), np.asarray(self.w_max, dtype=float))
        return np.stack((v, w), axis=-1)

    def commands_to_actions(self, commands: ArrayLike) -> dict[str, np.ndarray]:
        """``[v, omega]`` (N, 2) -> the env's normalized actions ``{agent: (v/v_max, omega/w_max)}``."""
        scaled = np.asarray(commands, dtype=np.float64) / self.limits
        scaled = np.clip(scaled, -1.0, 1.0).astype(np.float32)
        return {agent: scaled[i] for i, agent in enumerate(self.agents)}

    def actions_to_commands(self, actions: dict) -> np.ndarray:
        """The inverse of :meth:`commands_to_actions` (clipped to the limits), (N, 2); each
        action must be two real numbers of shape ``(2,)`` (a ValueError names the agent)."""
        rows = []
        for agent in self.agents:
            if agent not in actions:
                raise ValueError(f"missing action for {agent}")
            a = as_real_array(f"action of {agent}", actions[agent])
            if a.shape != (2,):
                raise ValueError(f"action of {agent} must have shape (2,), got {a.shape}")
            rows.append(a)
        return np.clip(np.stack(rows), -1.0, 1.0) * self.limits


if TYPE_CHECKING:  # (render imports nothing of the host; only the annotation needs it)
    from .render import Fallback


@runtime_checkable
class HostedEnv(Protocol):
    """What a host-side layer (the shield) may ask of the environment it wraps, and nothing
    more: the host's view, the validation of actions into commands, and the fields of the
    next packets the host writes. :class:`safetime_env.patrol_v0.PatrolEnv` implements it.

    ===========================  ==============================================================
    member                       meaning
    ===========================  ==============================================================
    ``possible_agents``          the agents' names, robot ``i`` at index ``i``
    ``host_view()``              a :class:`HostView` (E7: what the host knows)
    ``actions_to_commands(a)``   validate a full action dict -> ``(commands (N, 2), clipped (N,))``
    ``set_safe_times(...)``      the safe times (and their overlay, and ``plans``) of the NEXT
                                 packets only; ``check=False`` for arrays valid by construction
    ``render_title``             text the pictures append to their title
    ``render_fallback``          what the pictures say a robot does on loss
    ===========================  ==============================================================
    """

    possible_agents: list[str]
    render_title: str

    @property
    def render_fallback(self) -> Fallback: ...

    def host_view(self) -> HostView: ...

    def actions_to_commands(self, actions: Any) -> tuple[np.ndarray, np.ndarray]: ...

    def set_safe_times(self, safe_times: Any, ellipses: Any = None, limit_walls: Any = None, *,
                       plans: Any = None, check: bool = True) -> None: ...
