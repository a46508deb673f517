"""rllib: multi-agent PPO on ``patrol_v0`` with RLlib (the ``ray`` extra).

An optional integration in its own module, which imports Ray and RLlib at the top: import it
only with the extra installed (``pip install 'safetime_env[ray]'``); nothing else in the
package imports it except ``safetime train --backend rllib``. RLlib is used as it is (PPO,
env runners, checkpoints). The trained policy loads without Ray's cluster through
:class:`safetime_env.agents.RLlibPolicy` (:mod:`safetime_env.agents.loading`).

=====================================  ======================================================
name                                   what
=====================================  ======================================================
:class:`PatrolMultiAgentEnv`           ``patrol_v0`` (optionally shielded) as an RLlib
                                       ``MultiAgentEnv`` (a thin adapter, see below)
:func:`make_rllib_env`                 that adapter from an env_config
:func:`register_envs`                  registers :data:`ENV_NAME` and :data:`SHIELDED_ENV_NAME`
                                       with ``ray.tune.registry.register_env``
:func:`ppo_config`                     RLlib ``PPOConfig`` (new API stack), shared or
                                       per-robot policies, CPU only, a small MLP
:func:`rllib_train`                    PPO through RLlib -> :class:`RLlibTrainResult`
=====================================  ======================================================

**Why not RLlib's own PettingZoo wrapper.** ``ray.rllib.env.wrappers.pettingzoo_env.
ParallelPettingZooEnv`` (Ray 2.61) gets three things wrong for ``patrol_v0``:

1. ``render()`` calls ``par_env.render(self.render_mode)``: PettingZoo's ``render()``
   takes no argument (since PettingZoo 1.22), so it raises ``TypeError``; and the
   wrapper's ``render_mode`` is gymnasium's class default ``None``, not the env's.
2. ``agents`` / ``possible_agents`` come from ``set(par_env.agents)``: their order is
   string-hash order, so it changes with ``PYTHONHASHSEED`` from process to process
   (the driver and each env runner can disagree), instead of ``robot_0 ... robot_{N-1}``.
3. ``agents`` is a snapshot taken after an extra, unseeded ``reset()`` in the
   constructor, never updated again; it only works because our team is fixed. Only the
   old-stack ``Dict`` spaces are set, not the new stack's ``observation_spaces`` /
   ``action_spaces``.

The observation and action spaces themselves (``Box(-1, 1)``, float32) it handles
correctly. The adapter here keeps the team fixed for the whole life of the env
(``agents == possible_agents == robot_0 ... robot_{N-1}``): PettingZoo empties
``par_env.agents`` at truncation, but the episode's end reaches RLlib through the
``"__all__"`` flags, and RLlib's env checker validates the keys of a step's dicts against
``env.agents`` read *after* the step, which an emptied list would fail at truncation.

**env_config** of :data:`ENV_NAME` / :data:`SHIELDED_ENV_NAME` (unknown keys are errors):

=================  ============================  ========================================
key                default                       meaning
=================  ============================  ========================================
``scenario``       ``"corridor"``                scenario name (``patrol_v0``)
``n_robots``       scenario default              team size
``channel``        ``"default"``                 channel spec: ``"default"`` = the env's
                                                 default dropout, ``None`` = perfect link
``max_cycles``     scenario default              steps per episode
``fallback``       ``None`` / ``"safe_time"``    shield fallback; ``None`` = bare env
                                                 (the unshielded name's default)
``filter``         ``None``                      ``None`` or ``"cbf"`` (needs a fallback)
``margin``         ``None``                      shield margin (m), default derived
``render_mode``    ``None``                      ``"rgb_array"`` or ``"human"``
any other          --                            a ``patrol_v0.parallel_env`` argument or
                                                 scenario field (``n_rays``, ``v_max``, ...)
=================  ============================  ========================================

**Arguments** of :func:`rllib_train` (keyword-only):

=====================  ===============  ================================================
argument               default          meaning
=====================  ===============  ================================================
``total_timesteps``    (required)       agent steps to sample (at least one iteration)
``seed``               (required)       RLlib's ``debugging(seed=...)``: torch, env runners
``shield``             (required)       train in the shield (:data:`SHIELDED_ENV_NAME`)
                                        or on the bare env (:data:`ENV_NAME`)
``out_dir``            (required)       gets ``checkpoint/`` and ``logs/``
``scenario``           ``"corridor"``   scenario name
``n_robots``           4                team size (``None``: scenario default)
``address``            ``None``         Ray to use: the running one, else a local one;
                                        ``"auto"``, ``"ray://host:10001"``, ``"local"``
``num_env_runners``    1                RLlib env runner actors (1 CPU each; 0 = sample
                                        in this process)
``shared``             ``True``         parameter sharing, else one module per robot
``channel``            ``"default"``    the env's default dropout; ``None`` = a
                                        perfect link; or a spec
``fallback``           ``"safe_time"``  the shield's fallback (with ``shield``)
``filter``             ``None``         ``"cbf"``: the shield's barrier filter
``max_cycles``         ``None``         episode length (scenario default)
``train_batch_size``   1000             env steps per iteration
``minibatch_size``     256              SGD minibatch (agent steps)
``num_epochs``         5                SGD passes over each batch
``lr``                 3e-4             Adam learning rate
``hidden``             (64, 64)         MLP widths (tanh) of policy and value nets
``eval_episodes``      3                episodes of the trained policy (run_episode)
``eval_seed``          10000            their seeds: ``eval_seed + k``
``checkpoint_every``   ``None``         also save every that many iterations
``progress``           ``True``         a tqdm bar with the iteration and return per robot
``torch_threads``      1                torch threads of the learner (this process)
=====================  ===============  ================================================

**Policies.** ``shared=True``: parameter sharing, every robot maps to the module
:data:`SHARED_MODULE` (as the SB3 backend); ``shared=False``: one module per robot,
module id = agent id. Each module is RLlib's default PPO MLP (``hidden`` = (64, 64),
tanh, separate value network), Gaussian actions, CPU only (``num_gpus_per_learner=0``).

**Steps.** ``total_timesteps`` counts *agent* steps, as the SB3 backend does on the
SuperSuit vec env (one vec-env slot per robot): an env step of N robots is N timesteps.
``train_batch_size`` is in env steps (RLlib's ``train_batch_size_per_learner``).

**Checkpoints.** ``rllib_train`` saves with ``algo.save(out_dir / "checkpoint")`` and
adds ``safetime_policy.json`` (agent -> module mapping and the env_config) beside
RLlib's files; :class:`RLlibPolicy` restores only the ``MultiRLModule`` from it (no Ray
cluster needed) and acts per agent from its own observation (decentralized execution),
the mean action by default, clipped to the action box as RLlib's env runners do.

Face layer. Imports :mod:`safetime_env.experiments`, :mod:`safetime_env.distributed`
(``ray_session``), :mod:`safetime_env.outputs`, :mod:`safetime_env.progress`,
:mod:`safetime_env.report` and :mod:`safetime_env.agents.loading`; only the CLI imports it.

Version history: v0 (the RLlib half of ``safetime_env.distributed`` v1, same behaviour;
``channel=None`` now means a perfect link, as everywhere, and the default is ``"default"``).
"""

