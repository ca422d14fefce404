"""SHAC (Xu et al., "Accelerated Policy Learning with Parallel Differentiable Simulation", ICLR 2022) for the
Koopman-eNMPC policy (SPEC section 7): the actor is the Koopman model inside the convex MPC, trained through the
differentiable Warp plant over short windows of many parallel environments.

    python training/shac.py --num-envs 64 [--config configs/shac.yaml] [--seed 0] [--name NAME] [KEY=VALUE ...]
    python training/shac.py --resume runs/shac/NAME [KEY=VALUE ...]

Per iteration: roll out `horizon` steps of `num_envs` environments from the (detached) current states with
Gaussian exploration noise on the MPC's first move; actor loss  -(sum_i gamma^i r_i + gamma^h V'(s_h)) / (h N)
with V' the target critic (at an episode's end, V' of the observation before the automatic reset, or zero with
terminal_value=zero); clip the gradient norm; Adam. Then fit the critic to TD(lambda) targets of the window
(`critic_iterations` passes in `critic_minibatches` minibatches) and move the target critic towards it.

Writes under runs/shac/<name>/: config.yaml (resolved), TensorBoard events (charts/, losses/, time/),
checkpoint.pt (every `checkpoint_every` iterations and at the end, atomic; --resume continues from it) and
selected.pt, the Koopman model with the highest average window reward between two consecutive updates
(the run's controller), with selected.json.
"""
from __future__ import annotations

import copy
import dataclasses
import math
import pathlib
import time
from typing import Optional

import torch
import yaml
from torch.utils.tensorboard import SummaryWriter

from training.agents.start import check_policy, initial_actor, rate_note, start_run
from training.common import run_cli
from training.common.artifacts import save_selected
from training.common.checkpoint import atomic_save
from training.common.run_config import RunConfig, run_dict, training_prices
from training.evaluation.rollout import Actor, policy_for
from training.evaluation.validation import ValidationConfig, Validator
from training.models.critic import Critic, td_lambda_targets
from training.models.mlp import MLPConfig
from training.mpc import MPCConfig
from warp_cstr import CSTREnv, EnvConfig
from warp_cstr.config import check_ranges, to_dict
from warp_cstr.env import check_process, fold_process
from warp_cstr.prices import PriceSeries


@dataclasses.dataclass
class SHACConfig:
    """The algorithm's settings; where the run runs (name, out_dir, threads, init_model, prices) is its RunConfig."""

    seed: int = 0
    process: str = "cstr"  # the plant (warp_cstr.processes; its env section follows it)
    horizon_hours: int = 9  # the known prices, p_t .. p_t+h-1 (SPEC 2's 9; issue 41): its env and mpc follow it
    num_envs: int = 64  # N
    horizon: int = 32  # h, steps per window
    iterations: int = 1000  # windows (actor updates) in all
    gamma: float = 0.99
    lam: float = 0.95  # TD(lambda)
    noise_std: float = 0.05  # exploration noise on the scaled first move (gradient flows through it)
    actor_lr: float = 3e-5  # SPEC 7: 1e-5; 3e-5 measured better (configs/sweeps/tune_shac.yaml, docs/shac.md)
    betas: tuple[float, float] = (0.7, 0.95)
    grad_norm: float = 1.0  # actor gradient-norm clipping
    terminal_value: str = "bootstrap"  # at an episode's end: "bootstrap" (V' of the last observation) or "zero"
    critic_lr: float = 1e-3
    critic_hidden: tuple[int, ...] = (64, 64)
    critic_iterations: int = 16
    critic_minibatches: int = 4
    critic_grad_norm: float = 1.0
    target_critic_alpha: float = 0.2  # target <- alpha * target + (1 - alpha) * critic
    checkpoint_every: int = 10
    max_nonfinite: int = 5  # consecutive skipped updates (NaN or inf loss or gradient) before the run stops
    policy: str = "koopman_mpc"  # the actor: the Koopman model inside the eNMPC, or "mlp" (issue 40: no MPC)
    # a learned convex terminal cost of the MPC plan's last latent state and storage, trained with the model
    # (training/models/terminal.py; issue 41, step 5), at its own learning rate: its parameters are of order one
    # where the model's move by actor_lr
    terminal_cost: bool = False
    terminal_lr: float = 1e-2
    mlp: MLPConfig = dataclasses.field(default_factory=MLPConfig)  # the MLP policy's layers (policy=mlp only)
    env: EnvConfig = dataclasses.field(default_factory=EnvConfig)
    mpc: MPCConfig = dataclasses.field(default_factory=MPCConfig)
    validation: ValidationConfig = dataclasses.field(default_factory=ValidationConfig)  # validated.pt (SPEC 7)

    fold_keys = staticmethod(fold_process)  # `process` carried into env before env is checked

    def __post_init__(self):
        check_process(self)
        check_policy(self)
        self.mpc.check_trainable("shac")
        for key in ("num_envs", "horizon", "iterations", "critic_iterations", "critic_minibatches",
                    "checkpoint_every", "max_nonfinite"):
            if getattr(self, key) < 1:
                raise ValueError(f"{key} must be >= 1, got {getattr(self, key)}")
        check_ranges(self, gamma=(lambda v: 0 < v <= 1, "0 < gamma <= 1"), lam=(lambda v: 0 <= v <= 1, "0 <= lam <= 1"),
                     target_critic_alpha=(lambda v: 0 <= v < 1, "0 <= target_critic_alpha < 1"),
                     noise_std=(lambda v: v >= 0, ">= 0"), actor_lr=(lambda v: v > 0, "> 0"),
                     critic_lr=(lambda v: v > 0, "> 0"), grad_norm=(lambda v: v > 0, "> 0"),
                     critic_grad_norm=(lambda v: v > 0, "> 0"), terminal_lr=(lambda v: v > 0, "> 0"))
        if self.terminal_cost and self.policy != "koopman_mpc":
            raise ValueError(f"terminal_cost is the Koopman eNMPC's (policy koopman_mpc), not policy {self.policy}'s")
        if self.terminal_value not in ("bootstrap", "zero"):
            raise ValueError(f"terminal_value must be 'bootstrap' or 'zero', got {self.terminal_value!r}")
        if self.num_envs * self.horizon < self.critic_minibatches:
            raise ValueError("critic_minibatches exceeds the samples of a window (num_envs * horizon)")


