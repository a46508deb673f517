"""Packet-loss models for the host -> robot link (the simulated channel of thesis 4.6 / ch. 5).

Every host period ``k`` (time ``t = k * dt``) the host sends each robot one packet; a channel
model decides which arrive, i.e. the value of ``c_i(t_k)`` of Eq 42. All models share one
pure, vectorized interface (no per-robot Python loops, no global RNG)::

    state = model.reset(n_robots, rng)                  # initial conditions drawn from rng
    state, delivered = model.sample(state, k, t, dt, rng)   # delivered: (N,) bool
    state, delivered, delay = model.sample_delays(state, k, t, dt, rng)  # when model.has_delay

``rng`` is a ``np.random.Generator`` (the env's ``np_random``); ``state`` is a small frozen
dataclass that is never mutated (``sample`` returns a new one). Time-driven models need
``t`` non-decreasing across calls; Markov models step once per call and need consecutive
``k``. Channels are independent per robot unless the model says otherwise (``HostOutages``).

=================================================  ===========================================
model (``make_channel`` kind)                      loss process and formulas
=================================================  ===========================================
``Perfect()`` (``"perfect"``)                      every packet delivered
``Bernoulli(p)`` (``"bernoulli"``)                 each packet lost independently with prob
                                                   ``p``; loss runs are geometric, mean
                                                   ``1 / (1 - p)`` packets
``GilbertElliott(p, r, loss_good=0, loss_bad=1)``  two-state Markov chain per robot, one step
(``"gilbert_elliott"``; or ``mean_loss`` and       per period: ``P(G->B) = p``, ``P(B->G) = r``;
``mean_burst`` for the simple case)                the packet is lost with prob ``loss_good`` /
                                                   ``loss_bad`` of the state *after* this
                                                   period's transition. ``pi_B = p / (p + r)``;
                                                   stationary loss ``pi_G loss_good + pi_B
                                                   loss_bad`` (``= p / (p + r)`` in the simple
                                                   case); mean loss run ``P(L_k) / P(not L_(k-1),
                                                   L_k)`` (``= 1 / r`` in the simple case)
``RandomOutages(mean_gap, mean_duration)``         the thesis's failure injection ("random
(``"random_outages"``)                             times, random durations", 4.6): per robot,
                                                   alternating exponential connected gaps (mean
                                                   ``g`` s) and outages (mean ``d`` s); a packet
                                                   at ``t`` is lost iff ``t`` is in an outage
``HostOutages(mean_gap, mean_duration)``           the same process, one schedule for the whole
(``"host_outages"``)                               host: every robot loses every packet at once
``Scripted(schedule)`` (``"scripted"``)            ``schedule``: ``(robot, t_start, t_end)``;
                                                   robot's packets with ``t_start <= t < t_end``
                                                   are lost (``t`` read with a ``1e-9 (|t| +
                                                   dt)`` slack so ``3 * 0.3`` counts as 0.9).
                                                   Deterministic (tests, demos)
``Delay(mean, jitter=0)`` (``"delay"``)            netem ``delay``: loses nothing; each packet
                                                   arrives ``max(0, mean + jitter U(-1, 1))`` s
                                                   after its stamp (uniform jitter, so packets
                                                   overtake each other when ``2 jitter > dt``);
                                                   ``max_delay = mean + jitter``
``Compose(*models)`` (``"compose"``)               delivered iff every component delivers it
                                                   (independent draws); stationary loss
                                                   ``1 - prod_i (1 - loss_i)``; delay the sum
                                                   of the components' delays (netem stacking)
=================================================  ===========================================

Delay. ``sample_delays`` returns ``(state, delivered, delay)``: ``delay`` (N,) float, the
seconds from the packet's stamp ``t`` to its arrival, ``inf`` where the packet is lost (it
never arrives). The env calls it only when ``model.has_delay`` (``Delay``, or a ``Compose``
holding one); on any other model it draws exactly what ``sample`` draws and gives delay 0
where delivered. ``Delay.sample`` is a perfect link that draws nothing: the delay exists only
through ``sample_delays``, which draws ``rng.random(N)`` once per period when ``jitter > 0``
(nothing for a constant delay); a ``Compose`` samples its components in order from the same
``rng``. Reference: Linux ``tc-netem(8)``, ``delay TIME [JITTER]`` (netem's jitter is uniform,
as here, unless given a distribution table; its correlation, rate and reorder options are
not modelled).

Gilbert-Elliott ordering. Each period first draws the state transition, then the loss in the
new state, so with ``p = 1`` the first packet after a good period is already lost, and
``state.bad`` after ``sample`` is the state that produced this period's outcome. (The Linux
``sch_netem`` ``loss_gilb_ell`` draws its loss with the probability of the state *before*
the transition, i.e. the same chain read one period earlier. From a stationary start, which
``reset`` draws here, the two give loss sequences with the same distribution.)
``from_mean_loss_burst(m, b)`` solves the simple case: ``r = 1 / b``, ``p = r m / (1 - m)``;
feasible iff ``0 < m < 1``, ``b >= 1`` and ``p <= 1`` (``b >= m / (1 - m)``).

Outages. Exponential gaps and durations make the link a continuous-time Markov chain with
rates ``lam = 1/g`` (connected -> outage) and ``mu = 1/d`` (back). From a connected start
(``initial="connected"``, the default: failures are injected into a running system),
``P(outage at t) = lam/(lam + mu) (1 - exp(-(lam + mu) t))``, tending to the stationary
fraction ``d / (g + d)``; ``initial="stationary"`` starts in that distribution (the schedule's
time origin is ``t = 0``). Sampled every ``dt``, consecutive lost packets form runs of mean
``1 / (1 - a)``, ``a = pi_out + pi_conn exp(-(lam + mu) dt)`` (``mean_burst_packets(dt)``),
which tends to ``d / dt`` as ``dt -> 0``. Outages shorter than a period can fall between two
packets and then cost nothing, as on a real link.

``make_channel(spec)`` accepts ``None`` (``Perfect``: a perfect link, wherever a channel is
asked for), ``"default"`` (:data:`DEFAULT_CHANNEL`, the env's default dropout; resolved here
and nowhere else), a model, or a dict such as
``{"kind": "gilbert_elliott", "mean_loss": 0.3, "mean_burst": 10}`` or
``{"kind": "delay", "mean": 0.05, "jitter": 0.02}`` or
``{"kind": "compose", "models": [...]}``; ``model.to_dict()`` gives such a dict back, so
``make_channel(m.to_dict()) == m``. :data:`ChannelSpec` is the type of such an argument.

Size (about 800 lines): eight small models behind one base class, their states and the
spec factory; each model is 30-80 lines and the factory must know them all, so they live
together (a package of one file per model would hold more imports than code).

Version history: v0 (initial); v1: ``make_channel("default")``, :data:`DEFAULT_CHANNEL`,
:data:`ChannelSpec`; v2: delay (``Delay``, ``has_delay``, ``sample_delays``,
``sample_delays_copies``).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar, TypeAlias

import numpy as np

__all__ = [
    "DEFAULT_CHANNEL",
    "ChannelSpec",
    "ChannelModel",
    "Perfect",
    "Bernoulli",
    "GilbertElliott",
    "RandomOutages",
    "HostOutages",
    "Scripted",
    "Delay",
    "Compose",
    "MemorylessState",
    "GilbertElliottState",
    "OutageState",
    "ComposeState",
    "make_channel",
    "CHANNEL_KINDS",
]


# ----------------------------------------------------------------------------- validation
def _real(name: str, value: object, *, lo: float = -math.inf, hi: float = math.inf, lo_open: bool = False,
          hi_open: bool = False, finite: bool = True) -> float:
    """A real number in the given range, as float; ValueError naming ``name`` otherwise."""
    if type(value) is float:  # the per-step case; the ABC check below costs more than this
        x = value
    elif isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    else:
        x = float(value)
    if math.isnan(x) or (finite and not math.isfinite(x)):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if x < lo or (lo_open and x == lo) or x > hi or (hi_open and x == hi):
        lb = "(" if lo_open else "["
        rb = ")" if hi_open else "]"
        raise ValueError(f"{name} must be in {lb}{lo}, {hi}{rb}, got {value!r}")
    return x


def _check_rng(rng: object) -> None:
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")


def _check_n(n_robots: object) -> int:
    if isinstance(n_robots, bool) or not isinstance(n_robots, numbers.Integral) or n_robots < 0:
        raise ValueError(f"n_robots must be a non-negative integer, got {n_robots!r}")
    return int(n_robots)


# ----------------------------------------------------------------------------- states
@dataclass(frozen=True, eq=False)
class MemorylessState:
    """State of the models without memory (Perfect, Bernoulli, Scripted)."""

    n_robots: int


@dataclass(frozen=True, eq=False)
class GilbertElliottState:
    """``bad[i]``: robot i's chain is in the bad state (after the last sampled period);
    ``k``: the last sampled period (None before the first ``sample``)."""

    bad: np.ndarray
    k: int | None = None

    def __post_init__(self):
        bad = np.asarray(self.bad)
        if bad.dtype != bool or bad.ndim != 1:
            raise ValueError(f"bad must be a 1-D bool array, got {bad.dtype} {bad.shape}")
        object.__setattr__(self, "bad", bad)

    @property
    def n_robots(self) -> int:
        return int(self.bad.shape[0])


@dataclass(frozen=True, eq=False)
class OutageState:
    """Current (or next) outage ``[start, end)`` per schedule, and the last sampled time.

    ``start``/``end`` have shape (N,) for per-robot schedules and (1,) for a host schedule;
    ``start = -inf`` marks an outage already under way at the time origin.
    """

    n_robots: int
    start: np.ndarray
    end: np.ndarray
    t: float = -math.inf


@dataclass(frozen=True, eq=False)
class ComposeState:
    """The components' states, in order."""

    n_robots: int
    states: tuple