from __future__ import annotations

import contextlib
import json
import math
import numbers
import os
import shutil
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import gymnasium
import numpy as np
from ray.rllib.algorithms.algorithm import Algorithm
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
from ray.rllib.core.rl_module.rl_module import RLModuleSpec
from ray.rllib.env.multi_agent_env import MultiAgentEnv
from ray.rllib.utils.metrics import (
    ENV_RUNNER_RESULTS,
    EPISODE_LEN_MEAN,
    EPISODE_RETURN_MEAN,
    LEARNER_RESULTS,
    NUM_AGENT_STEPS_SAMPLED_LIFETIME,
    NUM_ENV_STEPS_SAMPLED_LIFETIME,
    NUM_EPISODES_LIFETIME,
)
from ray.rllib.utils.typing import AgentID, EpisodeType, MultiAgentDict
from ray.tune.registry import register_env

from ._checks import as_int
from .agents.loading import POLICY_META, RLLIB_CHECKPOINT_DIR, RLlibPolicy
from .distributed import check_address, ray_session
from .experiments import ChannelSpec, Env, make_env, patrol_env, run_episode
from .experiments import torch_threads as torch_threads_  # rllib_train has an argument torch_threads
from .outputs import StagedFiles, check_output_dir, replace_directory
from .patrol_v0 import PatrolEnv
from .progress import progress_bar
from .report import json_default, write_csv

