"""Robot-side firmware: the motion strategy of thesis section 4.3 with the timing of E9 in docs/errata.md.

Each robot keeps the last packet ``(v, omega, safe_time)`` it *received* and its stamp
``t_k``. Every host period ``[t, t + dt)`` is split into ``substeps`` physics sub-steps of
``h = dt / substeps``; sub-step ``s`` covers ``[t + s h, t + (s + 1) h)``. One mechanism
serves every fallback (the host only changes the safe time it writes, docs/errata.md):

==========================  ==================================================================
case (robot i, period t)    what it executes during sub-step s, and its mode
==========================  ==================================================================
packet of t received        ``c_i(t) = 1`` (Eq 42): the new command, every sub-step,
                            ``CLOSED_LOOP``
packet lost, last received  the last received command iff
packet stamped t_k          ``t + (s + 1) h <= t_k + safe_time`` (``OPEN_LOOP``), else 0
                            (``STOPPED``): it stops at the sub-step boundary at or before
                            ``t_k + safe_time``, never after (E9)
never received a packet     0, ``STOPPED``
==========================  ==================================================================

So in a lost period the robot moves for exactly ``clip(floor((t_k + safe_time - t) / h),
0, substeps)`` sub-steps, then stops for the rest of the period; ``safe_time = 0`` (the
"stop" fallback) stops at once on the first loss, ``inf`` ("hold") runs until the link
returns. The period ``[t_k, t_k + dt)`` of the last received packet itself is ordinary
closed-loop motion (E9); the safe time counts from ``t_k``, as in Theorem 3, so the robot
runs its last command until ``max(t_k + dt, t_k + safe_time)`` (rounded down to a sub-step).
The comparison allows a relative slack of ``1e-9 (|t| + h)`` seconds so that float
rounding of ``t_k + safe_time`` (e.g. ``0.2 + 0.1`` vs ``0.3``) does not cost a sub-step.

=====================  ======================================================================
argument               meaning
=====================  ======================================================================
``state``              :class:`FirmwareState`: last received ``command (N, 2)`` [v, omega],
                       ``safe_time (N,)`` seconds (>= 0, may be inf), ``stamp (N,)`` (-inf if
                       nothing received yet)
``packets (N, 3)``     this period's packets ``[v, omega, safe_time]`` as sent by the host
``delivered (N,)``     bool, ``c_i(t)`` from the channel (:mod:`safetime_env.comms`)
``t, dt, substeps``    period start ``t = k dt`` (s), period (s), physics sub-steps per period
returns                ``(new_state, sub_commands (substeps, N, 2), sub_modes (substeps, N)
                       int8)``; ``sub_modes[-1]`` (:func:`mode_at_end`) is the mode after the
                       period
=====================  ======================================================================

Mode codes: ``CLOSED_LOOP = 0``, ``OPEN_LOOP = 1``, ``STOPPED = 2`` (``MODE_NAMES``).

Plans (issue 15)
================

A packet may carry a *plan* instead of one command: ``plans (N, K, 3)``, arcs ``[v, omega,
duration]`` (:mod:`safetime_env.plans`) run one after the other from the packet's stamp,
after which the robot stands still. The timing above is unchanged; only *what* a moving
robot runs changes: during sub-step ``s`` of period ``t`` it runs the arc active at the
sub-step's start ``tau = t + s h - t_k`` (time since the stamp of the packet it holds),
i.e. arc ``k`` with ``start_k <= tau < end_k`` (the same rounding slack), and ``[0, 0]``
after the plan's end. A boundary inside a sub-step takes effect at the next sub-step's
start, so hosts send boundaries on the sub-step grid (the shield does): then the path run
is the path certified. A lost robot whose plan has ended is ``STOPPED`` (it stands still
before its deadline). A single command is the plan ``[[v, omega, inf]]``; without plans
(``plans=None`` and a state that holds none) :func:`step` is the v0 code, bit for bit.

Delay (E11, issue 14)
=====================

With ``max_delay = D > 0`` (the scenario's bound, known to host and robot) a packet stamped
``t_k`` arrives ``d`` seconds later (``delay=``, the channel's truth, ``inf`` if lost); one
that would arrive after ``t_k + D`` is lost (the firmware drops it). A packet takes effect
at the first sub-step start at or after its arrival, if its stamp is newer than that of
the packet in use, else it is discarded (jitter above the host period reorders packets:
the newest stamp wins). Packets still in flight at the end of a period wait in
:class:`InFlight`. The packet in use, stamped ``t_k`` with safe time ``S``, is run during
sub-step ``s`` iff the sub-step ends by ``t_k + max(S, dt + D')`` (the same rounding slack):

* ``CLOSED_LOOP`` while the sub-step ends by ``t_k + dt + D'``, ``D'`` = D rounded up to
  the sub-step grid (:func:`effective_delay`): the latest time at which the next packet
  can take effect, so a robot whose packets all arrive never stutters;
* ``OPEN_LOOP`` after that, up to ``t_k + S``: the safe time still counts from the stamp;
* ``STOPPED`` after that, after its plan's end (plans: arcs by time since the stamp, as
  above), and before any packet has taken effect.

With ``D = 0`` and every delay 0 this is the rule above (a delivered packet runs its whole
period closed-loop; a lost one's predecessor runs until ``t_k + S``); ``step`` keeps the v1
code for ``delay=None``, bit for bit. What the host must certify so that this is safe (the
path runs the old packet for up to ``D``, then the new one from a pose it does not know
exactly) is :mod:`safetime_env.delay`.

Strict deadlines
================

``closed_loop=False`` drops the closed-loop window: the packet in use runs exactly until
``t_k + S`` (still by sub-steps, never after), however soon that is, and the modes are as
above (``CLOSED_LOOP`` up to ``t_k + dt + D'``). The env uses it whenever it models delay or
inertia: the host then certifies every motion (:mod:`safetime_env.delay`), and a host that
wants a robot to keep its command until the next packet (the ``stop`` fallback) sends at
least ``dt + D'``.

Inertia (E12, issue 14)
=======================

With ``accel=(a_max, alpha_max)`` (m/s^2, rad/s^2; ``None`` for no bound on that axis) the
robot cannot follow the commands above at once: they become its *targets*, and at each
sub-step start its velocity moves towards the target by at most ``a_max h`` and
``alpha_max h`` and is held for the sub-step (``FirmwareState.velocity``, zero at start).
So "stop" (after the deadline, after a plan, a zero packet) is a braking manoeuvre:
``sub_commands`` are the velocities run, ``sub_modes`` still say what the firmware asks
for (``STOPPED`` while it brakes). The host certifies the braking path
(:mod:`safetime_env.delay`). ``accel=None`` is the instant model, bit for bit.

Version history: v0 (initial); v1: plans in packets (``plans=``, ``FirmwareState.plan``);
v2: delay (``delay=``, ``max_delay=``, :class:`InFlight`, ``FirmwareState.in_flight``);
v3: inertia (``accel=``, ``FirmwareState.velocity``).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import cast

import numpy as np
from numpy.typing import ArrayLike

from ._checks import is_real
from .plans import as_plans, padded, single_arc

__all__ = [
    "CLOSED_LOOP",
    "OPEN_LOOP",
    "STOPPED",
    "MODE_NAMES",
    "TIME_RTOL",
    "FirmwareState",
    "InFlight",
    "initial_state",
    "step",
    "mode_at_end",
    "open_loop_remaining",
    "effective_delay",
]

CLOSED_LOOP = 0
OPEN_LOOP = 1
STOPPED = 2
MODE_NAMES = ("closed_loop", "open_loop", "stopped")
# step() computes the mode codes: [not delivered, delivered] minus 1 while open-loop.
_MODE_IF_DELIVERED = np.array([STOPPED, CLOSED_LOOP], dtype=np.int8)
assert STOPPED - OPEN_LOOP == 1

#: Relative slack (times ``|t| + h``) on the deadline comparison, for float rounding only.
TIME_RTOL = 1e-9


def _float_array(name: str, value: object, shape_desc: str, ndim: int, width: int | None = None) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a numeric array of shape {shape_desc}") from None
    if arr.ndim != ndim or (width is not None and arr.shape[-1] != width):
        raise ValueError(f"{name} must have shape {shape_desc}, got {arr.shape}")
    return arr


def _check_safe_time(name: str, s: np.ndarray) -> None:
    if np.isnan(s).any():
        raise ValueError(f"{name} contains NaN (safe times may be inf, never NaN)")
    if (s < 0).any():
        raise ValueError(f"{name} must be >= 0 seconds, got min {s.min()!r}")


@dataclass(frozen=True, eq=False)
class InFlight:
    """Packets sent but not yet in effect (delay), ``P`` slots per robot: ``arrival (N, P)``
    seconds (``inf``: an empty slot), ``stamp (N, P)`` (``-inf`` empty), ``safe_time (N, P)``,
    ``plan (N, P, K, 3)`` (a single command as ``[[v, omega, inf]]``). Made by :func:`step`."""

    arrival: np.ndarray
    stamp: np.ndarray
    safe_time: np.ndarray
    plan: np.ndarray

    @property
    def count(self) -> np.ndarray:
        """(N,) packets in flight per robot."""
        return np.isfinite(self.arrival).sum(axis=1)


@dataclass(frozen=True, eq=False)
class FirmwareState:
    """Per robot, the last *received* packet: ``command (N, 2)`` [v, omega] (finite),
    ``safe_time (N,)`` seconds (>= 0, may be inf), ``stamp (N,)`` its time ``t_k``
    (``-inf`` if none received yet). Arrays are copied and made read-only."""

    command: np.ndarray
    safe_time: np.ndarray
    stamp: np.ndarray
    #: ``None``: each robot runs ``command`` (v0); else (N, K, 3) the received plans,
    #: ``command`` their first arcs (see *Plans* in the module docstring).
    plan: np.ndarray | None = None
    #: packets in flight (delay); ``None``: none (always, without delay)
    in_flight: InFlight | None = None
    #: (N, 2) the velocity ``[v, omega]`` run in the last sub-step (inertia); ``None``:
    #: the instant model (the command is the velocity)
    velocity: np.ndarray | None = None

    def __post_init__(self) -> None:
        command = _float_array("command", self.command, "(N, 2)", 2, 2)
        n = command.shape[0]
        safe_time = _float_array("safe_time", self.safe_time, f"({n},)", 1)
        stamp = _float_array("stamp", self.stamp, f"({n},)", 1)
        if safe_time.shape != (n,):
            raise ValueError(f"safe_time must have shape ({n},), got {safe_time.shape}")
        if stamp.shape != (n,):
            raise ValueError(f"stamp must have shape ({n},), got {stamp.shape}")
        if not np.isfinite(command).all():
            raise ValueError("command must be finite")
        _check_safe_time("safe_time", safe_time)
        if np.isnan(stamp).any() or (stamp == np.inf).any():
            raise ValueError("stamp must be finite, or -inf for 'nothing received'")
        fields = [("command", command), ("safe_time", safe_time), ("stamp", stamp)]
        if self.plan is not None:
            plan = as_plans(self.plan, n, name="plan")
            if not np.array_equal(plan[:, 0, :2], command):
                raise ValueError("command must be the first arc of each plan ([v, omega] of plan[:, 0])")
            fields.append(("plan", plan))
        for name, arr in fields:
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        if self.in_flight is not None:
            f = self.in_flight
            if not isinstance(f, InFlight):
                raise ValueError(f"in_flight must be an InFlight or None, got {type(f).__name__}")
            p = f.arrival.shape[1] if f.arrival.ndim == 2 else -1
            if (f.arrival.shape != (n, p) or f.stamp.shape != (n, p) or f.safe_time.shape != (n, p)
                    or f.plan.ndim != 4 or f.plan.shape[:2] != (n, p) or f.plan.shape[3] != 3):
                raise ValueError(f"in_flight arrays must have shapes ({n}, P) and ({n}, P, K, 3)")
        if self.velocity is not None:
            velocity = _float_array("velocity", self.velocity, f"({n}, 2)", 2, 2)
            if velocity.shape != (n, 2) or not np.isfinite(velocity).all():
                raise ValueError(f"velocity must be a finite ({n}, 2) array, got shape {velocity.shape}")
            velocity.setflags(write=False)
            object.__setattr__(self, "velocity", velocity)

    @classmethod
    def _trusted(cls, command: np.ndarray, safe_time: np.ndarray, stamp: np.ndarray,
                 plan: np.ndarray | None = None, in_flight: InFlight | None = None,
                 velocity: np.ndarray | None = None) -> FirmwareState:
        """A state from arrays already known valid (fresh float arrays from :func:`step`):
        the public constructor's checks, skipped in the per-step hot path."""
        self = object.__new__(cls)
        for name, arr in (("command", command), ("safe_time", safe_time), ("stamp", stamp), ("plan", plan)):
            if arr is not None:
                arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "in_flight", in_flight)
        if velocity is not None:
            velocity.setflags(write=False)
        object.__setattr__(self, "velocity", velocity)
        return self

    @property
    def n_robots(self) -> int:
        return int(self.command.shape[0])

    @property
    def received(self) -> np.ndarray:
        """(N,) bool: the robot has received at least one packet."""
        return np.isfinite(self.stamp)


