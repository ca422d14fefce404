"""PPO (Stable-Baselines3) for the Koopman-eNMPC policy: the paper's baseline to SHAC (SPEC section 7).

    python training/ppo.py [--config configs/ppo.yaml] [--num-envs 64] [--seed 0] [--name NAME] [KEY=VALUE ...]
    python training/ppo.py --resume runs/ppo/NAME [KEY=VALUE ...]

The actor's mean is the same differentiable Koopman-eNMPC layer as SHAC's, started from the Koopman-SI model;
the actions are Gaussian around it with the fixed standard deviation `noise_std` (log std not trained); the
critic is a separate MLP. SB3's PPO does the rest: `rollout_steps` transitions per update (spread over the
`num_envs` parallel Warp environments through training/agents/vec_env.py), GAE, clipped surrogate, `n_epochs` passes
in minibatches of `batch_size`. Where SB3 uses one learning rate for actor and critic, the critic here gets
`critic_lr` (SHAC's critic rate; null: the actor's), so that the two algorithms differ in the policy gradient
only.

Writes under runs/ppo/<name>/: config.yaml, TensorBoard events (SB3's rollout/, train/, time/ and charts/ and
losses/ as SHAC's), checkpoint.pt (atomic, every `checkpoint_every` updates and at the end; --resume continues
from it) and selected.pt with selected.json: the parameters with the highest average reward of a rollout between
two updates, in the format `training/evaluate.py --controller ppo` reads.
"""
from __future__ import annotations

import copy
import dataclasses
import math
import pathlib
import time
from typing import Optional

import numpy as np
import torch
import yaml
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import Logger, TensorBoardOutputFormat
from stable_baselines3.common.policies import ActorCriticPolicy
from torch.utils.tensorboard import SummaryWriter

from training.agents.start import check_policy, initial_actor, rate_note, start_run
from training.agents.vec_env import CSTRVecEnv
from training.common import run_cli
from training.common.artifacts import save_selected
from training.common.checkpoint import atomic_save
from training.common.run_config import RunConfig, run_dict, training_prices
from training.evaluation.rollout import Actor, policy_for
from training.evaluation.validation import ValidationConfig, Validator
from training.models.critic import Critic
from training.models.mlp import MLPConfig, MLPPolicy
from training.mpc import MPCConfig
from warp_cstr import EnvConfig
from warp_cstr.config import check_ranges, to_dict
from warp_cstr.env import check_process, fold_process
from warp_cstr.prices import PriceSeries
from warp_cstr.processes import get_process