__all__ = [
    "ENV_NAME", "SHIELDED_ENV_NAME", "SHARED_MODULE", "POLICY_META", "PatrolMultiAgentEnv", "make_rllib_env",
    "register_envs", "ppo_config", "rllib_train", "RLlibTrainResult",
]

#: Registered name of the bare env (stop on loss) for ``config.environment(...)``.
ENV_NAME = "safetime_patrol_v0"
#: Registered name of the env wrapped in :class:`~safetime_env.wrappers.SafeTimeShield`.
SHIELDED_ENV_NAME = "safetime_patrol_v0_shielded"
#: Module id of the shared policy (parameter sharing).
SHARED_MODULE = "shared"

_ADAPTER_KEYS = ("fallback", "filter", "margin", "render_mode")


# ----------------------------------------------------------------------------- the env
def _env_kwargs(config: Mapping[str, Any] | None, shielded: bool) -> tuple[dict[str, Any], dict[str, Any]]:
    """Split an env_config into (adapter options, patrol_v0 kwargs)."""
    cfg = dict(config or {})
    opts: dict[str, Any] = {"fallback": "safe_time" if shielded else None, "filter": None, "margin": None,
                            "render_mode": None}
    for key in _ADAPTER_KEYS:
        if key in cfg:
            opts[key] = cfg.pop(key)
    if shielded and opts["fallback"] is None:
        raise ValueError(f"env_config['fallback'] of {SHIELDED_ENV_NAME} must name a shield fallback, got None")
    cfg.setdefault("scenario", "corridor")
    return opts, cfg


def _make_env(config: Mapping[str, Any] | None, shielded: bool, **overrides: Any) -> Env:
    opts, kwargs = _env_kwargs(config, shielded)
    opts.update(overrides)
    return make_env(fallback=opts["fallback"], filter=opts["filter"], margin=opts["margin"],
                    render_mode=opts["render_mode"], **kwargs)


