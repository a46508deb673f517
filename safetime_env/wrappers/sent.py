"""The shield's packets certified against what the host sent (``SafeTimeShield(neighbours="sent")``).

Each step, for every robot, the shield tries the packet of the policy's command (and the
planner's route after it, with ``plan_horizon``) and the same path driven slower
(:data:`SLOWER`: speeds times ``f``, durations over ``f``, so the curve is the same and
only its prefix is reached in the horizon), then the command's turn alone (in place for
one period, then standing), and sends the first whose safe time against
the commitments (:mod:`safetime_env.commitments`) covers at least the host period ``dt``
(the firmware runs a delivered packet for its whole period). A robot for which none does
gets the *continuation* of a commitment it may be running (nothing new is committed: the
invariant holds whatever the channel does). Infos: ``delay_guard`` is True for the robots
whose command was slowed or replaced by a continuation; ``safe_time_limiter`` the robot
that limits each safe time (-1 none, -2 a wall).

Refused with a ValueError naming the setting: tracking noise (the host would not know
where a robot is, so not which packet it runs), packet delay and inertia (the robot would
leave the predicted motion; :mod:`safetime_env.delay` certifies those against reachable
sets), and fallbacks other than ``safe_time``.

Version history: v0 (initial, issue 15).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from safetime_env.commitments import Commitments
from safetime_env.host import HostView
from safetime_env.plans import padded, single_arc
from safetime_env.safetime import safe_times_detailed

__all__ = ["NEIGHBOURS", "SLOWER", "SentChoice", "check_sent_setting", "make_commitments", "certify_against_sent"]

#: What a safe time assumes of the other robots: anywhere their limits allow (the thesis's
#: reachable sets), or only what the host sent them (commitments).
NEIGHBOURS = ("reachable", "sent")
#: The slower packets tried in turn: 1/f whole, so that the stretched arcs' ends stay on the
#: firmware's sub-step grid.
SLOWER = (0.5, 0.25, 0.1)


def check_sent_setting(env: object, fallback: str) -> None:
    """Refuse what ``neighbours="sent"`` cannot certify (see the module docstring)."""
    sc = env.scenario  # type: ignore[attr-defined]
    if fallback != "safe_time":
        raise ValueError(f"neighbours='sent' certifies safe times itself: it needs fallback='safe_time', "
                         f"got {fallback!r}")
    if sc.tracking_noise > 0 or sc.heading_noise > 0:
        raise ValueError(f"neighbours='sent' needs exact tracking (tracking_noise={sc.tracking_noise:g}, "
                         f"heading_noise={sc.heading_noise:g}): the host must see which packet a robot runs; "
                         "use neighbours='reachable'")
    channel = getattr(env, "channel", None)
    if sc.max_delay > 0 or sc.accel is not None or (channel is not None and channel.has_delay):
        raise ValueError("neighbours='sent' needs packets without delay and robots without inertia "
                         f"(max_delay={sc.max_delay:g}, accel={sc.accel}): the robot would leave the motion the "
                         "host predicts; use neighbours='reachable' (safetime_env.delay)")


def make_commitments(host: HostView, margin: float) -> Commitments:
    """The record for the host's scene: its grid, horizon, radii and limits."""
    n = host.n_robots
    return Commitments(n, dt=host.dt, substeps=host.substeps, horizon=host.horizon, radii=host.radii,
                       v_max=np.broadcast_to(np.asarray(host.v_max, dtype=float), (n,)),
                       w_max=np.broadcast_to(np.asarray(host.w_max, dtype=float), (n,)), margin=margin)


@dataclass(frozen=True)
class SentChoice:
    """The packets to send: ``actions`` (N, 2) float32, ``commands`` (N, 2), ``plans`` (N,
    K, 3) or None (single commands, none changed), ``times`` (N,), ``limiter`` (N,),
    ``changed`` (N,) bool (slowed or continued), ``continued`` (N,) bool."""

    actions: np.ndarray
    commands: np.ndarray
    plans: np.ndarray | None
    times: np.ndarray
    limiter: np.ndarray
    changed: np.ndarray
    continued: np.ndarray


def _stretch(plans: np.ndarray, factor: float, first: np.ndarray) -> np.ndarray:
    """``plans`` driven ``factor`` times as fast along the same curve, the first arc's
    command replaced by ``first`` (N, 2) (the float32 action's command)."""
    out = plans.copy()
    out[:, :, :2] *= factor
    out[:, :, 2] /= factor
    out[:, 0, :2] = first
    return out


def _rounds(near: np.ndarray) -> np.ndarray:
    """(N,) the round of each robot: one more than that of every robot of lower index it
    interacts with (``near`` (N, N)), so that two robots of one round never meet."""
    n = near.shape[0]
    lower = np.tril(near, -1)
    rounds = np.zeros(n, dtype=np.intp)
    for _ in range(n):  # (the longest chain of lower-index neighbours: a few passes)
        nxt = np.max(np.where(lower, rounds[None, :] + 1, 0), axis=1, initial=0)
        if np.array_equal(nxt, rounds):
            break
        rounds = nxt
    return rounds


