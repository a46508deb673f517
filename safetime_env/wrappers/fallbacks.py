"""The shield's fallbacks: what safe time the host writes into each packet.

The robot side is one mechanism (run the last received command until its safe time has
passed, then stop, :mod:`safetime_env.firmware`); a fallback is only the rule for the safe
time sent. Each rule is a small frozen object with one method, ``packets(host, commands,
margin)``, returning :class:`PacketTimes`: the times and, for the picture, what limits
them.

==========================  ======================  ===============================================
rule                        ``make_fallback(...)``  safe time in the packet
==========================  ======================  ===============================================
:class:`CertifiedFallback`  ``"safe_time"``         the certified kernel (corrected ellipse ∩ reach
                                                    disc, radii and ``margin``, walls): never late
:class:`ThesisFallback`     ``"thesis"``            the method as printed (unsound; ablations)
:class:`StopFallback`       ``"stop"``              0: stop at the first lost packet
:class:`HoldFallback`       ``"hold"``              infinity: run on until the link returns
:class:`TimeoutFallback`    a number of seconds     that fixed timeout (ROS 2's diff_drive: 0.5 s)
==========================  ======================  ===============================================

Under packet delay (a host view with ``max_delay > 0``) the shield hands the kernel rules
the robots' :class:`~safetime_env.delay.Tube`: the certified rule then certifies the tube
round each path (:mod:`safetime_env.delay`), the others ignore it (delay-unaware baselines,
as ``CertifiedFallback(delay_aware=False)``, which sends the safe times of the packets as if
they took effect at their stamp).

Version history: v0 (initial: the shield's if/elif chain as strategies); v1: ``tube=``
(delay), ``certifies_delay``, ``CertifiedFallback(delay_aware=...)``; v2: ``certifies_tracking``
(the certified rule takes tracking error as tube widths, :mod:`safetime_env.tracking_margin`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from safetime_env._checks import as_real
from safetime_env.delay import Tube, tube_levels
from safetime_env.host import HostView
from safetime_env.render import Fallback as PictureFallback
from safetime_env.safetime import SafeTimeReport, safe_times_detailed

__all__ = ["FALLBACKS", "PacketTimes", "FallbackRule", "CertifiedFallback", "ThesisFallback",
           "StopFallback", "HoldFallback", "TimeoutFallback", "make_fallback"]

FALLBACKS = ("safe_time", "thesis", "stop", "hold")


@dataclass(frozen=True)
class PacketTimes:
    """What a fallback writes into one step's packets: ``times`` (N,) seconds (``inf``
    allowed); for the pictures and infos, ``limiter`` (N,) the limiting robot (-1 none, -2
    a wall), ``ellipses`` (N, 5) ``[cx, cy, a, b, angle]`` of the limiting neighbour's set
    (NaN rows: none) or None, ``limit_walls`` (N,) the limiting wall (-1 none) or None, and
    the kernel's ``report`` (None for constant rules)."""

    times: np.ndarray
    limiter: np.ndarray
    ellipses: np.ndarray | None = None
    limit_walls: np.ndarray | None = None
    report: SafeTimeReport | None = None


class FallbackRule:
    """A rule for the safe times a shield sends (see the module docstring)."""

    #: the name infos and tables use (``shield_fallback``)
    name: str = ""

    @property
    def picture(self) -> PictureFallback:
        """What the pictures say a robot does on loss (a rule of one's own: ``custom``)."""
        if self.name in FALLBACKS:
            return PictureFallback(self.name)
        return PictureFallback("custom", rule=self.name)

    #: the rule's safe times hold under delay when given the tube (the shield then guards
    #: the closed-loop window, :mod:`safetime_env.delay`)
    certifies_delay: bool = False

    #: the rule covers tracking error when handed it as tube widths (``margin = 0`` and
    #: :meth:`safetime_env.delay.Tube.with_tracking`: it reads ``Tube.widths``, the clearance
    #: round the neighbours' sets included); other rules get the constant margin
    #: (``Scenario.shield_margin``), so a rule of one's own stays as sound as it was
    certifies_tracking: bool = False

    def packets(self, host: HostView, commands: np.ndarray, margin: float,
                scene_size: int | None = None, tube: Tube | None = None) -> PacketTimes:
        """The safe times of the packets about to be sent with ``commands`` (N, 2), or
        with plans (N, K, 3) (:mod:`safetime_env.plans`);
        ``scene_size``: the host view holds independent copies of a scene of that many
        robots (the vector env), each to get what it would get alone; ``tube``: under
        delay, how far each robot's path may run from the one sent (rules that do not
        certify delay ignore it)."""
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