# ----------------------------------------------------------------------------- base
class ChannelModel:
    """Interface shared by all loss models (see the module docstring)."""

    kind: ClassVar[str] = ""
    _state_type: ClassVar[type] = MemorylessState

    def reset(self, n_robots: int, rng: np.random.Generator) -> Any:
        """Initial channel state for ``n_robots`` robots, drawn from ``rng``."""
        n = _check_n(n_robots)
        _check_rng(rng)
        return self._reset(n, rng)

    @property
    def has_delay(self) -> bool:
        """Whether the channel delays packets (then the env samples it with ``sample_delays``)."""
        return False

    def sample(self, state: Any, k: int, t: float, dt: float, rng: np.random.Generator) -> tuple[Any, np.ndarray]:
        """Delivery of the packets of period ``k`` (sent at ``t = k * dt``).

        Returns ``(new_state, delivered)`` with ``delivered`` a (N,) bool array.
        """
        k, t, dt = self._check_sample_args(state, k, t, dt, rng)
        return self._sample(state, k, t, dt, rng)

    def sample_delays(self, state: Any, k: int, t: float, dt: float,
                      rng: np.random.Generator) -> tuple[Any, np.ndarray, np.ndarray]:
        """``sample`` with each packet's delay: ``(new_state, delivered (N,) bool, delay (N,)
        float)``, ``delay`` in seconds after ``t``, ``inf`` where the packet is lost. A model
        without delay draws exactly what ``sample`` draws and returns delay 0 where delivered."""
        k, t, dt = self._check_sample_args(state, k, t, dt, rng)
        return self._sample_delays(state, k, t, dt, rng)

    def _check_sample_args(self, state: Any, k: int, t: float, dt: float,
                           rng: np.random.Generator) -> tuple[int, float, float]:
        if not isinstance(state, self._state_type):
            raise ValueError(
                f"state must be a {self._state_type.__name__} from {type(self).__name__}.reset, "
                f"got {type(state).__name__}")
        if type(k) is not int and (isinstance(k, bool) or not isinstance(k, numbers.Integral)) \
                or k < 0:
            raise ValueError(f"k must be a non-negative integer period index, got {k!r}")
        if not (type(t) is float and type(dt) is float and math.isfinite(t)
                and 0.0 < dt < math.inf):  # else the full checks (and their messages)
            t = _real("t", t)
            dt = _real("dt", dt, lo=0.0, lo_open=True)
        _check_rng(rng)
        return int(k), t, dt

    def sample_copies(self, states: Sequence, k: np.ndarray, t: np.ndarray, dt: float,
                      rngs: Sequence[np.random.Generator]) -> tuple[list, np.ndarray]:
        """``sample`` for independent copies of one scene (the vector env): copy ``c`` in
        state ``states[c]`` at period ``k[c]`` (time ``t[c]``) draws from ``rngs[c]``
        exactly what ``sample`` draws, so it gets the same bits. Returns ``(new_states,
        delivered (C, N))``. The models of this module sample all copies in one NumPy
        operation after drawing each copy's numbers; any other model runs ``sample`` (with
        its checks) copy by copy."""
        new, delivered = [], []
        for c, (state, rng) in enumerate(zip(states, rngs)):
            state, d = self.sample(state, int(k[c]), float(t[c]), dt, rng)
            new.append(state)
            delivered.append(d)
        return new, np.stack(delivered)

    def sample_delays_copies(self, states: Sequence, k: np.ndarray, t: np.ndarray, dt: float,
                             rngs: Sequence[np.random.Generator]) -> tuple[list, np.ndarray, np.ndarray]:
        """``sample_delays`` for independent copies, as ``sample_copies`` is ``sample``'s:
        ``(new_states, delivered (C, N), delay (C, N))``, each copy's bits those of
        ``sample_delays``."""
        if not self.has_delay:  # sample_copies' batched draws, and delay 0 / inf
            states, delivered = self.sample_copies(states, k, t, dt, rngs)
            return states, delivered, np.where(delivered, 0.0, np.inf)
        new, got, delay = [], [], []
        for c, (state, rng) in enumerate(zip(states, rngs)):
            state, d, dl = self.sample_delays(state, int(k[c]), float(t[c]), dt, rng)
            new.append(state)
            got.append(d)
            delay.append(dl)
        return new, np.stack(got), np.stack(delay)

    def to_dict(self) -> dict:
        raise NotImplementedError

    # subclasses implement these two (and _sample_delays if they delay packets)
    def _reset(self, n: int, rng: np.random.Generator) -> Any:
        return MemorylessState(n)

    def _sample(self, state, k, t, dt, rng):
        raise NotImplementedError

    def _sample_delays(self, state, k, t, dt, rng):
        state, delivered = self._sample(state, k, t, dt, rng)
        return state, delivered, np.where(delivered, 0.0, np.inf)


