"""The start of a SHAC or PPO run, the same for both: its threads and folder, the checkpoint of a resumed run,
and the Koopman model its actor starts from."""
from __future__ import annotations

import pathlib
from typing import Optional

import torch

from training.common.checkpoint import load_checkpoint
from training.common.run_config import RunConfig
from training.identification.sysid import initial_model
from training.models.koopman import KoopmanModel


def start_run(run: Optional[RunConfig], run_dir: pathlib.Path, kind: str, what: str, resume: bool,
              log=print) -> tuple[RunConfig, Optional[dict], KoopmanModel]:
    """(run settings, the checkpoint of a resumed run or None, the initial model); `kind` and `what` name the
    checkpoint's kind for load_checkpoint."""
    run = run or RunConfig()
    if run.threads:
        torch.set_num_threads(run.threads)
    run_dir.mkdir(parents=True, exist_ok=True)
    blob = load_checkpoint(run_dir / "checkpoint.pt", kind, what, log) if resume else None
    model = KoopmanModel.load(run.init_model) if resume else initial_model(run.init_model, run.make_sysid_if_missing,
                                                                            log)
    return run, blob, model