class _KernelFallback(FallbackRule):
    """The rules computed by the safe-time kernel (certified or as printed)."""

    method = "certified"

    def _report(self, host: HostView, commands: np.ndarray, margin: float, scene_size: int | None,
                own_margin: float | np.ndarray = 0.0, own_wall_margin: np.ndarray | None = None,
                own_time_shift: float | np.ndarray = 0.0, own_offset: np.ndarray | None = None,
                ) -> SafeTimeReport:
        # the host view and the shield's validated commands are valid by construction
        return safe_times_detailed(
            host.poses, commands, v_max=host.v_max, w_max=host.w_max, radius=host.radii,
            horizon=host.horizon, walls=host.walls, margin=margin, wall_radius=host.wall_radius,
            method=self.method, check=self.method == "thesis", scene_size=scene_size, own_margin=own_margin,
            own_wall_margin=own_wall_margin, own_time_shift=own_time_shift, own_offset=own_offset)

    def _variants_report(self, host: HostView, commands: np.ndarray, margin: float, scene_size: int | None,
                         own_margin: np.ndarray, own_time_shift: np.ndarray, own_offset: np.ndarray,
                         own_wall_margin: np.ndarray | None = None) -> SafeTimeReport:
        """The kernel on ``V`` variants of the scene at once (rows ``(V, N)`` of the own
        margins (``own_wall_margin``: at walls, None: the same) and time shifts, ``(V, N,
        2)`` of the offsets): the copies are independent
        scenes of one kernel call (``scene_size``), each getting exactly what it would get
        alone, for the price of one call's overhead. The report's rows are variant by
        variant, ``V N`` of them; limiters are this scene's indices."""
        n = host.n_robots
        size = n if scene_size is None else scene_size
        copies = own_margin.shape[0]

        def tile(x: float | np.ndarray) -> float | np.ndarray:
            return np.tile(x, copies) if isinstance(x, np.ndarray) else x

        offset = own_offset.reshape(-1, 2)
        report = safe_times_detailed(  # (commands (N, 2) or plans (N, K, 3))
            np.tile(host.poses, (copies, 1)), np.tile(commands, (copies,) + (1,) * (commands.ndim - 1)),
            v_max=tile(host.v_max), w_max=tile(host.w_max), radius=np.tile(host.radii, copies),
            horizon=host.horizon, walls=host.walls, margin=margin, wall_radius=host.wall_radius,
            method=self.method, check=False, scene_size=size, own_margin=own_margin.reshape(-1),
            own_wall_margin=None if own_wall_margin is None else own_wall_margin.reshape(-1),
            own_time_shift=own_time_shift.reshape(-1), own_offset=offset if offset.any() else None)
        shift = np.repeat(np.arange(copies) * n, n)
        return replace(report, limiter=np.where(report.limiter >= 0, report.limiter - shift, report.limiter))

    def _tube_report(self, host: HostView, commands: np.ndarray, margin: float, scene_size: int | None,
                     tube: Tube) -> SafeTimeReport:
        """The safe times of the tube (:mod:`safetime_env.delay`, point 1): per robot the
        best level ``max_l min(S_l, T_l)``, with that level's limiter (-1 if the level's
        own bound ``T_l`` is what limits)."""
        levels = tube_levels(host.dt + host.effect_delay, host.horizon)
        if not tube.grows:
            levels = levels[-1:]
        # braking (point 3 of safetime_env.delay; safetime_env.braking): the discs that hold
        # the braking path, each against each neighbour's set at the end of its stage (what it
        # can do while the robot brakes; walls stand still); from the nominal command once its
        # velocity is known (a single command after its ramp, ``settle``). Every level and
        # stage is a variant of one kernel call.
        n = host.n_robots
        stages = [] if tube.braking is None else [tube.braking]
        if tube.known_braking is not None and tube.settle is not None and np.isfinite(tube.settle).any():
            stages.append(tube.known_braking)
        if stages:
            radius = np.concatenate([st.radius for st in stages], axis=1).T           # (m, N)
            shift = np.concatenate([st.time for st in stages], axis=1).T
            offset = np.concatenate([st.offset for st in stages], axis=1).transpose(1, 0, 2)
        else:
            radius, shift, offset = np.zeros((1, n)), np.zeros((1, n)), np.zeros((1, n, 2))
        m, n_levels = radius.shape[0], len(levels)
        widths, wall_widths = tube.widths(levels)                                          # (L, N)
        report = self._variants_report(
            host, commands, margin, scene_size, (widths[:, None, :] + radius[None]).reshape(-1, n),
            np.broadcast_to(shift[None], (n_levels, m, n)).reshape(-1, n),
            np.broadcast_to(offset[None], (n_levels, m, n, 2)).reshape(-1, n, 2),
            None if wall_widths is widths else (wall_widths[:, None, :] + radius[None]).reshape(-1, n))
        times = report.times.reshape(n_levels, m, n)
        first = stages[0].n_stages if stages else 1
        # every stage of a bound must hold: its least time (the first such stage on ties)
        pick = np.argmin(times[:, :first], axis=1)                                        # (L, N)
        chosen = np.take_along_axis(times[:, :first], pick[:, None], axis=1)[:, 0]
        if len(stages) == 2:
            assert tube.settle is not None
            pick_known = first + np.argmin(times[:, first:], axis=1)
            known = np.take_along_axis(times, pick_known[:, None], axis=1)[:, 0]
            # braking from any mu before S_any is certified for any velocity, from any mu in
            # [settle, S_known] for the command's: together from any mu before the larger
            # when S_any reaches settle (the host may cut a packet short)
            take = (chosen >= tube.settle) & (known >= tube.settle) & (known > chosen)
            pick = np.where(take, pick_known, pick)
            chosen = np.where(take, known, chosen)
        capped_times = np.minimum(chosen, levels[:, None])
        level = np.argmax(capped_times, axis=0)                     # the best level (the first on ties)
        robots = np.arange(n)
        row = (level * m + pick[level, robots]) * n + robots       # the variant's row in the report
        capped = chosen[level, robots] > levels[level]
        return SafeTimeReport(
            capped_times[level, robots], np.where(capped, -1, report.limiter[row]),
            np.where(capped, -1, report.wall[row]), np.where(capped[:, None], np.nan, report.limiter_axes[row]),
            np.where(capped, np.nan, report.limiter_disc[row]), report.method, report.n_pairs, report.n_iterations)

    def packets(self, host: HostView, commands: np.ndarray, margin: float,
                scene_size: int | None = None, tube: Tube | None = None) -> PacketTimes:
        if tube is not None and self.certifies_delay and tube.any:
            report = self._tube_report(host, commands, margin, scene_size, tube)
        else:
            report = self._report(host, commands, margin, scene_size)
        limiter = report.limiter
        # the limiting neighbour's set [cx, cy, a, b, angle], centred on it, along its heading
        j = np.maximum(limiter, 0)
        ellipses = np.empty((host.n_robots, 5))
        ellipses[:, 0:2] = host.poses[j, :2]
        ellipses[:, 2:4] = report.limiter_axes
        ellipses[:, 4] = host.poses[j, 2]
        ellipses[limiter < 0] = np.nan
        return PacketTimes(report.times, limiter, ellipses, report.wall, report)


