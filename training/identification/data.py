"""System-identification data (SPEC section 4): the Warp plant driven by random controls, all trajectories in
one batch. Scaled states at the 15-minute points and the scaled control held over each quarter hour.

Schemes (SPEC 4 revised; docs/sysid.md compares them):
- controls "uniform": u~ ~ U[-1, 1]^2, a new draw every hour (the first version);
- controls "around_ss": the steady-state input plus a per-trajectory random amplitude A ~ U[0.2, 1] times
  U[-1, 1]^2, held for a random 1 to 4 hours, clipped to [-1, 1];
- restart: after an hour whose end state has x~^2 - 1 > 1 in c or T (|x~| > sqrt 2, the authors' rule) the next
  hour starts at the steady state. The transition into a restart is not a transition of the plant: it is marked
  invalid, and no training window crosses it.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import pathlib
from typing import Optional

import numpy as np
import torch

from training.common.checkpoint import atomic_write
from warp_cstr import grid as G
from warp_cstr import integrate
from warp_cstr.plant import check_substeps
from warp_cstr.processes import get_process


@dataclasses.dataclass
class DataConfig:
    num_trajectories: int = 84
    hours: int = 120  # 5 days: 480 transitions of 15 minutes per trajectory
    num_train: int = 63  # the first 63 train, the remaining 21 validate
    seed: int = 0
    substeps: Optional[int] = None  # RK4 substeps per quarter hour (None: the process's)
    # the scheme (see the module's doc); the default was chosen by the SI controller's closed-loop reward on
    # training-price episodes among the four combinations (docs/sysid.md)
    controls: str = "around_ss"  # "uniform" | "around_ss"
    restart: bool = True  # restart at the steady state after an hour ending with x~^2 - 1 > 1
    path: Optional[str] = None  # default: runs/sysid/data/sysid_data_<config hash>.npz
    process: str = "cstr"  # the plant simulated (SysIdConfig.process sets it)

    def __post_init__(self):
        process = get_process(self.process)  # (an unknown name is refused, with the known ones)
        if self.substeps is None:
            self.substeps = process.substeps
        check_substeps(self.substeps, "data")
        if self.controls not in CONTROLS:
            raise ValueError(f"controls must be one of {CONTROLS}, got {self.controls!r}")
        if not 0 < self.num_train < self.num_trajectories:
            raise ValueError(f"num_train must be in 1..num_trajectories-1, got {self.num_train} "
                             f"of {self.num_trajectories}")
        if self.hours < 1:
            raise ValueError(f"hours must be >= 1, got {self.hours}")

    def generating(self) -> dict:
        """The fields that determine the data (everything but where it is stored; the scheme's fields only where
        they differ from the first version, so that its files keep their names)."""
        d = dataclasses.asdict(self)
        d.pop("path")
        if d["process"] == "cstr":  # (the CSTR's files were named before there were other processes)
            d.pop("process")
        if d["controls"] == "uniform" and not d["restart"]:
            d.pop("controls"), d.pop("restart")
        return d

    def default_path(self, root: str | pathlib.Path = "runs/sysid/data") -> pathlib.Path:
        digest = hashlib.sha256(json.dumps(self.generating(), sort_keys=True).encode()).hexdigest()[:12]
        return pathlib.Path(root) / f"sysid_data_{digest}.npz"


CONTROLS = ("uniform", "around_ss")
RESTART_EXCESS = 1.0  # restart once x~^2 - 1 exceeds this in a state (the CSTR's c or T: the authors' rule)


@dataclasses.dataclass
class SysIdData:
    x: np.ndarray  # [n_traj, 4 * hours + 1, n_x] scaled states, 15-minute grid, x[:, 0] the steady state
    u: np.ndarray  # [n_traj, 4 * hours, n_u] scaled control over each quarter hour (held for 4 quarters)
    config: DataConfig
    valid: Optional[np.ndarray] = None  # [n_traj, 4 * hours] bool: transition k is the plant's (None: all are)

    def __post_init__(self):
        if self.valid is None:
            self.valid = np.ones(self.u.shape[:2], dtype=bool)

    @property
    def train(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n = self.config.num_train
        return self.x[:n], self.u[:n], self.valid[:n]

    @property
    def val(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n = self.config.num_train
        return self.x[n:], self.u[n:], self.valid[n:]


def hourly_controls(config: DataConfig, g: torch.Generator) -> torch.Tensor:
    """The scaled controls of every trajectory and hour [n, hours, n_u] of the configured scheme."""
    n, hours = config.num_trajectories, config.hours
    process = get_process(config.process)
    if config.controls == "uniform":
        return 2 * torch.rand(n, hours, process.n_u, generator=g, dtype=torch.float64) - 1
    u_ss = process.scale_u(torch.tensor(process.u_ss, dtype=torch.float64))
    amplitude = 0.2 + 0.8 * torch.rand(n, 1, generator=g, dtype=torch.float64)
    draw = 2 * torch.rand(n, hours, process.n_u, generator=g, dtype=torch.float64) - 1
    levels = u_ss + amplitude[..., None] * draw
    holds = torch.randint(1, 5, (n, hours), generator=g)  # hours each level is held
    out = torch.empty_like(levels)
    for i in range(n):  # a new level when the previous one's hold is over
        h = 0
        while h < hours:
            out[i, h:h + int(holds[i, h])] = levels[i, h]
            h += int(holds[i, h])
    return out.clamp(-1.0, 1.0)


def generate(config: DataConfig) -> SysIdData:
    """Simulate all trajectories at once from the steady state with the configured scheme, seeded."""
    g = torch.Generator().manual_seed(config.seed)
    n = config.num_trajectories
    process = get_process(config.process)
    u_hourly = hourly_controls(config, g)
    x_ss = torch.tensor(process.x_ss, dtype=torch.float64).expand(n, process.n_x)
    x = x_ss.clone()
    states = [process.scale_x(x)[:, None]]
    valid = torch.ones(n, config.hours, G.N_QUARTERS, dtype=torch.bool)
    for h in range(config.hours):
        quarters = integrate(x, process.unscale_u(u_hourly[:, h]), config.substeps, process=process)
        scaled = process.scale_x(quarters)
        x = quarters[:, -1]
        if config.restart and h < config.hours - 1:
            out = (scaled[:, -1] ** 2 - 1 > RESTART_EXCESS).any(-1)
            # the hour's last state is replaced by the steady state the next hour starts from
            x = torch.where(out[:, None], x_ss, x)
            scaled = scaled.clone()
            scaled[out, -1] = process.scale_x(x_ss[out])
            valid[out, h, -1] = False
        states.append(scaled)
    xs = torch.cat(states, 1)
    us = u_hourly.repeat_interleave(G.N_QUARTERS, dim=1)
    if not torch.isfinite(xs).all():
        raise RuntimeError("system-identification data: the simulation produced non-finite states")
    return SysIdData(xs.numpy(), us.numpy(), config, valid.reshape(n, -1).numpy())


def save(data: SysIdData, path: str | pathlib.Path) -> None:
    # (atomic, through a temporary file of this process's own: two runs of a sweep may make the same data at once)
    atomic_write(path, lambda f: np.savez(f, x=data.x, u=data.u, valid=data.valid,
                                          config=json.dumps(data.config.generating(), sort_keys=True)))


def load(path: str | pathlib.Path, config: DataConfig) -> SysIdData:
    """Load a data file, refusing one whose generating config differs from `config`."""
    path = pathlib.Path(path)
    try:
        with np.load(path) as f:
            stored = json.loads(str(f["config"]))
            x, u = f["x"], f["u"]
            valid = f["valid"] if "valid" in f.files else None
    except (OSError, KeyError, ValueError) as e:
        raise ValueError(f"{path}: not a system-identification data file ({e})") from None
    wanted = config.generating()
    if stored != wanted:
        diff = {k: (stored.get(k), wanted.get(k)) for k in sorted(set(stored) | set(wanted))
                if stored.get(k) != wanted.get(k)}
        raise ValueError(f"{path} was generated with a different config: "
                         + ", ".join(f"{k}: file {a!r}, config {b!r}" for k, (a, b) in diff.items())
                         + " (remove the file, or point data.path elsewhere, to regenerate)")
    process = get_process(config.process)
    expected = (config.num_trajectories, G.N_QUARTERS * config.hours + 1, process.n_x)
    if x.shape != expected or u.shape != (expected[0], expected[1] - 1, process.n_u):
        raise ValueError(f"{path}: arrays of shape {x.shape} and {u.shape} do not match the config "
                         f"(expected {expected})")
    return SysIdData(x, u, config, valid)


def load_or_generate(config: DataConfig, root: str | pathlib.Path = "runs/sysid/data",
                     log=print) -> tuple[SysIdData, pathlib.Path]:
    """Reuse the data file of this config if it exists, else simulate and save it."""
    path = pathlib.Path(config.path) if config.path else config.default_path(root)
    if path.exists():
        log(f"data: reusing {path}")
        return load(path, config), path
    data = generate(config)
    save(data, path)
    log(f"data: simulated {config.num_trajectories} trajectories x {config.hours} h -> {path}")
    return data, path
