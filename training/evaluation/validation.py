"""The validation-selected controller (SPEC 7, beyond the paper).

The paper keeps the parameters with the highest average reward of one training window (selected.pt). That window
is noisy and its prices are random, so the rule favours lucky prices (one seed picked the same iteration in three
runs). Beside it, every `every` iterations (SHAC) or updates (PPO) the current controller runs deterministically
(no exploration noise) on `weeks` fixed weeks of the training window, held out of the training episodes, and the
best of those is kept as validated.pt. The test window is never used.
"""
from __future__ import annotations

import dataclasses
import math
import pathlib
from typing import Callable, Optional

import torch

from training.common.artifacts import save_selected
from training.evaluation.rollout import run_episode
from training.models.koopman import KoopmanModel
from training.mpc import MPCConfig
from warp_cstr import CSTREnv, EnvConfig
from warp_cstr import grid as G
from warp_cstr.prices import PriceSeries


@dataclasses.dataclass
class ValidationConfig:
    every: int = 50  # iterations (SHAC) or updates (PPO) between validations, and one at the end; 0: none
    weeks: int = 8  # held-out episodes of the training window, evenly spaced, one environment each

    def __post_init__(self):
        if self.every < 0 or self.weeks < 1:
            raise ValueError(f"validation needs every >= 0 and weeks >= 1, got {self.every} and {self.weeks}")


def held_out_starts(n_hours: int, episode_length: int, weeks: int, horizon: int = G.PRICE_HORIZON) -> list[int]:
    """Start hours of `weeks` episodes evenly spaced over a window of `n_hours` (each in the middle of its share;
    `horizon` the known prices each observation reaches ahead)."""
    span = n_hours - episode_length
    starts = [round((k + 0.5) * span / weeks) for k in range(weeks)]
    if weeks > 1 and starts[1] - starts[0] < episode_length + horizon:
        raise ValueError(f"{weeks} validation episodes of {episode_length} h do not fit apart in {n_hours} h")
    return starts


def training_starts(n_hours: int, episode_length: int, held_out: list[int], horizon: int = G.PRICE_HORIZON
                    ) -> torch.Tensor:
    """Every start hour of a training episode whose prices (with the forecast) do not overlap a held-out one."""
    reach = episode_length + horizon  # hours of prices an episode observes
    t = torch.arange(n_hours - episode_length + 1)
    ok = torch.ones_like(t, dtype=torch.bool)
    for s in held_out:
        ok &= (t + reach <= s) | (t >= s + reach)
    return t[ok]


class Validator:
    """Deterministic rollouts of a controller on the held-out weeks; call it with the model to validate."""

    def __init__(self, prices: PriceSeries, env_config: EnvConfig, mpc_config: Optional[MPCConfig],
                 cfg: ValidationConfig):
        self.starts = held_out_starts(prices.n_hours, env_config.episode_length, cfg.weeks, env_config.horizon_hours)
        self.env = CSTREnv(cfg.weeks, prices, env_config, mode="validate", starts=self.starts)
        self.mpc_config, self.every = mpc_config, cfg.every
        self.best = -math.inf  # the best validation reward so far (saved in the trainers' checkpoints)
        self.last_step: Optional[int] = None

    def training_starts(self) -> torch.Tensor:
        return training_starts(self.env.price_series.n_hours, self.env.episode_length, self.starts,
                               self.env.config.horizon_hours)

    def due(self, step: int, last: Optional[int] = None) -> bool:
        """Whether to validate after `step` updates: every `every`, from step 0 (the initial model), and at `last`."""
        return step != self.last_step and (step % self.every == 0 or step == last)

    @torch.no_grad()
    def __call__(self, model: KoopmanModel) -> dict:
        self.env.reset()
        return run_episode(self.env, model, self.mpc_config)

    def keep_best(self, model: KoopmanModel, run_dir: pathlib.Path, algorithm: str, cfg, step: int,
                  add_scalar: Optional[Callable] = None, log: Callable[[str], None] = print) -> dict:
        """Validate `model` (the parameters after `step` updates); if it is the best so far, save it as
        validated.pt and validated.json. Logs the scalars charts/validation_* with `add_scalar(tag, value,
        step)` (if given) and a line with `log`. Returns the validation metrics, with `improved`."""
        stats = self(model)
        self.last_step = step
        stats["improved"] = stats["avg_reward"] > self.best
        if stats["improved"]:
            self.best = stats["avg_reward"]
            save_selected(run_dir, model, model.state_dict(), algorithm, cfg, step,
                          {"avg_reward": stats["avg_reward"], "violation_rate": stats["violation_pct"] / 100,
                           "economic_cost": stats["economic_cost"], "weeks": self.starts}, name="validated")
        if add_scalar is not None:
            for key in ("avg_reward", "economic_cost", "violation_pct"):
                add_scalar(f"charts/validation_{key}", stats[key], step)
        log(f"validation at {step}: reward {stats['avg_reward']:+.4f}, economic cost {stats['economic_cost']:.4f}, "
            f"violations {stats['violation_pct']:.1f} % on {stats['num_envs']} held-out "
            f"week{'s' if stats['num_envs'] != 1 else ''}" +
            (" (best so far: validated.pt)" if stats["improved"] else f" (best {self.best:+.4f})"))
        return stats