class CertifiedFallback(_KernelFallback):
    """The certified kernel; ``delay_aware=False`` ignores delay (a control for ablations
    and tests: unsound when packets are late)."""

    method = "certified"

    def __init__(self, delay_aware: bool = True) -> None:
        if not isinstance(delay_aware, bool):
            raise ValueError(f"delay_aware must be True or False, got {delay_aware!r}")
        self.delay_aware = delay_aware

    @property
    def name(self) -> str:  # type: ignore[override]
        return "safe_time" if self.delay_aware else "safe_time_delay_unaware"

    @property
    def certifies_delay(self) -> bool:  # type: ignore[override]
        return self.delay_aware

    @property
    def certifies_tracking(self) -> bool:  # type: ignore[override]
        return self.delay_aware  # (the tube's levels are what certify the growing clearance)

    @property
    def picture(self) -> PictureFallback:
        return PictureFallback("safe_time")

    def __repr__(self) -> str:
        return "CertifiedFallback()" if self.delay_aware else "CertifiedFallback(delay_aware=False)"


class ThesisFallback(_KernelFallback):
    """The printed method; it ignores radii and walls, so ``check`` runs (the thesis
    kernel's own validation: a baseline, off the hot path)."""

    name = "thesis"
    method = "thesis"


class _ConstantFallback(FallbackRule):
    value = 0.0

    def packets(self, host: HostView, commands: np.ndarray, margin: float,
                scene_size: int | None = None, tube: Tube | None = None) -> PacketTimes:
        n = host.n_robots
        return PacketTimes(np.full(n, self.value), np.full(n, -1, dtype=np.intp))


class StopFallback(_ConstantFallback):
    name = "stop"
    value = 0.0


class HoldFallback(_ConstantFallback):
    name = "hold"
    value = math.inf


@dataclass(frozen=True, repr=False)
class TimeoutFallback(_ConstantFallback):
    """A fixed timeout of ``seconds`` (finite, >= 0)."""

    seconds: float = 0.5

    def __post_init__(self) -> None:
        object.__setattr__(self, "seconds", as_real("fallback timeout", self.seconds, low=0.0))

    @property
    def name(self) -> str:  # type: ignore[override]
        return f"timeout_{self.seconds:g}s"

    @property
    def value(self) -> float:  # type: ignore[override]
        return self.seconds

    @property
    def picture(self) -> PictureFallback:
        return PictureFallback("timeout", self.seconds)

    def __repr__(self) -> str:
        return f"TimeoutFallback({self.seconds:g})"


_RULES = {"safe_time": CertifiedFallback, "thesis": ThesisFallback, "stop": StopFallback, "hold": HoldFallback}


def make_fallback(spec: str | float | FallbackRule) -> FallbackRule:
    """``"safe_time"``, ``"thesis"``, ``"stop"``, ``"hold"``, a timeout in seconds, or a
    rule (returned as is) -> the rule; anything else a ValueError naming ``fallback``."""
    if isinstance(spec, FallbackRule):
        return spec
    if isinstance(spec, str):
        if spec not in _RULES:
            raise ValueError(f"fallback must be one of {FALLBACKS} or a number of seconds, got {spec!r}")
        return _RULES[spec]()
    try:
        return TimeoutFallback(spec)
    except ValueError as err:
        raise ValueError(f"fallback must be one of {FALLBACKS} or a number of seconds >= 0: {err}") from None