# ----------------------------------------------------------------------------- models
@dataclass(frozen=True)
class Perfect(ChannelModel):
    """Every packet is delivered."""

    kind: ClassVar[str] = "perfect"

    @property
    def stationary_loss(self) -> float:
        return 0.0

    def _sample(self, state, k, t, dt, rng):
        return state, np.ones(state.n_robots, dtype=bool)

    def sample_copies(self, states, k, t, dt, rngs):
        return list(states), np.ones((len(states), states[0].n_robots), dtype=bool)

    def to_dict(self) -> dict:
        return {"kind": self.kind}


@dataclass(frozen=True)
class Bernoulli(ChannelModel):
    """Each packet is lost independently with probability ``p``."""

    p: float
    kind: ClassVar[str] = "bernoulli"

    def __post_init__(self):
        object.__setattr__(self, "p", _real("p", self.p, lo=0.0, hi=1.0))

    @property
    def stationary_loss(self) -> float:
        return self.p

    @property
    def mean_burst(self) -> float:
        """Mean number of consecutive lost packets (geometric runs)."""
        return math.inf if self.p == 1.0 else 1.0 / (1.0 - self.p)

    def _sample(self, state, k, t, dt, rng):
        return state, rng.random(state.n_robots) >= self.p

    def sample_copies(self, states, k, t, dt, rngs):
        n = states[0].n_robots
        u = np.empty((len(states), n))
        for c, rng in enumerate(rngs):
            rng.random(n, out=u[c])
        return list(states), u >= self.p

    def to_dict(self) -> dict:
        return {"kind": self.kind, "p": self.p}


