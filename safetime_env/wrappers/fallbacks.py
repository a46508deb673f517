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
(delay), ``certifies_delay``, ``CertifiedFallback(delay_aware=...)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from safetime_env._checks import as_real
from safetime_env.braking import BrakingStages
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

    def _braking_report(self, host: HostView, commands: np.ndarray, margin: float, scene_size: int | None,
                        width: np.ndarray, stages: BrakingStages) -> SafeTimeReport:
        """The least over the braking stages (:mod:`safetime_env.braking`) of the safe time
        with each stage's disc round the tube (width ``width`` (N,)), its offset and its time
        shift; the limiter is the binding stage's."""
        best: SafeTimeReport | None = None
        for s in range(stages.n_stages):
            radius = width + stages.radius[:, s]
            offset = stages.offset[:, s]
            report = self._report(host, commands, margin, scene_size, radius, radius, stages.time[:, s],
                                  offset if offset.any() else None)
            best = report if best is None else _least(best, report)
        assert best is not None  # (a stage at least)
        return best

    def _tube_report(self, host: HostView, commands: np.ndarray, margin: float, scene_size: int | None,
                     tube: Tube) -> SafeTimeReport:
        """The safe times of the tube (:mod:`safetime_env.delay`, point 1): per robot the
        best level ``max_l min(S_l, T_l)``, with that level's limiter (-1 if the level's
        own bound ``T_l`` is what limits)."""
        levels = tube_levels(host.dt + host.effect_delay, host.horizon)
        if not tube.growth.any():
            levels = levels[-1:]
        # braking (point 3 of safetime_env.delay; safetime_env.braking): the discs that hold
        # the braking path, each against each neighbour's set at the end of its stage (what it
        # can do while the robot brakes; walls stand still); from the nominal command once its
        # velocity is known (a single command after its ramp, ``settle``)
        best: SafeTimeReport | None = None
        for level in levels:
            width = tube.offset + tube.growth * level
            if tube.braking is None:
                report = self._report(host, commands, margin, scene_size, width, width)
            else:
                report = self._braking_report(host, commands, margin, scene_size, width, tube.braking)
                if (tube.known_braking is not None and tube.settle is not None
                        and np.any((report.times >= tube.settle) & (report.times < level))):
                    known = self._braking_report(host, commands, margin, scene_size, width, tube.known_braking)
                    # braking from any mu before S_any is certified for any velocity, from any
                    # mu in [settle, S_known] for the command's: together from any mu before
                    # the larger when S_any reaches settle (the host may cut a packet short)
                    report = _greatest(report, known, (report.times >= tube.settle)
                                       & (known.times >= tube.settle))
            capped = report.times > level
            times = np.minimum(report.times, level)
            report = replace(report, times=times, limiter=np.where(capped, -1, report.limiter),
                             wall=np.where(capped, -1, report.wall),
                             limiter_axes=np.where(capped[:, None], np.nan, report.limiter_axes),
                             limiter_disc=np.where(capped, np.nan, report.limiter_disc))
            if best is None:
                best = report
                continue
            best = _greatest(best, report, np.ones(report.times.shape, dtype=bool))
        assert best is not None  # (there is always the horizon's level)
        return best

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


def _pick(a: SafeTimeReport, b: SafeTimeReport, take_b: np.ndarray) -> SafeTimeReport:
    """Per robot ``b``'s row where ``take_b``, else ``a``'s (the pairs counted in both)."""
    return SafeTimeReport(
        np.where(take_b, b.times, a.times), np.where(take_b, b.limiter, a.limiter),
        np.where(take_b, b.wall, a.wall), np.where(take_b[:, None], b.limiter_axes, a.limiter_axes),
        np.where(take_b, b.limiter_disc, a.limiter_disc), a.method, a.n_pairs + b.n_pairs,
        max(a.n_iterations, b.n_iterations))


def _least(a: SafeTimeReport, b: SafeTimeReport) -> SafeTimeReport:
    """Per robot the smaller safe time of two certificates that must both hold."""
    return _pick(a, b, b.times < a.times)


def _greatest(a: SafeTimeReport, b: SafeTimeReport, valid_b: np.ndarray) -> SafeTimeReport:
    """Per robot the larger safe time of two certificates either of which suffices (``b``
    only where ``valid_b``)."""
    return _pick(a, b, valid_b & (b.times > a.times))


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