class PatrolMultiAgentEnv(MultiAgentEnv):
    """``patrol_v0`` (shielded if ``env_config['fallback']`` is set) as an RLlib
    ``MultiAgentEnv``. See the module docstring for the env_config keys and for what
    RLlib's ``ParallelPettingZooEnv`` gets wrong (render, agent order, a stale agents
    snapshot), which is why this adapter exists."""

    def __init__(self, config: Mapping[str, Any] | None = None, *, shielded: bool = False) -> None:
        super().__init__()
        opts, _ = _env_kwargs(config, shielded)
        self.fallback: str | float | None = opts["fallback"]
        self.render_mode: str | None = opts["render_mode"]
        self.par_env = _make_env(config, shielded)
        # Fixed team, in index order (see the module docstring).
        team = [str(a) for a in self.par_env.possible_agents]  # robot_0 ... robot_{N-1}
        self.possible_agents = list(team)
        self.agents = list(team)
        self._agent_ids = set(team)  # old-stack attribute RLlib's env checker looks for
        self.observation_spaces = {a: self.par_env.observation_space(a) for a in team}
        self.action_spaces = {a: self.par_env.action_space(a) for a in team}
        self.observation_space = gymnasium.spaces.Dict({a: self.observation_spaces[a] for a in team})
        self.action_space = gymnasium.spaces.Dict({a: self.action_spaces[a] for a in team})

    # RLlib's MultiAgentEnv subclasses gymnasium.Env but returns per-agent dicts from reset
    # and step: RLlib's signatures, not gymnasium's (mypy does not analyse Ray: pyproject.toml).
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None,
              ) -> tuple[MultiAgentDict, MultiAgentDict]:
        observations, infos = self.par_env.reset(seed=seed, options=options)
        return cast(MultiAgentDict, observations), cast(MultiAgentDict, infos)  # agent ids are str

    def step(self, action_dict: MultiAgentDict,
             ) -> tuple[MultiAgentDict, MultiAgentDict, MultiAgentDict, MultiAgentDict, MultiAgentDict]:
        # RLlib's ids are Hashable; ours are the str robot names
        observations, rewards, terminations, truncations, infos = self.par_env.step(
            cast(dict[str, Any], action_dict))
        done = cast(MultiAgentDict, dict(terminations))
        cut = cast(MultiAgentDict, dict(truncations))
        done["__all__"] = bool(terminations) and all(terminations.values())
        cut["__all__"] = bool(truncations) and all(truncations.values())
        return (cast(MultiAgentDict, observations), cast(MultiAgentDict, rewards), done, cut,
                cast(MultiAgentDict, infos))

    def render(self) -> Any:
        return self.par_env.render()

    def close(self) -> None:
        self.par_env.close()

    @property
    def patrol_env(self) -> PatrolEnv:
        """The underlying :class:`~safetime_env.patrol_v0.PatrolEnv`."""
        return patrol_env(self.par_env)


def make_rllib_env(env_config: Mapping[str, Any] | None = None, shielded: bool = False) -> PatrolMultiAgentEnv:
    """A :class:`PatrolMultiAgentEnv` from an env_config (the registered creators call this)."""
    return PatrolMultiAgentEnv(env_config, shielded=shielded)


def _create_bare(env_config: Mapping[str, Any]) -> PatrolMultiAgentEnv:
    return make_rllib_env(env_config, shielded=False)


def _create_shielded(env_config: Mapping[str, Any]) -> PatrolMultiAgentEnv:
    return make_rllib_env(env_config, shielded=True)


def register_envs() -> tuple[str, str]:
    """Register :data:`ENV_NAME` (bare env) and :data:`SHIELDED_ENV_NAME` with Tune's
    registry so that ``config.environment("safetime_patrol_v0_shielded", env_config=...)``
    works on every env runner; returns the two names."""
    register_env(ENV_NAME, _create_bare)
    register_env(SHIELDED_ENV_NAME, _create_shielded)
    return ENV_NAME, SHIELDED_ENV_NAME


# ----------------------------------------------------------------------------- PPO
def _map_shared(agent_id: AgentID, episode: EpisodeType | None = None, **kwargs: object) -> str:
    return SHARED_MODULE


def _map_per_robot(agent_id: AgentID, episode: EpisodeType | None = None, **kwargs: object) -> str:
    return str(agent_id)  # the agent ids are the module ids (robot_0, ...)


