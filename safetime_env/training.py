"""Training and cross-evaluation of shared-parameter PPO policies (Stable-Baselines3 + SuperSuit).

One PPO policy acts
for every robot from that robot's own observation (parameter sharing, decentralized
execution): SuperSuit turns a ``patrol_v0`` parallel env of N robots into a vector env of N
single-agent envs (``pettingzoo_env_to_vec_env_v1``) and concatenates ``n_envs`` copies of
it (``concat_vec_envs_v1``), so PPO sees ``n_envs * N`` environments and one PPO
"timestep" is one robot-step.

===========================================  =================================================
function                                     what
===========================================  =================================================
``make_vec_env(n_envs, seed, *, shield...)`` the SB3 vector env (:class:`PatrolVecEnv`)
``train(*, total_timesteps, seed, shield,``  PPO ("MlpPolicy", CPU), CSV (+ TensorBoard if
``out_dir, ...) -> TrainResult``             installed) logs, ``model.zip``, ``config.json``
``load_model(path)``                         the PPO model ``train`` saved, on the CPU
``trained_with_shield(path)``                what its ``config.json`` says (or None)
===========================================  =================================================

The cross evaluation (``evaluate``, ``cross_evaluate``, ``summarize``, ``write_records``,
``read_records``, ``RECORD_KEYS``, ``METRIC_KEYS``) is :mod:`safetime_env.evaluation`; the
names are re-exported here, as they were defined here before v2.

Arguments of :func:`train` (those of :func:`make_vec_env` are the same env arguments):

===================  =================  =====================================================
argument             default            meaning
===================  =================  =====================================================
``total_timesteps``  (required)         PPO timesteps = robot-steps (``n_envs * N`` per
                                        vector step); PPO stops at the first full rollout
                                        that reaches it
``seed``             (required)         seeds PPO (torch, its action space) and the envs:
                                        env copy ``k`` is reset with ``seed + k``
``shield``           (required)         train inside :class:`SafeTimeShield` (fallback
                                        ``safe_time``): the certified safe times go into
                                        the packets, so a robot that loses its link keeps
                                        going instead of stopping; without it the bare env
                                        stops on loss (safe time 0)
``out_dir``          (required)         gets ``model.zip``, ``config.json``, ``logs/``
``scenario``         ``"corridor"``     :mod:`safetime_env.scenarios` preset
``n_robots``         4                  team size N
``channel``          ``"default"``      packet-loss spec (GE, 20 % loss, bursts of 5)
``max_cycles``       ``None``           episode length (scenario default: 500 steps)
``filter``           ``None``           ``"cbf"``: the shield's barrier filter (needs
                                        ``shield=True``)
``n_envs``           4                  env copies (each with N robots)
``num_cpus``         1                  SuperSuit worker processes (1 = in process)
``progress_bar``     ``True``           SB3's tqdm/rich bar
``log_formats``      ``None``           SB3 logger formats; ``None`` = ``("csv",
                                        "tensorboard")`` with TensorBoard dropped (and a
                                        note in the result) when the ``tensorboard``
                                        package is missing
``ppo_kwargs``       ``None``           overrides of :data:`DEFAULT_PPO_KWARGS` (any PPO
                                        argument but ``policy env seed device verbose
                                        tensorboard_log``)
``torch_threads``    1                  torch intra-op threads while training (restored
                                        after; ``None`` = leave torch's setting). One
                                        thread: the MLP is tiny, and on a shared 2-core box
                                        two threads made a tiny run 8x slower
``backend``          ``"vector"``       ``"vector"``: the copies stepped together
                                        (:func:`safetime_env.patrol_v0.vector_env`);
                                        ``"supersuit"``: SuperSuit's concatenation (the
                                        only one with ``num_cpus > 1``). The same
                                        observations, rewards and dones, so the same
                                        model for the same seed; vector is faster
===================  =================  =====================================================

``out_dir`` receives ``model.zip``, ``config.json`` (the :class:`TrainConfig`, the PPO
arguments used, the result and package versions) and ``logs/`` (SB3's ``progress.csv``,
TensorBoard event files, and ``notes.txt`` when a note such as "tensorboard is not
installed" applies).

Traps of SuperSuit 3.11 with SB3 2.x, handled by :class:`PatrolVecEnv` (a subclass of
SuperSuit's ``SB3VecEnvWrapper``):

* Its wrapper has no working ``seed()``: SB3's ``VecEnvWrapper.seed`` forwards to the
  concatenated gymnasium vector env, which has none, so ``PPO(seed=...)`` and
  ``reset(seed=...)`` raise ``AttributeError``; and its ``reset()`` never passes a seed
  down. Here ``seed(s)`` stores ``s`` and the next ``reset()`` resets env copy ``k`` with
  ``seed + k`` (SB3's convention: a seed applies at the next reset; ``seed(None)`` keeps
  the envs' current streams, it never draws from the global RNG).
* With ``num_cpus > 1`` SuperSuit's own seeding gives worker ``i`` the seed ``s + i`` and
  its ``j``-th env ``s + i + j``, so copies in different workers share seeds; and its reset
  infos come back unflattened. Here each worker is reset with ``seed + (index of its first
  copy)``, so the copies get ``seed + k`` whatever ``num_cpus`` (the same data as in
  process), and the infos are flattened.
* SuperSuit folds truncation into ``done`` without SB3's ``TimeLimit.truncated`` flag, so
  PPO would treat the time limit (the env's only episode end) as a terminal state and
  never bootstrap its value; here the flag is set on truncation.
* Worker processes keep the interpreter alive at exit unless closed: :func:`make_vec_env`'s
  result is a context manager (``close()`` is idempotent) and :func:`train` uses it in a
  ``with`` block, so the workers end even when training fails.
* SB3's ``VecEnv.__init__`` (of ``VecMonitor``) asks the wrapper for ``get_attr("render_mode")``,
  which the concatenated env cannot answer (a warning on every run); answered here.

Reproducibility: with ``num_cpus=1`` the same ``seed`` gives the same trained parameters
bit for bit (CPU torch, same ``torch_threads``; tested with ``n_envs=1``); after ``seed(s)``
the vector env's runs are the same whatever ``num_cpus``.

:data:`DEFAULT_PPO_KWARGS` are SB3's defaults with shorter rollouts; with them the
learning check (``benchmarks/bench_learning.py``: shield, corridor, 4 robots, default
channel, 300k timesteps, about 5 min on 2 shared cores) clearly beats random robots.

Face layer. Imports :mod:`safetime_env.experiments`, :mod:`safetime_env.evaluation` (for the
re-exports), :mod:`safetime_env.outputs`, :mod:`safetime_env.report` and the agents' loaders;
imported by the CLI and the examples only.

Version history: v0 (initial); v1: outputs staged (:mod:`safetime_env.outputs`): a failed run keeps
the earlier ``model.zip``, ``config.json`` and ``logs/``; :func:`cross_evaluate` loads every
model before the first episode, ``progress=``, ``trained=``; :func:`trained_with_shield`; v2: the
cross evaluation in :mod:`safetime_env.evaluation`, the loaders in
:mod:`safetime_env.agents.loading` (every name still here).
"""