def actor_param_groups(model, cfg: SHACConfig) -> list[dict]:
    """The actor's parameters for Adam: the model's at actor_lr, a learned terminal cost's at terminal_lr."""
    terminal = getattr(model, "terminal", None)
    if terminal is None:
        return [{"params": list(model.parameters())}]
    own = {id(p) for p in terminal.parameters()}
    return [{"params": [p for p in model.parameters() if id(p) not in own]},
            {"params": list(terminal.parameters()), "lr": cfg.terminal_lr}]


class NonFiniteError(RuntimeError):
    """Too many consecutive updates had a NaN or inf loss or gradient."""


# --- pieces ----------------------------------------------------------------------------------------------------


def soft_update(target: torch.nn.Module, source: torch.nn.Module, alpha: float) -> None:
    """target <- alpha * target + (1 - alpha) * source for the parameters; buffers (normalisation) copied."""
    with torch.no_grad():
        for pt, ps in zip(target.parameters(), source.parameters()):
            pt.mul_(alpha).add_(ps, alpha=1.0 - alpha)
        for bt, bs in zip(target.buffers(), source.buffers()):
            bt.copy_(bs)


@dataclasses.dataclass
class Window:
    """What one rollout window leaves for the critic and the logs (all detached, [h, N])."""

    obs: torch.Tensor  # [h, N, obs_dim] observations the steps started from
    rewards: torch.Tensor
    dones: torch.Tensor
    next_values: torch.Tensor  # V' of the observation each step reached (before an automatic reset)
    r_cost: torch.Tensor
    r_con: torch.Tensor
    violated: torch.Tensor  # bool: some bound (the CSTR's c, T or S) violated at the step's end
    cost: torch.Tensor
    steady_state_cost: torch.Tensor