def ppo_config(env_config: Mapping[str, Any], *, shielded: bool, agents: Sequence[str], shared: bool = True,
               seed: int = 0, num_env_runners: int = 1, train_batch_size: int = 1000, minibatch_size: int = 256,
               num_epochs: int = 5, lr: float = 3e-4, gamma: float = 0.99, hidden: Sequence[int] = (64, 64),
               entropy_coeff: float = 0.0) -> PPOConfig:
    """RLlib's ``PPOConfig`` for the registered env (new API stack, CPU only)."""
    num_env_runners = as_int("num_env_runners", num_env_runners, 0)
    train_batch_size = as_int("train_batch_size", train_batch_size, 1)
    minibatch_size = as_int("minibatch_size", minibatch_size, 1)
    num_epochs = as_int("num_epochs", num_epochs, 1)
    widths = [as_int("hidden", h, 1) for h in hidden]
    for name, value in (("lr", lr), ("gamma", gamma), ("entropy_coeff", entropy_coeff)):
        if not isinstance(value, numbers.Real) or not math.isfinite(value) or value < 0:
            raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    if lr <= 0 or gamma > 1:
        raise ValueError(f"lr must be > 0 and gamma <= 1, got lr={lr!r}, gamma={gamma!r}")
    if not agents:
        raise ValueError("agents must list the env's agents")
    modules = [SHARED_MODULE] if shared else list(agents)
    register_envs()
    return (
        PPOConfig()
        .environment(SHIELDED_ENV_NAME if shielded else ENV_NAME, env_config=dict(env_config))
        .framework("torch")
        .env_runners(num_env_runners=num_env_runners, num_envs_per_env_runner=1, num_cpus_per_env_runner=1,
                     rollout_fragment_length="auto")
        .learners(num_learners=0, num_gpus_per_learner=0)
        .training(train_batch_size_per_learner=train_batch_size, minibatch_size=minibatch_size,
                  num_epochs=num_epochs, lr=lr, gamma=gamma, entropy_coeff=entropy_coeff)
        .multi_agent(policies=set(modules), policy_mapping_fn=_map_shared if shared else _map_per_robot)
        .rl_module(
            rl_module_spec=MultiRLModuleSpec(rl_module_specs={m: RLModuleSpec() for m in modules}),
            model_config=DefaultModelConfig(fcnet_hiddens=widths, fcnet_activation="tanh", vf_share_layers=False),
        )
        .debugging(seed=int(seed))
    )


@dataclass(frozen=True)
class RLlibTrainResult:
    """What :func:`rllib_train` returns (the CLI reads ``model_path``, ``log_dir``, ``seconds``)."""

    model_path: Path                    # the RLlib checkpoint directory (with safetime_policy.json)
    log_dir: Path                       # progress.csv (one row per iteration) and evaluation.json
    seconds: float                      # building the algorithm + training (not the evaluation)
    setup_seconds: float                # building the algorithm (env runners, modules)
    iterations: int
    timesteps: int                      # agent steps sampled
    env_steps: int
    history: tuple[dict[str, Any], ...]  # one dict per iteration (see progress.csv)
    evaluation: dict[str, Any]          # mean EpisodeMetrics of the trained policy (run_episode), + "episodes"


def _nan(x: Any) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return float("nan")


def _row(it: int, result: Mapping[str, Any], t0: float, iter_seconds: float,
         modules: Sequence[str]) -> dict[str, Any]:
    runners = result.get(ENV_RUNNER_RESULTS, {})
    learners = result.get(LEARNER_RESULTS, {})
    agent_steps = runners.get(NUM_AGENT_STEPS_SAMPLED_LIFETIME, 0)
    if isinstance(agent_steps, dict):  # some versions report it per agent
        agent_steps = sum(agent_steps.values())
    row: dict[str, Any] = {
        "iteration": it,
        "env_steps": int(runners.get(NUM_ENV_STEPS_SAMPLED_LIFETIME, 0)),
        "agent_steps": int(agent_steps),
        "episodes": int(runners.get(NUM_EPISODES_LIFETIME, 0)),
        # RLlib's episode return sums every robot's reward; per robot matches SB3's ep_rew_mean.
        "episode_return_mean": _nan(runners.get(EPISODE_RETURN_MEAN)),
        "episode_len_mean": _nan(runners.get(EPISODE_LEN_MEAN)),
        "seconds": time.perf_counter() - t0,  # since the algorithm was built
        "iter_seconds": iter_seconds,
    }
    for key in ("policy_loss", "vf_loss", "entropy", "mean_kl_loss"):
        vals = [_nan(learners.get(m, {}).get(key)) for m in modules]
        vals = [v for v in vals if not math.isnan(v)]
        row[key] = float(np.mean(vals)) if vals else float("nan")
    return row


