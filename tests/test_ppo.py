"""PPO with Stable-Baselines3 on a small batch: the environment adapters pass the checkers, a tiny run trains,
logs and saves a controller that evaluate reads, a killed run resumes to the uninterrupted run's parameters, and
the policy is a fixed-std Gaussian around the Koopman-eNMPC move."""
import json
import math

import numpy as np
import pytest
import torch
from conftest import quiet

from training.agents.ppo import PPOConfig, main, train
from training.agents.vec_env import CSTRGymEnv, CSTRVecEnv
from training.common.run_config import RunConfig, load_run
from training.models.koopman import KoopmanModel
from warp_cstr import EnvConfig
from warp_cstr.prices import get_prices, synthetic_prices

TINY = ["num_envs=4", "rollout_steps=16", "batch_size=8", "total_timesteps=48", "checkpoint_every=1",
        "env.episode_length=6", "prices=null"]


def tiny_config(init_model, tmp_path, *extra):
    return load_run(PPOConfig, None, TINY + [f"init_model={init_model}", f"out_dir={tmp_path}", "name=run", *extra])


def tiny_train(init_model, tmp_path, *extra, run_dir, **kw):
    run, cfg = tiny_config(init_model, tmp_path, *extra)
    return train(cfg, run_dir, run=run, **kw)


@pytest.mark.filterwarnings("ignore:.*infinity")  # observations are unbounded (prices, states beyond bounds)
def test_gym_env_passes_the_checkers():
    """The checkers only warn about most problems: every warning is an error here (issue 42, 10)."""
    import warnings

    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    env = CSTRGymEnv(synthetic_prices("train"), EnvConfig(episode_length=5))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # the one warning allowed: the observation space is unbounded on purpose (prices have no bound, and a
        # violated state's scaled value leaves [-1, 1]); gymnasium only calls infinite bounds "probably" wrong
        warnings.filterwarnings("ignore", message=r".*Box observation space (minimum|maximum) value is -?infinity")
        gym_check(env, skip_render_check=True)
        sb3_check(env, warn=True)


def test_the_checkers_would_catch_a_broken_env():
    """The test above can fail: an observation outside its declared space is reported (as an error or a warning
    made one)."""
    import warnings

    import gymnasium as gym
    from stable_baselines3.common.env_checker import check_env as sb3_check

    env = CSTRGymEnv(synthetic_prices("train"), EnvConfig(episode_length=5))
    env.observation_space = gym.spaces.Box(-1e-3, 1e-3, env.observation_space.shape, env.observation_space.dtype)
    with warnings.catch_warnings(), pytest.raises(Exception):
        warnings.simplefilter("error")
        sb3_check(env, warn=True)


def test_the_sb3_attributes_the_ppo_checkpoint_keeps_exist():
    """The checkpoint saves and restores SB3's private _n_updates, _last_obs and _last_episode_starts (no public
    way to resume a rollout exactly): a new SB3 that renamed them must fail here, not resume a run wrongly."""
    import inspect

    from stable_baselines3 import PPO
    from stable_baselines3.common.base_class import BaseAlgorithm

    source = inspect.getsource(BaseAlgorithm) + inspect.getsource(PPO)
    for name in ("_n_updates", "_last_obs", "_last_episode_starts"):
        assert f"self.{name}" in source, name


def test_vec_env_resets_automatically_and_reports_episodes():
    env = CSTRVecEnv(3, synthetic_prices("train"), EnvConfig(episode_length=4), seed=0)
    env.seed(7)
    obs = env.reset()
    assert obs.shape == (3, 12) and obs.dtype == np.float32
    assert env.observation_space.contains(obs[0]) and env.action_space.shape == (2,)
    total = np.zeros(3)
    for step in range(4):
        obs, reward, done, infos = env.step(np.zeros((3, 2), dtype=np.float32))
        total += reward
        assert reward.shape == (3,) and done.shape == (3,)
        assert done.all() == (step == 3)
    for info in infos:
        assert info["episode"]["l"] == 4
        assert info["terminal_observation"].shape == (12,) and 0 <= info["violation_pct"] <= 100
    assert np.allclose([i["episode"]["r"] for i in infos], total, rtol=1e-5)
    # the new episodes start at the steady state (0 in scaled units) with fresh storages in [1, 2]
    assert np.allclose(obs[:, :2], 0.0, atol=1e-5) and ((1 <= obs[:, 2]) & (obs[:, 2] <= 2)).all()
    assert not np.allclose(obs, np.stack([i["terminal_observation"] for i in infos]))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros((2, 2)))


