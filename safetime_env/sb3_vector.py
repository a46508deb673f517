"""Stable-Baselines3 over ``patrol_v0.vector_env``: parameter sharing, one SB3 env per robot.

:func:`safetime_env.training.make_vec_env` builds this with ``backend="vector"``: ``n_envs``
copies of the patrol env stepped together by :class:`~safetime_env.vector.PatrolVectorEnv`,
presented to SB3 as ``n_envs * n_robots`` envs (robot ``i`` of copy ``k`` is env
``k * n_robots + i``), exactly as the SuperSuit path (``backend="supersuit"``) presents its
copies: the same observations, rewards, dones and infos step for step for the same seed
(tests hold the two backends to each other), only faster.

=================  ============================================================================
SB3 call           here
=================  ============================================================================
``seed(s)``        copy ``k`` gets ``s + k`` at the next ``reset()``; ``None``: keep the streams
``reset()``        ``(n_envs * n_robots, obs_dim)`` float32; ``reset_infos`` per robot
``step(actions)``  ``actions (n_envs * n_robots, 2)``; a finished copy is reset in the same
                   step: its robots' infos are the finished episode's last ones with
                   ``terminal_observation`` and ``TimeLimit.truncated``, the new episode's
                   go to ``reset_infos`` (SB3's DummyVecEnv convention; the SuperSuit path
                   hands the new episode's infos in place of the last ones)
=================  ============================================================================

Version history: v0 (initial).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from ._checks import as_int
from .firmware import MODE_NAMES
from .vector import PatrolVectorEnv

__all__ = ["CopySeeding", "VectorVecEnv"]


class CopySeeding:
    """SB3's ``seed`` for ``n_envs`` copies of ``n_agents`` robot envs, shared by both
    training backends: the seed is kept for the next reset, copy ``k`` gets ``seed + k``."""

    n_envs: int
    n_agents: int
    num_envs: int
    _pending_seed: int | None

    def seed(self, seed: int | None = None) -> list[int | None]:
        """Seed for the next reset: copy ``k`` gets ``seed + k``; ``None`` keeps the streams."""
        if seed is None:
            self._pending_seed = None
            return [None] * self.num_envs
        self._pending_seed = as_int("seed", seed, 0)
        return [self._pending_seed + k for k in range(self.n_envs) for _ in range(self.n_agents)]


class VectorVecEnv(CopySeeding, VecEnv):
    """``venv``'s copies as one SB3 vector env of ``num_envs * n_robots`` robot envs."""

    render_mode = None

    def __init__(self, venv: PatrolVectorEnv) -> None:
        if not isinstance(venv, PatrolVectorEnv):
            raise ValueError(f"venv must be a PatrolVectorEnv (patrol_v0.vector_env), got {type(venv).__name__}")
        self.venv = venv
        self.n_envs, self.n_agents = venv.num_envs, venv.n_robots
        super().__init__(self.n_envs * self.n_agents, venv.observation_space, venv.action_space)
        self._pending_seed: int | None = None
        self._actions: np.ndarray | None = None
        self.closed = False

    # SB3 API --------------------------------------------------------------------------
    def set_options(self, options: dict[str, Any] | list[dict[str, Any]] | None = None) -> None:
        if options:
            raise ValueError("the vector backend's reset takes no options (use backend='supersuit' for "
                             "reset options such as poses)")

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None) -> np.ndarray:
        """SB3's reset; ``seed`` (as :meth:`seed` then reset) and ``options`` (none are
        taken) as the SuperSuit backend's ``reset`` accepts them."""
        if seed is not None:
            self.seed(seed)
        self.set_options(options)
        seed, self._pending_seed = self._pending_seed, None
        obs, infos = self.venv.reset(seed=seed)
        self.reset_infos = self._robot_infos(infos)
        return obs.reshape(self.num_envs, -1)

    def step_async(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions)
        if actions.shape != (self.num_envs, 2):
            raise ValueError(f"actions must have shape ({self.num_envs}, 2) (one row per robot env), "
                             f"got {actions.shape}")
        self._actions = actions.reshape(self.n_envs, self.n_agents, 2)

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async(actions)")
        actions, self._actions = self._actions, None
        obs, rewards, terminations, truncations, infos = self.venv.step(actions)
        done = (terminations | truncations).reshape(-1)
        robot_infos = self._robot_infos(infos)
        if "_final_obs" in infos:
            final_obs = infos["final_obs"].reshape(self.num_envs, -1)
            final = self._robot_infos(infos["final_info"])
            timed_out = (truncations & ~terminations).reshape(-1)
            for i in np.flatnonzero(done).tolist():
                # SB3's convention (DummyVecEnv): the infos of the step that ended the
                # episode with its last observation; the new episode's infos in reset_infos
                self.reset_infos[i] = robot_infos[i]
                info = final[i]
                info["terminal_observation"] = final_obs[i]
                if timed_out[i]:
                    info["TimeLimit.truncated"] = True
                robot_infos[i] = info
        return obs.reshape(self.num_envs, -1), rewards.reshape(-1).astype(np.float32), done, robot_infos

    def _robot_infos(self, infos: dict[str, Any]) -> list[dict[str, Any]]:
        """The vector env's (n_envs, n_robots) info arrays as one dict per robot env, with
        the values the single env reports (Python scalars; ``mode`` by name)."""
        keys, columns = [], []
        for key, value in infos.items():
            if key in ("final_obs", "final_info", "_final_obs"):
                continue
            keys.append(key)
            if key == "mode":
                columns.append([MODE_NAMES[m] for m in value.reshape(-1).tolist()])
            else:
                columns.append(value.reshape(-1).tolist())
        return [dict(zip(keys, row)) for row in zip(*columns)]

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self.venv.close()

    def get_attr(self, attr_name: str, indices: int | Iterable[int] | None = None) -> list[Any]:
        if attr_name == "render_mode":
            return [None] * len(list(self._get_indices(indices)))
        return [getattr(self.venv, attr_name)] * len(list(self._get_indices(indices)))

    def set_attr(self, attr_name: str, value: Any, indices: int | Iterable[int] | None = None) -> None:
        raise AttributeError(f"the vector backend's copies share one env object: cannot set {attr_name!r} "
                             f"per robot env")

    def env_method(self, method_name: str, *method_args: Any, indices: int | Iterable[int] | None = None,
                   **method_kwargs: Any) -> list[Any]:
        method = getattr(self.venv, method_name)
        return [method(*method_args, **method_kwargs)] * len(list(self._get_indices(indices)))

    def env_is_wrapped(self, wrapper_class: type, indices: int | Iterable[int] | None = None) -> list[bool]:
        return [False] * len(list(self._get_indices(indices)))

    def get_images(self) -> Sequence[np.ndarray | None]:
        raise NotImplementedError("the vector backend does not render: use patrol_v0.parallel_env for pictures")

    def __enter__(self) -> VectorVecEnv:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