from __future__ import annotations

import dataclasses
import importlib.util
import inspect
import json
import os
import shutil
import tempfile
import time
import warnings
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import supersuit
from stable_baselines3 import PPO
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import VecMonitor
from supersuit.vector.concat_vec_env import ConcatVecEnv
from supersuit.vector.multiproc_vec import ProcConcatVec, decompress_info, numpy_deepcopy
from supersuit.vector.sb3_vector_wrapper import SB3VecEnvWrapper

from ._checks import as_int, fields_from_dict
from .agents.loading import SB3_CONFIG_FILE, SB3_MODEL_FILE, trained_with_shield
from .agents.loading import load_sb3_model as load_model
from .evaluation import METRIC_KEYS, RECORD_KEYS, cross_evaluate, evaluate, read_records, summarize, write_records
from .experiments import ChannelSpec, channel_model, make_env
from .experiments import torch_threads as torch_threads_  # train() has an argument torch_threads
from .outputs import StagedFiles, check_output_dir, replace_directory
from .report import json_default
from .sb3_vector import CopySeeding, VectorVecEnv

__all__ = [
    "DEFAULT_BACKEND", "DEFAULT_PPO_KWARGS", "METRIC_KEYS", "TRAIN_BACKENDS", "RECORD_KEYS", "PatrolVecEnv",
    "TrainConfig", "TrainResult",
    "cross_evaluate", "evaluate", "load_model", "make_vec_env", "read_records", "summarize", "train",
    "tensorboard_available", "trained_with_shield", "write_records",
]