def rllib_train(*, total_timesteps: int, seed: int, shield: bool, out_dir: str | os.PathLike[str],
                scenario: str = "corridor", n_robots: int | None = 4, address: str | None = None,
                num_env_runners: int = 1, shared: bool = True, channel: ChannelSpec = "default",
                fallback: str | float = "safe_time",
                filter: str | None = None, max_cycles: int | None = None, train_batch_size: int = 1000,
                minibatch_size: int = 256, num_epochs: int = 5, lr: float = 3e-4,
                hidden: Sequence[int] = (64, 64), eval_episodes: int = 3, eval_seed: int = 10_000,
                checkpoint_every: int | None = None, progress: bool = True,
                torch_threads: int | None = 1) -> RLlibTrainResult:
    """Multi-agent PPO on ``patrol_v0`` through RLlib; see the module docstring.

    ``shield``: train inside :class:`SafeTimeShield` (``fallback``, ``filter``) or on the
    bare env. ``channel``: ``"default"`` = the env's default dropout
    (``comms.DEFAULT_CHANNEL``), ``None`` = a perfect link, or a channel spec.
    ``address``: see :func:`ray_session` (``None``: the running Ray, or a local one).
    Iterations run until ``total_timesteps`` agent steps are sampled (at least one). The
    checkpoint goes to ``out_dir/checkpoint`` (also every ``checkpoint_every`` iterations);
    ``out_dir/logs`` gets ``progress.csv`` and ``evaluation.json``: the trained policy
    (:class:`RLlibPolicy`, deterministic) over ``eval_episodes`` episodes (seeds
    ``eval_seed + k``) with :func:`run_episode`.
    ``torch_threads``: torch intra-op threads in this process (where the learner runs)
    while training, as the SB3 backend (``None``: leave torch's setting); env runners are
    Ray actors of one CPU each.
    """
    total_timesteps = as_int("total_timesteps", total_timesteps, 1)
    seed = as_int("seed", seed, 0)
    eval_episodes = as_int("eval_episodes", eval_episodes, 0)
    if checkpoint_every is not None:
        checkpoint_every = as_int("checkpoint_every", checkpoint_every, 1)
    if torch_threads is not None:
        torch_threads = as_int("torch_threads", torch_threads, 1)
    if n_robots is not None:
        n_robots = as_int("n_robots", n_robots, 1)
    if not isinstance(shield, bool):
        raise ValueError(f"shield must be a bool, got {shield!r}")
    if not isinstance(shared, bool):
        raise ValueError(f"shared must be a bool, got {shared!r}")
    if not shield and filter is not None:
        raise ValueError("filter needs the shield: pass shield=True to use filter='cbf'")
    check_address(address, allow_none=True)

    env_config: dict[str, Any] = {"scenario": scenario, "channel": channel}
    if n_robots is not None:
        env_config["n_robots"] = n_robots
    if max_cycles is not None:
        env_config["max_cycles"] = max_cycles
    if shield:
        env_config["fallback"] = fallback
        env_config["filter"] = filter
    probe = make_rllib_env(env_config, shielded=shield)  # validates the config before Ray starts
    agents = [str(a) for a in probe.possible_agents]
    probe.close()

    out = check_output_dir(out_dir, "out_dir")
    ckpt_dir = (out / RLLIB_CHECKPOINT_DIR).resolve()
    log_dir = (out / "logs").resolve()
    modules = [SHARED_MODULE] if shared else agents
    meta = {
        "format": "safetime_rllib_policy/v0", "env_name": SHIELDED_ENV_NAME if shield else ENV_NAME,
        "env_config": env_config, "shield": shield, "shared": shared,
        "modules": {a: (SHARED_MODULE if shared else a) for a in agents}, "seed": seed, "algorithm": "PPO",
    }

    config = ppo_config(env_config, shielded=shield, agents=agents, shared=shared, seed=seed,
                        num_env_runners=num_env_runners, train_batch_size=train_batch_size,
                        minibatch_size=minibatch_size, num_epochs=num_epochs, lr=lr, hidden=hidden)
    t_start = time.perf_counter()
    history: list[dict[str, Any]] = []
    with ray_session(address), torch_threads_(torch_threads):
        algo = config.build_algo()
        t0 = time.perf_counter()
        setup_seconds = t0 - t_start
        bar = progress_bar(total_timesteps, f"rllib PPO ({'shielded' if shield else 'bare'})", "step", progress)
        try:
            done = 0
            while not history or done < total_timesteps:
                t_iter = time.perf_counter()
                result = algo.train()
                row = _row(len(history) + 1, result, t0, time.perf_counter() - t_iter, modules)
                history.append(row)
                bar.update(max(0, min(row["agent_steps"], total_timesteps) - done))
                done = row["agent_steps"]
                bar.set_postfix_str(f"it {row['iteration']} return/robot "
                                    f"{row['episode_return_mean'] / len(agents):.2f}")
                if checkpoint_every and row["iteration"] % checkpoint_every == 0:
                    _save(algo, ckpt_dir, meta)
            _save(algo, ckpt_dir, meta)
        finally:
            bar.close()
            algo.stop()
            # Tune's Trainable makes an (empty) logdir under ~/ray_results; our logs are in log_dir.
            with contextlib.suppress(OSError, AttributeError, TypeError):
                os.rmdir(algo.logdir)
    train_seconds = time.perf_counter() - t_start

    with torch_threads_(torch_threads):
        evaluation = _evaluate(ckpt_dir, env_config, shield, eval_episodes, eval_seed)
    # both logs replace an earlier run's only when complete (safetime_env.outputs)
    with StagedFiles(log_dir) as files:
        write_csv(history, files.path("progress.csv"))
        files.path("evaluation.json").write_text(json.dumps(
            {"env_config": env_config, "shielded": shield, "train_seconds": train_seconds, **evaluation},
            indent=1, default=json_default))
    last = history[-1]
    return RLlibTrainResult(
        model_path=ckpt_dir, log_dir=log_dir, seconds=train_seconds, setup_seconds=setup_seconds,
        iterations=len(history),
        timesteps=last["agent_steps"], env_steps=last["env_steps"], history=tuple(history),
        evaluation=evaluation,
    )


