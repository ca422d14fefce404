"""Every process as a Gymnasium environment (issue 36): registered ids, Gymnasium's vector API over the Warp batch,
the checkers of Gymnasium and SB3 with their warnings as errors, and the PPO baseline's SB3 VecEnv as a thin adapter
over it."""
import warnings

import gymnasium
import numpy as np
import pytest
import torch
import toy_process  # noqa: F401  (registers heated_tank)

import warp_cstr  # noqa: F401  (registers warp_cstr/CSTR-v0)
from training.agents.vec_env import CSTRVecEnv
from warp_cstr import CSTREnv, EnvConfig, synthetic_prices
from warp_cstr.gym_env import register_gym

# the one warning left on: observations are unbounded (prices, states beyond their bounds), which both checkers
# flag as a hint, not an error
UNBOUNDED = r".*Box observation space (minimum|maximum) value is -?infinity"


def test_make_vec_gives_the_warp_batch_with_same_step_autoreset():
    envs = gymnasium.make_vec("warp_cstr/CSTR-v0", num_envs=4, prices="synthetic", config={"episode_length": 3})
    assert envs.num_envs == 4 and envs.single_observation_space.shape == (12,) and envs.action_space.shape == (4, 2)
    assert envs.metadata["autoreset_mode"] == gymnasium.vector.AutoresetMode.SAME_STEP
    reference = CSTREnv(4, synthetic_prices("train"), EnvConfig(episode_length=3), seed=7)
    obs, _ = envs.reset(seed=7)
    assert np.array_equal(obs, reference.observation().numpy().astype(np.float32))  # the same batch underneath
    action = np.tile(np.array([[0.3, -0.5]], np.float32), (4, 1))
    for step in range(3):
        obs, reward, terminated, truncated, infos = envs.step(action)
        ref_obs, ref_reward, done, info = reference.step(torch.as_tensor(action, dtype=torch.float64))
        assert np.array_equal(reward, ref_reward.numpy().astype(np.float32)) and not terminated.any()
        assert np.array_equal(obs, ref_obs.numpy().astype(np.float32))  # after the last step: the next episode's
        assert truncated.all() == (step == 2) and done.all() == (step == 2)
    assert np.array_equal(infos["final_obs"], info["terminal_obs"].numpy().astype(np.float32))
    assert infos["_final_obs"].all() and (infos["episode"]["l"] == 3).all()
    assert (infos["economic_cost"] > 0).all() and infos["_economic_cost"].all()  # the episode's cost over the steady's
    with pytest.raises(ValueError, match=r"actions must have shape \[4, 2\]"):
        envs.step(np.zeros((4, 3)))


def test_every_registered_process_has_an_id_and_passes_both_checkers():
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    for gym_id, obs_dim, n_u in (("warp_cstr/CSTR-v0", 12, 2), (register_gym("toy_process:heated_tank"), 10, 1)):
        env = gymnasium.make(gym_id, prices="synthetic", config={"episode_length": 4})
        assert env.observation_space.shape == (obs_dim,) and env.action_space.shape == (n_u,)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            warnings.filterwarnings("ignore", message=UNBOUNDED)
            gym_check(env.unwrapped)
            sb3_check(env.unwrapped)
        envs = gymnasium.make_vec(gym_id, num_envs=3, prices="synthetic")
        obs, _ = envs.reset(seed=0)
        assert obs.shape == (3, obs_dim) and obs.dtype == np.float32
    assert register_gym("toy_process:heated_tank") == "warp_cstr/heated_tank-v0"  # registered once


def test_the_sb3_vec_env_is_a_thin_adapter_over_the_gymnasium_one():
    prices = synthetic_prices("train")
    sb3 = CSTRVecEnv(3, prices, EnvConfig(episode_length=2), seed=0)
    vector = gymnasium.make_vec("warp_cstr/CSTR-v0", num_envs=3, prices="synthetic", config={"episode_length": 2},
                                seed=0)
    sb3.seed(5)
    assert np.array_equal(sb3.reset(), vector.reset(seed=5)[0])
    action = np.full((3, 2), 0.2, np.float32)
    for _ in range(2):
        sb3.step_async(action)
        obs, reward, done, infos = sb3.step_wait()
        v_obs, v_reward, _, truncated, v_infos = vector.step(action)
        assert np.array_equal(obs, v_obs) and np.array_equal(reward, v_reward) and np.array_equal(done, truncated)
    assert all(np.array_equal(i["terminal_observation"], v_infos["final_obs"][k]) for k, i in enumerate(infos))
    assert infos[0]["episode"]["l"] == 2 and "economic_cost" in infos[0] and infos[0]["TimeLimit.truncated"]
