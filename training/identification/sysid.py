"""System identification of the Koopman surrogate (SPEC sections 4 and 5), ten seeds, best by validation loss.

    python training/sysid.py [--config configs/sysid.yaml] [KEY=VALUE ...]

Writes under runs/sysid/<name>/: model.pt (the Koopman-SI model), seeds.json (every seed's validation loss),
metrics.json (open-loop prediction errors at 1, 3 and 9 h on the validation trajectories), prediction.png,
config.yaml (the resolved config) and TensorBoard scalars per seed under tb/seed_<k>/.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import sys
import time
from typing import Optional

import numpy as np
import torch
import yaml
from torch.func import functional_call, stack_module_state, vmap
from torch.utils.tensorboard import SummaryWriter

from training.identification.data import DataConfig, SysIdData, load_or_generate
from training.identification.loss import LossConfig, prediction_rmse, sysid_loss, windows
from training.models.koopman import KoopmanConfig, KoopmanModel
from warp_cstr.config import ConfigError, from_dict, load_config, to_dict
from warp_cstr.interrupt import exit_on_interrupt
from warp_cstr.prices import check_horizon
from warp_cstr.processes import get_process

HORIZONS = {"1h": 4, "3h": 12, "9h": 36}  # in 15-minute model steps; 9 h is the MPC horizon


@dataclasses.dataclass
class TrainConfig:
    lr: float = 1e-3
    batch_size: int = 64
    max_epochs: int = 60
    patience: int = 8  # epochs without a new best validation loss before stopping
    batches_per_epoch: Optional[int] = None  # None: one pass over all training windows

    def __post_init__(self):
        for key in ("batch_size", "max_epochs", "patience"):
            if getattr(self, key) < 1:
                raise ValueError(f"train.{key} must be >= 1, got {getattr(self, key)}")
        if self.lr <= 0:
            raise ValueError(f"train.lr must be > 0, got {self.lr}")
        if self.batches_per_epoch is not None and self.batches_per_epoch < 1:
            raise ValueError(f"train.batches_per_epoch must be >= 1 or null, got {self.batches_per_epoch}")


@dataclasses.dataclass
class SysIdConfig:
    name: str = "default"
    out_dir: str = "runs/sysid"
    num_seeds: int = 10
    first_seed: int = 0  # seeds first_seed .. first_seed + num_seeds - 1
    threads: int = 0  # torch CPU threads (0: torch's default)
    process: str = "cstr"  # the plant identified (warp_cstr.processes): sets data.process and the model's sizes
    # the MPC's plan the model is for (issue 41): the loss rolls out over as many hours (4 h quarter hours) unless
    # loss.rollout_steps is given; SPEC 4's 9 h (36 quarter hours) by default
    horizon_hours: int = 9
    data: DataConfig = dataclasses.field(default_factory=DataConfig)
    model: KoopmanConfig = dataclasses.field(default_factory=KoopmanConfig)
    loss: LossConfig = dataclasses.field(default_factory=LossConfig)
    train: TrainConfig = dataclasses.field(default_factory=TrainConfig)

    @staticmethod
    def fold_keys(data: dict) -> dict:
        """`process` carried into the data section and the model's sizes (before they are built and checked);
        `horizon_hours` into the loss's rollout (4 quarter hours per hour) where that is not given."""
        if "horizon_hours" in data:
            loss = dict(data.get("loss") or {})
            loss.setdefault("rollout_steps", 4 * check_horizon(data["horizon_hours"]))
            data = {**data, "loss": loss}
        if "process" not in data:
            return data
        process = get_process(data["process"])
        sections = {"data": {"process": data["process"]}, "model": {"state_dim": process.n_x,
                                                                  "control_dim": process.n_u}}
        out = dict(data)
        out["data"] = {**process.sysid_data, **(out.get("data") or {})}  # the process's SI data settings, then the run's
        for section, values in sections.items():
            given = dict(out.get(section) or {})
            for key, value in values.items():
                if given.setdefault(key, value) != value:
                    raise ValueError(f"{section}.{key}={given[key]!r} does not fit process {process.name} "
                                     f"({value!r}): leave it out")
            out[section] = given
        return out

    def __post_init__(self):
        process = get_process(self.process)
        if self.data.process != self.process or (self.model.state_dim, self.model.control_dim) != (
                process.n_x, process.n_u):
            raise ValueError(f"process {self.process}: data.process {self.data.process!r} and the model's sizes "
                             f"({self.model.state_dim} states, {self.model.control_dim} inputs) must be its own "
                             f"({process.n_x}, {process.n_u})")
        if self.num_seeds < 1:
            raise ValueError(f"num_seeds must be >= 1, got {self.num_seeds}")
        if self.first_seed < 0 or self.threads < 0:
            raise ValueError(f"first_seed and threads must be >= 0, got {self.first_seed} and {self.threads}")