def initial_state(n: int) -> FirmwareState:
    """Nothing received yet: command 0, safe time 0, stamp -inf (robots stopped)."""
    if isinstance(n, bool) or not isinstance(n, numbers.Integral) or n < 0:
        raise ValueError(f"n must be a non-negative integer, got {n!r}")
    return FirmwareState(np.zeros((n, 2)), np.zeros(n), np.full(n, -np.inf))


def _deadline_substeps(state: FirmwareState, t: float, h: float, slack: float) -> np.ndarray:
    """(N,) float: whole sub-steps of length h from t to each robot's open-loop deadline
    ``stamp + safe_time`` (floored, >= 0; inf for 'hold'; 0 if nothing received)."""
    remaining = np.where(state.received, state.stamp + state.safe_time - t, -np.inf)
    return np.maximum(np.floor((remaining + slack) / h), 0.0)


_SUB_STEP_ENDS: dict[int, np.ndarray] = {}


def _sub_step_ends(substeps: int) -> np.ndarray:
    """``[[1], [2], ..., [substeps]]`` (float): sub-step s ends ``s + 1`` sub-steps in."""
    ends = _SUB_STEP_ENDS.get(substeps)
    if ends is None:
        ends = _SUB_STEP_ENDS[substeps] = np.arange(1.0, substeps + 1.0)[:, None]
        ends.setflags(write=False)
    return ends