@dataclass(frozen=True)
class GilbertElliott(ChannelModel):
    """Two-state Markov (Gilbert-Elliott) bursty loss, independent per robot.

    ``p = P(good -> bad)``, ``r = P(bad -> good)`` per period; packet loss probability
    ``loss_good`` / ``loss_bad`` in the state after the period's transition.
    """

    p: float
    r: float
    loss_good: float = 0.0
    loss_bad: float = 1.0
    kind: ClassVar[str] = "gilbert_elliott"
    _state_type: ClassVar[type] = GilbertElliottState

    def __post_init__(self):
        for name in ("p", "r", "loss_good", "loss_bad"):
            object.__setattr__(self, name, _real(name, getattr(self, name), lo=0.0, hi=1.0))
        if self.p + self.r == 0.0:
            # A frozen chain has no unique stationary distribution to start from.
            raise ValueError("p and r cannot both be 0 (the chain would never move, and its "
                             "stationary distribution is undefined)")

    @classmethod
    def from_mean_loss_burst(cls, mean_loss: float, mean_burst: float) -> GilbertElliott:
        """Simple Gilbert model (loss_good 0, loss_bad 1) with the given stationary loss
        rate and mean burst length in packets: ``r = 1/mean_burst``, ``p = r m / (1 - m)``."""
        m = _real("mean_loss", mean_loss, lo=0.0, hi=1.0, lo_open=True, hi_open=True)
        b = _real("mean_burst", mean_burst, lo=1.0)
        r = 1.0 / b
        p = r * m / (1.0 - m)
        if p > 1.0 + 1e-12:
            raise ValueError(
                f"mean_burst={mean_burst!r} is too short for mean_loss={mean_loss!r}: a "
                f"Gilbert chain needs mean_burst >= mean_loss / (1 - mean_loss) = {m / (1 - m):.6g} "
                f"(it would need P(good -> bad) = {p:.6g} > 1)")
        return cls(p=min(p, 1.0), r=r)

    @property
    def pi_bad(self) -> float:
        """Stationary probability of the bad state, ``p / (p + r)``."""
        return self.p / (self.p + self.r)

    @property
    def stationary_loss(self) -> float:
        pb = self.pi_bad
        return (1.0 - pb) * self.loss_good + pb * self.loss_bad

    @property
    def mean_burst(self) -> float:
        """Mean length (packets) of a run of consecutive losses in stationarity:
        ``P(L_k) / P(not L_(k-1), L_k)``; ``1 / r`` in the simple case; nan if no loss."""
        pb = self.pi_bad
        pi = np.array([1.0 - pb, pb])
        loss = np.array([self.loss_good, self.loss_bad])
        trans = np.array([[1.0 - self.p, self.p], [self.r, 1.0 - self.r]])
        start = float(np.einsum("s,s,st,t->", pi, 1.0 - loss, trans, loss))
        rate = self.stationary_loss
        if rate == 0.0:
            return math.nan
        return math.inf if start == 0.0 else rate / start

    @property
    def mean_bad_duration(self) -> float:
        """Mean sojourn in the bad state, ``1 / r`` periods."""
        return math.inf if self.r == 0.0 else 1.0 / self.r

    def _reset(self, n, rng):
        return GilbertElliottState(bad=rng.random(n) < self.pi_bad, k=None)

    def _sample(self, state, k, t, dt, rng):
        if state.k is not None and k != state.k + 1:
            raise ValueError(f"k={k} must follow the last sampled period {state.k} "
                             f"(the Gilbert-Elliott chain steps once per period)")
        n = state.n_robots
        u_switch, u_loss = rng.random((2, n))  # the same draws as two rng.random(n) calls
        bad = np.where(state.bad, u_switch >= self.r, u_switch < self.p)
        if self.loss_good == 0.0 and self.loss_bad == 1.0:
            delivered = ~bad  # u_loss in [0, 1): never below 0, always below 1
        else:
            delivered = u_loss >= np.where(bad, self.loss_bad, self.loss_good)  # not lost
        new_state = object.__new__(GilbertElliottState)  # bad is a fresh 1-D bool array:
        object.__setattr__(new_state, "bad", bad)        # no need for __post_init__'s checks
        object.__setattr__(new_state, "k", k)
        return new_state, delivered

    def sample_copies(self, states, k, t, dt, rngs):
        n = states[0].n_robots
        u = np.empty((len(states), 2, n))
        for c, rng in enumerate(rngs):
            rng.random((2, n), out=u[c])  # each copy's draws, as _sample's
        bad = np.where(np.array([s.bad for s in states]), u[:, 0] >= self.r, u[:, 0] < self.p)
        if self.loss_good == 0.0 and self.loss_bad == 1.0:
            delivered = ~bad
        else:
            delivered = u[:, 1] >= np.where(bad, self.loss_bad, self.loss_good)
        new = []
        for c in range(len(states)):
            state = object.__new__(GilbertElliottState)  # a row of a fresh bool array
            object.__setattr__(state, "bad", bad[c])
            object.__setattr__(state, "k", int(k[c]))
            new.append(state)
        return new, delivered

    def to_dict(self) -> dict:
        return {"kind": self.kind, "p": self.p, "r": self.r,
                "loss_good": self.loss_good, "loss_bad": self.loss_bad}


