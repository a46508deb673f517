"""Policies, installed as ``safetime_env.agents``.

=====================  ==================================================================
name                   what
=====================  ==================================================================
``Policy``             the protocol every policy meets: ``reset(seed)``, ``act(obs, host)``
``PatrolController``   the thesis's waypoint patrol with barrier certificates (Def. 15)
``RandomPolicy``       seeded uniform actions, optionally smoothed in time
``SB3Policy``          adapter for a trained Stable-Baselines3 model (observations only)
=====================  ==================================================================

Version history: v0 (initial).
"""

from __future__ import annotations

from .base import Policy, SB3Policy
from .patrol import PatrolController
from .random import RandomPolicy

__all__ = ["Policy", "PatrolController", "RandomPolicy", "SB3Policy"]
