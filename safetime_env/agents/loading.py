"""Trained policies from files: a Stable-Baselines3 ``model.zip`` or an RLlib checkpoint.

Loaders only: the code that writes these files (:mod:`safetime_env.training`,
:mod:`safetime_env.rllib`) imports the file names from here, so writer and reader share
one definition; nothing here imports the face layer. Stable-Baselines3, torch and RLlib are
imported only in the branch that needs them, so ``import safetime_env.agents`` needs none
of them (and never imports Ray).

==========================================  ============================================
``load_policy(path)`` with ``path``         policy
==========================================  ============================================
``model.zip`` (or the path without .zip)    :class:`~safetime_env.agents.SB3Policy` of
                                            the PPO model
a directory holding ``model.zip``           the same (what ``training.train`` wrote)
an RLlib checkpoint directory               :class:`RLlibPolicy`
a directory holding ``checkpoint/``         :class:`RLlibPolicy` of it (what
                                            ``rllib.rllib_train`` wrote)
==========================================  ============================================

===============================  ============================================================
name                             what
===============================  ============================================================
:func:`load_policy`              a path -> a :class:`~safetime_env.agents.Policy` (above)
:func:`load_sb3_model`           ``model.zip`` (or the directory holding it) -> PPO, on CPU
:func:`trained_with_shield`      what the ``config.json`` beside an SB3 model says, or None
:class:`RLlibPolicy`             an RLlib checkpoint as a policy (no Ray cluster needed)
:func:`is_rllib_checkpoint`      whether a directory is an RLlib algorithm checkpoint
:data:`SB3_MODEL_FILE`           ``model.zip``: what ``training.train`` saves in ``out_dir``
:data:`SB3_CONFIG_FILE`          ``config.json``: the run's configuration, beside the model
:data:`RLLIB_CHECKPOINT_DIR`     ``checkpoint``: what ``rllib.rllib_train`` saves in ``out_dir``
:data:`POLICY_META`              ``safetime_policy.json``, added to that checkpoint: agent ->
                                 module mapping, env_config, whether trained in the shield
===============================  ============================================================

Version history: v0 (moved here from ``safetime_env.distributed`` and
``safetime_env.training``; the same behaviour).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from safetime_env.agents.base import Policy, SB3Policy, clip_actions
from safetime_env.host import HostView

if TYPE_CHECKING:
    from stable_baselines3 import PPO

__all__ = ["POLICY_META", "RLLIB_CHECKPOINT_DIR", "SB3_CONFIG_FILE", "SB3_MODEL_FILE", "RLlibPolicy",
           "is_rllib_checkpoint", "load_policy", "load_sb3_model", "trained_with_shield"]

#: The PPO model that ``training.train`` saves in its ``out_dir``.
SB3_MODEL_FILE = "model.zip"
#: The run's configuration that ``training.train`` saves beside the model.
SB3_CONFIG_FILE = "config.json"
#: The file that ``rllib.rllib_train`` adds to a checkpoint for :class:`RLlibPolicy`.
POLICY_META = "safetime_policy.json"
#: The checkpoint directory that ``rllib.rllib_train`` writes in its ``out_dir``.
RLLIB_CHECKPOINT_DIR = "checkpoint"


def load_sb3_model(path: str | os.PathLike[str]) -> PPO:
    """A PPO model from ``model.zip`` (or the directory ``training.train`` wrote), on the
    CPU; a ValueError naming ``model_path`` if there is no such file."""
    p = Path(path)
    if p.is_dir():
        p = p / SB3_MODEL_FILE
    if not p.is_file():
        raise ValueError(f"model_path {str(path)!r}: no such model file")
    from stable_baselines3 import PPO

    return PPO.load(str(p), device="cpu")


def trained_with_shield(path: str | os.PathLike[str]) -> bool | None:
    """From the ``config.json`` that ``training.train`` writes beside the model, if any."""
    p = Path(path)
    cfg = (p if p.is_dir() else p.parent) / SB3_CONFIG_FILE
    try:
        return bool(json.loads(cfg.read_text())["config"]["shield"])
    except (OSError, KeyError, ValueError, TypeError):
        return None


def is_rllib_checkpoint(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is an RLlib algorithm checkpoint directory."""
    p = Path(path)
    return (p / "rllib_checkpoint.json").is_file() or (p / "learner_group").is_dir()


