"""A run's controller files: the Koopman model with chosen parameters, its MPC settings and where it came from
(selected.pt / validated.pt with their JSON), what training/evaluate.py reads."""
from __future__ import annotations

import copy
import json
import pathlib

import torch

from warp_cstr.config import to_dict


def save_selected(run_dir: pathlib.Path, model: torch.nn.Module, state: dict, algorithm: str, cfg, iteration: int,
                  stats: dict, name: str = "selected") -> None:
    """A run's controller: `model` with the parameters `state`, its MPC settings (cfg.mpc) and where it came
    from, as <name>.pt (what training/evaluate.py reads) and <name>.json; `stats` holds avg_reward and
    violation_rate and may hold more. `iteration` counts the actor updates the parameters had received (SHAC's
    selected.pt of iteration k collected the window of the log's line k + 1)."""
    selected = copy.deepcopy(model)
    selected.load_state_dict(state)
    info = {"algorithm": algorithm, "selection": name, "iteration": iteration, **stats, "mpc": to_dict(cfg.mpc),
            "seed": cfg.seed, "process": cfg.process}
    if getattr(cfg, "policy", "koopman_mpc") == "mlp":  # no MPC around it (Koopman files keep their keys)
        del info["mpc"]
        info.update(policy="mlp", mlp=to_dict(cfg.mlp))
    selected.save(run_dir / f"{name}.pt", **info)
    (run_dir / f"{name}.json").write_text(json.dumps(info, indent=2))