#: PPO hyperparameters used unless ``ppo_kwargs`` overrides them. ``n_steps`` is per SB3 env
#: (= per robot), so a rollout is ``n_steps * n_envs * N`` robot-steps (4096 by default).
#: The SB3 vector envs of :func:`make_vec_env`: the vector env (default: measured faster,
#: ``benchmarks/bench_vector.py`` and the README's training table) or SuperSuit's concatenation.
TRAIN_BACKENDS = ("vector", "supersuit")
DEFAULT_BACKEND = "vector"

DEFAULT_PPO_KWARGS: dict[str, Any] = {
    "n_steps": 256,
    "batch_size": 256,
    "n_epochs": 10,
    "learning_rate": 3e-4,
    "gamma": 0.99,
    "gae_lambda": 0.95,
    "clip_range": 0.2,
    "ent_coef": 0.0,
}

#: Arguments that :func:`train` sets itself.
_RESERVED_PPO = frozenset({"policy", "env", "seed", "device", "verbose", "tensorboard_log", "_init_setup_model"})
_PPO_ARGS = frozenset(inspect.signature(PPO.__init__).parameters) - {"self"}
_LOG_FORMATS = ("stdout", "csv", "log", "json", "tensorboard")

def tensorboard_available() -> bool:
    """True if the ``tensorboard`` package (needed by SB3's TensorBoard logger) is importable."""
    return importlib.util.find_spec("tensorboard") is not None


def _channel_dict(channel: ChannelSpec) -> dict[str, Any]:
    """The channel spec as a JSON-able dict (``None`` = perfect link)."""
    return channel_model(channel).to_dict()