_INITIAL = ("connected", "stationary")
_TIME_RTOL = 1e-9  # relative slack on Scripted's interval boundaries (float rounding only)


@dataclass(frozen=True)
class RandomOutages(ChannelModel):
    """Per-robot alternating exponential connected gaps (mean ``mean_gap`` s) and outages
    (mean ``mean_duration`` s); a packet sent during an outage is lost."""

    mean_gap: float
    mean_duration: float
    initial: str = "connected"
    kind: ClassVar[str] = "random_outages"
    _state_type: ClassVar[type] = OutageState
    _shared: ClassVar[bool] = False

    def __post_init__(self):
        for name in ("mean_gap", "mean_duration"):
            object.__setattr__(self, name,
                               _real(name, getattr(self, name), lo=0.0, lo_open=True))
        if self.initial not in _INITIAL:
            raise ValueError(f"initial must be one of {_INITIAL}, got {self.initial!r}")

    @property
    def stationary_loss(self) -> float:
        """Long-run fraction of time (and of packets) in an outage, ``d / (g + d)``."""
        return self.mean_duration / (self.mean_gap + self.mean_duration)

    def loss_probability(self, t):
        """``P(outage at time t)`` from this model's initial condition (t >= 0 seconds)."""
        t = np.asarray(t, dtype=float)
        if self.initial == "stationary":
            return np.full_like(t, self.stationary_loss)
        rate = 1.0 / self.mean_gap + 1.0 / self.mean_duration
        return self.stationary_loss * -np.expm1(-rate * np.maximum(t, 0.0))

    def mean_burst_packets(self, dt: float) -> float:
        """Mean run of consecutive lost packets when sampled every ``dt`` s (stationary):
        ``1 / (1 - a)``, ``a = pi_out + pi_conn exp(-(1/g + 1/d) dt)``."""
        dt = _real("dt", dt, lo=0.0, lo_open=True)
        pi_out = self.stationary_loss
        decay = math.exp(-(1.0 / self.mean_gap + 1.0 / self.mean_duration) * dt)
        return 1.0 / ((1.0 - pi_out) * (1.0 - decay))

    def _reset(self, n, rng):
        m = 1 if self._shared else n
        u = rng.random(m)
        gap = rng.exponential(self.mean_gap, m)
        dur = rng.exponential(self.mean_duration, m)
        if self.initial == "stationary":
            # Memorylessness: the residual of the current phase has the phase's own law.
            in_out = u < self.stationary_loss
            start = np.where(in_out, -np.inf, gap)
            end = np.where(in_out, dur, gap + dur)
        else:
            start, end = gap, gap + dur
        return OutageState(n_robots=n, start=start, end=end, t=-math.inf)

    def _sample(self, state, k, t, dt, rng):
        if t < state.t:
            raise ValueError(f"t={t!r} is earlier than the last sampled time {state.t!r}; "
                             f"outage schedules only run forward")
        start, end = state.start.copy(), state.end.copy()
        need = np.flatnonzero(end <= t)
        # Advance only the schedules whose outage is over, all at once, until each has an
        # outage ending after t (several may be skipped within one period).
        while need.size:
            gap = rng.exponential(self.mean_gap, need.size)
            dur = rng.exponential(self.mean_duration, need.size)
            start[need] = end[need] + gap
            end[need] = start[need] + dur
            need = need[end[need] <= t]
        lost = (start <= t) & (t < end)
        if self._shared:
            lost = np.broadcast_to(lost, (state.n_robots,)).copy()
        return OutageState(n_robots=state.n_robots, start=start, end=end, t=t), ~lost

    def to_dict(self) -> dict:
        return {"kind": self.kind, "mean_gap": self.mean_gap,
                "mean_duration": self.mean_duration, "initial": self.initial}