@dataclasses.dataclass
class PPOConfig:
    """The algorithm's settings; where the run runs (name, out_dir, threads, init_model, prices) is its RunConfig."""

    seed: int = 0
    process: str = "cstr"  # the plant (warp_cstr.processes; its env section follows it)
    horizon_hours: int = 9  # the known prices, p_t .. p_t+h-1 (SPEC 2's 9; issue 41): its env and mpc follow it
    num_envs: int = 64  # parallel environments
    rollout_steps: int = 2048  # transitions per update, all environments together (SPEC: n_steps 2048)
    batch_size: int = 256
    n_epochs: int = 1
    gamma: float = 0.95
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.001
    vf_coef: float = 0.5  # SB3's default
    max_grad_norm: float = 0.5  # SB3's default
    learning_rate: float = 1e-5  # the actor's (the Koopman model's)
    critic_lr: Optional[float] = 1e-3  # null: learning_rate, as plain SB3
    noise_std: float = 0.05  # fixed standard deviation of the actions (scaled units)
    critic_hidden: tuple[int, ...] = (64, 64)
    total_timesteps: int = 2_048_000  # 1000 updates; SHAC's default run sees as many environment hours
    checkpoint_every: int = 10  # updates
    policy: str = "koopman_mpc"  # the actor: the Koopman model inside the eNMPC, or "mlp" (issue 40: no MPC)
    mlp: MLPConfig = dataclasses.field(default_factory=MLPConfig)  # the MLP policy's layers (policy=mlp only)
    env: EnvConfig = dataclasses.field(default_factory=EnvConfig)
    mpc: MPCConfig = dataclasses.field(default_factory=MPCConfig)
    validation: ValidationConfig = dataclasses.field(default_factory=ValidationConfig)  # validated.pt (SPEC 7)

    fold_keys = staticmethod(fold_process)  # `process` carried into env before env is checked

    def __post_init__(self):
        check_process(self)
        check_policy(self)
        self.mpc.check_trainable("ppo")
        for key in ("num_envs", "rollout_steps", "batch_size", "n_epochs", "total_timesteps", "checkpoint_every"):
            if getattr(self, key) < 1:
                raise ValueError(f"{key} must be >= 1, got {getattr(self, key)}")
        if self.rollout_steps % self.num_envs:
            raise ValueError(f"rollout_steps ({self.rollout_steps}) must be a multiple of num_envs ({self.num_envs})")
        if self.rollout_steps // self.num_envs < 2:
            raise ValueError("rollout_steps must give at least 2 steps per environment")
        if self.batch_size > self.rollout_steps:
            raise ValueError(f"batch_size ({self.batch_size}) exceeds rollout_steps ({self.rollout_steps})")
        check_ranges(self, noise_std=(lambda v: v > 0, "> 0"), learning_rate=(lambda v: v > 0, "> 0"),
                     critic_lr=(lambda v: v is None or v > 0, "> 0 or null"),
                     gamma=(lambda v: 0 < v <= 1, "0 < gamma <= 1"),
                     gae_lambda=(lambda v: 0 <= v <= 1, "0 <= gae_lambda <= 1"), clip_range=(lambda v: v > 0, "> 0"))


# --- the policy --------------------------------------------------------------------------------------------------

class KoopmanMPCPolicy(ActorCriticPolicy):
    """SB3 actor-critic whose action mean is the Koopman-eNMPC first move (float64 inside) with a fixed log std,
    and whose value function is an MLP critic on normalised observations (training/models/critic.py). With an MLP
    policy as `koopman` (policy=mlp) the mean is that network's output instead: `mpc` is then the MLP itself (the
    same name, so that the rest is one code path) and there is no `koopman`; `actor` is the trained module."""

    def __init__(self, observation_space, action_space, lr_schedule, koopman: Actor,
                 mpc: Optional[MPCConfig] = None, noise_std: float = 0.05, critic_hidden=(64, 64),
                 critic_lr: Optional[float] = None, process: str = "cstr", **kwargs):
        self._parts = (koopman, mpc, tuple(critic_hidden), critic_lr, process)  # for _build (the base __init__'s)
        super().__init__(observation_space, action_space, lr_schedule, log_std_init=math.log(noise_std),
                         ortho_init=False, **kwargs)

    def _build(self, lr_schedule) -> None:
        koopman, mpc, hidden, critic_lr, process = self._parts
        del self._parts
        process = get_process(process)
        actor = copy.deepcopy(koopman).to(torch.float64)
        self.mpc = policy_for(actor, mpc, process)  # (an MLP policy is its own)
        if not isinstance(actor, MLPPolicy):
            self.koopman = actor
        self.value_net = Critic(self.observation_space.shape[0], hidden, torch.float64)
        self.log_std = torch.nn.Parameter(torch.full((process.n_u,), self.log_std_init, dtype=torch.float64),
                                          requires_grad=False)
        critic = {"params": list(self.value_net.parameters()), "name": "critic"}
        if critic_lr is not None:
            critic["lr"] = critic["fixed_lr"] = critic_lr
        self.optimizer = self.optimizer_class(
            [{"params": list(actor.parameters()), "name": "actor"}, critic], lr=lr_schedule(1),
            **self.optimizer_kwargs)

    @property
    def actor(self) -> Actor:
        """The trained module: the Koopman model, or the MLP policy."""
        return self.mpc if isinstance(self.mpc, MLPPolicy) else self.koopman

    def _distribution(self, obs: torch.Tensor):
        mean, _ = self.mpc(obs.to(torch.float64))
        return self.action_dist.proba_distribution(mean, self.log_std)

    def forward(self, obs, deterministic: bool = False):
        dist = self._distribution(obs)
        actions = dist.get_actions(deterministic=deterministic)
        return actions, self.predict_values(obs), dist.log_prob(actions)

    def evaluate_actions(self, obs, actions):
        dist = self._distribution(obs)
        return self.predict_values(obs), dist.log_prob(actions.to(torch.float64)), dist.entropy()

    def get_distribution(self, obs):
        return self._distribution(obs)

    def predict_values(self, obs) -> torch.Tensor:
        # float32 like SB3's buffers (its value loss mixes them with the returns)
        return self.value_net(obs.to(torch.float64)).float()[:, None]

    def _predict(self, observation, deterministic: bool = False):
        return self._distribution(observation).get_actions(deterministic=deterministic)