def step(state: FirmwareState, packets: ArrayLike, delivered: ArrayLike, t: float | np.ndarray, dt: float,
         substeps: int, *, plans: ArrayLike | None = None, delay: ArrayLike | None = None,
         max_delay: float = 0.0, accel: tuple[float | None, float | None] | None = None,
         closed_loop: bool = True, check: bool = True) -> tuple[FirmwareState, np.ndarray, np.ndarray]:
    """Run one host period ``[t, t + dt)`` on every robot (see the module docstring).

    ``plans``: ``None`` (each packet's command ``packets[:, :2]``) or (N, K, 3), this
    period's plans, whose first arcs must be the packets' commands (*Plans* in the module
    docstring). ``delay``: ``None`` (packets arrive at their stamp: the v1 rule) or (N,)
    seconds after its stamp at which this period's packet arrives (``>= 0``, ``inf`` or any
    value where not ``delivered``); ``max_delay``: the bound D of *Delay* in the module
    docstring (``>= 0``; with ``delay=None`` it must be 0). ``accel``: ``None`` (instant)
    or ``(a_max, alpha_max)``, each ``> 0`` or ``None`` (*Inertia*). ``closed_loop=False``:
    a packet runs exactly until its stamp + safe time, with no closed-loop window (*Strict
    deadlines*; the delay path, delay 0 if ``delay=None``).
    Returns ``(new_state, sub_commands (substeps, N, 2), sub_modes (substeps, N) int8)``.
    ``check=False`` skips the argument checks, for callers whose arguments are valid by
    construction (the env: float (N, 3) packets with finite commands and safe times >= 0,
    a bool (N,) delivery, float times that only move forward, an int ``substeps``); ``t``
    may then also be an (N,) array of per-robot period starts (the vector env's copies
    restart at 0 on their own).
    """
    if not check:  # valid by construction: arrays already
        if accel is not None:
            return _with_inertia(state, accel, dt / substeps, step(
                _without_velocity(state), packets, delivered, t, dt, substeps, plans=plans, delay=delay,
                max_delay=max_delay, closed_loop=closed_loop, check=False))
        if delay is not None or state.in_flight is not None or not closed_loop:
            return _step_delayed(state, cast(np.ndarray, packets), cast(np.ndarray, delivered), t, dt, substeps,
                                 cast("np.ndarray | None", plans), cast("np.ndarray | None", delay), max_delay,
                                 closed_loop)
        return _step_trusted(state, cast(np.ndarray, packets), cast(np.ndarray, delivered), t, dt, substeps,
                             cast("np.ndarray | None", plans))
    if not isinstance(state, FirmwareState):
        raise ValueError(f"state must be a FirmwareState, got {type(state).__name__}")
    n = state.command.shape[0]
    try:
        packets = np.asarray(packets, dtype=float)  # read only: no copy needed
    except (TypeError, ValueError):
        raise ValueError(f"packets must be a numeric array of shape ({n}, 3)") from None
    if packets.shape != (n, 3):
        raise ValueError(f"packets must have shape ({n}, 3), got {packets.shape}")
    if not np.isfinite(packets[:, :2]).all():
        raise ValueError("packets [v, omega] must be finite")
    packet_safe = packets[:, 2]
    if not (packet_safe >= 0).all():  # False for NaN too: say which
        _check_safe_time("packets[:, 2] (safe_time)", packet_safe)
    delivered = np.asarray(delivered)
    if delivered.dtype != bool or delivered.shape != (n,):
        raise ValueError(f"delivered must be a bool array of shape ({n},), "
                         f"got {delivered.dtype} {delivered.shape}")
    if not is_real(t) or not math.isfinite(t):
        raise ValueError(f"t must be a finite number of seconds, got {t!r}")
    if not is_real(dt) or not math.isfinite(dt) or dt <= 0:
        raise ValueError(f"dt must be a finite number > 0, got {dt!r}")
    if isinstance(substeps, bool) or not isinstance(substeps, numbers.Integral) or substeps < 1:
        raise ValueError(f"substeps must be an integer >= 1, got {substeps!r}")
    t, dt, substeps = float(t), float(dt), int(substeps)
    stamp = state.stamp
    if (stamp > t).any():
        raise ValueError(f"state holds a packet stamped after t={t!r} "
                         f"(max stamp {stamp.max()!r}); t must not go backwards")
    if plans is not None:
        plans = as_plans(plans, n, name="plans")
        if not np.array_equal(plans[:, 0, :2], packets[:, :2]):
            raise ValueError("plans[:, 0, :2] (each plan's first arc) must be the packets' commands "
                             "packets[:, :2]")
    if not is_real(max_delay) or not math.isfinite(max_delay) or max_delay < 0:
        raise ValueError(f"max_delay must be a finite number of seconds >= 0, got {max_delay!r}")
    max_delay = float(max_delay)
    if accel is not None:
        if not isinstance(accel, tuple) or len(accel) != 2:
            raise ValueError(f"accel must be None or a pair (a_max, alpha_max), got {accel!r}")
        for name, value in zip(("a_max", "alpha_max"), accel):
            if value is not None and (not is_real(value) or not math.isfinite(value) or value <= 0):
                raise ValueError(f"accel: {name} must be None or a finite number > 0, got {value!r}")
        return _with_inertia(state, accel, dt / substeps, step(
            _without_velocity(state), packets, delivered, t, dt, substeps, plans=plans, delay=delay,
            max_delay=max_delay, closed_loop=closed_loop, check=True))
    if delay is None:
        if max_delay > 0:
            raise ValueError(f"max_delay={max_delay:g} needs delay= (the (N,) arrival delays of this period's "
                             "packets, e.g. zeros)")
        if state.in_flight is not None:
            raise ValueError("state holds packets in flight: pass delay= (zeros if none are late)")
        if closed_loop:
            return _step_trusted(state, packets, delivered, t, dt, substeps, plans)
        return _step_delayed(state, packets, delivered, t, dt, substeps, plans, None, max_delay, False)
    delay_arr = _float_array("delay", delay, f"({n},)", 1)
    if delay_arr.shape != (n,):
        raise ValueError(f"delay must have shape ({n},), got {delay_arr.shape}")
    sent = delay_arr[delivered]
    if np.isnan(sent).any() or (sent < 0).any():
        raise ValueError("delay of a delivered packet must be >= 0 seconds (inf: it never arrives), got "
                         f"min {np.nanmin(sent) if sent.size else 0.0!r} or NaN")
    return _step_delayed(state, packets, delivered, t, dt, substeps, plans, delay_arr, max_delay, closed_loop)


