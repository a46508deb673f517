"""Training and cross-evaluation (safetime_env.training): the SuperSuit vector env is seeded
per copy and reproducibly (with and without worker processes), PPO trains on it, the saved
model acts for every robot, and the cross evaluation writes complete records."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO

from safetime_env.agents import RandomPolicy, SB3Policy
from safetime_env.agents.loading import load_sb3_model as load_model
from safetime_env.evaluation import (
    METRIC_KEYS,
    RECORD_KEYS,
    cross_evaluate,
    evaluate,
    read_records,
    summarize,
    write_records,
)
from safetime_env.experiments import make_env
from safetime_env.training import TrainConfig, _resolve_log_formats, make_vec_env, tensorboard_available, train

from scripts import script

# Tiny runs: 1 env copy of 4 robots, rollouts of 128 steps x 4 robots = 512 timesteps.
TINY = {"n_envs": 1, "max_cycles": 64, "progress_bar": False,
        "ppo_kwargs": {"n_steps": 128, "batch_size": 128, "n_epochs": 4}}


def _rollout(vec, steps):
    """Observations of ``steps`` steps under a policy of each robot's own observation
    (steer at the next waypoint), so that every copy's run depends on its seed only."""
    obs = [vec.reset()]
    for _ in range(steps):
        vec.step_async(np.clip(10.0 * obs[-1][:, 9:11], -1, 1))
        o, _, _, _ = vec.step_wait()
        obs.append(o)
    return np.array(obs)


def _params(path):
    return {k: v.detach().numpy().copy() for k, v in load_model(path).policy.state_dict().items()}


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return train(total_timesteps=2048, seed=3, shield=True, out_dir=tmp_path_factory.mktemp("tiny"), **TINY)


# ---------------------------------------------------------------------------- vector env
def test_vec_env_seeding_is_reproducible_per_copy_and_independent_of_workers():
    with make_vec_env(3, 5, shield=True, max_cycles=20) as v:
        a = _rollout(v, 30)
    with make_vec_env(3, 5, shield=True, max_cycles=20) as v:
        b = _rollout(v, 30)
    with make_vec_env(3, 5, shield=True, max_cycles=20, num_cpus=2, backend="supersuit") as v:
        c = _rollout(v, 30)
    with make_vec_env(3, 6, shield=True, max_cycles=20) as v:
        d = _rollout(v, 30)
    assert a.shape == (31, 12, 42)
    assert np.array_equal(a, b)
    # SuperSuit's workers: copy k is still seeded with seed + k (SuperSuit alone would repeat
    # seed + 1), and gives what the (default) vector backend gives.
    assert np.array_equal(a, c)
    # Copy k of seed 5 is copy k - 1 of seed 6; the copies differ from each other.
    assert np.array_equal(a[:, 4:12], d[:, 0:8])
    assert not np.array_equal(a[:, 0:4], a[:, 4:8])


def test_vec_env_seed_applies_once_and_none_keeps_the_streams():
    with make_vec_env(2, None, shield=False, max_cycles=20) as v:
        assert v.seed(None) == [None] * 8
        assert v.seed(9) == [9] * 4 + [10] * 4
        first = v.reset()
        again = v.reset()  # no pending seed: the env continues its stream
        seeded = v.reset(seed=9)
    assert np.array_equal(first, seeded)
    assert not np.array_equal(first, again)


def test_vec_env_carries_the_shield_and_flags_truncation():
    for shield in (True, False):
        with make_vec_env(1, 0, shield=shield, max_cycles=5) as v:
            v.reset()
            for k in range(5):
                v.step_async(np.full((4, 2), 0.5, dtype=np.float32))
                obs, rewards, dones, infos = v.step_wait()
                assert rewards.shape == (4,) and dones.shape == (4,)
                if k < 4:
                    assert not dones.any() and not any("TimeLimit.truncated" in i for i in infos)
                    # obs index 8: the safe time sent last period / L (0: the bare env's stop on loss)
                    assert (obs[:, 8] > 0).all() if shield else (obs[:, 8] == 0).all()
            assert dones.all()
            assert (obs[:, 8] == 0).all()  # auto-reset: the first observation of the next episode
            assert all(i["TimeLimit.truncated"] and i["terminal_observation"].shape == (42,) for i in infos)


def test_vec_env_workers_are_gone_after_close():
    v = make_vec_env(2, 0, shield=False, max_cycles=10, num_cpus=2, backend="supersuit")
    procs = list(v.venv.procs)
    assert all(p.is_alive() for p in procs)
    v.close()
    v.close()  # idempotent
    assert not any(p.is_alive() for p in procs)


def test_ppo_seed_reaches_the_envs():
    # PPO(seed=...) calls env.seed(), which SuperSuit's own wrapper cannot do.
    with make_vec_env(1, None, shield=False, max_cycles=20) as v:
        model = PPO("MlpPolicy", v, seed=7, device="cpu", n_steps=64, batch_size=64)
        obs = model.env.reset()
    with make_vec_env(1, 7, shield=False, max_cycles=20) as v:
        assert np.array_equal(obs, v.reset())


