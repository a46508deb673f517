"""Plans for packets: the host turns a planner's route ahead into the plan a packet carries.

A packet's plan (:mod:`safetime_env.plans`, arcs ``[v, omega, duration]``) starts with the
command of the period, for one host period ``dt``, and continues with a *planner*'s arcs
from where that command leads. :func:`build_plans` assembles it for the shield
(:class:`~safetime_env.wrappers.safety.SafeTimeShield` with ``plan_horizon > 0``):

1. ``start`` = the poses after running the commands for ``dt`` from the host's poses;
2. ``planner(host, start, plan_horizon - dt)`` -> (N, K, 3) arcs from ``start``, their
   ``v`` and ``omega`` clipped to each robot's limits (as the env clips actions: the other
   robots' safe times assume every robot keeps its limits);
3. the arcs' boundaries are moved to the firmware's sub-step grid (``h = dt /
   host.substeps``): each cumulative end is rounded to the nearest multiple of ``h``
   (the firmware switches arcs only at sub-step starts, so this is the plan it runs);
4. the plan is cut at ``plan_horizon`` (rounded down to the grid); after it the robot
   stands still.

Every step of it is exact arithmetic on the plan as sent, so the safe time the kernel
certifies for the returned plan is a certificate for what the firmware runs.

:data:`Planner` is the callback protocol; :meth:`safetime_env.agents.PatrolController.plan`
is the route-following one. :func:`remaining_plan` gives the rest of a plan after some
time (the renderer draws it from the robot's current pose).

Example::

    >>> import numpy as np
    >>> from safetime_env.planning import on_grid
    >>> on_grid(np.array([[[0.2, 0.0, 0.1], [0.2, 0.5, 0.26]]]), 0.05)[0, :, 2].round(3).tolist()
    [0.1, 0.25]

Version history: v0 (initial, issue 15).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .host import HostView
from .plans import as_plans
from .unicycle import arc_pose

__all__ = ["Planner", "build_plans", "cut_plans", "on_grid", "remaining_plan"]

#: ``planner(host, start, horizon) -> (N, K, 3)``: arcs ``[v, omega, duration]`` from the
#: poses ``start`` (N, 3), about ``horizon`` seconds in all (longer is cut, shorter ends
#: in a standstill).
Planner = Callable[[HostView, np.ndarray, float], np.ndarray]


def _with_ends(plans: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """A copy of ``plans`` (N, K, 3) whose arcs end at the cumulative times ``ends`` (N, K)
    (monotone; an arc after an infinite end gets duration 0: it is never reached)."""
    out = np.array(plans, dtype=float)
    starts = np.concatenate((np.zeros((out.shape[0], 1)), ends[:, :-1]), axis=1)
    with np.errstate(invalid="ignore"):  # inf - inf after an infinite arc
        durations = ends - starts
    out[:, :, 2] = np.where(np.isnan(durations), 0.0, durations)
    return out


def on_grid(plans: np.ndarray, h: float) -> np.ndarray:
    """``plans`` (N, K, 3) with every cumulative arc end rounded to the nearest multiple of
    ``h`` (durations stay >= 0: the ends are monotone; an arc may shrink to 0 and is then
    never run). Infinite durations stay infinite."""
    ends = np.cumsum(np.asarray(plans, dtype=float)[:, :, 2], axis=1)
    finite = np.isfinite(ends)
    return _with_ends(plans, np.where(finite, np.round(np.where(finite, ends, 0.0) / h) * h, np.inf))


def cut_plans(plans: np.ndarray, total: float | np.ndarray) -> np.ndarray:
    """``plans`` (N, K, 3) ending at ``total`` seconds (a number, or (N,) one per plan) at
    the latest (later arcs get duration 0)."""
    limit = np.asarray(total, dtype=float)
    return _with_ends(plans, np.minimum(np.cumsum(plans[:, :, 2], axis=1), limit[:, None] if limit.ndim else limit))


def build_plans(host: HostView, commands: np.ndarray, plan_horizon: float, planner: Planner) -> np.ndarray:
    """The packets' plans (N, 1 + K, 3): the commands (N, 2) for one period, then the
    planner's arcs (see the module docstring). A planner's output of the wrong shape or
    with bad values is a ValueError naming the planner."""
    dt = float(host.dt)
    h = dt / int(host.substeps)
    # (the shield refuses plan_horizon < dt: the period's own command is never cut short)
    total = max(np.floor(plan_horizon / h + 1e-9) * h, dt)
    n = host.n_robots
    first = np.empty((n, 1, 3))
    first[:, 0, :2] = commands
    first[:, 0, 2] = dt
    if total <= dt:
        return first
    start = arc_pose(host.poses, commands, dt)
    planned = planner(host, start, total - dt)  # a planner's own errors propagate as they are
    try:
        rest = as_plans(planned, n)
    except ValueError as err:
        raise ValueError(f"the planner {planner!r} returned a bad plan: {err}") from None
    # within each robot's limits, as the env clips actions: every other robot's safe time
    # assumes this one keeps them (its reachable set), and the margin a path <= v_max L
    limits = np.broadcast_to(host.limits, (n, 2))[:, None, :]
    rest[:, :, :2] = np.clip(rest[:, :, :2], -limits, limits)
    plans = np.concatenate((first, rest), axis=1)
    return cut_plans(on_grid(plans, h), total)


def remaining_plan(plans: np.ndarray, elapsed: np.ndarray) -> np.ndarray:
    """What is left of each plan (N, K, 3) ``elapsed`` (N,) seconds after its start: the
    arcs shortened from the front (finished ones get duration 0)."""
    ends = np.cumsum(np.asarray(plans, dtype=float)[:, :, 2], axis=1) - np.asarray(elapsed, dtype=float)[:, None]
    return _with_ends(plans, np.maximum(ends, 0.0))