class SHAC:
    """The trainer's state (actor, critics, optimisers, environment, generators) and its iteration."""

    def __init__(self, cfg: SHACConfig, model: Optional[Actor], prices: PriceSeries, log=print):
        self.cfg, self.log = cfg, log
        device = torch.device(cfg.env.device)  # the environment's device holds everything
        # the held-out validation weeks, out of the training episodes
        self.validator = Validator(prices, cfg.env, cfg.mpc, cfg.validation) if cfg.validation.every else None
        starts = self.validator.training_starts() if self.validator else None
        self.env = CSTREnv(cfg.num_envs, prices, cfg.env, mode="train", seed=cfg.seed, starts=starts)
        dtype = self.env.dtype
        # the actor's parameters: the Koopman model's (its MPC around it) or the MLP's (model None: a new one)
        self.model = initial_actor(cfg, model, self.env.process, prices).to(device=device, dtype=dtype)
        if cfg.terminal_cost:
            self.model.with_terminal_cost()  # (kept where the initial model has one already)
        self.policy = policy_for(self.model, cfg.mpc, self.env.process)
        torch.manual_seed(cfg.seed)  # the critic's initial weights
        self.critic = Critic(self.env.obs_dim, cfg.critic_hidden, dtype).to(device)
        self.target_critic = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor_opt = torch.optim.Adam(actor_param_groups(self.model, cfg), lr=cfg.actor_lr, betas=cfg.betas)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=cfg.critic_lr, betas=cfg.betas)
        self.noise_gen = torch.Generator(device=device).manual_seed(cfg.seed + 1)
        self.batch_gen = torch.Generator().manual_seed(cfg.seed + 2)
        self.obs = self.env.observation()
        self.iteration = 0
        self.best_reward = -math.inf
        self.nonfinite_in_a_row = 0
        self.counters = {"nonfinite_skips": 0, "env_steps": 0}
        n = cfg.num_envs
        self.episode = {k: torch.zeros(n, dtype=dtype, device=device) for k in ("reward", "cost", "ss_cost", "viol")}

    # --- one window ----------------------------------------------------------------------------------------
    def rollout(self, timers: dict) -> tuple[torch.Tensor, Window]:
        cfg, env = self.cfg, self.env
        h, n = cfg.horizon, cfg.num_envs
        env.detach()
        if self.policy.offset is not None:
            self.policy.offset.detach()  # offset-free MPC: the estimate goes on, its graph does not
        obs = self.obs.detach()
        dtype, device = obs.dtype, obs.device
        rew_acc = torch.zeros(n, dtype=dtype, device=device)
        discount = torch.ones(n, dtype=dtype, device=device)
        actor_loss = torch.zeros((), dtype=dtype, device=device)
        keep = {k: [] for k in ("obs", "rewards", "dones", "next_values", "r_cost", "r_con", "violated", "cost",
                                "steady_state_cost")}
        for i in range(h):
            keep["obs"].append(obs.detach())
            t0 = time.perf_counter()
            u, _ = self.policy(obs)
            t1 = time.perf_counter()
            noise = torch.randn(u.shape, generator=self.noise_gen, dtype=dtype, device=device)
            action = u + cfg.noise_std * noise
            obs, reward, done, info = env.step(action)
            t2 = time.perf_counter()
            if self.policy.offset is not None:
                self.policy.applied(action.clamp(-1.0, 1.0))  # what the plant got, as the env clips it
            timers["qp_forward"] += t1 - t0
            timers["simulation"] += t2 - t1
            rew_acc = rew_acc + discount * reward
            discount = discount * cfg.gamma
            ended = bool(done[0])  # lockstep: every environment ends its episode at the same step
            if ended:
                self.policy.reset()  # offset-free MPC: a new episode (a new plant) starts without an estimate
            closes = ended or i == h - 1  # the discounted sum closes with V' of the state reached
            with torch.set_grad_enabled(closes and torch.is_grad_enabled()):
                value = self.target_critic(info["terminal_obs"])  # == obs unless the episode ended
            if ended and cfg.terminal_value == "zero":
                value = torch.zeros_like(value)
            if closes:
                actor_loss = actor_loss - (rew_acc + discount * value).sum()
                rew_acc = torch.zeros_like(rew_acc)
                discount = torch.ones_like(discount)
            next_value = value.detach()
            keep["rewards"].append(reward.detach())
            keep["dones"].append(done)
            keep["next_values"].append(next_value)
            keep["r_cost"].append(cfg.env.alpha * info["r_cost"].detach())
            keep["r_con"].append(info["r_con"].detach())
            keep["violated"].append((info["violation"] > 0).any(1))
            keep["cost"].append(info["cost"].detach())
            keep["steady_state_cost"].append(info["steady_state_cost"])
        self.obs = obs
        window = Window(**{k: torch.stack(v) for k, v in keep.items()})
        return actor_loss / (h * n), window

    def update_actor(self, actor_loss: torch.Tensor, timers: dict) -> dict:
        t0 = time.perf_counter()
        self.actor_opt.zero_grad(set_to_none=True)
        stats = {"actor_loss": float(actor_loss.detach())}
        if torch.isfinite(actor_loss):
            actor_loss.backward()
        grads = [p.grad for p in self.model.parameters() if p.grad is not None]
        norm = torch.linalg.vector_norm(torch.stack([torch.linalg.vector_norm(g) for g in grads])) if grads \
            else torch.tensor(float("nan"))
        stats["actor_grad_norm"] = float(norm)
        if torch.isfinite(actor_loss) and torch.isfinite(norm):
            torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.cfg.grad_norm)
            self.actor_opt.step()
            self.nonfinite_in_a_row = 0
        else:
            self.nonfinite_in_a_row += 1
            self.counters["nonfinite_skips"] += 1
            self.log(f"iteration {self.iteration}: non-finite actor loss or gradient "
                     f"(loss {stats['actor_loss']}, grad norm {stats['actor_grad_norm']}); update skipped")
            if self.nonfinite_in_a_row >= self.cfg.max_nonfinite:
                raise NonFiniteError(f"{self.nonfinite_in_a_row} consecutive updates with a NaN or inf actor loss "
                                     f"or gradient (iteration {self.iteration}); stopping. The last checkpoint is "
                                     "intact; try a smaller actor_lr or check the environment's reward scale.")
        timers["backward"] += time.perf_counter() - t0
        return stats

    def update_critic(self, w: Window, timers: dict) -> dict:
        cfg = self.cfg
        t0 = time.perf_counter()
        targets = td_lambda_targets(w.rewards, w.next_values, w.dones, cfg.gamma, cfg.lam).flatten()
        obs = w.obs.flatten(0, 1)
        self.critic.obs_rms.update(obs)
        n = obs.shape[0]
        size = n // cfg.critic_minibatches
        losses, norms = [], []
        for _ in range(cfg.critic_iterations):
            perm = torch.randperm(n, generator=self.batch_gen).to(obs.device)
            for b in range(cfg.critic_minibatches):
                idx = perm[b * size:(b + 1) * size]
                loss = ((self.critic(obs[idx]) - targets[idx]) ** 2).mean()
                self.critic_opt.zero_grad(set_to_none=True)
                loss.backward()
                norms.append(torch.nn.utils.clip_grad_norm_(self.critic.parameters(), cfg.critic_grad_norm))
                self.critic_opt.step()
                losses.append(loss.detach())
        soft_update(self.target_critic, self.critic, cfg.target_critic_alpha)
        timers["critic"] += time.perf_counter() - t0
        last = slice(-cfg.critic_minibatches, None)  # the last pass over the window's samples
        return {"critic_loss": float(torch.stack(losses[last]).mean()),
                "critic_grad_norm": float(torch.stack(norms[last]).mean()),  # (before clipping)
                "value_target_mean": float(targets.mean())}

    def iterate(self) -> dict:
        """One SHAC iteration; returns its scalars."""
        timers = dict.fromkeys(("qp_forward", "simulation", "backward", "critic"), 0.0)
        solves0 = dict(self.policy.stats)
        t0 = time.perf_counter()
        actor_loss, w = self.rollout(timers)
        avg_reward = float(w.rewards.mean())  # of the parameters before this update
        stats = self.update_actor(actor_loss, timers)
        stats.update(self.update_critic(w, timers))
        elapsed = time.perf_counter() - t0
        steps = self.cfg.horizon * self.cfg.num_envs
        self.counters["env_steps"] += steps
        stats.update({
            "avg_reward": avg_reward, "reward_cost": float(w.r_cost.mean()), "reward_constraint": float(w.r_con.mean()),
            "violation_rate": float(w.violated.float().mean()),
            **{f"solver_{k}": self.policy.stats.get(k, 0) - solves0.get(k, 0)  # (an MLP policy has no solver)
               for k in ("not_converged", "fallbacks", "fallback_rejected")},
            "nonfinite_skips": self.counters["nonfinite_skips"], "sps": steps / elapsed, "iteration_s": elapsed,
            **{f"time_{k}": v for k, v in timers.items()},
        })
        stats.update(self._episode_stats(w))
        if (terminal := getattr(self.model, "terminal", None)) is not None:
            with torch.no_grad():  # what the learned terminal cost has become: the storage's value, its curvature
                stats["terminal_storage_value"] = float(-terminal.linear()[-1])  # per hour left at the plan's end
                stats["terminal_curvature"] = float(terminal.factor().square().sum())  # |F|^2
        self.iteration += 1
        return stats

    def _episode_stats(self, w: Window) -> dict:
        """Accumulate per-environment episode sums; report the means of the episodes that ended in this window."""
        out, ep = {}, self.episode
        for i in range(w.rewards.shape[0]):
            ep["reward"] += w.rewards[i]
            ep["cost"] += w.cost[i]
            ep["ss_cost"] += w.steady_state_cost[i]
            ep["viol"] += w.violated[i].to(ep["viol"].dtype)
            if bool(w.dones[i, 0]):
                length = self.env.episode_length
                out = {"episode_reward": float(ep["reward"].mean()),
                       "episode_economic_cost": float((ep["cost"] / ep["ss_cost"]).mean()),
                       "episode_violation_pct": float(100 * ep["viol"].mean() / length)}
                for v in ep.values():
                    v.zero_()
        return out

    # --- persistence ---------------------------------------------------------------------------------------
    def state_dict(self) -> dict:
        return {
            "kind": "shac_checkpoint", "iteration": self.iteration, "config": to_dict(self.cfg),
            "model": self.model.state_dict(), "critic": self.critic.state_dict(),
            "target_critic": self.target_critic.state_dict(), "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(), "best_reward": self.best_reward,
            "best_validation": self.validator.best if self.validator else None,
            "nonfinite_in_a_row": self.nonfinite_in_a_row, "counters": dict(self.counters),
            "episode": {k: v.cpu() for k, v in self.episode.items()},
            "env": self.env.state_dict(),
            "obs": self.obs.detach().cpu(),
            "rng": {"noise": self.noise_gen.get_state(), "batch": self.batch_gen.get_state(),
                    "torch": torch.get_rng_state()},
            "policy_stats": dict(self.policy.stats),
            **({"offset": self.policy.offset.state_dict()} if self.policy.offset is not None else {}),
        }

    def load_state_dict(self, blob: dict) -> None:
        device = torch.device(self.cfg.env.device)
        self.iteration = blob["iteration"]
        self.model.load_state_dict(blob["model"])
        self.critic.load_state_dict(blob["critic"])
        self.target_critic.load_state_dict(blob["target_critic"])
        self.actor_opt.load_state_dict(blob["actor_opt"])
        self.critic_opt.load_state_dict(blob["critic_opt"])
        self.best_reward, self.nonfinite_in_a_row = blob["best_reward"], blob["nonfinite_in_a_row"]
        if self.validator and blob.get("best_validation") is not None:
            self.validator.best = blob["best_validation"]
        self.counters = dict(blob["counters"])
        self.episode = {k: v.to(device) for k, v in blob["episode"].items()}
        self.env.load_state_dict(blob["env"])
        self.obs = blob["obs"].to(device)
        self.noise_gen.set_state(blob["rng"]["noise"])
        self.batch_gen.set_state(blob["rng"]["batch"])
        torch.set_rng_state(blob["rng"]["torch"])
        self.policy.stats.update(blob["policy_stats"])
        if self.policy.offset is not None:
            self.policy.offset.load_state_dict({k: None if v is None else v.to(device)
                                                for k, v in blob["offset"].items()})


