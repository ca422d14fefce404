"""System identification of the Koopman surrogate (SPEC sections 4 and 5), ten seeds, best by validation loss.

    python training/sysid.py [--config configs/sysid.yaml] [KEY=VALUE ...]

Writes under runs/sysid/<name>/: model.pt (the Koopman-SI model), seeds.json (every seed's validation loss),
metrics.json (open-loop prediction errors at 1, 3 and 9 h on the validation trajectories), prediction.png,
config.yaml (the resolved config) and TensorBoard scalars per seed under tb/seed_<k>/.
"""
from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import pathlib
import sys
import time
from typing import Optional

import numpy as np
import torch
import yaml

from warp_cstr.config import ConfigError, load_config, to_dict

from training.koopman import KoopmanConfig, KoopmanModel
from training.sysid_data import DataConfig, SysIdData, load_or_generate
from training.sysid_loss import LossConfig, prediction_rmse, sysid_loss, windows

HORIZONS = {"1h": 4, "3h": 12, "9h": 36}  # in 15-minute model steps; 9 h is the MPC horizon


@dataclasses.dataclass
class TrainConfig:
    lr: float = 1e-3
    batch_size: int = 64
    max_epochs: int = 60
    patience: int = 8  # epochs without a new best validation loss before stopping
    batches_per_epoch: Optional[int] = None  # None: one pass over all training windows


@dataclasses.dataclass
class SysIdConfig:
    name: str = "default"
    out_dir: str = "runs/sysid"
    num_seeds: int = 10
    first_seed: int = 0  # seeds first_seed .. first_seed + num_seeds - 1
    threads: int = 0  # torch CPU threads (0: torch's default)
    data: DataConfig = dataclasses.field(default_factory=DataConfig)
    model: KoopmanConfig = dataclasses.field(default_factory=KoopmanConfig)
    loss: LossConfig = dataclasses.field(default_factory=LossConfig)
    train: TrainConfig = dataclasses.field(default_factory=TrainConfig)


