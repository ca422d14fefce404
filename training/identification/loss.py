"""The system-identification loss of SPEC section 5 and open-loop prediction errors."""
from __future__ import annotations

import dataclasses

import numpy as np
import torch

from training.models.koopman import KoopmanModel


@dataclasses.dataclass
class LossConfig:
    rollout_steps: int = 36  # steps of 15 minutes the prediction terms roll out over (docs/sysid.md: the choice)
    w_reconstruction: float = 1.0  # |C psi(x) - x|^2
    w_latent: float = 1.0  # |z_pred - psi(x_next)|^2
    w_prediction: float = 1.0  # |C z_pred - x_next|^2

    def __post_init__(self):
        if self.rollout_steps < 1:
            raise ValueError(f"rollout_steps must be >= 1, got {self.rollout_steps}")


def window_mask(valid: np.ndarray, steps: int) -> np.ndarray:
    """[n * (T - steps + 1)] bool, in the order of `windows`: the window's transitions are all the plant's."""
    return np.lib.stride_tricks.sliding_window_view(valid, steps, axis=1).all(-1).reshape(-1)


def windows(x: np.ndarray, u: np.ndarray, valid: np.ndarray | None, steps: int) -> tuple[torch.Tensor, torch.Tensor]:
    """All windows of `steps` transitions that cross no restart: x [n, T+1, n_x], u [n, T, n_u], valid [n, T] (None:
    every transition is the plant's) -> [W, steps+1, n_x], [W, steps, n_u]."""
    n, T = u.shape[:2]
    if steps > T:
        raise ValueError(f"rollout of {steps} steps is longer than the trajectories ({T} steps)")
    xw = np.lib.stride_tricks.sliding_window_view(x, steps + 1, axis=1)  # [n, T-steps+1, n_x, steps+1]
    uw = np.lib.stride_tricks.sliding_window_view(u, steps, axis=1)[:, : T - steps + 1]
    to = lambda a: torch.as_tensor(  # noqa: E731
        np.ascontiguousarray(a.transpose(0, 1, 3, 2).reshape(-1, a.shape[-1], a.shape[-2])))
    xw, uw = to(xw), to(uw)
    if valid is not None:
        keep = torch.as_tensor(window_mask(valid, steps))
        xw, uw = xw[keep], uw[keep]
    return xw, uw


def sysid_loss(model: KoopmanModel, x: torch.Tensor, u: torch.Tensor, cfg: LossConfig) -> dict[str, torch.Tensor]:
    """Weighted SPEC loss on windows x [B, K+1, n_x], u [B, K, n_u]; the terms are means over windows and steps."""
    z_true = model.encode(x)  # psi of every state in the window
    z_pred = model.rollout_latent(z_true[:, 0], u)
    terms = {
        "reconstruction": ((model.decode(z_true) - x) ** 2).sum(-1).mean(),
        "latent": ((z_pred - z_true[:, 1:]) ** 2).sum(-1).mean(),
        "prediction": ((model.decode(z_pred) - x[:, 1:]) ** 2).sum(-1).mean(),
    }
    terms["total"] = (cfg.w_reconstruction * terms["reconstruction"] + cfg.w_latent * terms["latent"]
                      + cfg.w_prediction * terms["prediction"])
    return terms


@torch.no_grad()
def prediction_rmse(model: KoopmanModel, x: np.ndarray, u: np.ndarray, valid: np.ndarray | None,
                    horizons: dict[str, int], start_every: int = 4,
                    in_bounds_only: bool = False, names: tuple[str, ...] | None = None) -> dict[str, dict[str, float]]:
    """Open-loop prediction error: from every `start_every`-th state whose rollout crosses no restart, encode and
    roll out with the true controls; scaled RMSE of each state (`names`: the process's, the CSTR's c and T; default
    x0, x1, ...) at each horizon (in model steps). `in_bounds_only` keeps starts with |x~| <= 1."""
    K = max(horizons.values())
    xw, uw = windows(x, u, None, K)
    n_starts = u.shape[1] - K + 1
    keep = (torch.arange(xw.shape[0]) % n_starts) % start_every == 0
    if valid is not None:
        keep &= torch.as_tensor(window_mask(valid, K))
    if in_bounds_only:
        keep &= (xw[:, 0].abs() <= 1).all(-1)
    xw, uw = xw[keep], uw[keep]
    out = {"n_starts": int(keep.sum())}
    if out["n_starts"] == 0:  # (no window of the longest horizon crosses no restart)
        return {**out, **dict.fromkeys(horizons)}
    pred = model.rollout(xw[:, 0], uw)
    for name, k in horizons.items():
        err = pred[:, k - 1] - xw[:, k]
        rmse = err.pow(2).mean(0).sqrt()
        out[name] = {state: float(rmse[i]) for i, state in enumerate(names or [f"x{i}" for i in range(len(rmse))])}
    return out