class KoopmanPPO(PPO):
    """SB3's PPO with a fixed learning rate for the critic's parameter group (SB3 sets every group to its
    schedule's rate before each update) and SHAC-style loss scalars."""

    def _update_learning_rate(self, optimizers) -> None:
        super()._update_learning_rate(optimizers)
        for group in self.policy.optimizer.param_groups:
            if "fixed_lr" in group:
                group["lr"] = group["fixed_lr"]

    def train(self) -> None:
        super().train()
        values = self.logger.name_to_value
        for sb3, ours in (("train/policy_gradient_loss", "losses/actor_loss"), ("train/value_loss",
                                                                                 "losses/critic_loss")):
            if sb3 in values:
                self.logger.record(ours, values[sb3])


# --- the run -------------------------------------------------------------------------------------------------------

class RunCallback(BaseCallback):
    """Per update: charts/ scalars and a progress line; keeps the controller of the best rollout (selected.pt);
    writes checkpoint.pt every `checkpoint_every` updates (between updates, where the state is whole)."""

    def __init__(self, trainer: "PPOTrainer", log=print):
        super().__init__()
        self.trainer, self.log = trainer, log
        self._t_rollout = time.perf_counter()

    def _on_step(self) -> bool:
        for info in self.locals["infos"]:
            if "economic_cost" in info:
                self.trainer.episodes.append((info["economic_cost"], info["violation_pct"], info["episode"]["r"]))
        return True

    def _on_rollout_start(self) -> None:
        tr = self.trainer
        if tr.updates and tr.updates % tr.cfg.checkpoint_every == 0 and tr.updates != tr.last_checkpoint:
            tr.save_checkpoint()
        self._t_rollout = time.perf_counter()

    def _on_rollout_end(self) -> None:
        tr, buf, cfg = self.trainer, self.model.rollout_buffer, self.trainer.cfg
        rewards = buf.rewards  # [n_steps, num_envs], the parameters before this update
        avg_reward = float(rewards.mean())
        obs = torch.as_tensor(buf.observations.reshape(-1, tr.env.env.obs_dim), dtype=torch.float64)
        tr.policy.value_net.obs_rms.update(obs)
        elapsed = time.perf_counter() - self._t_rollout
        stats = {"avg_reward": avg_reward, "violation_rate": tr.window_violation_rate(obs)}
        if avg_reward > tr.best_reward:
            tr.best_reward = avg_reward
            save_selected(tr.run_dir, tr.policy.actor, tr.policy.actor.state_dict(), "ppo", cfg, tr.updates, stats)
        rec = self.logger.record
        rec("charts/avg_reward", avg_reward)
        rec("charts/violation_rate", stats["violation_rate"])
        rec("charts/rollout_sps", rewards.size / elapsed)
        if cfg.policy == "koopman_mpc":  # (an MLP policy has no solver)
            rec("charts/solver_not_converged", tr.policy.mpc.stats["not_converged"])
            rec("charts/solver_fallbacks", tr.policy.mpc.stats["fallbacks"])
            rec("charts/solver_fallback_rejected", tr.policy.mpc.stats["fallback_rejected"])
        if tr.episodes:
            cost, viol, ret = np.mean(np.array(tr.episodes), 0)
            rec("charts/episode_economic_cost", cost)
            rec("charts/episode_violation_pct", viol)
            rec("charts/episode_reward", ret)
            tr.episodes.clear()
        if tr.validator and tr.validator.due(tr.updates):
            # the parameters that made this rollout, i.e. after `updates` updates
            tr.validator.keep_best(tr.policy.actor, tr.run_dir, "ppo", cfg, tr.updates, rec, self.log)
        tr.updates += 1
        total = cfg.total_timesteps // cfg.rollout_steps
        self.log(f"[{tr.updates:>5}/{total}] steps {self.num_timesteps} reward {avg_reward:+.4f} viol "
                 f"{100 * stats['violation_rate']:5.1f}% | {rewards.size / elapsed:.0f} rollout steps/s | best "
                 f"{tr.best_reward:+.4f}")


