"""The QP layer's autograd function: the forward solve by the torch IPM or the Warp IPM, and the backward by
implicit differentiation of the KKT conditions at the solution (as OptNet does; docs/mpc.md).

The adjoint system has the IPM's Newton matrix, and gradients flow to Phi, y0, c (and Q). The multiplier adjoints are
(G a) / t; on an active row t falls to 1e-15 and G a is round-off, so t is floored at BACKWARD_T_FLOOR there
(docs/mpc.md, "Gradient accuracy").
"""
from __future__ import annotations

import torch

from .ipm import _Newton, _Structure, _where_instances, solve
from .problem import CondensedQP, auto_takes_warp
from .result import IPMResult


def _solver(qp: CondensedQP):
    """The forward solver: this module's torch IPM, or the same iteration as one Warp kernel (backend "warp", and
    "auto" for the small CPU batches where it is the faster one: problem.auto_takes_warp)."""
    backend = qp.config.backend
    if backend == "warp" or (backend == "auto" and auto_takes_warp(qp.batch, qp.y0.device, qp.n_v)):
        from . import ipm_warp  # (lazy: imports Warp, which the torch IPM does not need)
        return ipm_warp.solve
    return solve


# Floor of the row slacks t in the backward. An active row's t ends near 1e-15, where a_lam = (G a) / t turns the
# round-off of G a (~1e-16 |a|) into O(1) errors of the gradient; 1e-11 still weights such a row by lam / t >= 1e11,
# far above the problem's curvature (2 M |Phi|^2 ~ 1e5). Measured against central differences of the Clarabel
# reference (519 instance-directions): worst relative error 5.8e-3 -> 2.4e-4, 99th percentile 1.2e-3 -> 9.3e-6.
BACKWARD_T_FLOOR = 1e-11


class IPMFunction(torch.autograd.Function):
    """(Phi, y0, c[, Q]) -> optimal moves v [B, n_v]; backward by implicit differentiation of the KKT conditions."""

    @staticmethod
    def forward(ctx, Phi, y0, c, lower, upper, config, Q=None):
        qp = CondensedQP(Phi, y0, c, lower, upper, config, Q)
        res = _solver(qp)(qp)
        # Outputs go through save_for_backward only: an output kept as a ctx attribute makes a reference cycle
        # (output -> grad_fn -> ctx -> output) that is never freed (it leaked ~10 MB/s in SHAC).
        ctx.qp = CondensedQP(Phi.detach(), y0.detach(), c.detach(), lower, upper, config,
                             None if Q is None else Q.detach())
        ctx.s, ctx.t, ctx.lam = res.s, res.t, res.lam
        ctx.save_for_backward(res.v, res.converged)
        ctx.mark_non_differentiable(res.converged, res.iterations)
        return res.v, res.converged, res.iterations

    @staticmethod
    def backward(ctx, grad_v, _grad_converged, _grad_iterations):
        qp = ctx.qp
        v, converged = ctx.saved_tensors
        res = IPMResult(v, ctx.s, ctx.t.clamp(min=BACKWARD_T_FLOOR), ctx.lam, None, None, None)
        rows = _Structure(qp)
        newton = _Newton(rows, res.lam / res.t, qp.config.u_reg, qp.config.M, qp.Q)
        a_v, a_s = newton.solve(grad_v.contiguous(), torch.zeros_like(res.s))
        a_lam = rows.G(a_v, a_s) / res.t  # adjoint of the multipliers, [B, R, n_w]
        g_h = res.lam * a_lam  # d loss / d h
        # h_upper = upper - y0 and h_lower = y0 - lower on the outputs
        n_v = qp.n_v
        grad_y0 = (-g_h[:, 0] + g_h[:, 1])[:, n_v:]
        grad_c = -a_v
        # d loss / d G_r = -lam_r (a_x + a_lam_r x): the v part of the output rows is sign * Phi
        lam_y, alam_y = res.lam[:, :2, n_v:], a_lam[:, :2, n_v:]  # [B, 2, n_y]
        sign = rows.sign[:, :2]
        coef = -(sign * lam_y)  # [B, 2, n_y]
        grad_Phi = (coef.sum(1)[..., None] * a_v[:, None] + (coef * alam_y).sum(1)[..., None] * res.v[:, None])
        # No gradient through an instance that did not converge: its point can be far from the KKT conditions,
        # even non-finite, and one such instance would poison the gradient of a shared Phi. (The policy replaces
        # its output by the fallback's, which carries that instance's gradient.)
        grad_Phi, grad_y0, grad_c = (_where_instances(converged, g, torch.zeros_like(g))
                                     for g in (grad_Phi, grad_y0, grad_c))
        if qp.Phi.shape[0] == 1 and grad_Phi.shape[0] != 1:
            grad_Phi = grad_Phi.sum(0, keepdim=True)
        grad_Q = None
        if qp.Q is not None:  # Q enters the stationarity as c does, times v: d loss / d Q = sym(grad_c v^T)
            v_ok = _where_instances(converged, res.v, torch.zeros_like(res.v))  # (0 x NaN would poison it)
            outer = torch.einsum("bi,bj->ij", grad_c, v_ok)
            grad_Q = (0.5 * (outer + outer.T)).unsqueeze(0)
        return grad_Phi, grad_y0, grad_c, None, None, None, grad_Q