@dataclass(frozen=True)
class HostOutages(RandomOutages):
    """Whole-host outages: one exponential gap/duration schedule; during an outage every
    robot loses every packet."""

    kind: ClassVar[str] = "host_outages"
    _shared: ClassVar[bool] = True


@dataclass(frozen=True)
class Scripted(ChannelModel):
    """Deterministic losses: ``schedule`` is a sequence of ``(robot_index, t_start, t_end)``;
    that robot's packets with ``t_start <= t < t_end`` are lost (``t_end`` may be inf)."""

    schedule: tuple = ()
    kind: ClassVar[str] = "scripted"

    def __post_init__(self):
        try:
            entries = list(self.schedule)
        except TypeError:
            raise ValueError(f"schedule must be a sequence of (robot_index, t_start, t_end), "
                             f"got {self.schedule!r}") from None
        clean = []
        for j, entry in enumerate(entries):
            try:
                robot, t0, t1 = entry
            except (TypeError, ValueError):
                raise ValueError(f"schedule[{j}] must be (robot_index, t_start, t_end), "
                                 f"got {entry!r}") from None
            if isinstance(robot, bool) or not isinstance(robot, numbers.Integral) or robot < 0:
                raise ValueError(f"schedule[{j}] robot_index must be a non-negative integer, "
                                 f"got {robot!r}")
            t0 = _real(f"schedule[{j}] t_start", t0)
            t1 = _real(f"schedule[{j}] t_end", t1, finite=False)
            if not t1 > t0:
                raise ValueError(f"schedule[{j}] needs t_start < t_end, got {t0!r} >= {t1!r}")
            clean.append((int(robot), t0, t1))
        object.__setattr__(self, "schedule", tuple(clean))

    @property
    def _arrays(self):
        s = np.array(self.schedule, dtype=float).reshape(-1, 3)
        return s[:, 0].astype(np.intp), s[:, 1], s[:, 2]

    def _reset(self, n, rng):
        if self.schedule:
            top = max(e[0] for e in self.schedule)
            if top >= n:
                raise ValueError(f"schedule names robot {top} but n_robots={n}")
        return MemorylessState(n)

    def _sample(self, state, k, t, dt, rng):
        robot, t0, t1 = self._arrays
        # Read t as a hair later, so that a boundary written as a decimal (0.9) is hit by
        # the float product k * dt (3 * 0.3 = 0.8999999999999999) that means it.
        t = t + _TIME_RTOL * (abs(t) + dt)
        active = (t0 <= t) & (t < t1)
        delivered = np.ones(state.n_robots, dtype=bool)
        delivered[robot[active]] = False
        return state, delivered

    def to_dict(self) -> dict:
        return {"kind": self.kind, "schedule": [list(e) for e in self.schedule]}