# --- the run ---------------------------------------------------------------------------------------------------

def log_scalars(writer, stats: dict, step: int) -> None:
    groups = {"losses": ("actor_loss", "critic_loss", "actor_grad_norm", "critic_grad_norm", "value_target_mean"),
              "time": tuple(k for k in stats if k.startswith("time_")) + ("iteration_s",)}
    for key, value in stats.items():
        group = next((g for g, keys in groups.items() if key in keys), "charts")
        name = key[len("time_"):] if key.startswith("time_") else key
        writer.add_scalar(f"{group}/{name}", value, step)


def train(cfg: SHACConfig, run_dir: pathlib.Path, run: Optional[RunConfig] = None, resume: bool = False,
          log=print) -> SHAC:
    ckpt_path = run_dir / "checkpoint.pt"
    run, blob, model = start_run(run, run_dir, "shac_checkpoint", "SHAC checkpoint", resume, log,
                                 needs_model=cfg.policy == "koopman_mpc", process=cfg.process)
    if blob is not None and cfg.iterations < blob["iteration"]:
        raise ValueError(f"iterations={cfg.iterations} is fewer than the {blob['iteration']} the run has done "
                         f"(a resume can only go on: iterations >= {blob['iteration']})")
    run, prices = training_prices(run, log, cfg.horizon_hours)
    trainer = SHAC(cfg, model, prices, log)
    if blob is not None:
        trainer.load_state_dict(blob)
        log(f"resumed {run_dir} at iteration {trainer.iteration}")
    (run_dir / "config.yaml").write_text(yaml.safe_dump(run_dict(run, cfg), sort_keys=False))
    # a resume repeats the iterations after the checkpoint: their old scalars (from iteration + 1 on) are purged
    writer = SummaryWriter(str(run_dir), purge_step=trainer.iteration + 1 if resume else None)
    if cfg.policy == "koopman_mpc" and cfg.mpc.compile and trainer.iteration == 0:
        log("the QP layer compiles its IPM step on first use (about 30 s on a cold cache, cached afterwards)")
    if (note := rate_note(cfg, "actor_lr")) is not None:
        log(note)
    log(f"SHAC{' (MLP policy)' if cfg.policy == 'mlp' else ''}: {cfg.num_envs} environments, windows of {cfg.horizon} h, iterations {trainer.iteration}.."
        f"{cfg.iterations}, run directory {run_dir}")
    t_start, first = time.perf_counter(), trainer.iteration
    try:
        if trainer.validator and trainer.iteration == 0:  # the initial (SI) model is a candidate too
            trainer.validator.keep_best(trainer.model, run_dir, "shac", cfg, 0, writer.add_scalar, log)
        while trainer.iteration < cfg.iterations:
            params_before = {k: v.detach().clone() for k, v in trainer.model.state_dict().items()}
            stats = trainer.iterate()
            it = trainer.iteration
            if stats["avg_reward"] > trainer.best_reward:  # the parameters that produced this window
                trainer.best_reward = stats["avg_reward"]
                save_selected(run_dir, trainer.model, params_before, "shac", cfg, it - 1,
                              {k: stats[k] for k in ("avg_reward", "violation_rate")})
            log_scalars(writer, stats, it)
            log(progress_line(it, cfg.iterations, stats, trainer.best_reward))
            if trainer.validator and trainer.validator.due(it, cfg.iterations):
                trainer.validator.keep_best(trainer.model, run_dir, "shac", cfg, it, writer.add_scalar, log)
            if it % cfg.checkpoint_every == 0 or it == cfg.iterations:
                atomic_save(trainer.state_dict(), ckpt_path, keep_previous=True)
    finally:
        writer.close()
    log(f"done: {trainer.iteration - first} iterations in {time.perf_counter() - t_start:.1f} s this session "
        f"({trainer.iteration} in all); "
        f"best average reward {trainer.best_reward:.4f} (selected.pt)")
    return trainer