def _open_loop_modes(state: FirmwareState, delivered: np.ndarray, t: float | np.ndarray, h: float,
                     substeps: int) -> tuple[np.ndarray, np.ndarray, float | np.ndarray]:
    """The timing both step paths share: ``(open_loop (substeps, N), modes (substeps, N)
    int8, slack)``, the sub-steps each lost robot still runs before its deadline, the modes,
    and the rounding slack of the comparison (s)."""
    # Sub-step s runs open-loop iff s < floor(x) with x = (t_k + safe_time - t + slack) / h
    # (the _deadline_substeps count), i.e. iff s + 1 <= x: the same comparison without the
    # floor, and a robot that never received a packet (t_k = -inf: x = -inf, or nan if its
    # safe time is inf) fails it as it should.
    t_size = cast("float | np.ndarray", abs(t))  # (abs of the union is not inferred)
    slack = TIME_RTOL * (t_size + h)
    x = (state.stamp + state.safe_time - t + slack) / h
    open_loop = ~delivered & (_sub_step_ends(substeps) <= x)  # (substeps, N)
    # CLOSED_LOOP if delivered, else STOPPED, minus 1 (STOPPED -> OPEN_LOOP) while open-loop
    # (open_loop is False where delivered), in int8.
    modes = np.subtract(_MODE_IF_DELIVERED.take(delivered.view(np.int8)), open_loop.view(np.int8))
    return open_loop, modes, slack