# ---------------------------------------------------------------------------- training
def test_train_saves_a_model_that_acts_for_every_robot(tiny):
    assert tiny.timesteps == 2048 and tiny.seconds > 0
    assert tiny.model_path.is_file() and tiny.model_path.name == "model.zip"
    rows = tiny.progress_csv.read_text().strip().splitlines()
    header = rows[0].split(",")
    assert len(rows) - 1 == 4  # one row per PPO iteration of 512 timesteps
    assert int(float(rows[-1].split(",")[header.index("time/total_timesteps")])) == 2048
    assert "rollout/ep_rew_mean" in header  # VecMonitor's episode statistics
    meta = json.loads(tiny.config_path.read_text())
    assert meta["config"]["shield"] is True and meta["ppo_arguments"]["n_steps"] == 128
    assert TrainConfig.from_dict(meta["config"]).ppo_arguments == tiny.config.ppo_arguments
    assert tensorboard_available()  # in the train extra, which make test installs
    assert tiny.log_formats == ("csv", "tensorboard") and not tiny.notes
    assert any(p.name.startswith("events.out.tfevents") for p in tiny.log_dir.rglob("*"))

    model = PPO.load(tiny.model_path, device="cpu")
    policy = SB3Policy(model)
    env = make_env("corridor", fallback="safe_time", n_robots=6, max_cycles=10)  # another team size works too
    obs, _ = env.reset(seed=0)
    for _ in range(10):
        actions = policy.act(obs, env.unwrapped.host_view())
        assert set(actions) == set(env.agents)
        for a in actions.values():
            assert a.shape == (2,) and a.dtype == np.float32 and np.all(np.abs(a) <= 1)
        obs, *_ = env.step(actions)


def test_torch_threads_are_restored(tiny):
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        evaluate(tiny.model_path, seeds=[0], max_cycles=5)  # runs with torch_threads=1
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)


def test_training_is_reproducible(tiny, tmp_path):
    same = train(total_timesteps=2048, seed=3, shield=True, out_dir=tmp_path / "same", **TINY)
    other = train(total_timesteps=512, seed=4, shield=False, out_dir=tmp_path / "other", **TINY)
    a, b, c = _params(tiny.model_path), _params(same.model_path), _params(other.model_path)
    assert a.keys() == b.keys()
    assert all(np.array_equal(a[k], b[k]) for k in a)
    assert not all(np.array_equal(a[k], c[k]) for k in a)
    assert json.loads(other.config_path.read_text())["config"]["shield"] is False


def test_bad_arguments_are_value_errors(tmp_path):
    base = {"total_timesteps": 10, "seed": 0, "shield": True}
    with pytest.raises(ValueError, match="unknown PPO arguments.*n_step"):
        TrainConfig(**base, ppo_kwargs={"n_step": 4})
    with pytest.raises(ValueError, match="may not set.*seed"):
        TrainConfig(**base, ppo_kwargs={"seed": 4})
    with pytest.raises(ValueError, match="unknown TrainConfig keys.*timesteps"):
        TrainConfig.from_dict({**base, "timesteps": 3})
    with pytest.raises(ValueError, match="total_timesteps"):
        TrainConfig(total_timesteps=0, seed=0, shield=True)
    with pytest.raises(ValueError, match="filter needs the shield"):
        TrainConfig(total_timesteps=1, seed=0, shield=False, filter="cbf")
    with pytest.raises(ValueError, match="mean_los"):
        TrainConfig(**base, channel={"kind": "gilbert_elliott", "mean_los": 0.1})
    with pytest.raises(ValueError, match="n_envs"):
        make_vec_env(0, 0, shield=True)
    with pytest.raises(ValueError, match="log_formats.*csvv"):
        _resolve_log_formats(("csvv",))
    assert _resolve_log_formats(None)[0] == ("csv", "tensorboard")
    with pytest.raises(ValueError, match="seeds"):
        evaluate(RandomPolicy(), seeds=[-1])
    with pytest.raises(ValueError, match="seeds"):
        evaluate(RandomPolicy(), seeds=[])
    with pytest.raises(ValueError, match="model_path"):
        load_model(tmp_path / "missing.zip")
    with pytest.raises(ValueError, match="model 'x'"):
        cross_evaluate({"x": 3}, seeds=1)