def certify_against_sent(record: Commitments, host: HostView, actions: np.ndarray, commands: np.ndarray,
                         plans: np.ndarray | None, margin: float,
                         to_commands: Callable[[np.ndarray], np.ndarray]) -> SentChoice:
    """One step of the module docstring: observe, certify the options, choose, record.
    ``actions`` (N, 2) float32 of ``commands``; ``to_commands`` as the env turns actions
    into commands."""
    n = host.n_robots
    time = float(host.time)
    running = record.observe(time, host.poses)
    full = single_arc(commands) if plans is None else plans
    options, option_actions, option_commands = [full], [actions], [commands]
    # the slower options from the actions as the env clips them (|a| <= 1): the same curve
    within = np.clip(actions, -1.0, 1.0).astype(np.float32)
    for factor in SLOWER:
        scaled = (within * np.float32(factor)).astype(np.float32)
        first = to_commands(scaled)
        options.append(_stretch(full, factor, first))
        option_actions.append(scaled)
        option_commands.append(first)
    # last, the command's turn alone for one period, then standing: a robot that may stand
    # where it is may turn there too, and facing elsewhere its next command may be certified
    # (two robots that met head-on otherwise wait on each other for good)
    turn_actions = within * np.array([0.0, 1.0], dtype=np.float32)
    turn = np.zeros_like(full)
    turn[:, 0, :2] = to_commands(turn_actions)
    turn[:, 0, 2] = host.dt
    options.append(turn)
    option_actions.append(turn_actions)
    option_commands.append(turn[:, 0, :2])
    stacked = np.stack(options)                                             # (O, N, K, 3)
    n_opt = stacked.shape[0]
    # the walls: the certified kernel with each robot alone in its scene (no neighbours),
    # the robot's slack from its predicted motion included
    limits = np.broadcast_to(host.limits, (n, 2))
    walls = safe_times_detailed(
        np.tile(host.poses, (n_opt, 1)), stacked.reshape(n_opt * n, *stacked.shape[2:]),
        v_max=np.tile(limits[:, 0], n_opt), w_max=np.tile(limits[:, 1], n_opt),
        radius=np.tile(host.radii, n_opt), horizon=host.horizon, walls=host.walls, margin=margin + record.tolerance,
        wall_radius=host.wall_radius, check=False, scene_size=1).times.reshape(n_opt, n)
    # in rounds: each robot against every commitment, this step's packets of the robots
    # before it among those it may meet included (lower index first); in each round the
    # options in turn, each for the robots that none before it served
    path = record.sample(host.poses, stacked)
    rounds = _rounds(record.interacting(path))
    pick = np.full(n, -1)
    times = np.zeros(n)
    limiter = np.full(n, -1)
    out_actions = actions.copy()
    out_commands = np.array(commands, dtype=float)
    width = stacked.shape[2]
    out_plans = stacked[0].copy()
    continued = np.zeros(n, dtype=bool)
    for r in range(int(rounds.max()) + 1):
        undecided = rounds == r
        first_limiter = None
        for o in range(n_opt):
            cert = record.certify(time, host.poses, stacked[o:o + 1], walls=walls[o:o + 1], robots=undecided,
                                  path=path[o:o + 1])
            if first_limiter is None:
                first_limiter = cert.limiter[0]
            new = undecided & (cert.times[0] >= host.dt - 1e-9)
            pick[new] = o
            out_actions[new] = option_actions[o][new]
            out_commands[new] = option_commands[o][new]
            out_plans[new] = stacked[o, new]
            times[new] = cert.times[0, new]
            limiter[new] = cert.limiter[0, new]
            undecided &= ~new
            if not undecided.any():
                break
        cont = undecided
        if cont.any():
            assert first_limiter is not None
            continued |= cont
            arcs, left = record.continuation(time, running[cont])
            if arcs.shape[1] > width:
                width = arcs.shape[1]
                out_plans = padded(out_plans, width)
            trial = out_actions.copy()
            trial[cont] = np.clip(arcs[:, 0, :2] / limits[cont], -1.0, 1.0).astype(np.float32)
            arcs[:, 0, :2] = to_commands(trial)[cont]  # (the command the env makes of the action)
            out_actions = trial
            out_commands[cont] = arcs[:, 0, :2]
            out_plans[cont] = padded(arcs, width)
            times[cont] = left
            limiter[cont] = first_limiter[cont]
        record.record(time, host.poses, out_plans, times, (rounds == r) & ~cont)
    changed = pick != 0
    if plans is None and not changed.any():
        return SentChoice(out_actions, out_commands, None, times, limiter, changed, continued)
    return SentChoice(out_actions, out_commands, out_plans, times, limiter, changed, continued)