def _save(algo: Algorithm, ckpt_dir: Path, meta: Mapping[str, Any]) -> None:
    # a complete checkpoint beside the old one, then swapped in: a run that dies while
    # saving leaves the previous checkpoint whole
    ckpt_dir.parent.mkdir(parents=True, exist_ok=True)
    staged = Path(tempfile.mkdtemp(prefix=f".{ckpt_dir.name}.", dir=ckpt_dir.parent))
    try:
        algo.save(str(staged))
        (staged / POLICY_META).write_text(json.dumps(meta, indent=1, default=json_default))
        replace_directory(staged, ckpt_dir)
    finally:
        shutil.rmtree(staged, ignore_errors=True)


def _evaluate(ckpt_dir: Path, env_config: Mapping[str, Any], shield: bool, episodes: int,
              seed0: int) -> dict[str, Any]:
    """Mean :class:`EpisodeMetrics` of the checkpoint's deterministic policy."""
    if episodes == 0:
        return {"episodes": 0}
    policy = RLlibPolicy(ckpt_dir)
    rows = []
    for k in range(episodes):
        env = _make_env(env_config, shield, render_mode=None)
        try:
            rows.append(run_episode(env, policy, seed=seed0 + k).to_dict())
        finally:
            env.close()
    summary: dict[str, Any] = {"episodes": episodes}
    for key in rows[0]:
        vals = [r[key] for r in rows]
        if "collisions" in key or key == "filter_failures":
            summary[key] = int(sum(vals))  # counts: summed over episodes, as ablation.summarize does
        elif all(v == vals[0] for v in vals) and isinstance(vals[0], int):
            summary[key] = vals[0]
        else:
            with np.errstate(all="ignore"):
                summary[key] = float(np.nanmean(vals)) if not all(math.isnan(v) for v in vals) else float("nan")
    summary["per_episode"] = rows
    return summary