class PPOTrainer:
    """The SB3 model, the vectorised environment and the run's bookkeeping (selection, checkpoints)."""

    def __init__(self, cfg: PPOConfig, model: Optional[Actor], prices: PriceSeries, run_dir: pathlib.Path,
                 log=print):
        self.cfg, self.run_dir, self.log = cfg, run_dir, log
        # the held-out validation weeks, out of the training episodes
        self.validator = Validator(prices, cfg.env, cfg.mpc, cfg.validation) if cfg.validation.every else None
        starts = self.validator.training_starts() if self.validator else None
        self.env = CSTRVecEnv(cfg.num_envs, prices, cfg.env, mode="train", seed=cfg.seed, starts=starts)
        model = initial_actor(cfg, model, self.env.env.process, prices)  # (model None: a new MLP policy)
        policy_kwargs = {"koopman": model, "mpc": cfg.mpc, "noise_std": cfg.noise_std,
                         "critic_hidden": cfg.critic_hidden, "critic_lr": cfg.critic_lr, "process": cfg.process}
        self.algo = KoopmanPPO(
            KoopmanMPCPolicy, self.env, learning_rate=cfg.learning_rate, n_steps=cfg.rollout_steps // cfg.num_envs,
            batch_size=cfg.batch_size, n_epochs=cfg.n_epochs, gamma=cfg.gamma, gae_lambda=cfg.gae_lambda,
            clip_range=cfg.clip_range, ent_coef=cfg.ent_coef, vf_coef=cfg.vf_coef, max_grad_norm=cfg.max_grad_norm,
            policy_kwargs=policy_kwargs, seed=cfg.seed, device="cpu", verbose=0)
        self.policy: KoopmanMPCPolicy = self.algo.policy
        self.best_reward = -math.inf
        self.updates = self.last_checkpoint = 0
        self.episodes: list[tuple[float, float, float]] = []

    def window_violation_rate(self, obs: torch.Tensor) -> float:
        """Share of the rollout's states (each step's start) outside a bound (the CSTR's c, T or S)."""
        process = self.env.env.process
        x_scaled, S, _ = process.split_obs(obs)
        return float((self.env.env.violation(process.unscale_x(x_scaled), S) > 0).any(1).double().mean())

    def state_dict(self) -> dict:
        a = self.algo
        return {"kind": "ppo_checkpoint", "config": to_dict(self.cfg), "updates": self.updates,
                "num_timesteps": a.num_timesteps, "n_updates": a._n_updates, "policy": self.policy.state_dict(),
                "optimizer": self.policy.optimizer.state_dict(), "best_reward": self.best_reward,
                "best_validation": self.validator.best if self.validator else None,
                "last_obs": a._last_obs, "last_episode_starts": a._last_episode_starts, "env": self.env.state_dict(),
                "mpc_stats": dict(self.policy.mpc.stats),
                "rng": {"torch": torch.get_rng_state(), "numpy": np.random.get_state()}}

    def load_state_dict(self, blob: dict) -> None:
        a = self.algo
        self.updates = self.last_checkpoint = blob["updates"]
        a.num_timesteps, a._n_updates = blob["num_timesteps"], blob["n_updates"]
        self.policy.load_state_dict(blob["policy"])
        self.policy.optimizer.load_state_dict(blob["optimizer"])
        self.best_reward = blob["best_reward"]
        if self.validator and blob.get("best_validation") is not None:
            self.validator.best = blob["best_validation"]
        self.env.load_state_dict(blob["env"])
        a._last_obs, a._last_episode_starts = blob["last_obs"], blob["last_episode_starts"]
        self.policy.mpc.stats.update(blob["mpc_stats"])
        torch.set_rng_state(blob["rng"]["torch"])
        np.random.set_state(blob["rng"]["numpy"])

    def save_checkpoint(self) -> None:
        atomic_save(self.state_dict(), self.run_dir / "checkpoint.pt", keep_previous=True)
        self.last_checkpoint = self.updates

    def learn(self) -> None:
        cfg, a = self.cfg, self.algo
        remaining = cfg.total_timesteps - a.num_timesteps
        if remaining > 0:
            a.learn(remaining, callback=RunCallback(self, self.log), log_interval=1,
                    reset_num_timesteps=a._last_obs is None)
        if self.validator and self.validator.due(self.updates, self.updates):  # the final parameters
            # (after SB3's last update its logger writes no more: the line only)
            self.validator.keep_best(self.policy.actor, self.run_dir, "ppo", cfg, self.updates, None, self.log)
        self.save_checkpoint()


