"""The start of a SHAC or PPO run, the same for both: its threads and folder, the checkpoint of a resumed run,
and the actor it trains (the Koopman model inside the eNMPC, started from SI, or an MLP policy, issue 40)."""
from __future__ import annotations

import dataclasses
import pathlib
from typing import Optional

import torch

from training.common.checkpoint import load_checkpoint
from training.common.run_config import RunConfig, default_init_model
from training.evaluation.rollout import Actor
from training.identification.sysid import initial_model
from training.models.koopman import KoopmanModel
from training.models.mlp import initial_policy

POLICIES = ("koopman_mpc", "mlp")


def check_policy(cfg) -> None:
    """A clear error for an unknown `policy` setting."""
    if cfg.policy not in POLICIES:
        raise ValueError(f"policy must be one of {', '.join(POLICIES)}, got {cfg.policy!r}")


def start_run(run: Optional[RunConfig], run_dir: pathlib.Path, kind: str, what: str, resume: bool,
              log=print, needs_model: bool = True, process: str = "cstr"
              ) -> tuple[RunConfig, Optional[dict], Optional[KoopmanModel]]:
    """(run settings, the checkpoint of a resumed run or None, the initial Koopman model or None where the run
    needs none: an MLP policy); `kind` and `what` name the checkpoint's kind for load_checkpoint. A missing
    default model is made by SI of `process` (the run config's)."""
    run = run or RunConfig()
    if run.init_model is None:
        run = dataclasses.replace(run, init_model=default_init_model(process))
    if run.threads:
        torch.set_num_threads(run.threads)
    run_dir.mkdir(parents=True, exist_ok=True)
    blob = load_checkpoint(run_dir / "checkpoint.pt", kind, what, log) if resume else None
    if not needs_model:
        return run, blob, None
    model = KoopmanModel.load(run.init_model) if resume else initial_model(run.init_model, run.make_sysid_if_missing,
                                                                            log, process)
    return run, blob, model


# the MLP's learning rates chosen on training prices (configs/sweeps/tune_mlp.yaml): a fresh network needs larger
# steps than the Koopman actor's defaults, which a run with policy=mlp is told of
MLP_RATES = {"actor_lr": 3e-3, "learning_rate": 3e-3}


def rate_note(cfg, key: str) -> str | None:
    """A note for an MLP run left at the Koopman actor's default learning rate (`key`: SHAC's actor_lr or PPO's
    learning_rate), None otherwise."""
    default = getattr(type(cfg)(), key)
    if cfg.policy != "mlp" or getattr(cfg, key) != default:
        return None
    return (f"note: {key}={default:g} is the Koopman actor's default; the MLP policy's rate chosen on training prices "
            f"is {MLP_RATES[key]:g} ({key}={MLP_RATES[key]:g}; configs/sweeps/tune_mlp.yaml, docs/shac.md)")


def initial_actor(cfg, model: Optional[KoopmanModel], process, prices) -> Actor:
    """The actor a run starts from: the Koopman model (policy koopman_mpc) or a new MLP policy for `process`,
    normalised on the training prices and drawn from the run's seed (policy mlp)."""
    if cfg.policy == "mlp":
        return initial_policy(cfg.mlp, process, prices, seed=cfg.seed)
    if model is None:
        raise ValueError("policy koopman_mpc needs the initial Koopman model")
    return model