def test_tiny_run_logs_checkpoints_and_saves_a_controller_evaluate_reads(init_model, tmp_path):
    trainer = tiny_train(init_model, tmp_path, run_dir=tmp_path / "run", log=quiet)
    run = tmp_path / "run"
    assert trainer.algo.num_timesteps == 48 and trainer.updates == 3
    blob = torch.load(run / "checkpoint.pt", weights_only=False)
    assert blob["kind"] == "ppo_checkpoint" and blob["num_timesteps"] == 48
    info = json.loads((run / "selected.json").read_text())
    assert info["algorithm"] == "ppo" and 0 <= info["iteration"] < 3
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    tags = EventAccumulator(str(run)).Reload().Tags()["scalars"]
    for tag in ("charts/avg_reward", "charts/violation_rate", "losses/actor_loss", "losses/critic_loss",
                "train/approx_kl", "rollout/ep_rew_mean"):
        assert tag in tags, tag
    # the actor moved, its log std did not, and the critic learned at its own rate
    pol = trainer.policy
    start = KoopmanModel.load(init_model)
    assert any(not torch.equal(a, b) for a, b in zip(start.parameters(), pol.koopman.parameters()))
    assert torch.equal(pol.log_std, torch.full((2,), math.log(0.05), dtype=torch.float64))
    lrs = {g["name"]: g["lr"] for g in pol.optimizer.param_groups}
    assert lrs == {"actor": 1e-5, "critic": 1e-3}

    from training.evaluation.evaluate import evaluate
    metrics, rows = evaluate("ppo", get_prices(None, "2018-04-02..2018-04-03"), str(run / "selected.pt"))
    assert metrics["hours"] == len(rows) == 48


def test_policy_is_a_fixed_std_gaussian_around_the_mpc_move(init_model, tmp_path):
    trainer = tiny_train(init_model, tmp_path, "total_timesteps=16", run_dir=tmp_path / "run", log=quiet)
    pol = trainer.policy
    obs = torch.as_tensor(trainer.env.reset())
    with torch.no_grad():
        mean, _ = pol.mpc(obs.double())
        actions = mean + 0.05 * torch.randn_like(mean)
        _, log_prob, _ = pol.evaluate_actions(obs, actions)
        det = pol._predict(obs, deterministic=True)
    expected = torch.distributions.Normal(mean, 0.05).log_prob(actions).sum(1)
    assert torch.allclose(log_prob, expected, rtol=1e-10)
    assert torch.allclose(det, mean)


class Killed(Exception):
    pass


@pytest.mark.parametrize("extra", [(), ("policy=mlp", "mlp.hidden=[8]", "learning_rate=1e-3")], ids=["koopman", "mlp"])
def test_resume_after_a_kill_reproduces_the_uninterrupted_run(init_model, tmp_path, extra):
    full = tiny_train(init_model, tmp_path / "a", "total_timesteps=64", *extra, run_dir=tmp_path / "a" / "run",
                      log=quiet)

    def kill_after_update_3(line):
        if line.startswith("[    3/"):
            raise Killed  # during update 3 (its rollout done); the last checkpoint is that after update 2

    run, cfg = tiny_config(init_model, tmp_path / "b", "total_timesteps=64", *extra)
    with pytest.raises(Killed):
        train(cfg, tmp_path / "b" / "run", run=run, log=kill_after_update_3)
    assert torch.load(tmp_path / "b" / "run" / "checkpoint.pt", weights_only=False)["updates"] == 2
    resumed = train(cfg, tmp_path / "b" / "run", run=run, resume=True, log=quiet)
    assert resumed.algo.num_timesteps == 64
    for (k, a), b in zip(full.policy.state_dict().items(), resumed.policy.state_dict().values()):
        assert torch.equal(a, b), k
    # TensorBoard holds each update once, as the uninterrupted run does (the resume purged what it repeated)
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    def steps(run_dir):
        acc = EventAccumulator(str(run_dir), size_guidance={"scalars": 0}).Reload()
        return sorted(e.step for e in acc.Scalars("charts/avg_reward"))

    assert steps(tmp_path / "b" / "run") == steps(tmp_path / "a" / "run") and len(steps(tmp_path / "a" / "run")) == 4


def test_cli_refuses_bad_input(init_model, tmp_path):
    with pytest.raises(SystemExit, match="multiple of num_envs"):
        main(["--num-envs", "3", "rollout_steps=16"])
    with pytest.raises(SystemExit, match="unknown key"):
        main(["no_such_key=1"])
    with pytest.raises(SystemExit, match="no checkpoint to resume"):
        main(["--resume", str(tmp_path / "nothing")])


def test_configs_ppo_yaml_holds_the_defaults():
    import pathlib
    root = pathlib.Path(__file__).resolve().parents[1]
    assert load_run(PPOConfig, root / "configs" / "ppo.yaml", out_dir="runs/ppo") == (
        RunConfig(out_dir="runs/ppo", init_model="runs/sysid/default/model.pt"), PPOConfig())