def _step_trusted(state: FirmwareState, packets: np.ndarray, delivered: np.ndarray, t: float | np.ndarray,
                  dt: float, substeps: int, plans: np.ndarray | None = None,
                  ) -> tuple[FirmwareState, np.ndarray, np.ndarray]:
    """:func:`step` after its argument checks (``t`` a float or an (N,) array)."""
    if plans is not None or state.plan is not None:
        return _step_plans(state, packets, delivered, t, dt, substeps, plans)
    stamp = state.stamp
    packet_safe = packets[:, 2]
    h = dt / substeps
    open_loop, modes, _ = _open_loop_modes(state, delivered, t, h, substeps)

    # A delivered robot runs its new packet, an open-loop one its old command: either way
    # the command it holds after this period.
    new_command = np.where(delivered[:, None], packets[:, :2], state.command)
    moving = delivered | open_loop
    sub_commands = np.where(moving[..., None], new_command, 0.0)

    new_state = FirmwareState._trusted(
        new_command,
        np.where(delivered, packet_safe, state.safe_time),
        np.where(delivered, t, stamp),
    )
    return new_state, sub_commands, modes


def _as_plan_rows(commands: np.ndarray, plan: np.ndarray | None, width: int) -> np.ndarray:
    """(N, width, 3): ``plan`` padded with arcs of duration 0 (never active), or the single
    commands as ``[[v, omega, inf]]`` when there is no plan."""
    rows = single_arc(commands) if plan is None else plan
    out = np.zeros((commands.shape[0], width, 3))
    out[:, :rows.shape[1]] = rows
    return out


