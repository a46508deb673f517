"""Random robots: uniform actions in the action box, optionally smoothed in time.

Useful as a baseline and in tests: with ``smooth`` close to 1 the actions are strongly
correlated over steps and, with a small ``turn_scale``, random robots actually travel,
meet and collide.

==========  =======  ================================================================
argument    default  meaning
==========  =======  ================================================================
``seed``    None     seed of the policy's own ``np.random.Generator`` (or a Generator)
``smooth``  0.0      ``rho in [0, 1)``, the step-to-step correlation of a latent
                     Gauss-Markov (discrete Ornstein-Uhlenbeck) process
``turn_``   1.0      ``(0, 1]``: the omega action is scaled by it. Correlated turning
``scale``            at a full random rate makes a robot spin on tight circles
                     (radius ``v / omega`` ~ 4 cm for GRITSBots); ``smooth=0.95,
                     turn_scale=0.2`` gives long arcs: random robots that travel
                     (4 times farther in 10 s than i.i.d. actions) and meet
==========  =======  ================================================================

Each action component is ``a_k = 2 Phi(z_k) - 1`` with ``z_k = rho z_(k-1) +
sqrt(1 - rho^2) n_k``, ``n_k ~ N(0, 1)``, ``z_0 ~ N(0, 1)`` and ``Phi`` the standard normal
CDF. ``z_k`` is stationary ``N(0, 1)``, so every action is exactly uniform on ``[-1, 1]``
(the omega one on ``[-turn_scale, turn_scale]``) whatever ``rho``: smoothing does not shrink
the actions towards 0, as a plain exponential filter of uniform draws would. ``rho = 0`` is
i.i.d. uniform.

``reset(seed)`` reseeds (``None`` keeps the current stream) and forgets the previous
actions; an agent seen for the first time starts from a fresh uniform draw. Actions are
drawn for all agents at once, in the order of the observation dict.

Version history: v0 (initial).
"""

from __future__ import annotations

import numpy as np
from scipy.special import ndtr

from safetime_env.host import HostView

from .base import clip_actions

__all__ = ["RandomPolicy"]


class RandomPolicy:
    """Uniform random actions, optionally smoothed (see the module docstring)."""

    def __init__(self, seed: int | np.random.Generator | None = None, smooth: float = 0.0,
                 turn_scale: float = 1.0):
        if not (isinstance(smooth, (int, float, np.number)) and np.isfinite(smooth) and 0.0 <= smooth < 1.0):
            raise ValueError(f"smooth must be in [0, 1), got {smooth!r}")
        if not (isinstance(turn_scale, (int, float, np.number)) and 0.0 < turn_scale <= 1.0):
            raise ValueError(f"turn_scale must be in (0, 1], got {turn_scale!r}")
        self.smooth = float(smooth)
        self.turn_scale = float(turn_scale)
        self.rng = np.random.default_rng(seed)
        self._last: dict[str, np.ndarray] = {}

    def reset(self, seed: int | None = None) -> None:
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self._last = {}

    def act(self, observations: dict[str, np.ndarray], host: HostView | None = None) -> dict[str, np.ndarray]:
        agents = list(observations)
        z = self.rng.standard_normal((len(agents), 2))
        if self.smooth > 0.0:
            if self._last:
                known = np.array([a in self._last for a in agents], dtype=bool)
                prev = np.stack([self._last.get(a, np.zeros(2)) for a in agents])
                mixed = self.smooth * prev + np.sqrt(1.0 - self.smooth**2) * z
                z = np.where(known[:, None], mixed, z)
            self._last = {a: z[i] for i, a in enumerate(agents)}
        return clip_actions(agents, (2.0 * ndtr(z) - 1.0) * np.array([1.0, self.turn_scale]))

    __call__ = act
