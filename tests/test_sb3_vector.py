"""The SB3 adapter of the vector env (training backend "vector") against the SuperSuit path:
the same observations, rewards, dones and infos step for step for the same seed, across
autoresets; PPO trains on it."""

from __future__ import annotations

import numpy as np
import pytest

from safetime_env import patrol_v0
from safetime_env.sb3_vector import VectorVecEnv
from safetime_env.training import make_vec_env

SB3_KEYS = ("terminal_observation", "TimeLimit.truncated")


@pytest.mark.parametrize("shield, filter", [(False, None), (True, None), (True, "cbf")])
def test_vector_backend_is_the_supersuit_backend(shield, filter):
    copies, seed = 3, 7
    ref = make_vec_env(copies, seed, shield=shield, filter=filter, max_cycles=40, backend="supersuit")
    vec = make_vec_env(copies, seed, shield=shield, filter=filter, max_cycles=40, backend="vector")
    assert isinstance(vec, VectorVecEnv)
    with ref, vec:
        assert vec.num_envs == ref.num_envs == 12
        assert vec.seed(seed) == ref.seed(seed)
        np.testing.assert_array_equal(vec.reset(), ref.reset())
        assert vec.reset_infos == ref.reset_infos
        rng = np.random.default_rng(0)
        ends = 0
        for t in range(90):
            actions = rng.uniform(-1.1, 1.1, (12, 2)).astype(np.float32)
            obs, rew, done, infos = vec.step(actions)
            r_obs, r_rew, r_done, r_infos = ref.step(actions)
            np.testing.assert_array_equal(obs, r_obs, err_msg=f"step {t}")
            np.testing.assert_array_equal(rew, r_rew, err_msg=f"step {t}")
            assert rew.dtype == r_rew.dtype == np.float32
            np.testing.assert_array_equal(done, r_done, err_msg=f"step {t}")
            for j, (info, r_info) in enumerate(zip(infos, r_infos)):
                if done[j]:
                    # SuperSuit hands the new episode's infos; SB3's convention (ours) puts
                    # them in reset_infos and keeps the finished episode's last infos
                    ends += 1
                    assert {k: v for k, v in r_info.items() if k not in SB3_KEYS} == vec.reset_infos[j]
                    np.testing.assert_array_equal(info["terminal_observation"], r_info["terminal_observation"])
                    assert info["TimeLimit.truncated"] and info["mode"] in ("closed_loop", "open_loop", "stopped")
                else:
                    assert info == r_info, f"step {t} env {j}"
        assert ends == 2 * 12


def test_ppo_learns_on_the_vector_backend():
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor

    with VectorVecEnv(patrol_v0.vector_env(4, fallback="safe_time", max_cycles=30)) as vec:
        vec.seed(0)
        model = PPO("MlpPolicy", VecMonitor(vec), n_steps=32, batch_size=64, n_epochs=1, seed=0, device="cpu")
        model.learn(total_timesteps=1024)
        assert model.num_timesteps >= 1024
        assert len(model.ep_info_buffer) > 0  # VecMonitor saw whole episodes


def test_refusals():
    with pytest.raises(ValueError, match="PatrolVectorEnv"):
        VectorVecEnv(patrol_v0.parallel_env())
    with VectorVecEnv(patrol_v0.vector_env(2)) as vec:
        vec.reset()
        with pytest.raises(ValueError, match=r"shape \(8, 2\)"):
            vec.step(np.zeros((2, 4, 2)))
        with pytest.raises(ValueError, match="no options"):
            vec.set_options({"poses": None})


def test_both_backends_train_the_same_model(tmp_path):
    """The same rollouts, so PPO learns bit for bit the same weights (the default backend,
    vector, is only faster)."""
    from safetime_env.training import load_model, train

    weights = {}
    for backend in ("vector", "supersuit"):
        result = train(total_timesteps=1024, seed=3, shield=True, out_dir=tmp_path / backend, n_envs=2,
                       progress_bar=False, backend=backend, ppo_kwargs={"n_steps": 64, "batch_size": 64, "n_epochs": 2})
        weights[backend] = [p.detach().numpy() for p in load_model(result.model_path).policy.parameters()]
    assert all(np.array_equal(a, b) for a, b in zip(weights["vector"], weights["supersuit"], strict=True))


def test_backend_refusals():
    with pytest.raises(ValueError, match="backend must be one of"):
        make_vec_env(1, 0, shield=True, backend="nope")
    with pytest.raises(ValueError, match="num_cpus"):
        make_vec_env(1, 0, shield=True, num_cpus=2, backend="vector")