def _step_plans(state: FirmwareState, packets: np.ndarray, delivered: np.ndarray, t: float | np.ndarray,
                dt: float, substeps: int, plans: np.ndarray | None,
                ) -> tuple[FirmwareState, np.ndarray, np.ndarray]:
    """:func:`_step_trusted` for packets or states that hold plans: the same timing and
    modes, the command of each moving sub-step taken from the plan it runs."""
    stamp = state.stamp
    packet_safe = packets[:, 2]
    h = dt / substeps
    open_loop, modes, slack = _open_loop_modes(state, delivered, t, h, substeps)

    width = max(1 if p is None else p.shape[1] for p in (plans, state.plan))
    new_plan = np.where(delivered[:, None, None], _as_plan_rows(packets[:, :2], plans, width),
                        _as_plan_rows(state.command, state.plan, width))
    new_stamp = np.where(delivered, t, stamp)
    # time since the stamp at each sub-step's start, and the arc active then
    tau = (t - new_stamp) + (_sub_step_ends(substeps) - 1.0) * h        # (substeps, N)
    ends = np.cumsum(new_plan[:, :, 2], axis=1)                          # (N, K)
    arc = np.count_nonzero(ends[None, :, :] <= (tau + slack)[:, :, None], axis=2)  # (substeps, N)
    running = arc < width
    rows = np.arange(new_plan.shape[0])[None, :]
    arc_commands = new_plan[rows, np.minimum(arc, width - 1), :2]       # (substeps, N, 2)
    moving = (delivered | open_loop) & running
    sub_commands = np.where(moving[..., None], arc_commands, 0.0)
    # a lost robot whose plan has ended stands still: STOPPED, as after its deadline
    modes = np.where(open_loop & ~running, np.int8(STOPPED), modes).astype(np.int8)

    new_state = FirmwareState._trusted(
        np.ascontiguousarray(new_plan[:, 0, :2]),
        np.where(delivered, packet_safe, state.safe_time),
        new_stamp,
        new_plan,
    )
    return new_state, sub_commands, modes


def effective_delay(max_delay: float, h: float) -> float:
    """The latest a packet can take effect after its stamp: ``max_delay`` rounded up to the
    sub-step grid ``h`` (a packet takes effect at the first sub-step start after its arrival),
    with the firmware's rounding slack. 0 for ``max_delay = 0``."""
    if max_delay <= 0:
        return 0.0
    return math.ceil(max_delay / h - TIME_RTOL * (1.0 + max_delay / h)) * h


