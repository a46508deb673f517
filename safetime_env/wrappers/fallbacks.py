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

Version history: v0 (initial: the shield's if/elif chain as strategies).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from safetime_env._checks import as_real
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

    def packets(self, host: HostView, commands: np.ndarray, margin: float,
                scene_size: int | None = None) -> PacketTimes:
        """The safe times of the packets about to be sent with ``commands`` (N, 2), or
        with plans (N, K, 3) (:mod:`safetime_env.plans`);
        ``scene_size``: the host view holds independent copies of a scene of that many
        robots (the vector env), each to get what it would get alone."""
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


class _KernelFallback(FallbackRule):
    """The rules computed by the safe-time kernel (certified or as printed)."""

    method = "certified"

    def packets(self, host: HostView, commands: np.ndarray, margin: float,
                scene_size: int | None = None) -> PacketTimes:
        # the host view and the shield's validated commands are valid by construction
        report = safe_times_detailed(
            host.poses, commands, v_max=host.v_max, w_max=host.w_max, radius=host.radii,
            horizon=host.horizon, walls=host.walls, margin=margin, wall_radius=host.wall_radius,
            method=self.method, check=self.method == "thesis", scene_size=scene_size)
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
    name = "safe_time"
    method = "certified"


class ThesisFallback(_KernelFallback):
    """The printed method; it ignores radii and walls, so ``check`` runs (the thesis
    kernel's own validation: a baseline, off the hot path)."""

    name = "thesis"
    method = "thesis"


class _ConstantFallback(FallbackRule):
    value = 0.0

    def packets(self, host: HostView, commands: np.ndarray, margin: float,
                scene_size: int | None = None) -> PacketTimes:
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