class _LossModule(torch.nn.Module):
    """The SI loss as a module, so that torch.func can evaluate it for stacked parameters of many seeds."""

    def __init__(self, model: KoopmanModel, loss_cfg: LossConfig):
        super().__init__()
        self.model, self.loss_cfg = model, loss_cfg

    def forward(self, x, u):
        terms = sysid_loss(self.model, x, u, self.loss_cfg)
        return torch.stack([terms[k] for k in ("total", "reconstruction", "latent", "prediction")])


def train_seeds(cfg: SysIdConfig, data: SysIdData, seeds: list[int], writers=None,
                log=print) -> list[tuple[KoopmanModel, dict]]:
    """Train one model per seed, all seeds at once (torch.func.vmap over stacked parameters).

    Each seed has its own initialisation, minibatch order and early stopping; Adam is elementwise, so one Adam
    over the stacked parameters is the same as one per seed. Returns, per seed, the parameters with the lowest
    validation loss and their record.
    """
    models = [KoopmanModel(cfg.model, seed=s) for s in seeds]
    params, buffers = stack_module_state([_LossModule(m, cfg.loss) for m in models])
    base = _LossModule(KoopmanModel(cfg.model), cfg.loss).to("meta")
    batched_loss = vmap(lambda p, b, x, u: functional_call(base, (p, b), (x, u)), in_dims=(0, 0, 0, 0))
    opt = torch.optim.Adam(params.values(), lr=cfg.train.lr)
    K, bs = cfg.loss.rollout_steps, cfg.train.batch_size
    x_tr, u_tr = windows(*data.train, K)
    x_va, u_va = windows(*data.val, K)
    gens = [torch.Generator().manual_seed(s) for s in seeds]
    n_batches = cfg.train.batches_per_epoch or -(-len(x_tr) // bs)
    S = len(seeds)
    best = [{"val_loss": float("inf"), "epoch": -1, "stopped": False} for _ in seeds]
    best_params = [{k: v[i].detach().clone() for k, v in params.items()} for i in range(S)]
    start = time.perf_counter()
    expand = lambda t: t.expand(S, *t.shape)  # noqa: E731  (the same validation windows for every seed)
    for epoch in range(cfg.train.max_epochs):
        perms = torch.stack([torch.randperm(len(x_tr), generator=g) for g in gens])
        train_loss = torch.zeros(S, dtype=torch.float64)
        for b in range(n_batches):
            idx = perms[:, (b * bs) % len(x_tr):][:, :bs]
            losses = batched_loss(params, buffers, x_tr[idx], u_tr[idx])[:, 0]
            opt.zero_grad()
            losses.sum().backward()  # seeds do not interact: each one's gradient is its own loss's
            opt.step()
            train_loss += losses.detach() / n_batches
        with torch.no_grad():
            val = batched_loss(params, buffers, expand(x_va), expand(u_va))
        for i, seed in enumerate(seeds):
            rec, v = best[i], float(val[i, 0])
            if rec["stopped"]:
                continue
            if np.isfinite(v) and v < rec["val_loss"]:
                rec.update(val_loss=v, epoch=epoch)
                best_params[i] = {k: p[i].detach().clone() for k, p in params.items()}
            if writers is not None:
                w = writers[i]
                w.add_scalar("losses/train", float(train_loss[i]), epoch)
                w.add_scalar("losses/val", v, epoch)
                for j, name in enumerate(("reconstruction", "latent", "prediction"), start=1):
                    w.add_scalar(f"losses/val_{name}", float(val[i, j]), epoch)
            if not np.isfinite(v) or epoch - rec["epoch"] >= cfg.train.patience:
                rec.update(stopped=True, epochs_run=epoch + 1)
                log(f"  seed {seed}: stopped at epoch {epoch} (best val {rec['val_loss']:.3e} at epoch {rec['epoch']}"
                    + ("" if np.isfinite(v) else f"; validation loss {v}") + ")")
        if epoch % 5 == 0:
            active = [i for i in range(S) if not best[i]["stopped"]]
            log(f"  epoch {epoch:3d}  {len(active)}/{S} seeds training  best val "
                f"{min(r['val_loss'] for r in best):.3e}  median train {float(train_loss.median()):.3e}  "
                f"{time.perf_counter() - start:.0f} s")
        if all(r["stopped"] for r in best):
            break
    out = []
    for i, m in enumerate(models):
        m.load_state_dict({k[len("model."):]: v for k, v in best_params[i].items()})
        rec = best[i]
        rec.setdefault("epochs_run", epoch + 1)
        rec.pop("stopped")
        rec["seconds"] = time.perf_counter() - start  # shared: all seeds trained together
        out.append((m, rec))
    return out


def train_seed(cfg: SysIdConfig, data: SysIdData, seed: int, writer=None, log=print) -> tuple[KoopmanModel, dict]:
    """Train one model (see :func:`train_seeds`)."""
    return train_seeds(cfg, data, [seed], None if writer is None else [writer], log)[0]


def run(cfg: SysIdConfig, log=print) -> dict:
    """Ten-seed system identification; writes everything under out_dir/name and returns the summary."""
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    t0 = time.perf_counter()
    run_dir = pathlib.Path(cfg.out_dir) / cfg.name
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "config.yaml").write_text(yaml.safe_dump(to_dict(cfg), sort_keys=False))
    data, data_path = load_or_generate(cfg.data, pathlib.Path(cfg.out_dir) / "data", log=log)
    seed_list = list(range(cfg.first_seed, cfg.first_seed + cfg.num_seeds))
    log(f"training {len(seed_list)} seeds at once: {seed_list}")
    writers = [SummaryWriter(str(run_dir / "tb" / f"seed_{s}")) for s in seed_list]
    results = train_seeds(cfg, data, seed_list, writers, log)
    for w in writers:
        w.close()
    seeds = {str(s): info for s, (_, info) in zip(seed_list, results)}
    (run_dir / "seeds.json").write_text(json.dumps(seeds, indent=2))
    i_best = int(np.argmin([info["val_loss"] for _, info in results]))
    names = tuple(v.name for v in get_process(cfg.process).states)
    best_model, best_seed = results[i_best][0], seed_list[i_best]
    metrics = {
        "best_seed": best_seed,
        "val_loss": seeds[str(best_seed)]["val_loss"],
        "rollout_steps": cfg.loss.rollout_steps,
        # SPEC 4: how much of the data lies in the operating region (the CSTR's |c~|, |T~| <= 1.2), and restarts
        "share_within_1.2_bounds": float((np.abs(data.x) <= 1.2).all(-1).mean()),
        "restarts": int((~data.valid).sum()),
        "prediction_rmse_scaled": prediction_rmse(best_model, *data.val, HORIZONS, names=names),
        "prediction_rmse_scaled_in_bounds_starts": prediction_rmse(best_model, *data.val, HORIZONS,
                                                                   in_bounds_only=True, names=names),
        "data": str(data_path),
        "seconds": time.perf_counter() - t0,
    }
    best_model.save(run_dir / "model.pt", seed=best_seed, val_loss=metrics["val_loss"], data=str(data_path),
                    process=cfg.process)
    (run_dir / "metrics.json").write_text(json.dumps(metrics, indent=2))
    plot_prediction(best_model, data, run_dir / "prediction.png", names)
    rm = metrics["prediction_rmse_scaled"]
    log(f"best seed {best_seed}: val loss {metrics['val_loss']:.4e}; open-loop RMSE (scaled) "
        + ", ".join(f"{h}: " + " ".join(f"{n} {rm[h][n]:.3f}" for n in names) if rm[h] else f"{h}: no window"
                    for h in HORIZONS))
    log(f"wrote {run_dir}/ (model.pt, seeds.json, metrics.json, prediction.png, tb/) in {metrics['seconds']:.0f} s")
    return metrics