def logger(run_dir: pathlib.Path, purge_step: Optional[int]) -> Logger:
    """SB3's TensorBoard logger; after a resume its writer purges the steps logged after the checkpoint (SB3 logs
    against environment steps), which the resumed run logs again."""
    fmt = TensorBoardOutputFormat(str(run_dir))
    if purge_step is not None:
        fmt.writer.close()
        fmt.writer = SummaryWriter(str(run_dir), purge_step=purge_step)
    return Logger(folder=str(run_dir), output_formats=[fmt])


def train(cfg: PPOConfig, run_dir: pathlib.Path, run: Optional[RunConfig] = None, resume: bool = False,
          log=print) -> PPOTrainer:
    run, blob, model = start_run(run, run_dir, "ppo_checkpoint", "PPO checkpoint", resume, log,
                                 needs_model=cfg.policy == "koopman_mpc", process=cfg.process)
    if blob is not None and cfg.total_timesteps < blob["num_timesteps"]:
        raise ValueError(f"total_timesteps={cfg.total_timesteps} is fewer than the {blob['num_timesteps']} steps the "
                         f"run has done (a resume can only go on: total_timesteps >= {blob['num_timesteps']})")
    run, prices = training_prices(run, log, cfg.horizon_hours)
    trainer = PPOTrainer(cfg, model, prices, run_dir, log)
    if blob is not None:
        trainer.load_state_dict(blob)
        log(f"resumed {run_dir} at update {trainer.updates} ({trainer.algo.num_timesteps} steps)")
    (run_dir / "config.yaml").write_text(yaml.safe_dump(run_dict(run, cfg), sort_keys=False))
    trainer.algo.set_logger(logger(run_dir, trainer.algo.num_timesteps + 1 if blob is not None else None))
    if (note := rate_note(cfg, "learning_rate")) is not None:
        log(note)
    log(f"PPO{' (MLP policy)' if cfg.policy == 'mlp' else ''}: {cfg.num_envs} environments, {cfg.rollout_steps} transitions per update, "
        f"{cfg.total_timesteps} steps in all, run directory {run_dir}")
    t0, first = time.perf_counter(), trainer.algo.num_timesteps
    trainer.learn()
    log(f"done: {trainer.algo.num_timesteps - first} steps this session in {time.perf_counter() - t0:.1f} s "
        f"({trainer.algo.num_timesteps} steps, {trainer.updates} updates in all); best average reward "
        f"{trainer.best_reward:.4f} (selected.pt)")
    return trainer


def main(argv=None) -> None:
    a = run_cli.parse_args(__doc__, "configs/ppo.yaml", "total_timesteps=20480", argv)
    run, cfg, run_dir = run_cli.resolve_run("ppo", PPOConfig, a, "runs/ppo")
    # ValueError: e.g. a NaN state reached the MPC
    run_cli.run_training("ppo", train, run, cfg, run_dir, bool(a.resume), (FileNotFoundError, ValueError))


if __name__ == "__main__":
    main()