def _step_delayed(state: FirmwareState, packets: np.ndarray, delivered: np.ndarray, t: float | np.ndarray,
                  dt: float, substeps: int, plans: np.ndarray | None, delay: np.ndarray | None,
                  max_delay: float, closed_loop: bool = True) -> tuple[FirmwareState, np.ndarray, np.ndarray]:
    """:func:`step` with delay (*Delay* in the module docstring), vectorized over robots and
    sub-steps: the candidates of each robot are the packet in use, those in flight and this
    period's; at each sub-step the newest stamp among those that have taken effect runs."""
    n = packets.shape[0]
    h = dt / substeps
    t_size = cast("float | np.ndarray", abs(t))
    slack = TIME_RTOL * (t_size + h)
    t_col = np.broadcast_to(np.asarray(t, dtype=float), (n,))
    if delay is None:
        delay = np.zeros(n)
    accepted = delivered & (delay <= max_delay + slack)
    fl = state.in_flight
    held_plan = single_arc(state.command) if state.plan is None else state.plan
    new_plan = single_arc(packets[:, :2]) if plans is None else plans
    width = max(held_plan.shape[1], new_plan.shape[1], 1 if fl is None else fl.plan.shape[2])
    # candidates (N, C): 0 the packet in use, then those in flight, then this period's
    parts_plan = [padded(held_plan, width)[:, None]]
    parts_stamp = [state.stamp[:, None]]
    parts_arrival = [np.full((n, 1), -np.inf)]
    parts_safe = [state.safe_time[:, None]]
    if fl is not None:
        parts_plan.append(padded(fl.plan, width))
        parts_stamp.append(fl.stamp)
        parts_arrival.append(fl.arrival)
        parts_safe.append(fl.safe_time)
    parts_plan.append(padded(new_plan, width)[:, None])
    parts_stamp.append(np.where(accepted, t_col, -np.inf)[:, None])
    parts_arrival.append(np.where(accepted, t_col + delay, np.inf)[:, None])
    parts_safe.append(packets[:, 2:3])
    c_plan = np.concatenate(parts_plan, axis=1)                  # (N, C, K, 3)
    c_stamp = np.concatenate(parts_stamp, axis=1)                # (N, C)
    c_arrival = np.concatenate(parts_arrival, axis=1)
    c_safe = np.concatenate(parts_safe, axis=1)
    # first sub-step whose start is at or after the arrival (-inf: in use already)
    slack_n = np.broadcast_to(np.asarray(slack, dtype=float), (n,))
    first = np.maximum(np.ceil((c_arrival - t_col[:, None] - slack_n[:, None]) / h), 0.0)
    s_idx = _sub_step_ends(substeps) - 1.0                       # (S, 1): s
    in_effect = first[None, :, :] <= s_idx[:, :, None]           # (S, N, C)
    chosen = np.argmax(np.where(in_effect, c_stamp[None], -np.inf), axis=2)  # (S, N): newest stamp
    rows = np.arange(n)[None, :]
    stamp = c_stamp[rows, chosen]                                # (S, N)
    safe = c_safe[rows, chosen]
    plan = c_plan[rows, chosen]                                  # (S, N, K, 3)
    start = t_col[None, :] + s_idx * h                           # sub-step starts (S, N)
    end = t_col[None, :] + (s_idx + 1.0) * h
    slack_col = slack_n[None, :]
    received = np.isfinite(stamp)
    window = dt + effective_delay(max_delay, h)  # (the next packet takes effect by then)
    # strict deadlines (closed_loop=False): exactly the safe time, the host certified every motion
    in_window = received & (end <= stamp + (np.maximum(safe, window) if closed_loop else safe) + slack_col)
    closed = received & (end <= stamp + window + slack_col)
    if not closed_loop:
        closed &= in_window  # (stopped before its window: STOPPED)
    tau = start - stamp
    ends = np.cumsum(plan[..., 2], axis=2)                       # (S, N, K)
    arc = np.count_nonzero(ends <= (tau + slack_col)[..., None], axis=2)
    running = arc < width
    arc_commands = np.take_along_axis(plan[..., :2], np.minimum(arc, width - 1)[..., None, None],
                                      axis=2)[:, :, 0, :]        # (S, N, 2)
    moving = in_window & running
    sub_commands = np.where(moving[..., None], arc_commands, 0.0)
    modes = np.where(closed, np.int8(CLOSED_LOOP),
                     np.where(moving, np.int8(OPEN_LOOP), np.int8(STOPPED))).astype(np.int8)

    # after the period: the packet in use at its last sub-step; still in flight: what has
    # not taken effect yet and is newer than it (older ones will be discarded anyway)
    last = chosen[-1]
    r = np.arange(n)
    held_stamp = c_stamp[r, last]
    waiting = (first >= substeps) & np.isfinite(c_arrival) & (c_stamp > held_stamp[:, None])
    in_flight = None
    n_wait = waiting.sum(axis=1)
    if n_wait.any():
        p = int(n_wait.max())
        order = np.argsort(~waiting, axis=1, kind="stable")[:, :p]   # waiting ones first
        keep = np.take_along_axis(waiting, order, axis=1)
        in_flight = InFlight(
            np.where(keep, np.take_along_axis(c_arrival, order, axis=1), np.inf),
            np.where(keep, np.take_along_axis(c_stamp, order, axis=1), -np.inf),
            np.where(keep, np.take_along_axis(c_safe, order, axis=1), 0.0),
            np.where(keep[..., None, None], c_plan[r[:, None], order], 0.0),
        )
        for arr in (in_flight.arrival, in_flight.stamp, in_flight.safe_time, in_flight.plan):
            arr.setflags(write=False)
    held = c_plan[r, last]                                       # (N, K, 3)
    keep_plans = plans is not None or state.plan is not None or (fl is not None and fl.plan.shape[2] > 1)
    new_state = FirmwareState._trusted(
        np.ascontiguousarray(held[:, 0, :2]),
        c_safe[r, last].copy(),
        held_stamp.copy(),
        held if keep_plans else None,
        in_flight,
    )
    return new_state, sub_commands, modes


