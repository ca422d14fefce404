"""The learned terminal cost of the Koopman eNMPC's plan (issue 41, step 5; docs/spec.md section 6).

SPEC 6's plan ends at a hand-set soft target (the CSTR's S_35 >= 1), which values nothing the plan leaves behind:
with the true-model NMPC a linear value of the final storage in place of the target saved 0.0074 of economic cost
at 9 h (docs/results.md, "What the horizon costs"). This is the Koopman controller's counterpart, learned: a convex
cost of the plan's last point w_N = (z_N, S_N) (the latent state and the storage; S_N = 0 for a process without a
storage), added to the QP's objective beside the target,

    V(w_N) = q^T w_N + (1/2) |F^T w_N|^2,   q = SCALE q~,   F = sqrt(SCALE) tril(L~),

convex for any parameters (F F^T is positive semidefinite), so the QP stays convex. SCALE puts the raw parameters
q~, L~ at order one in the objective's units (a move's cost is its price times the quarter hours it covers, ~100).
It starts at q~ = 0 and L~ = INIT_L I: nearly no cost, so a fine-tuning run starts from the SI controller's plan
(L~ = 0 would be a saddle: the quadratic's gradient in L~ is proportional to L~).
"""
from __future__ import annotations

import math

import torch
from torch import nn

SCALE = 100.0  # objective units per unit of q~ (a move's price times its quarter hours is ~100 at 25 EUR/MWh)
INIT_L = 1e-2  # L~ = INIT_L I at the start: a curvature of SCALE INIT_L^2 = 0.01 per unit of w_N squared


class TerminalCost(nn.Module):
    """V(w) = q^T w + (1/2)|F^T w|^2 over w = (z_N, S_N) of dimension latent_dim + 1."""

    def __init__(self, latent_dim: int, dtype=torch.float64):
        super().__init__()
        dim = latent_dim + 1
        self.q = nn.Parameter(torch.zeros(dim, dtype=dtype))
        self.L = nn.Parameter(INIT_L * torch.eye(dim, dtype=dtype))

    def linear(self) -> torch.Tensor:
        """q [latent_dim + 1] in the objective's units."""
        return SCALE * self.q

    def factor(self) -> torch.Tensor:
        """F [latent_dim + 1, latent_dim + 1] (lower triangular): the quadratic part is (1/2)|F^T w|^2."""
        return math.sqrt(SCALE) * torch.tril(self.L)

    def forward(self, w: torch.Tensor) -> torch.Tensor:
        """V(w) for w [..., latent_dim + 1] (what the QP adds to its objective at the plan's last point)."""
        return w @ self.linear() + 0.5 * ((w @ self.factor()) ** 2).sum(-1)