@dataclass(frozen=True)
class Delay(ChannelModel):
    """netem-style delay: every packet is delivered, ``mean + jitter * U(-1, 1)`` seconds
    after its stamp (clipped at 0). The delay exists only through ``sample_delays``;
    ``sample`` sees a perfect link and draws nothing."""

    mean: float
    jitter: float = 0.0
    kind: ClassVar[str] = "delay"

    def __post_init__(self):
        for name in ("mean", "jitter"):
            object.__setattr__(self, name, _real(name, getattr(self, name), lo=0.0))

    @property
    def has_delay(self) -> bool:
        return True

    @property
    def stationary_loss(self) -> float:
        return 0.0

    @property
    def max_delay(self) -> float:
        """The largest delay it can produce, ``mean + jitter`` seconds."""
        return self.mean + self.jitter

    @property
    def mean_delay(self) -> float:
        """Expected delay: ``mean``, or ``(mean + jitter)^2 / (4 jitter)`` when the clipping at
        0 cuts (``jitter > mean``)."""
        if self.jitter <= self.mean:
            return self.mean
        return (self.mean + self.jitter) ** 2 / (4.0 * self.jitter)

    def _delay(self, u: np.ndarray) -> np.ndarray:
        # u in [0, 1) from rng.random: one expression for both sampling paths, so that they
        # agree bit for bit (rng.uniform computes the same thing inside NumPy's C code).
        return np.maximum(self.mean + self.jitter * (2.0 * u - 1.0), 0.0)

    def _sample(self, state, k, t, dt, rng):
        return state, np.ones(state.n_robots, dtype=bool)

    def _sample_delays(self, state, k, t, dt, rng):
        n = state.n_robots
        if self.jitter == 0.0:  # a constant delay draws nothing: the other models' streams stay
            return state, np.ones(n, dtype=bool), np.full(n, self.mean)
        return state, np.ones(n, dtype=bool), self._delay(rng.random(n))

    def sample_copies(self, states, k, t, dt, rngs):
        return list(states), np.ones((len(states), states[0].n_robots), dtype=bool)

    def sample_delays_copies(self, states, k, t, dt, rngs):
        n = states[0].n_robots
        delivered = np.ones((len(states), n), dtype=bool)
        if self.jitter == 0.0:
            return list(states), delivered, np.full((len(states), n), self.mean)
        u = np.empty((len(states), n))
        for c, rng in enumerate(rngs):
            rng.random(n, out=u[c])  # each copy's draws, as _sample_delays'
        return list(states), delivered, self._delay(u)

    def to_dict(self) -> dict:
        return {"kind": self.kind, "mean": self.mean, "jitter": self.jitter}


@dataclass(frozen=True, init=False)
class Compose(ChannelModel):
    """A packet is delivered iff every component model delivers it (independent draws); its
    delay is the sum of the components' delays (netem stacking)."""

    models: tuple = field(default=())
    kind: ClassVar[str] = "compose"
    _state_type: ClassVar[type] = ComposeState

    def __init__(self, *models):
        object.__setattr__(self, "models", tuple(models))
        self.__post_init__()

    def __post_init__(self):
        if not self.models:
            raise ValueError("Compose needs at least one model (use Perfect() for a lossless link)")
        for j, m in enumerate(self.models):
            if not isinstance(m, ChannelModel):
                raise ValueError(f"models[{j}] must be a channel model, got {type(m).__name__}")

    @property
    def has_delay(self) -> bool:
        return any(m.has_delay for m in self.models)

    @property
    def stationary_loss(self) -> float:
        keep = 1.0
        for m in self.models:
            if not hasattr(m, "stationary_loss"):
                raise ValueError(f"component {type(m).__name__} has no stationary loss rate")
            keep *= 1.0 - m.stationary_loss
        return 1.0 - keep

    def _reset(self, n, rng):
        return ComposeState(n, tuple(m.reset(n, rng) for m in self.models))

    def _sample(self, state, k, t, dt, rng):
        if len(state.states) != len(self.models):
            raise ValueError("state does not match this Compose's models")
        delivered = np.ones(state.n_robots, dtype=bool)
        new = []
        for m, s in zip(self.models, state.states):
            s, d = m.sample(s, k, t, dt, rng)
            new.append(s)
            delivered &= d
        return ComposeState(state.n_robots, tuple(new)), delivered

    def sample_copies(self, states, k, t, dt, rngs):
        n = states[0].n_robots
        delivered = np.ones((len(states), n), dtype=bool)
        parts = []
        for i, m in enumerate(self.models):  # per copy: the components in order, as _sample
            new, d = m.sample_copies([s.states[i] for s in states], k, t, dt, rngs)
            parts.append(new)
            delivered &= d
        return [ComposeState(n, tuple(p[c] for p in parts)) for c in range(len(states))], delivered

    def _sample_delays(self, state, k, t, dt, rng):
        if len(state.states) != len(self.models):
            raise ValueError("state does not match this Compose's models")
        delivered = np.ones(state.n_robots, dtype=bool)
        delay = np.zeros(state.n_robots)
        new = []
        for m, s in zip(self.models, state.states):  # the components in order, as _sample
            s, d, dl = m.sample_delays(s, k, t, dt, rng)
            new.append(s)
            delivered &= d
            delay += dl
        # inf where lost, whatever a component wrote there
        return ComposeState(state.n_robots, tuple(new)), delivered, np.where(delivered, delay, np.inf)

    def sample_delays_copies(self, states, k, t, dt, rngs):
        if not self.has_delay:
            return super().sample_delays_copies(states, k, t, dt, rngs)
        n = states[0].n_robots
        delivered = np.ones((len(states), n), dtype=bool)
        delay = np.zeros((len(states), n))
        parts = []
        for i, m in enumerate(self.models):
            new, d, dl = m.sample_delays_copies([s.states[i] for s in states], k, t, dt, rngs)
            parts.append(new)
            delivered &= d
            delay += dl
        return ([ComposeState(n, tuple(p[c] for p in parts)) for c in range(len(states))], delivered,
                np.where(delivered, delay, np.inf))

    def to_dict(self) -> dict:
        return {"kind": self.kind, "models": [m.to_dict() for m in self.models]}


