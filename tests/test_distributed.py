"""Ray and RLlib (the ``ray`` extra): distributed ablation, RLlib PPO, checkpoints, policies.

Ray is imported at the top on purpose: without the extra this file fails, it never skips
(CI installs ``safetime_env[ray]``). One local Ray (2 CPUs, no dashboard) serves the module.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import ray  # noqa: F401  (a missing extra must fail the suite, not skip it)

from safetime_env import comms, distributed, rllib
from safetime_env.ablation import Task, make_tasks, run_ablation
from safetime_env.agents.loading import POLICY_META, RLlibPolicy, load_policy
from safetime_env.distributed import ray_map
from safetime_env.experiments import make_env, run_episode
from safetime_env.rllib import ENV_NAME, SHARED_MODULE, SHIELDED_ENV_NAME, make_rllib_env, register_envs, rllib_train

TINY = dict(max_cycles=24, train_batch_size=48, minibatch_size=48, num_epochs=1, eval_episodes=1, progress=False)


@pytest.fixture(scope="module")
def ray_local():
    ray.init(num_cpus=2, include_dashboard=False)
    try:
        yield ray
    finally:
        ray.shutdown()


def _valid_actions(actions, agents):
    assert sorted(actions) == sorted(agents)
    for agent in agents:
        a = actions[agent]
        assert a.shape == (2,) and a.dtype == np.float32, agent
        assert np.all(np.isfinite(a)) and np.all(np.abs(a) <= 1.0), (agent, a)


# ----------------------------------------------------------------------------- imports
def test_core_package_does_not_import_ray():
    probe = ("import sys, safetime_env, safetime_env.ablation, safetime_env.cli, safetime_env.experiments, "
             "safetime_env.distributed, safetime_env.wrappers, safetime_env.agents, safetime_env.agents.loading, "
             "safetime_env.grid, safetime_env.evaluation, safetime_env.report; "
             "from safetime_env import patrol_v0; "
             "print(sorted(m for m in sys.modules if m == 'ray' or m.startswith('ray.')))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "[]", out.stdout


# ----------------------------------------------------------------------------- env adapter
def test_registered_env_names_create_working_envs(ray_local):
    from ray.tune.registry import ENV_CREATOR, _global_registry

    assert register_envs() == (ENV_NAME, SHIELDED_ENV_NAME)
    for name, shielded in ((ENV_NAME, False), (SHIELDED_ENV_NAME, True)):
        creator = _global_registry.get(ENV_CREATOR, name)
        env = creator({"scenario": "corridor", "n_robots": 3, "max_cycles": 3, "render_mode": "rgb_array",
                       "channel": {"kind": "gilbert_elliott", "mean_loss": 0.5, "mean_burst": 2.0}})
        agents = ["robot_0", "robot_1", "robot_2"]
        assert env.possible_agents == agents and env.agents == agents  # index order, not set order
        assert type(env.par_env).__name__ == ("SafeTimeShield" if shielded else "PatrolEnv")
        assert type(env.patrol_env).__name__ == "PatrolEnv"
        assert env.get_observation_space("robot_1") == env.par_env.observation_space("robot_1")
        assert env.get_action_space("robot_2").shape == (2,)
        obs, infos = env.reset(seed=3)
        assert sorted(obs) == agents
        frame = env.render()  # RLlib's ParallelPettingZooEnv raises TypeError here
        assert isinstance(frame, np.ndarray) and frame.ndim == 3
        for k in range(3):
            obs, rew, term, trunc, infos = env.step({a: np.array([0.5, 0.0], np.float32) for a in agents})
            assert sorted(obs) == agents and trunc["__all__"] is (k == 2) and term["__all__"] is False
            assert ("shield_fallback" in infos["robot_0"]) is shielded
        assert env.agents == agents  # the fixed team, although PettingZoo emptied par_env.agents
        assert env.par_env.agents == []
        env.close()


def test_env_config_is_validated():
    with pytest.raises(ValueError, match="bogus"):
        make_rllib_env({"bogus": 1})
    with pytest.raises(ValueError, match="fallback"):
        make_rllib_env({"fallback": None}, shielded=True)
    with pytest.raises(ValueError, match="filter"):
        make_rllib_env({"filter": "cbf"})  # a filter needs the shield
    env = make_rllib_env({"fallback": "stop", "n_robots": 2})  # the bare name accepts a fallback too
    assert env.par_env.fallback == "stop" and env.possible_agents == ["robot_0", "robot_1"]


@pytest.mark.parametrize("channel", [None, "default"])
def test_rllib_env_channel_means_what_it_means_everywhere(channel):
    # (it meant the env's default dropout for None in rllib_train once)
    env = make_rllib_env({"channel": channel})
    assert env.patrol_env.channel == comms.make_channel(channel)
    env.close()


def test_adapter_matches_the_pettingzoo_env_step_for_step():
    env = make_rllib_env({"n_robots": 4, "max_cycles": 10}, shielded=True)
    ref = make_env("corridor", fallback="safe_time", n_robots=4, max_cycles=10)
    o1, _ = env.reset(seed=11)
    o2, _ = ref.reset(seed=11)
    rng = np.random.default_rng(0)
    for _ in range(10):
        for a in o2:
            np.testing.assert_array_equal(o1[a], o2[a])
        act = {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in ref.agents}
        o1, r1, *_ = env.step(act)
        o2, r2, *_ = ref.step(act)
        assert r1 == r2


# ----------------------------------------------------------------------------- ablation on Ray
def test_ray_ablation_equals_local_run_record_by_record(ray_local):
    grid = {"fallback": ["stop", "safe_time"], "filter": [None], "dropout": ["ge_loss0.3_burst25"],
            "policy": ["patrol"]}
    tasks = make_tasks(grid, seeds=2, max_cycles=40)
    assert len(tasks) == 4
    local = run_ablation(tasks, workers=1, progress=False)
    remote = run_ablation(tasks, ray_address="auto", progress=False)
    assert ray.is_initialized()  # a Ray it did not start is left running
    assert [(r["fallback"], r["seed"]) for r in remote] == [(str(t.fallback), t.seed) for t in tasks]
    assert len(remote) == len(local)
    for a, b in zip(local, remote):  # identical numbers (NaN where the local run has NaN)
        assert json.dumps(a) == json.dumps(b)  # exact floats, same keys in the same order
    # Not degenerate: every record differs (fallbacks and seeds), so equality means something.
    assert len({json.dumps(r, sort_keys=True) for r in local}) == 4
    assert local[0]["mean_safe_time"] == 0.0 < local[2]["mean_safe_time"]


def test_ray_map_raises_the_task_error_and_validates(ray_local):
    good = make_tasks({"fallback": ["stop"], "filter": [None], "dropout": ["ge_loss0.1_burst10"],
                       "policy": ["random"]}, seeds=1, max_cycles=5)[0]
    bad = Task(good.fallback, None, good.dropout, "random", 0, scenario="no_such_scenario", max_cycles=5)
    with pytest.raises(ValueError, match="no_such_scenario"):
        ray_map([good, bad], address="auto", progress=False)
    with pytest.raises(ValueError, match=r"tasks\[0\]"):
        ray_map(["not a task"], address="auto")
    with pytest.raises(ValueError, match="address"):
        ray_map([good], address="")
    assert ray_map([], address="auto") == []


def test_ray_map_local_starts_and_stops_its_own_ray(tmp_path):
    # In a fresh process: "local" starts a Ray, runs the task, and shuts that Ray down.
    code = (
        "import json, ray\n"
        "from safetime_env.ablation import make_tasks, run_task\n"
        "from safetime_env.distributed import ray_map\n"
        "t = make_tasks({'fallback': ['safe_time'], 'filter': [None], 'dropout': ['host_outages'],"
        " 'policy': ['patrol']}, seeds=[7], max_cycles=20)\n"
        "r = ray_map(t, address='local', progress=False)\n"
        "print(json.dumps({'same': json.dumps(r) == json.dumps([run_task(t[0])]), 'up': ray.is_initialized()}))\n"
    )
    env = dict(os.environ, RAY_ADDRESS="")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, env=env,
                         timeout=240)
    assert out.returncode == 0, out.stderr[-3000:]
    assert json.loads(out.stdout.strip().splitlines()[-1]) == {"same": True, "up": False}


# ----------------------------------------------------------------------------- RLlib
@pytest.fixture(scope="module")
def shared_run(ray_local, tmp_path_factory):
    out = tmp_path_factory.mktemp("rllib_shared")
    return rllib_train(total_timesteps=1, seed=0, shield=True, out_dir=out, n_robots=3, num_env_runners=1, **TINY)


def test_rllib_ppo_iteration_on_the_shielded_env(shared_run):
    r = shared_run
    assert r.iterations == 1 and len(r.history) == 1
    row = r.history[0]
    assert row["env_steps"] == 48 and r.timesteps == row["agent_steps"] == 3 * 48  # 3 robots per env step
    assert row["episodes"] >= 2 and row["episode_len_mean"] == 24.0  # two full 24-step episodes
    assert np.isfinite(row["episode_return_mean"]) and np.isfinite(row["policy_loss"])
    assert 0 < row["iter_seconds"] <= row["seconds"] and 0 < r.setup_seconds < r.seconds
    assert (r.log_dir / "progress.csv").read_text().startswith("iteration,env_steps,agent_steps")
    ev = json.loads((r.log_dir / "evaluation.json").read_text())
    assert ev["shielded"] is True and ev["episodes"] == 1 and ev["steps"] == 24 and ev["robots"] == 3
    assert r.evaluation["collisions_open_loop"] == 0  # Theorem 3 holds for any policy under safe_time
    assert 0.0 <= r.evaluation["loss_rate"] <= 1.0


def test_checkpoint_restores_and_acts_on_a_fresh_env(shared_run):
    ckpt = shared_run.model_path
    assert (ckpt / "rllib_checkpoint.json").is_file()
    meta = json.loads((ckpt / POLICY_META).read_text())
    assert meta["shared"] is True and set(meta["modules"].values()) == {SHARED_MODULE}
    policy = load_policy(ckpt)
    assert isinstance(policy, RLlibPolicy) and policy.module_ids == [SHARED_MODULE]
    assert policy.trained_with_shield is True
    assert load_policy(ckpt.parent).path == ckpt  # the out_dir rllib_train wrote
    env = make_env("corridor", fallback="safe_time", n_robots=3, max_cycles=6)
    obs, _ = env.reset(seed=5)
    policy.reset(5)
    a1 = policy.act(obs, env.unwrapped.host_view())
    _valid_actions(a1, env.agents)
    a2 = policy(obs, env.unwrapped.host_view())
    for agent in a1:  # deterministic: the mean action
        np.testing.assert_array_equal(a1[agent], a2[agent])
    # Per-agent execution: an agent's action depends on its own observation only.
    solo = policy.act({"robot_1": obs["robot_1"]}, None)
    np.testing.assert_allclose(solo["robot_1"], a1["robot_1"], atol=1e-6)
    # A larger team than trained on still works with the shared module.
    big = make_env("corridor", fallback=None, n_robots=5, max_cycles=6)
    metrics = run_episode(big, policy, seed=1)
    assert metrics.steps == 6 and metrics.robots == 5
    # Stochastic mode is seeded by reset().
    sp = RLlibPolicy(ckpt, deterministic=False)
    sp.reset(3)
    s1 = sp.act(obs, None)
    sp.reset(3)
    s2 = sp.act(obs, None)
    _valid_actions(s1, env.agents)
    for agent in s1:
        np.testing.assert_array_equal(s1[agent], s2[agent])
    assert any(not np.array_equal(s1[a], a1[a]) for a in s1)


def test_per_robot_policies_on_the_bare_env(ray_local, tmp_path):
    r = rllib_train(total_timesteps=1, seed=1, shield=False, out_dir=tmp_path, n_robots=2, num_env_runners=0,
                    shared=False, **TINY)
    assert r.iterations == 1 and r.timesteps == 2 * 48
    policy = RLlibPolicy(r.model_path)
    assert policy.module_ids == ["robot_0", "robot_1"]
    assert policy.mapping == {"robot_0": "robot_0", "robot_1": "robot_1"}
    env = make_env("corridor", fallback=None, n_robots=2, max_cycles=4)
    obs, _ = env.reset(seed=2)
    _valid_actions(policy.act(obs, None), env.agents)
    # Two independently initialized modules: the same observation gives different actions.
    same = policy.act({"robot_0": obs["robot_0"], "robot_1": obs["robot_0"]}, None)
    assert not np.array_equal(same["robot_0"], same["robot_1"])
    with pytest.raises(ValueError, match="robot_7"):
        policy.act({"robot_7": obs["robot_0"]}, None)
    assert policy.trained_with_shield is False
    ev = json.loads((r.log_dir / "evaluation.json").read_text())
    assert ev["shielded"] is False and ev["mean_safe_time"] == 0.0  # the bare env sends 0 (stop on loss)


def test_rllib_train_validates_arguments(tmp_path):
    with pytest.raises(ValueError, match="total_timesteps"):
        rllib_train(total_timesteps=0, seed=0, shield=True, out_dir=tmp_path)
    with pytest.raises(ValueError, match="filter"):
        rllib_train(total_timesteps=10, seed=0, shield=False, filter="cbf", out_dir=tmp_path)
    with pytest.raises(ValueError, match="num_env_runners"):
        rllib_train(total_timesteps=10, seed=0, shield=True, num_env_runners=-1, out_dir=tmp_path)
    with pytest.raises(ValueError, match="address"):
        rllib_train(total_timesteps=10, seed=0, shield=True, address="", out_dir=tmp_path)


def test_load_policy_dispatches_on_the_path(tmp_path):
    import gymnasium
    from stable_baselines3 import PPO

    from safetime_env.agents import SB3Policy

    class Spaces(gymnasium.Env):  # only the spaces matter for a saved model
        observation_space = make_env("corridor", fallback=None).observation_space("robot_0")
        action_space = gymnasium.spaces.Box(-1.0, 1.0, (2,), np.float32)

    PPO("MlpPolicy", Spaces(), n_steps=8, batch_size=8, device="cpu",
        policy_kwargs={"net_arch": [8]}).save(tmp_path / "m.zip")
    assert isinstance(load_policy(tmp_path / "m.zip"), SB3Policy)
    assert isinstance(load_policy(tmp_path / "m"), SB3Policy)  # SB3's own convention: .zip optional
    (tmp_path / "run").mkdir()
    (tmp_path / "m.zip").rename(tmp_path / "run" / "model.zip")
    assert isinstance(load_policy(tmp_path / "run"), SB3Policy)  # the out_dir training.train wrote
    with pytest.raises(ValueError, match="path"):
        load_policy(tmp_path / "missing.zip")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="checkpoint_path"):
        load_policy(tmp_path / "empty")


def test_adapter_class_is_importable_and_picklable():
    import pickle

    cls = rllib.PatrolMultiAgentEnv
    assert cls.__module__ == "safetime_env.rllib" and cls.__qualname__ == "PatrolMultiAgentEnv"
    assert pickle.loads(pickle.dumps(cls)) is cls
    with pytest.raises(AttributeError):
        distributed.NoSuchThing  # noqa: B018


def test_names_that_moved_out_of_distributed_still_work_and_say_where_they_went():
    from safetime_env import agents

    for name, home in distributed.MOVED.items():
        with pytest.warns(DeprecationWarning, match=rf"safetime_env\.distributed\.{name} moved to {home}"):
            value = getattr(distributed, name)
        assert value is getattr(rllib if home == "safetime_env.rllib" else agents.loading, name)
    with pytest.warns(DeprecationWarning, match="safetime_env.rllib"):
        from safetime_env.distributed import rllib_train as old  # the old import line
    assert old is rllib_train
    assert "PatrolMultiAgentEnv" not in distributed.__all__ and set(distributed.__all__) <= set(dir(distributed))