# ---------------------------------------------------------------------------- vector env
class PatrolVecEnv(CopySeeding, SB3VecEnvWrapper):
    """SuperSuit's SB3 wrapper with a working ``seed()``, per-copy seeds and truncation flags.

    ``venv`` is what ``supersuit.concat_vec_envs_v1`` wraps (a ``ConcatVecEnv`` in process,
    a ``ProcConcatVec`` with workers); ``n_envs`` copies of ``n_agents`` robots each. See the
    module docstring for the traps it handles. Use it as a context manager, or ``close()``.
    """

    def __init__(self, venv: ConcatVecEnv | ProcConcatVec, n_envs: int, n_agents: int) -> None:
        if not isinstance(venv, (ConcatVecEnv, ProcConcatVec)):
            raise ValueError(f"venv must be SuperSuit's ConcatVecEnv or ProcConcatVec, got {type(venv).__name__}")
        super().__init__(venv)
        if venv.num_envs != n_envs * n_agents:
            raise ValueError(f"venv has {venv.num_envs} envs, expected n_envs * n_agents = {n_envs * n_agents}")
        self.n_envs = int(n_envs)
        self.n_agents = int(n_agents)
        self._pending_seed: int | None = None
        self._pending_options: dict[str, Any] | None = None
        self.closed = False

    # SB3 API (seed: CopySeeding) ----------------------------------------------------

    def set_options(self, options: dict[str, Any] | None = None) -> None:
        """Reset options (e.g. ``{"poses": ...}``) for every copy at the next reset."""
        if options is not None and not isinstance(options, dict):
            raise ValueError(f"options must be a dict or None (the same for every copy), got {type(options).__name__}")
        self._pending_options = options

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None) -> np.ndarray:
        if seed is not None:
            self.seed(seed)
        if options is not None:
            self.set_options(options)
        seed, self._pending_seed = self._pending_seed, None
        options, self._pending_options = self._pending_options, None
        if isinstance(self.venv, ConcatVecEnv):
            # In process, ConcatVecEnv already resets copy k with seed + k.
            observations, infos = self.venv.reset(seed=seed, options=options)
        else:
            observations, infos = self._reset_workers(seed, options)
        self.reset_infos = list(infos)
        return observations

    def _reset_workers(self, seed: int | None, options: dict[str, Any] | None,
                       ) -> tuple[np.ndarray, list[dict[str, Any]]]:
        # Each worker holds a ConcatVecEnv that adds its local index j to the seed it gets,
        # so worker i must get seed + (global index of its first copy), not seed + i.
        v = self.venv
        for i, pipe in enumerate(v.pipes):
            first = v.idx_starts[i] // self.n_agents
            pipe.send(("reset", (None if seed is None else seed + first, options)))
        compressed = v._receive_info()  # SuperSuit's own step of its reset (no public way to send seeds)
        infos = decompress_info(v.num_envs, v.idx_starts, compressed)
        return numpy_deepcopy(v.observations_buffers), infos

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        observations, rewards, terminations, truncations, infos = self.venv.step_wait()
        terminations = np.asarray(terminations, dtype=bool)
        truncations = np.asarray(truncations, dtype=bool)
        # Copies: SuperSuit's worker path shares one empty dict between several envs.
        infos = [dict(info) for info in infos]
        for i in np.flatnonzero(truncations & ~terminations):
            infos[i]["TimeLimit.truncated"] = True
        return observations, np.asarray(rewards, dtype=np.float32), terminations | truncations, infos

    def get_attr(self, attr_name: str, indices: int | Iterable[int] | None = None) -> list[Any]:
        # SB3's VecEnv.__init__ (e.g. of VecMonitor) asks for render_mode per env; the
        # concatenated gymnasium vector env has no get_attr, so answer from here.
        if attr_name == "render_mode":
            return [self.render_mode] * len(self._get_indices(indices))
        return super().get_attr(attr_name, indices)

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self.venv.close()

    def __enter__(self) -> PatrolVecEnv:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def make_vec_env(n_envs: int, seed: int | None, *, shield: bool, scenario: str = "corridor", n_robots: int | None = 4,
                 channel: ChannelSpec = "default", max_cycles: int | None = None, filter: str | None = None,
                 num_cpus: int = 1, backend: str = DEFAULT_BACKEND, **env_kwargs: Any) -> PatrolVecEnv | VectorVecEnv:
    """``n_envs`` copies of the (shielded or bare) patrol env as one SB3 vector env.

    ``seed`` is applied at the first ``reset()`` (copy ``k`` gets ``seed + k``; ``None``:
    unseeded). ``env_kwargs`` go to :func:`safetime_env.patrol_v0.parallel_env`.
    ``backend``: ``"vector"`` (:func:`safetime_env.patrol_v0.vector_env` under
    :class:`~safetime_env.sb3_vector.VectorVecEnv`, the default: faster, in process) or
    ``"supersuit"`` (SuperSuit's concatenation of parallel envs, :class:`PatrolVecEnv`;
    ``num_cpus > 1`` runs its worker processes); both give the same observations, rewards
    and dones for the same seed. Close the result (or use it in a ``with`` block), in
    particular with ``num_cpus > 1``.
    """
    n_envs = as_int("n_envs", n_envs, 1)
    num_cpus = as_int("num_cpus", num_cpus, 1)
    if backend not in TRAIN_BACKENDS:
        raise ValueError(f"backend must be one of {TRAIN_BACKENDS}, got {backend!r}")
    if seed is not None:
        seed = as_int("seed", seed, 0)
    if not isinstance(shield, (bool, np.bool_)):
        raise ValueError(f"shield must be True or False, got {shield!r}")
    if filter is not None and not shield:
        raise ValueError("filter needs the shield: pass shield=True to use filter='cbf'")
    if backend == "vector":
        if num_cpus != 1:
            raise ValueError(f"num_cpus={num_cpus}: worker processes are for backend='supersuit'; the vector "
                             "backend steps every copy in this process")
        from . import patrol_v0

        venv = patrol_v0.vector_env(n_envs, scenario=scenario, n_robots=n_robots, channel=channel,
                                    max_cycles=max_cycles, fallback="safe_time" if shield else None, filter=filter,
                                    **env_kwargs)
        vector_vec = VectorVecEnv(venv)
        vector_vec.seed(seed)
        return vector_vec
    par_env = make_env(scenario, fallback="safe_time" if shield else None, filter=filter,
                       n_robots=n_robots, channel=channel, max_cycles=max_cycles, **env_kwargs)
    n_agents = len(par_env.possible_agents)
    markov = supersuit.pettingzoo_env_to_vec_env_v1(par_env)
    concat = supersuit.concat_vec_envs_v1(markov, n_envs, num_cpus=num_cpus, base_class="stable_baselines3")
    try:
        vec = PatrolVecEnv(concat.venv, n_envs, n_agents)
    except BaseException:
        concat.venv.close()
        raise
    vec.seed(seed)
    return vec