# ----------------------------------------------------------------------------- factory
CHANNEL_KINDS = {
    cls.kind: cls
    for cls in (Perfect, Bernoulli, GilbertElliott, RandomOutages, HostOutages, Scripted, Delay, Compose)
}

_KEYS = {
    "perfect": (set(), set()),
    "bernoulli": ({"p"}, set()),
    "random_outages": ({"mean_gap", "mean_duration"}, {"initial"}),
    "host_outages": ({"mean_gap", "mean_duration"}, {"initial"}),
    "scripted": ({"schedule"}, set()),
    "delay": ({"mean"}, {"jitter"}),
    "compose": ({"models"}, set()),
}


def _check_keys(kind: str, given: set, required: set, optional: set) -> None:
    unknown = sorted(given - required - optional)
    if unknown:
        raise ValueError(f"unknown key(s) {unknown} for channel kind {kind!r}; "
                         f"allowed: {sorted(required | optional)}")
    missing = sorted(required - given)
    if missing:
        raise ValueError(f"missing key(s) {missing} for channel kind {kind!r}")


#: The env's default dropout, what ``channel="default"`` stands for everywhere: Gilbert-Elliott,
#: 20 % of the packets lost in bursts of 5 on average.
DEFAULT_CHANNEL: dict[str, Any] = {"kind": "gilbert_elliott", "mean_loss": 0.2, "mean_burst": 5.0}

#: What a ``channel=`` argument takes (:func:`make_channel`): ``None`` (a perfect link),
#: ``"default"`` (:data:`DEFAULT_CHANNEL`), a spec dict or a channel model.
ChannelSpec: TypeAlias = "ChannelModel | dict[str, Any] | str | None"


def make_channel(spec: ChannelSpec = None) -> ChannelModel:
    """Build a channel model from ``None`` (Perfect), ``"default"`` (:data:`DEFAULT_CHANNEL`),
    a model (returned as is) or a dict ``{"kind": ..., **parameters}``; unknown kinds or keys
    raise ValueError naming them."""
    if spec is None:
        return Perfect()
    if isinstance(spec, ChannelModel):
        return spec
    if isinstance(spec, str) and spec == "default":
        spec = DEFAULT_CHANNEL
    if not isinstance(spec, dict):
        got = repr(spec) if isinstance(spec, str) else type(spec).__name__
        raise ValueError(f'channel spec must be None, "default", a channel model or a dict, got {got}')
    if "kind" not in spec:
        raise ValueError(f"channel spec is missing 'kind' (one of {sorted(CHANNEL_KINDS)})")
    kind = spec["kind"]
    if kind not in CHANNEL_KINDS:
        raise ValueError(f"unknown channel kind {kind!r}; known: {sorted(CHANNEL_KINDS)}")
    params = {key: val for key, val in spec.items() if key != "kind"}
    given = set(params)
    if kind == "gilbert_elliott":
        simple = {"mean_loss", "mean_burst"}
        if given & simple:
            _check_keys(kind, given, simple, set())
            return GilbertElliott.from_mean_loss_burst(params["mean_loss"], params["mean_burst"])
        _check_keys(kind, given, {"p", "r"}, {"loss_good", "loss_bad"})
        return GilbertElliott(**params)
    required, optional = _KEYS[kind]
    _check_keys(kind, given, required, optional)
    if kind == "compose":
        models = params["models"]
        if isinstance(models, (dict, str)) or not hasattr(models, "__iter__"):
            raise ValueError(f"'models' of a compose spec must be a list of specs, got {models!r}")
        return Compose(*(make_channel(m) for m in models))
    return CHANNEL_KINDS[kind](**params)