class RLlibPolicy:
    """An RLlib checkpoint as a :class:`~safetime_env.agents.Policy`.

    ``checkpoint_path``: a checkpoint directory of ``rllib.rllib_train`` (any PPO
    checkpoint of the registered envs works: without ``safetime_policy.json`` a single
    module serves every agent, several modules map by agent id). Only the
    ``MultiRLModule`` is restored (no Ray cluster needed). Each agent acts from its own
    observation; ``deterministic`` takes the Gaussian's mean, otherwise it samples with a
    generator seeded by :meth:`reset`. Actions are clipped to ``[-1, 1]``, as RLlib's env
    runners do.
    """

    def __init__(self, checkpoint_path: str | os.PathLike[str], deterministic: bool = True) -> None:
        path = Path(checkpoint_path)
        module_dir = path / "learner_group" / "learner" / "rl_module"
        if not module_dir.is_dir():
            raise ValueError(f"checkpoint_path {str(path)!r} is not an RLlib algorithm checkpoint "
                             f"(no {module_dir.relative_to(path)})")
        import torch
        from ray.rllib.core.rl_module.multi_rl_module import MultiRLModule

        self._torch = torch
        self.path = path
        self.deterministic = bool(deterministic)
        self.module = MultiRLModule.from_checkpoint(module_dir)
        self.module_ids: list[str] = sorted(self.module.keys())
        meta_path = path / POLICY_META
        self.meta: dict[str, Any] = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
        self.mapping: dict[str, str] = dict(self.meta.get("modules", {}))
        #: Whether it was trained inside the shield (``None`` if the checkpoint does not say).
        self.trained_with_shield: bool | None = self.meta.get("shield")
        for agent, mid in self.mapping.items():
            if mid not in self.module_ids:
                raise ValueError(f"{POLICY_META} maps agent {agent!r} to module {mid!r}, which is not in the "
                                 f"checkpoint (modules: {self.module_ids})")
        self._dist: dict[str, Any] = {mid: self.module[mid].get_inference_action_dist_cls() for mid in self.module_ids}
        self._rng = np.random.default_rng(None)

    def module_of(self, agent: str) -> str:
        """The module id that acts for ``agent``; a ValueError naming it if there is none."""
        if agent in self.mapping:
            return self.mapping[agent]
        if len(self.module_ids) == 1:
            return self.module_ids[0]
        if agent in self.module_ids:
            return agent
        raise ValueError(f"agent {agent!r} has no module in the checkpoint (modules: {self.module_ids})")

    def reset(self, seed: int | None = None) -> None:
        self._rng = np.random.default_rng(seed)

    def act(self, observations: dict[str, np.ndarray], host: HostView | None = None) -> dict[str, np.ndarray]:
        agents = list(observations)
        if not agents:
            return {}
        torch = self._torch
        actions = np.zeros((len(agents), 2))
        groups: dict[str, list[int]] = {}
        for k, agent in enumerate(agents):
            groups.setdefault(self.module_of(agent), []).append(k)
        for mid, idx in groups.items():
            obs = np.stack([np.asarray(observations[agents[k]], dtype=np.float32) for k in idx])
            with torch.no_grad():
                out = self.module[mid].forward_inference({"obs": torch.from_numpy(obs)})
                logits: Any = out["action_dist_inputs"]  # a torch tensor (RLlib types it as a union)
                if self.deterministic:
                    a = self._dist[mid].from_logits(logits).to_deterministic().sample().numpy()
                else:
                    # RLlib's diagonal Gaussian: logits = [mean, log_std]; sample with our generator.
                    loc, log_std = (x.numpy() for x in logits.chunk(2, dim=-1))
                    a = loc + np.exp(log_std) * self._rng.standard_normal(loc.shape)
            if a.shape != (len(idx), 2):
                raise ValueError(f"module {mid!r} returned actions of shape {a.shape}, expected ({len(idx)}, 2)")
            actions[idx] = a
        return clip_actions(agents, actions)

    __call__ = act


def load_policy(path: str | os.PathLike[str], deterministic: bool = True) -> Policy:
    """A trained policy from ``path`` (see the module docstring's table), for ``safetime
    evaluate``, ``safetime ablate --model`` and the examples. A ValueError names ``path``
    (or ``checkpoint_path``) when it is neither kind."""
    p = Path(path)
    if p.is_dir():
        if (p / SB3_MODEL_FILE).is_file():
            p = p / SB3_MODEL_FILE
        elif is_rllib_checkpoint(p):
            return RLlibPolicy(p, deterministic=deterministic)
        elif is_rllib_checkpoint(p / RLLIB_CHECKPOINT_DIR):
            return RLlibPolicy(p / RLLIB_CHECKPOINT_DIR, deterministic=deterministic)
        else:
            return RLlibPolicy(p, deterministic=deterministic)  # raises, naming what is missing
    zip_path = p if p.suffix == ".zip" else p.with_name(p.name + ".zip")
    if zip_path.is_file():
        return SB3Policy(load_sb3_model(zip_path), deterministic=deterministic)
    raise ValueError(f"path {str(path)!r} is neither an SB3 model .zip nor an RLlib checkpoint directory")
