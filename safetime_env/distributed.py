"""distributed: the ablation's tasks as Ray tasks, on a local Ray or a cluster.

The ``ray`` extra (``pip install 'safetime_env[ray]'``). Ray is used as it is (one Ray task
per ablation task, ``ray.wait`` to stream the results back); nothing here schedules work
itself. Ray is imported when a session starts, not with this module: :mod:`safetime_env.
ablation` (and so ``safetime ablate``) imports this module and must work without the
extra. RLlib (multi-agent PPO) is :mod:`safetime_env.rllib`, which imports Ray at the top.

=====================================  ======================================================
name                                   what
=====================================  ======================================================
:func:`ray_map`                        ablation tasks -> records, one Ray task per (cell,
                                       seed), streamed back in task order; the same numbers
                                       as the local run (the env is deterministic per seed)
:func:`ray_session`                    context manager: connect to / start Ray, shut down
                                       only what it started
:func:`check_address`                  ValueError unless an address is one Ray understands
=====================================  ======================================================

Face layer. Imports :mod:`safetime_env.grid` (the tasks) and :mod:`safetime_env.progress`;
imported by :mod:`safetime_env.ablation` and :mod:`safetime_env.rllib`.

Version history: v0 (initial); v1: checkpoints and logs staged (:mod:`safetime_env.outputs`);
v2: RLlib in :mod:`safetime_env.rllib`, ``load_policy`` and ``RLlibPolicy`` in
:mod:`safetime_env.agents.loading`. Their old names here still work, with a
``DeprecationWarning`` naming the new home (:data:`MOVED`).
"""

from __future__ import annotations

import contextlib
import importlib
import os
import warnings
from collections.abc import Iterator, Sequence
from types import ModuleType
from typing import Any, cast

from ._checks import as_int
from .grid import Task, run_task
from .progress import progress_bar

__all__ = ["MOVED", "check_address", "ray_map", "ray_session"]

#: Names that moved out of this module in v2 -> their new module. ``safetime_env.
#: distributed.NAME`` still gives them (importing the new module, so RLlib's imports Ray).
MOVED: dict[str, str] = {
    **dict.fromkeys(("ENV_NAME", "SHIELDED_ENV_NAME", "SHARED_MODULE", "PatrolMultiAgentEnv", "make_rllib_env",
                     "register_envs", "ppo_config", "rllib_train", "RLlibTrainResult"), "safetime_env.rllib"),
    **dict.fromkeys(("POLICY_META", "RLlibPolicy", "load_policy"), "safetime_env.agents.loading"),
}


def __getattr__(name: str) -> Any:
    # Only the names of MOVED: a user's old import keeps working and is told where to go.
    home = MOVED.get(name)
    if home is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    warnings.warn(f"safetime_env.distributed.{name} moved to {home}.{name}: import it from there",
                  DeprecationWarning, stacklevel=2)
    return getattr(importlib.import_module(home), name)


def _import_ray() -> ModuleType:
    try:
        import ray
    except ImportError as exc:  # pragma: no cover - the test suite requires the extra
        raise ImportError("this needs the ray extra: pip install 'safetime_env[ray]'") from exc
    return ray


def check_address(address: object, name: str = "address", allow_none: bool = False) -> None:
    """A ValueError naming ``name`` unless ``address`` is a non-empty string (``"auto"``,
    ``"local"``, ``"ray://host:port"``, ``"host:port"``), or None with ``allow_none``."""
    if address is None and allow_none:
        return
    if not isinstance(address, str) or not address.strip():
        raise ValueError(f"{name} must be 'auto', 'local', 'ray://host:port' or 'host:port', got {address!r}")


@contextlib.contextmanager
def ray_session(address: str | None = "auto", num_cpus: int | None = None) -> Iterator[ModuleType]:
    """Yield the ``ray`` module connected to a cluster; shut down only what this started.

    If Ray is already initialized in this process it is used as it is (and left running).
    Otherwise ``"local"`` (or ``None``) starts a local Ray on ``num_cpus`` (default all
    cores) without the dashboard; ``"auto"``, ``"host:port"`` and ``"ray://host:port"``
    connect to a running cluster (``ray start --head``). Either is shut down on exit.
    """
    check_address(address, allow_none=True)
    if num_cpus is not None:
        num_cpus = as_int("num_cpus", num_cpus, 1)
    ray = _import_ray()
    if ray.is_initialized():
        yield ray
        return
    if address is None or address == "local":
        # address="local": a new instance even if RAY_ADDRESS or a `ray start` cluster exists.
        ray.init(address="local", num_cpus=int(num_cpus or os.cpu_count() or 1), include_dashboard=False)
    else:
        ray.init(address=address)
    try:
        yield ray
    finally:
        ray.shutdown()


def ray_map(tasks: Sequence[Task], *, address: str = "auto", progress: bool = True) -> list[dict[str, Any]]:
    """Run ablation tasks as Ray tasks (one per cell and seed); records in task order.

    ``tasks``: :class:`~safetime_env.ablation.Task` objects; each becomes one
    ``ray.remote(run_task)`` call on one CPU. Results stream back through a ``ray.wait``
    loop (a tqdm bar with ``progress``). ``address``: see :func:`ray_session`. If a task
    fails, the others are cancelled and its exception is raised.
    """
    tasks = list(tasks)
    for k, t in enumerate(tasks):
        if not isinstance(t, Task):
            raise ValueError(f"tasks[{k}] must be a safetime_env.ablation.Task, got {type(t).__name__}")
    check_address(address)
    if not tasks:
        return []
    with ray_session(address) as ray:
        remote_task = ray.remote(num_cpus=1)(run_task)
        refs = [remote_task.remote(t) for t in tasks]
        where = {ref: k for k, ref in enumerate(refs)}
        results: list[dict[str, Any] | None] = [None] * len(tasks)
        pending = list(refs)
        bar = progress_bar(len(tasks), "ablation episodes (ray)", "ep", progress)
        try:
            while pending:
                ready, pending = ray.wait(pending, num_returns=1)
                if pending:  # and whatever else is done by now: one wait per batch, not per task
                    more, pending = ray.wait(pending, num_returns=len(pending), timeout=0)
                    ready += more
                for ref, value in zip(ready, ray.get(ready)):
                    results[where[ref]] = value
                bar.update(len(ready))
        except BaseException:
            for ref in pending:
                ray.cancel(ref)
            raise
        finally:
            bar.close()
    return cast("list[dict[str, Any]]", results)