# ---------------------------------------------------------------------------- training
@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run depends on (see the module docstring's table)."""

    total_timesteps: int
    seed: int
    shield: bool
    scenario: str = "corridor"
    n_robots: int | None = 4
    channel: ChannelSpec = "default"
    max_cycles: int | None = None
    filter: str | None = None
    n_envs: int = 4
    num_cpus: int = 1
    ppo_kwargs: Mapping[str, Any] = field(default_factory=dict)
    torch_threads: int | None = 1
    backend: str = DEFAULT_BACKEND

    def __post_init__(self) -> None:
        as_int("total_timesteps", self.total_timesteps, 1)
        as_int("seed", self.seed, 0)
        as_int("n_envs", self.n_envs, 1)
        as_int("num_cpus", self.num_cpus, 1)
        if self.n_robots is not None:
            as_int("n_robots", self.n_robots, 1)
        if self.max_cycles is not None:
            as_int("max_cycles", self.max_cycles, 1)
        if self.torch_threads is not None:
            as_int("torch_threads", self.torch_threads, 1)
        if not isinstance(self.shield, (bool, np.bool_)):
            raise ValueError(f"shield must be True or False, got {self.shield!r}")
        if not isinstance(self.scenario, str):
            raise ValueError(f"scenario must be a preset name, got {type(self.scenario).__name__}")
        if self.filter is not None and not self.shield:
            raise ValueError("filter needs the shield: pass shield=True to use filter='cbf'")
        if not isinstance(self.ppo_kwargs, Mapping):
            raise ValueError(f"ppo_kwargs must be a dict, got {type(self.ppo_kwargs).__name__}")
        reserved = sorted(set(self.ppo_kwargs) & _RESERVED_PPO)
        if reserved:
            raise ValueError(f"ppo_kwargs may not set {reserved}: train() sets them")
        unknown = sorted(set(self.ppo_kwargs) - _PPO_ARGS)
        if unknown:
            raise ValueError(f"ppo_kwargs has unknown PPO arguments {unknown}")
        _channel_dict(self.channel)  # a bad channel spec fails here, naming its key
        if self.backend not in TRAIN_BACKENDS:
            raise ValueError(f"backend must be one of {TRAIN_BACKENDS}, got {self.backend!r}")
        if self.backend == "vector" and self.num_cpus != 1:
            raise ValueError(f"num_cpus={self.num_cpus}: worker processes are for backend='supersuit'")

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TrainConfig:
        """From a dict (e.g. ``config.json``'s ``"config"``); unknown keys are a ValueError."""
        return fields_from_dict(cls, data)

    @property
    def ppo_arguments(self) -> dict[str, Any]:
        """:data:`DEFAULT_PPO_KWARGS` updated with ``ppo_kwargs``."""
        return {**DEFAULT_PPO_KWARGS, **dict(self.ppo_kwargs)}

    @property
    def env_arguments(self) -> dict[str, Any]:
        """The env arguments of :func:`make_vec_env` and :func:`evaluate`."""
        return {"scenario": self.scenario, "n_robots": self.n_robots, "channel": self.channel,
                "max_cycles": self.max_cycles}

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["ppo_kwargs"] = dict(self.ppo_kwargs)
        d["channel"] = _channel_dict(self.channel)
        return d


@dataclass(frozen=True)
class TrainResult:
    """What :func:`train` produced. ``notes`` says e.g. that TensorBoard was not available."""

    model_path: Path
    log_dir: Path
    config_path: Path
    seconds: float
    timesteps: int
    log_formats: tuple[str, ...]
    notes: tuple[str, ...]
    config: TrainConfig

    @property
    def progress_csv(self) -> Path | None:
        """SB3's CSV log (one row per PPO iteration), if ``csv`` was among the formats."""
        return self.log_dir / "progress.csv" if "csv" in self.log_formats else None

    def to_dict(self) -> dict[str, Any]:
        return {"model_path": str(self.model_path), "log_dir": str(self.log_dir), "config_path": str(self.config_path),
                "seconds": self.seconds, "timesteps": self.timesteps, "log_formats": list(self.log_formats),
                "notes": list(self.notes)}


def _resolve_log_formats(log_formats: str | Iterable[str] | None) -> tuple[tuple[str, ...], tuple[str, ...]]:
    notes: list[str] = []
    if log_formats is None:
        formats = ["csv", "tensorboard"]
        if not tensorboard_available():
            formats.remove("tensorboard")
            notes.append("tensorboard is not installed: logging CSV only "
                         "(pip install tensorboard for TensorBoard logs)")
    else:
        if isinstance(log_formats, str):
            log_formats = (log_formats,)
        formats = list(dict.fromkeys(log_formats))
        unknown = [f for f in formats if f not in _LOG_FORMATS]
        if unknown:
            raise ValueError(f"log_formats has unknown formats {unknown}; known: {list(_LOG_FORMATS)}")
        if "tensorboard" in formats and not tensorboard_available():
            raise ValueError("log_formats asks for 'tensorboard' but the tensorboard package is not installed; "
                             "install it or pass log_formats=None (CSV, plus TensorBoard when available)")
    return tuple(formats), tuple(notes)


def train(*, total_timesteps: int, seed: int, shield: bool, out_dir: str | os.PathLike[str], scenario: str = "corridor",
          n_robots: int | None = 4, channel: ChannelSpec = "default", max_cycles: int | None = None,
          filter: str | None = None,
          n_envs: int = 4, num_cpus: int = 1, progress_bar: bool = True, log_formats: Iterable[str] | None = None,
          ppo_kwargs: Mapping[str, Any] | None = None, torch_threads: int | None = 1,
          backend: str = DEFAULT_BACKEND) -> TrainResult:
    """Train a shared-parameter PPO policy; writes ``model.zip``, ``config.json``, ``logs/``."""
    config = TrainConfig(total_timesteps=total_timesteps, seed=seed, shield=bool(shield), scenario=scenario,
                         n_robots=n_robots, channel=channel, max_cycles=max_cycles, filter=filter, n_envs=n_envs,
                         num_cpus=num_cpus, ppo_kwargs=dict(ppo_kwargs or {}), torch_threads=torch_threads,
                         backend=backend)
    formats, notes = _resolve_log_formats(log_formats)
    out = check_output_dir(out_dir, "out_dir")
    out.mkdir(parents=True, exist_ok=True)
    log_dir = out / "logs"
    model_path = out / SB3_MODEL_FILE
    # The logs of this run go to a temporary directory beside the old ones and replace them,
    # with model.zip and config.json, only once training has succeeded: a failed run
    # leaves an earlier run's outputs as they were.
    staged_logs = Path(tempfile.mkdtemp(prefix=".logs.", dir=out))
    try:
        # The with block closes the vector env even on errors (SuperSuit's workers would outlive the run).
        with torch_threads_(config.torch_threads), make_vec_env(
                config.n_envs, config.seed, shield=config.shield, filter=config.filter, num_cpus=config.num_cpus,
                backend=config.backend, **config.env_arguments) as vec:
            # VecMonitor: per-robot episode returns and lengths in the logs (rollout/ep_rew_mean).
            model = PPO("MlpPolicy", VecMonitor(vec), seed=config.seed, device="cpu", verbose=0,
                        **config.ppo_arguments)
            logger = configure(str(staged_logs), list(formats))
            model.set_logger(logger)
            if notes:
                (staged_logs / "notes.txt").write_text("\n".join(notes) + "\n")
            try:
                with warnings.catch_warnings():
                    # SB3's bar is tqdm.rich, which warns that it is experimental on every run.
                    warnings.filterwarnings("ignore", message="rich is experimental")
                    start = time.perf_counter()
                    model.learn(total_timesteps=config.total_timesteps, progress_bar=bool(progress_bar))
                    seconds = time.perf_counter() - start
            finally:
                logger.close()
            timesteps = int(model.num_timesteps)
            result = TrainResult(model_path=model_path, log_dir=log_dir, config_path=out / SB3_CONFIG_FILE,
                                 seconds=seconds, timesteps=timesteps, log_formats=formats, notes=notes,
                                 config=config)
            import stable_baselines3
            import torch

            from . import __version__

            meta = {"config": config.to_dict(), "ppo_arguments": config.ppo_arguments, "result": result.to_dict(),
                    "versions": {"safetime_env": __version__, "stable_baselines3": stable_baselines3.__version__,
                                 "supersuit": getattr(supersuit, "__version__", "unknown"),
                                 "torch": torch.__version__}}
            with StagedFiles(out) as files:
                model.save(str(files.path(model_path.name)))
                files.path(result.config_path.name).write_text(json.dumps(meta, indent=2, default=json_default)
                                                               + "\n")
        replace_directory(staged_logs, log_dir)
    finally:
        shutil.rmtree(staged_logs, ignore_errors=True)  # gone already after a success
    return result