def train_seed(cfg: SysIdConfig, data: SysIdData, seed: int, writer=None, log=print) -> tuple[KoopmanModel, dict]:
    """Train one model; returns the parameters with the lowest validation loss and its history."""
    torch.manual_seed(seed)
    model = KoopmanModel(cfg.model, seed=seed)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.train.lr)
    K = cfg.loss.rollout_steps
    x_tr, u_tr = windows(*data.train, K)
    x_va, u_va = windows(*data.val, K)
    g = torch.Generator().manual_seed(seed)
    n_batches = cfg.train.batches_per_epoch or -(-len(x_tr) // cfg.train.batch_size)
    best = {"val_loss": float("inf"), "epoch": -1}
    best_state = copy.deepcopy(model.state_dict())
    start = time.perf_counter()
    for epoch in range(cfg.train.max_epochs):
        perm = torch.randperm(len(x_tr), generator=g)
        train_loss = 0.0
        for b in range(n_batches):
            idx = perm[(b * cfg.train.batch_size) % len(x_tr):][: cfg.train.batch_size]
            loss = sysid_loss(model, x_tr[idx], u_tr[idx], cfg.loss)["total"]
            opt.zero_grad()
            loss.backward()
            opt.step()
            train_loss += float(loss.detach()) / n_batches
        with torch.no_grad():
            val = sysid_loss(model, x_va, u_va, cfg.loss)
        val_loss = float(val["total"])
        if not np.isfinite(val_loss):
            log(f"  seed {seed}: validation loss is {val_loss} at epoch {epoch}; stopping this seed")
            break
        if val_loss < best["val_loss"]:
            best = {"val_loss": val_loss, "epoch": epoch}
            best_state = copy.deepcopy(model.state_dict())
        if writer is not None:
            writer.add_scalar("losses/train", train_loss, epoch)
            writer.add_scalar("losses/val", val_loss, epoch)
            for k in ("reconstruction", "latent", "prediction"):
                writer.add_scalar(f"losses/val_{k}", float(val[k]), epoch)
        if epoch % 5 == 0 or epoch == cfg.train.max_epochs - 1:
            log(f"  seed {seed} epoch {epoch:3d}  train {train_loss:.3e}  val {val_loss:.3e}  "
                f"best {best['val_loss']:.3e} (epoch {best['epoch']})  {time.perf_counter() - start:.0f} s")
        if epoch - best["epoch"] >= cfg.train.patience:
            log(f"  seed {seed}: early stop at epoch {epoch} (best {best['val_loss']:.3e} at epoch {best['epoch']})")
            break
    model.load_state_dict(best_state)
    best["epochs_run"] = epoch + 1
    best["seconds"] = time.perf_counter() - start
    return model, best


def run(cfg: SysIdConfig, log=print) -> dict:
    """Ten-seed system identification; writes everything under out_dir/name and returns the summary."""
    from torch.utils.tensorboard import SummaryWriter

    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    t0 = time.perf_counter()
    run_dir = pathlib.Path(cfg.out_dir) / cfg.name
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "config.yaml").write_text(yaml.safe_dump(to_dict(cfg), sort_keys=False))
    data, data_path = load_or_generate(cfg.data, pathlib.Path(cfg.out_dir) / "data", log=log)
    seeds, best_model, best_seed = {}, None, None
    for seed in range(cfg.first_seed, cfg.first_seed + cfg.num_seeds):
        log(f"seed {seed} ({seed - cfg.first_seed + 1}/{cfg.num_seeds})")
        writer = SummaryWriter(str(run_dir / "tb" / f"seed_{seed}"))
        model, info = train_seed(cfg, data, seed, writer, log)
        writer.close()
        seeds[str(seed)] = info
        if best_model is None or info["val_loss"] < seeds[str(best_seed)]["val_loss"]:
            best_model, best_seed = model, seed
        (run_dir / "seeds.json").write_text(json.dumps(seeds, indent=2))
    metrics = {
        "best_seed": best_seed,
        "val_loss": seeds[str(best_seed)]["val_loss"],
        "rollout_steps": cfg.loss.rollout_steps,
        "prediction_rmse_scaled": prediction_rmse(best_model, *data.val, HORIZONS),
        "prediction_rmse_scaled_in_bounds_starts": prediction_rmse(best_model, *data.val, HORIZONS,
                                                                   in_bounds_only=True),
        "data": str(data_path),
        "seconds": time.perf_counter() - t0,
    }
    best_model.save(run_dir / "model.pt", seed=best_seed, val_loss=metrics["val_loss"], data=str(data_path))
    (run_dir / "metrics.json").write_text(json.dumps(metrics, indent=2))
    plot_prediction(best_model, data, run_dir / "prediction.png")
    rm = metrics["prediction_rmse_scaled"]
    log(f"best seed {best_seed}: val loss {metrics['val_loss']:.4e}; open-loop RMSE (scaled) "
        + ", ".join(f"{h}: c {rm[h]['c']:.3f} T {rm[h]['T']:.3f}" for h in HORIZONS))
    log(f"wrote {run_dir}/ (model.pt, seeds.json, metrics.json, prediction.png, tb/) in {metrics['seconds']:.0f} s")
    return metrics


@torch.no_grad()
def plot_prediction(model: KoopmanModel, data: SysIdData, path: pathlib.Path, traj: int = 0) -> None:
    """Simulated c~ and T~ of one validation trajectory against 9-hour open-loop predictions restarted every 9 h."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x, u = (a[traj] for a in data.val)
    K = HORIZONS["9h"]
    t = np.arange(len(x)) / 4.0
    fig, axes = plt.subplots(2, 1, figsize=(11, 5.5), sharex=True)
    for ax, i, name in zip(axes, (0, 1), ("c~ (scaled)", "T~ (scaled)")):
        ax.plot(t, x[:, i], color="k", lw=1.2, label="simulated (Warp plant)")
        for s in range(0, len(u) - K + 1, K):
            pred = model.rollout(torch.as_tensor(x[None, s]), torch.as_tensor(u[None, s:s + K]))[0].numpy()
            ax.plot(t[s:s + K + 1], np.concatenate([x[s:s + 1, i], pred[:, i]]), color="tab:orange", lw=1,
                    label="Koopman, 9 h open loop" if s == 0 else None)
        ax.axhspan(-1, 1, color="tab:green", alpha=0.08, label="bounds")
        ax.set_ylabel(name)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[1].set_xlabel("time [h]")
    fig.suptitle("Koopman-SI model on a validation trajectory (random controls)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", default=None, help="YAML config (default: built-in defaults = configs/sysid.yaml)")
    p.add_argument("overrides", nargs="*", help="dotted KEY=VALUE overrides, e.g. loss.rollout_steps=4 num_seeds=2")
    a = p.parse_args(argv)
    try:
        cfg = load_config(SysIdConfig, a.config, a.overrides)
    except (ConfigError, ValueError) as e:
        sys.exit(f"sysid: {e}")
    run(cfg)


if __name__ == "__main__":
    main()
