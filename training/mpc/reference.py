"""Tight reference solves of the condensed QP with Clarabel (an independent interior-point solver), one instance at
a time: the yardstick of the tests and of the regulariser measurement."""
from __future__ import annotations

import dataclasses

import numpy as np
import scipy.sparse as sp
import torch

from .problem import CondensedQP, dense


@dataclasses.dataclass
class ReferenceSolution:
    x: np.ndarray  # [B, n_x] (moves then slacks)
    row_slack: np.ndarray  # [B, m] h - G x
    objective: np.ndarray  # [B] (without the constant sum of prices)
    solved: np.ndarray  # [B] bool
    n_v: int = 18  # moves (the first n_v entries of x; the CSTR's 18)

    @property
    def v(self) -> np.ndarray:
        return self.x[:, :self.n_v]


def solve_clarabel(qp: CondensedQP, u_reg: float | None = None, tol: float = 1e-12) -> ReferenceSolution:
    """Solve every instance with Clarabel at gap/feasibility tolerance `tol`; `u_reg` overrides the regulariser
    (0 gives the unregularised problem)."""
    import clarabel  # (lazy: only the reference solves of tests and benchmarks need it)

    with torch.no_grad():
        Q, p, G, h = (t.detach().cpu().double().numpy() for t in dense(qp))
    if u_reg is not None:
        Q = Q.copy()
        Q[:, np.arange(qp.n_v), np.arange(qp.n_v)] = u_reg
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = tol
    settings.tol_ktratio = 1e-10
    settings.max_iter = 200
    B, n_x = p.shape
    xs, slack, obj, ok = np.zeros((B, n_x)), np.zeros((B, G.shape[1])), np.zeros(B), np.zeros(B, bool)
    for i in range(B):
        solver = clarabel.DefaultSolver(sp.csc_matrix(np.triu(Q[i])), p[i], sp.csc_matrix(G[i]), h[i],
                                        [clarabel.NonnegativeConeT(G.shape[1])], settings)
        sol = solver.solve()
        xs[i] = np.asarray(sol.x)
        slack[i] = h[i] - G[i] @ xs[i]
        obj[i] = 0.5 * xs[i] @ Q[i] @ xs[i] + p[i] @ xs[i]
        ok[i] = str(sol.status) == "Solved"
    return ReferenceSolution(xs, slack, obj, ok, qp.n_v)