def initial_model(path, make_if_missing: bool = True, log=print, process: str = "cstr") -> KoopmanModel:
    """The Koopman-SI model a SHAC or PPO run starts from; made with the default config of `process` if missing and
    allowed."""
    path = pathlib.Path(path)
    if not path.is_file():
        if not make_if_missing:
            raise FileNotFoundError(f"no Koopman-SI model at {path}: make one with `python training/sysid.py"
                                    f"{'' if process == 'cstr' else ' process=' + process}` (a few minutes on 2 "
                                    "cores), or set init_model=PATH")
        log(f"no Koopman-SI model at {path}: running system identification with its default config first "
            f"(python training/sysid.py{'' if process == 'cstr' else ' process=' + process}; a few minutes on 2 cores)")
        make_default_model(path, log, process)
    return KoopmanModel.load(path)


def make_default_model(path, log=print, process: str = "cstr") -> None:
    """The default ten-seed Koopman-SI model of `process`, written to `path` (= <out_dir>/<name>/model.pt)."""
    path = pathlib.Path(path)
    cfg = from_dict(SysIdConfig, {"out_dir": str(path.parent.parent), "name": path.parent.name, "process": process})
    run(cfg, log=log)


@torch.no_grad()
def plot_prediction(model: KoopmanModel, data: SysIdData, path: pathlib.Path, names: tuple[str, ...],
                    traj: int = 0) -> None:
    """The simulated scaled states (`names`: the CSTR's c~ and T~) of one validation trajectory against 9-hour
    open-loop predictions restarted every 9 h."""
    import matplotlib  # (lazy: slow to import, and only the figures need it)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x, u, _ = (a[traj] for a in data.val)
    K = HORIZONS["9h"]
    t = np.arange(len(x)) / 4.0
    fig, axes = plt.subplots(len(names), 1, figsize=(11, 2.75 * len(names)), sharex=True, squeeze=False)
    axes = axes[:, 0]
    for ax, i, name in zip(axes, range(len(names)), (f"{n}~ (scaled)" for n in names)):
        ax.plot(t, x[:, i], color="k", lw=1.2, label="simulated (Warp plant)")
        for s in range(0, len(u) - K + 1, K):
            pred = model.rollout(torch.as_tensor(x[None, s]), torch.as_tensor(u[None, s:s + K]))[0].numpy()
            ax.plot(t[s:s + K + 1], np.concatenate([x[s:s + 1, i], pred[:, i]]), color="tab:orange", lw=1,
                    label="Koopman, 9 h open loop" if s == 0 else None)
        ax.axhspan(-1, 1, color="tab:green", alpha=0.08, label="bounds")
        ax.set_ylabel(name)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("time [h]")
    fig.suptitle("Koopman-SI model on a validation trajectory (random controls)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


@exit_on_interrupt("sysid", "no new model was written")
def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", default=None, help="YAML config (default: built-in defaults = configs/sysid.yaml)")
    p.add_argument("overrides", nargs="*", help="dotted KEY=VALUE overrides, e.g. loss.rollout_steps=4 num_seeds=2")
    a = p.parse_intermixed_args(argv)
    try:
        cfg = load_config(SysIdConfig, a.config, a.overrides)
    except (ConfigError, ValueError) as e:
        sys.exit(f"sysid: {e}")
    run(cfg)


if __name__ == "__main__":
    main()
