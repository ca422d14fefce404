"""What an IPM solve returns (the torch IPM, the Warp IPM): a leaf module both solvers and the backward import."""
from __future__ import annotations

import dataclasses

import torch


@dataclasses.dataclass
class IPMResult:
    v: torch.Tensor  # [B, 18] moves
    s: torch.Tensor  # [B, n_y] slacks
    t: torch.Tensor  # [B, R, n_w] row slacks h - G x (R = 2 rows per output, 3 with the exact penalty)
    lam: torch.Tensor  # [B, R, n_w] multipliers
    converged: torch.Tensor  # [B] bool
    iterations: torch.Tensor  # [B]
    rel_gap: torch.Tensor  # [B]