def _without_velocity(state: FirmwareState) -> FirmwareState:
    """The state the instant model steps (its velocity is :func:`_with_inertia`'s)."""
    if state.velocity is None:
        return state
    return FirmwareState._trusted(state.command, state.safe_time, state.stamp, state.plan, state.in_flight)


def _with_inertia(state: FirmwareState, accel: tuple[float | None, float | None], h: float,
                  stepped: tuple[FirmwareState, np.ndarray, np.ndarray],
                  ) -> tuple[FirmwareState, np.ndarray, np.ndarray]:
    """The instant model's sub-commands as targets, run with bounded acceleration
    (*Inertia* in the module docstring): one pass over the sub-steps, vectorized over robots."""
    new_state, targets, modes = stepped
    limit = np.array([math.inf if a is None else float(a) * h for a in accel])
    velocity = np.zeros((targets.shape[1], 2)) if state.velocity is None else state.velocity
    run = np.empty_like(targets)
    for s in range(targets.shape[0]):  # (a recurrence over the few sub-steps of one period)
        velocity = velocity + np.clip(targets[s] - velocity, -limit, limit)
        run[s] = velocity
    new_state = FirmwareState._trusted(new_state.command, new_state.safe_time, new_state.stamp, new_state.plan,
                                       new_state.in_flight, run[-1].copy())
    return new_state, run, modes


def mode_at_end(sub_modes: ArrayLike) -> np.ndarray:
    """(N,) int8: each robot's mode after the period, i.e. ``sub_modes[-1]``."""
    sub_modes = np.asarray(sub_modes)
    if sub_modes.ndim != 2 or sub_modes.shape[0] < 1:
        raise ValueError(f"sub_modes must have shape (substeps, N), got {sub_modes.shape}")
    return sub_modes[-1]


def open_loop_remaining(state: FirmwareState, t: float, h: float | None = None) -> np.ndarray:
    """(N,) seconds each robot would still move open-loop from time ``t`` if no further
    packet arrives: ``max(0, stamp + safe_time - t)`` (inf for 'hold'; 0 if nothing was
    received). With ``h`` (the sub-step) it is rounded down to whole sub-steps, exactly as
    :func:`step` executes it. Call it with the start of the coming period, e.g.
    ``open_loop_remaining(new_state, t + dt)`` after ``step(state, ..., t, dt, ...)``.
    """
    if not isinstance(state, FirmwareState):
        raise ValueError(f"state must be a FirmwareState, got {type(state).__name__}")
    if isinstance(t, bool) or not isinstance(t, numbers.Real) or not math.isfinite(t):
        raise ValueError(f"t must be a finite number of seconds, got {t!r}")
    t = float(t)
    if h is None:
        remaining = np.where(state.received, state.stamp + state.safe_time - t, 0.0)
        return np.maximum(remaining, 0.0)
    if (isinstance(h, bool) or not isinstance(h, numbers.Real) or not math.isfinite(h)
            or h <= 0):
        raise ValueError(f"h must be a finite number > 0, got {h!r}")
    h = float(h)
    n_move = _deadline_substeps(state, t, h, TIME_RTOL * (abs(t) + h))
    return np.where(np.isinf(n_move), np.inf, n_move * h)