def progress_line(it: int, total: int, s: dict, best: float) -> str:
    return (f"[{it:>5}/{total}] reward {s['avg_reward']:+.4f} (cost {s['reward_cost']:+.4f}, constr "
            f"{s['reward_constraint']:.4f}) viol {100 * s['violation_rate']:5.1f}% | actor {s['actor_loss']:+.4f} "
            f"|g| {s['actor_grad_norm']:.2e} critic {s['critic_loss']:.3e} | {s['sps']:.0f} steps/s "
            f"(qp {s['time_qp_forward']:.2f} s, sim {s['time_simulation']:.2f}, bwd {s['time_backward']:.2f}, "
            f"critic {s['time_critic']:.2f}) | best {best:+.4f}"
            + (f" | solver fallbacks {s['solver_fallbacks']}" if s["solver_fallbacks"] else ""))


def main(argv=None) -> None:
    a = run_cli.parse_args(__doc__, "configs/shac.yaml", "horizon=16 env.alpha=2e-4", argv)
    run, cfg, run_dir = run_cli.resolve_run("shac", SHACConfig, a, "runs/shac")
    # ValueError: e.g. a NaN state reached the MPC
    run_cli.run_training("shac", train, run, cfg, run_dir, bool(a.resume),
                         (NonFiniteError, FileNotFoundError, ValueError))


if __name__ == "__main__":
    main()
