"""The policy interface shared by the patrol controller, random robots and trained models.

A policy maps one step's observations (and, for centralized controllers, the host's view)
to the env's normalized actions, so that a trained SB3 model, :class:`PatrolController`
and :class:`RandomPolicy` are interchangeable in the CLI, the examples and the tests.

=========================  =====================================================================
member                     meaning
=========================  =====================================================================
``reset(seed=None)``       start an episode; a seed makes any randomness reproducible
``act(obs, host)``         ``{agent: obs (float32)}``, :class:`~safetime_env.host.HostView`
                           -> ``{agent: (v / v_max, omega / w_max)}`` float32 in ``[-1, 1]^2``
``__call__``               same as ``act``
=========================  =====================================================================

:class:`SB3Policy` adapts a Stable-Baselines3 model (anything with
``predict(obs, deterministic=...) -> (actions, state)``): it stacks the agents'
observations into one batch, acts for every agent from its own observation only (shared
parameters, decentralized execution) and never reads the host view.

Version history: v0 (initial).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from safetime_env.host import HostView

__all__ = ["ActionPredictor", "Policy", "SB3Policy", "clip_actions"]


@runtime_checkable
class Policy(Protocol):
    """Anything that acts for the env's agents (see the module docstring)."""

    def reset(self, seed: int | None = None) -> None: ...

    def act(self, observations: dict[str, np.ndarray], host: HostView) -> dict[str, np.ndarray]: ...

    def __call__(self, observations: dict[str, np.ndarray], host: HostView) -> dict[str, np.ndarray]: ...


class ActionPredictor(Protocol):
    """What :class:`SB3Policy` needs of a model: Stable-Baselines3's ``predict``."""

    def predict(self, observation: np.ndarray, *, deterministic: bool = ...) -> tuple[Any, Any]: ...


def clip_actions(agents: Sequence[str], actions: ArrayLike) -> dict[str, np.ndarray]:
    """(N, 2) array -> ``{agent: float32 (2,)}`` clipped to the action box ``[-1, 1]^2``."""
    a = np.clip(np.asarray(actions, dtype=np.float64).reshape(len(agents), 2), -1.0, 1.0)
    a = a.astype(np.float32)
    return {agent: a[i] for i, agent in enumerate(agents)}


class SB3Policy:
    """Acts with a trained model, per agent, from the observations only.

    ``model``: an object with ``predict(observations (N, obs_dim), deterministic=bool)``
    returning ``(actions (N, 2), state)`` (Stable-Baselines3's signature).
    """

    def __init__(self, model: ActionPredictor, deterministic: bool = True) -> None:
        if not callable(getattr(model, "predict", None)):
            raise ValueError(f"model must have a predict(obs, deterministic=...) method, got {type(model).__name__}")
        self.model = model
        self.deterministic = bool(deterministic)

    def reset(self, seed: int | None = None) -> None:
        # A feed-forward model keeps no state between steps; seeding is the env's business.
        return None

    def act(self, observations: dict[str, np.ndarray], host: HostView | None = None) -> dict[str, np.ndarray]:
        agents = list(observations)
        if not agents:
            return {}
        batch = np.stack([np.asarray(observations[a], dtype=np.float32) for a in agents])
        actions, _ = self.model.predict(batch, deterministic=self.deterministic)
        actions = np.asarray(actions)
        if actions.shape != (len(agents), 2):
            raise ValueError(f"model.predict returned actions of shape {actions.shape}, expected ({len(agents)}, 2)")
        return clip_actions(agents, actions)

    __call__ = act
