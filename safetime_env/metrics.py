"""The episode's counters behind the env's infos: contacts, waypoints, stop-and-go, outage
and open-loop times, per robot. Metrics may read the channel's truth (which packets
arrived); decisions may not (E7, docs/errata.md).

========================  =======================================================================
counter (per robot)       meaning
========================  =======================================================================
``collisions``            robot-robot contacts begun (each contact counts for both robots)
``wall_collisions``       robot-wall contacts begun
``collisions_open_loop``  contacts begun while this robot ran open-loop (Theorem 3 promises 0)
``waypoints``             waypoints reached
``stops``                 moving -> stopped transitions of the firmware (stop-and-go events)
``clipped_total``         actions clipped to the action box
``outage_time``           seconds without a packet
``open_loop_time``        seconds run open-loop
``moving_outage_time``    seconds moving while without a packet
========================  =======================================================================

One :class:`EpisodeCounters` serves one env or the robots of many copies (the vector env:
robot indices are global, copies reset on their own).

Version history: v0 (initial: out of ``patrol_v0``).
"""

from __future__ import annotations

import numpy as np

from .firmware import CLOSED_LOOP, OPEN_LOOP, STOPPED

__all__ = ["EpisodeCounters", "COUNTS", "TIMES"]

COUNTS = ("collisions", "wall_collisions", "collisions_open_loop", "waypoints", "stops", "clipped_total")
TIMES = ("outage_time", "open_loop_time", "moving_outage_time")


class EpisodeCounters:
    """Per-robot counters (``counts``, int64) and times (``times``, seconds) of ``n`` robots."""

    def __init__(self, n: int):
        self.counts = {key: np.zeros(n, dtype=np.int64) for key in COUNTS}
        self.times = {key: np.zeros(n) for key in TIMES}
        self.was_moving = np.zeros(n, dtype=bool)

    def reset(self, robots: slice | np.ndarray | None = None) -> None:
        """Zero every counter (of the listed robots only, e.g. a copy that starts over)."""
        rows = slice(None) if robots is None else robots
        for values in (*self.counts.values(), *self.times.values()):
            values[rows] = 0
        self.was_moving[rows] = False

    def count_contacts(self, robot_robot: np.ndarray, robot_wall: np.ndarray, sub_modes: np.ndarray) -> np.ndarray:
        """Add the contact begin events ``robot_robot`` (K, 3) ``[i, j, s]`` and ``robot_wall``
        (K, 3) ``[i, m, s]`` (``s`` the sub-step; ``sub_modes`` (S, N) the firmware's modes
        then); returns the new contacts of each robot this step (N,) float."""
        new = np.zeros(self.was_moving.shape[0])
        c = self.counts
        if len(robot_robot):
            i, j, s = robot_robot[:, 0], robot_robot[:, 1], robot_robot[:, 2]
            np.add.at(c["collisions"], i, 1)
            np.add.at(c["collisions"], j, 1)
            np.add.at(new, i, 1.0)
            np.add.at(new, j, 1.0)
            np.add.at(c["collisions_open_loop"], i, sub_modes[s, i] == OPEN_LOOP)
            np.add.at(c["collisions_open_loop"], j, sub_modes[s, j] == OPEN_LOOP)
        if len(robot_wall):
            i, s = robot_wall[:, 0], robot_wall[:, 2]
            np.add.at(c["wall_collisions"], i, 1)
            np.add.at(new, i, 1.0)
            np.add.at(c["collisions_open_loop"], i, sub_modes[s, i] == OPEN_LOOP)
        return new

    def update_motion(self, delivered: np.ndarray, sub_commands: np.ndarray, sub_modes: np.ndarray,
                      dt: float) -> None:
        """Outage, open-loop and moving times and stop-and-go events of one host period of
        ``dt`` seconds (``sub_commands`` (S, N, 2) and ``sub_modes`` (S, N) per sub-step)."""
        h = dt / sub_modes.shape[0]
        moving_sub = (sub_commands != 0.0).any(axis=2)  # (S, N)
        was_moving, self.was_moving = self.was_moving, moving_sub[-1]
        if delivered.all() and not (sub_modes != CLOSED_LOOP).any():
            # Nothing lost and every robot in closed loop (always so without delay: open loop
            # and stopping need a loss), so every increment below is 0 (and the times, >= 0,
            # are unchanged by + 0.0). Under delay a robot whose packet is still on its way may
            # run open loop or stop in a period whose packets all arrived: counted below.
            return
        lost = ~delivered
        times = self.times
        times["outage_time"] += lost * dt
        times["open_loop_time"] += (sub_modes == OPEN_LOOP).sum(axis=0) * h
        times["moving_outage_time"] += lost * moving_sub.sum(axis=0) * h
        # A stop-and-go event: the firmware halts a robot that was moving (loss of link).
        self.counts["stops"] += was_moving & (sub_modes[-1] == STOPPED)