# ---------------------------------------------------------------------------- evaluation
def test_cross_evaluate_records_both_modes(tiny, tmp_path):
    seeds = [0, 1]
    records = cross_evaluate({"tiny": tiny.model_path, "random": RandomPolicy(smooth=0.8)}, seeds, max_cycles=40)
    assert len(records) == 2 * 2 * len(seeds)
    assert [(r["model"], r["evaluated_with_shield"], r["seed"]) for r in records] == [
        (m, s, k) for m in ("tiny", "random") for s in (True, False) for k in seeds]
    for r in records:
        assert list(r) == list(RECORD_KEYS) + list(METRIC_KEYS)
        assert r["steps"] == 40 and r["robots"] == 4
        assert r["trained_with_shield"] is (True if r["model"] == "tiny" else None)
        # The shield sends certified safe times; the bare env sends 0 (stop on loss).
        assert (r["mean_safe_time"] > 0) if r["evaluated_with_shield"] else (r["mean_safe_time"] == 0)
        assert r["fallback"] == ("safe_time" if r["evaluated_with_shield"] else "none")
    # The channel's loss pattern depends on the seed only, not on the mode or the policy.
    loss = {(r["model"], r["evaluated_with_shield"], r["seed"]): r["loss_rate"] for r in records}
    assert len({loss[(m, s, 0)] for m in ("tiny", "random") for s in (True, False)}) == 1
    assert loss[("tiny", True, 0)] != loss[("tiny", True, 1)]
    # Deterministic: evaluate() on one seed gives the cross evaluation's record again.
    assert evaluate(tiny.model_path, seeds=[1], shield=False, name="tiny", max_cycles=40)[0] == records[3]

    for suffix in (".csv", ".json"):
        back = read_records(write_records(records, tmp_path / f"eval{suffix}"))
        assert len(back) == len(records)
        for r, s in zip(records, back):
            assert r.keys() == s.keys()
            for k in r:
                if isinstance(r[k], float) and math.isnan(r[k]):
                    assert math.isnan(s[k]), k
                else:
                    assert s[k] == r[k], (suffix, k)
    summary = summarize(records)
    assert [(s["model"], s["evaluated_with_shield"], s["episodes"]) for s in summary] == [
        ("tiny", True, 2), ("tiny", False, 2), ("random", True, 2), ("random", False, 2)]
    assert summary[0]["waypoints_per_robot_minute"] == pytest.approx(
        np.mean([r["waypoints_per_robot_minute"] for r in records[:2]]))


def test_example_train_ppo_runs_tiny(tmp_path):
    with script("examples/train_ppo.py") as module:
        out = module.main(["--timesteps", "1024", "--out", str(tmp_path), "--n-envs", "1", "--max-cycles", "64",
                           "--eval-seeds", "1", "--eval-max-cycles", "30", "--train-shield", "both"])
    assert set(out["models"]) == {"trained_shield", "trained_bare"}
    assert all(Path(p).is_file() for p in out["models"].values())
    records = read_records(out["records"])
    assert {(r["model"], r["trained_with_shield"], r["evaluated_with_shield"]) for r in records} == {
        ("trained_shield", True, True), ("trained_shield", True, False),
        ("trained_bare", False, True), ("trained_bare", False, False)}


def test_without_tensorboard_training_logs_csv_and_says_so(monkeypatch):
    """An install without tensorboard: the default formats drop it with a note; asking
    for it explicitly is an error that names it."""
    import safetime_env.training as training

    monkeypatch.setattr(training, "tensorboard_available", lambda: False)
    formats, notes = _resolve_log_formats(None)
    assert formats == ("csv",) and "tensorboard" in notes[0]
    with pytest.raises(ValueError, match="tensorboard"):
        _resolve_log_formats(("csv", "tensorboard"))


def _files(directory: Path) -> dict[str, bytes]:
    return {str(f.relative_to(directory)): f.read_bytes() for f in sorted(directory.rglob("*")) if f.is_file()}


def test_a_failed_training_run_keeps_the_earlier_outputs(tiny, tmp_path, monkeypatch):
    out = tmp_path / "run"
    first = train(total_timesteps=512, seed=1, shield=True, out_dir=out, **TINY)
    before = _files(out)
    assert {"model.zip", "config.json", "logs/progress.csv"} <= set(before)

    def broken(self, *args, **kwargs):
        raise RuntimeError("training diverged")

    monkeypatch.setattr(PPO, "learn", broken)
    with pytest.raises(RuntimeError, match="diverged"):
        train(total_timesteps=512, seed=2, shield=True, out_dir=out, **TINY)
    assert _files(out) == before and sorted(p.name for p in out.iterdir()) == ["config.json", "logs", "model.zip"]
    monkeypatch.undo()
    second = train(total_timesteps=512, seed=2, shield=False, out_dir=out, **TINY)  # a success replaces all three
    assert second.model_path == first.model_path and json.loads(second.config_path.read_text())["config"]["seed"] == 2
    assert sorted(p.name for p in out.iterdir()) == ["config.json", "logs", "model.zip"]
    assert (out / "logs" / "progress.csv").read_bytes() != before["logs/progress.csv"]


def test_write_records_replaces_a_file_only_when_complete(tmp_path):
    path = tmp_path / "records.json"
    path.write_text("earlier\n")
    with pytest.raises(TypeError):
        write_records([{"model": object()}], path)  # not JSON: fails while writing
    assert path.read_text() == "earlier\n" and [p.name for p in tmp_path.iterdir()] == ["records.json"]
    write_records([{"model": "m", "seed": 0}], path)
    assert read_records(path) == [{"model": "m", "seed": 0}]


def test_the_evaluation_names_are_still_in_training():
    import safetime_env.evaluation as evaluation
    import safetime_env.training as training

    for name in ("METRIC_KEYS", "RECORD_KEYS", "cross_evaluate", "evaluate", "read_records", "summarize",
                 "write_records"):
        assert getattr(training, name) is getattr(evaluation, name) and name in training.__all__
    assert training.load_model is load_model
