"""Policies: ``safetime_env.agents`` (the repository's top-level ``agents/`` folder is a
link to this package, for browsing; import it by its full name).

=====================  ==================================================================
name                   what
=====================  ==================================================================
``Policy``             the protocol every policy meets: ``reset(seed)``, ``act(obs, host)``
``PatrolController``   the thesis's waypoint patrol with barrier certificates (Def. 15)
``RandomPolicy``       seeded uniform actions, optionally smoothed in time
``SB3Policy``          adapter for a trained Stable-Baselines3 model (observations only)
``RLlibPolicy``        an RLlib checkpoint as a policy (:mod:`.loading`)
``load_policy``        a trained policy from a path: SB3 ``model.zip`` or RLlib checkpoint
=====================  ==================================================================

Nothing here imports the face layer (experiments, training, rllib, cli, ...): the face
imports the agents, never the other way round.

Version history: v0 (initial); v1: ``load_policy`` and ``RLlibPolicy`` (from
``safetime_env.distributed``).
"""

from __future__ import annotations

if __name__ != "safetime_env.agents":  # e.g. ``import agents`` from the repository's root
    raise ImportError(
        "the top-level folder agents/ is a link to safetime_env/agents, the package's own "
        "subpackage: import safetime_env.agents (e.g. from safetime_env.agents import PatrolController)")

from .base import Policy, SB3Policy
from .loading import RLlibPolicy, load_policy
from .patrol import PatrolController
from .random import RandomPolicy

__all__ = ["Policy", "PatrolController", "RLlibPolicy", "RandomPolicy", "SB3Policy", "load_policy"]
