"""A batched primal-dual interior-point method for the condensed QP (its backward: :mod:`training.mpc.implicit`).

Mehrotra predictor-corrector on  min c^T v + (u_reg/2)|v|^2 (+ (1/2) v^T Q v) + M sum s^2 (+ M sum s)  over the
moves v and the slacks s (Q: the learned terminal cost's, dense and shared by the batch; it adds to the Newton
matrix below). The outputs w = (v, y) = (v, Phi v + y0) each have an upper and a lower row,

    w_j - sigma_j <= upper_j,   -w_j - sigma_j <= -lower_j     (sigma = 0 on the moves, = s on the outputs y)

and, for the exact penalty, -s <= 0. Each slack enters only its own output's rows, so it is eliminated from the
Newton system in closed form: every step solves one batched n_v x n_v Cholesky system (the CSTR's 18 x 18)

    (u_reg I + diag(W_u + W_l)_moves + Phi^T diag(omega) Phi) dv = r,
    omega = ((W_u + W_l)(2M + W_n) + 4 W_u W_l) / (2M + W_u + W_l + W_n),

with row weights W = lambda / t; the form has no cancellation, even where a weight is huge.

The backward pass differentiates the KKT conditions at the solution (as OptNet does). Its adjoint system has the
same matrix, and gradients flow to Phi, y0 and c. The multiplier adjoints are (G a) / t; on an active row t falls
to 1e-15 and G a is round-off, so t is floored at BACKWARD_T_FLOOR there (docs/mpc.md, "Gradient accuracy").
"""
from __future__ import annotations

import functools
import warnings

import torch
import torch.nn.functional as F

from .problem import CondensedQP
from .result import IPMResult


class _Structure:
    """The rows of one batch: signs of w and right-hand sides per row kind (upper, lower[, nonneg])."""

    def __init__(self, qp: CondensedQP):
        self.qp, self.Phi = qp, qp.Phi
        self.n_v = n_v = qp.Phi.shape[-1]  # moves
        self.exact = qp.config.penalty == "exact"
        dtype, device = qp.y0.dtype, qp.y0.device
        ones = torch.ones(n_v, dtype=dtype, device=device)
        upper = torch.cat([ones, qp.upper]) - F.pad(qp.y0, (n_v, 0))  # [B, n_w]: bounds on J v
        lower = torch.cat([-ones, qp.lower]) - F.pad(qp.y0, (n_v, 0))
        h = [upper, -lower]
        sign = [1.0, -1.0]
        if self.exact:  # -s <= 0; on the moves a row 0 <= 1 that never binds keeps the layout uniform
            h.append(F.pad(torch.zeros_like(qp.y0), (n_v, 0), value=1.0))
            sign.append(0.0)
        self.h = torch.stack(h, 1)  # [B, R, n_w]
        self.sign = torch.tensor(sign, dtype=dtype, device=device)[None, :, None]
        self.m = self.h.shape[1] * self.h.shape[2]

    @classmethod
    def of(cls, Phi, h, sign, exact: bool) -> "_Structure":
        """The structure from its tensors (inside the compiled step, which takes tensors only and must not copy
        from the host, for CUDA graphs)."""
        rows = cls.__new__(cls)
        rows.Phi, rows.h, rows.sign, rows.exact = Phi, h, sign, exact
        rows.n_v = Phi.shape[-1]
        rows.m = h.shape[1] * h.shape[2]
        return rows

    def J(self, v):  # (v, Phi v)
        Phi = self.Phi
        pv = v @ Phi[0].T if Phi.shape[0] == 1 else torch.bmm(Phi, v.unsqueeze(-1)).squeeze(-1)
        return torch.cat([v, pv], 1)

    def J_T(self, d):  # d_v + Phi^T d_y
        Phi, dv, dy = self.Phi, d[:, :self.n_v], d[:, self.n_v:]
        return dv + (dy @ Phi[0] if Phi.shape[0] == 1 else torch.bmm(dy.unsqueeze(1), Phi).squeeze(1))

    def G(self, v, s):  # row activities [B, R, n_w]
        return torch.mul(self.J(v)[:, None], self.sign).sub_(F.pad(s, (self.n_v, 0))[:, None])

    def G_T(self, r):  # (v part, s part) of G^T r
        return self.J_T(r[:, 0] - r[:, 1]), r[:, :, self.n_v:].sum(1).neg_()


class _Newton:
    """The reduced Newton matrix for row weights W = lambda / t, factorised once, solved for any right-hand side."""

    def __init__(self, rows: _Structure, W: torch.Tensor, u_reg: float, M: float, Q: torch.Tensor | None = None):
        self.rows, n_v = rows, rows.n_v
        W_u, W_l = W[:, 0], W[:, 1]
        W_n = W[:, 2, n_v:] if rows.exact else 0.0
        two_M = 2.0 * M
        Wu_y, Wl_y = W_u[:, n_v:], W_l[:, n_v:]
        self.h_s = two_M + Wu_y + Wl_y + W_n
        self.beta = Wu_y - Wl_y
        omega = ((Wu_y + Wl_y) * (two_M + W_n) + 4.0 * Wu_y * Wl_y) / self.h_s
        Phi = rows.Phi.expand(W.shape[0], -1, -1)
        K = torch.bmm((Phi * omega[..., None]).transpose(1, 2), Phi)
        K = K + torch.diag_embed(u_reg + W_u[:, :n_v] + W_l[:, :n_v])
        if Q is not None:  # the learned terminal cost's curvature
            K = K + Q
        self.L, self.info = torch.linalg.cholesky_ex(K)

    def solve(self, R_v, R_s):
        """Solve (P + G^T W G) [dv; ds] = [R_v; R_s]."""
        rhs = R_v + self.rows.J_T(F.pad(self.beta * R_s / self.h_s, (self.rows.n_v, 0)))
        if self.L.is_cuda:  # two cuBLAS triangular solves: unlike MAGMA's batched potrs, a CUDA graph can hold them
            half = torch.linalg.solve_triangular(self.L, rhs.unsqueeze(-1), upper=False)
            dv = torch.linalg.solve_triangular(self.L.mT, half, upper=True).squeeze(-1)
        else:
            dv = torch.cholesky_solve(rhs.unsqueeze(-1), self.L).squeeze(-1)
        ds = (R_s + self.beta * self.rows.J(dv)[:, self.rows.n_v:]) / self.h_s
        return dv, ds


def _max_step(x, dx):
    """Largest alpha in (0, 1] with x + alpha dx >= 0 (x > 0), per instance: 1 / max(1, max(-dx / x))."""
    ratio = torch.where(dx < 0, -x / dx, torch.ones_like(x))
    return ratio.flatten(1).amin(1).clamp(max=1.0)


def solve(qp: CondensedQP) -> IPMResult:
    """Solve the batch until relative residuals < config.tol_feas and relative gap < config.tol, per instance."""
    cfg = qp.config
    with torch.no_grad():
        # detached, so that the compiled step sees one kind of input (requires_grad is part of its guards)
        qp = CondensedQP(qp.Phi.detach(), qp.y0.detach(), qp.c.detach(), qp.lower, qp.upper, cfg,
                         None if qp.Q is None else qp.Q.detach())
        rows = _Structure(qp)
        B, dtype, device = qp.batch, qp.y0.dtype, qp.y0.device
        # Start: zero moves, slacks 1 beyond each output's violation, so every row holds with a margin >= 1, and
        # complementarity M (the slack multipliers are of order 2 M s).
        v = torch.zeros(B, qp.n_v, dtype=dtype, device=device)
        s = torch.clamp(torch.maximum(qp.y0 - qp.upper, qp.lower - qp.y0), min=0.0) + 1.0
        t = rows.h - rows.G(v, s)
        lam = cfg.M / t
        return _iterate(qp, rows, v, s, t, lam, first_iteration=0)


def _iterate(qp: CondensedQP, rows: _Structure, v, s, t, lam, first_iteration: int) -> IPMResult:
    """Mehrotra iterations from the given point. Once at most half of a batch is still running, the rest continue
    as a smaller batch (the converged instances cost nothing more)."""
    cfg = qp.config
    B, device = qp.batch, qp.y0.device
    step = _compiled_step() if cfg.compile else _step
    scales = (1.0 + rows.h.flatten(1).abs().amax(1), qp.c.abs().amax(1))
    if device.type == "cuda" and cfg.cuda_graphs:  # launch-bound there: replay GRAPH_STEPS steps as one graph
        return _iterate_graphed(qp, rows, scales, v, s, t, lam, first_iteration, step)
    iterations = torch.full((B,), first_iteration, dtype=torch.long, device=device)
    for it in range(first_iteration, cfg.max_iter + 1):
        v_new, s_new, t_new, lam_new, converged, rel_gap = step(
            rows.Phi, rows.h, rows.sign, qp.c, qp.Q, *scales, v, s, t, lam, cfg.u_reg, cfg.M, rows.exact, cfg.tol,
            cfg.tol_feas)
        if it >= MIN_ITERATIONS:  # no instance converges earlier: skip the device sync
            n_active = int(B - converged.sum())
            if it == cfg.max_iter or n_active == 0:
                break  # the point checked is the one before this step
        iterations += (~converged).long()
        if it >= MIN_ITERATIONS and B >= 8 and n_active <= B // 2:
            # the running instances go on from their new point as a smaller batch
            idx = (~converged).nonzero().squeeze(1)
            sub_qp = CondensedQP(qp.Phi if qp.Phi.shape[0] == 1 else qp.Phi[idx], qp.y0[idx], qp.c[idx],
                                 qp.lower, qp.upper, cfg, qp.Q)
            sub = _iterate(sub_qp, _Structure(sub_qp), v_new[idx], s_new[idx], t_new[idx], lam_new[idx], it + 1)
            v, s, t, lam = (x.index_copy(0, idx, y) for x, y in ((v, sub.v), (s, sub.s), (t, sub.t),
                                                                 (lam, sub.lam)))
            return IPMResult(v, s, t, lam, converged.index_copy(0, idx, sub.converged),
                             iterations.index_copy(0, idx, sub.iterations), rel_gap.index_copy(0, idx, sub.rel_gap))
        v, s, t, lam = v_new, s_new, t_new, lam_new
    return IPMResult(v, s, t, lam, converged, iterations, rel_gap)


MIN_ITERATIONS = 10  # measured: no instance converged in fewer than 11
GRAPH_STEPS = 8  # steps per CUDA-graph replay: 2-3 replays (and host checks) per solve of 11-21 iterations


def _iterate_graphed(qp: CondensedQP, rows: _Structure, scales, v, s, t, lam, first_iteration: int, step):
    """The iterations on a GPU: GRAPH_STEPS Mehrotra steps at a time, captured once and replayed as one CUDA
    graph, with one host check (has every instance converged?) per replay instead of one per step. The batch stays
    whole; a converged instance does not move, so the steps after its convergence change nothing. An instance
    still running at max_iter has taken one step past its last check and is reported as not converged."""
    cfg = qp.config
    iterations = torch.full((qp.batch,), first_iteration, dtype=torch.long, device=qp.y0.device)
    it = first_iteration
    while True:
        n = min(GRAPH_STEPS, cfg.max_iter - it)
        v, s, t, lam, converged, rel_gap, taken = _graphed(_chunk(step, n))(
            rows.Phi, rows.h, rows.sign, qp.c, qp.Q, *scales, v, s, t, lam, cfg.u_reg, cfg.M, rows.exact, cfg.tol,
            cfg.tol_feas)
        iterations += taken
        it += n
        if it >= cfg.max_iter or bool(converged.all()):
            return IPMResult(v, s, t, lam, converged, iterations, rel_gap)


@functools.lru_cache(maxsize=None)
def _chunk(step, n: int):
    """n steps in a row as one function (cached, so that its CUDA graph is captured once per signature); returns
    the last step's convergence test and the number of steps each instance took."""

    def steps(Phi, h, sign, c, Q, h_scale, c_scale, v, s, t, lam, *params):
        taken = torch.zeros(v.shape[0], dtype=torch.long, device=v.device)
        for _ in range(n):
            v, s, t, lam, converged, rel_gap = step(Phi, h, sign, c, Q, h_scale, c_scale, v, s, t, lam, *params)
            taken += (~converged).long()
        return v, s, t, lam, converged, rel_gap, taken

    return steps


def _step(Phi, h, sign, c, Q, h_scale, c_scale, v, s, t, lam, u_reg: float, M: float, exact: bool, tol: float,
          tol_feas: float):
    """One Mehrotra predictor-corrector step of every instance from (v, s, t, lam), and whether that point has
    converged (converged instances do not move). A pure tensor function, so torch.compile can fuse it."""
    rows = _Structure.of(Phi, h, sign, exact)
    q_s = M if exact else 0.0
    r_p = rows.G(v, s) + t - h
    gv, gs = rows.G_T(lam)
    r_v = u_reg * v + c + gv
    if Q is not None:  # the learned terminal cost's curvature (Q symmetric, shared by the batch)
        Qv = v @ Q[0]
        r_v = r_v + Qv
    two_M_s = 2.0 * M * s
    r_s = two_M_s + q_s + gs
    gap = (t * lam).flatten(1).sum(1)
    # convergence: relative primal and dual residuals below tol_feas and relative duality gap below tol
    obj = (c * v).sum(1) + 0.5 * u_reg * (v * v).sum(1) + 0.5 * (two_M_s * s).sum(1) + q_s * s.sum(1)
    if Q is not None:
        obj = obj + 0.5 * (Qv * v).sum(1)
    rel_gap = gap / (1.0 + obj.abs())
    pres = r_p.flatten(1).abs().amax(1) / h_scale
    # the dual residual relative to the terms it is made of (the slack multipliers are of order 2 M s)
    d_scale = 1.0 + torch.stack([c_scale, gv.abs().amax(1), gs.abs().amax(1), two_M_s.amax(1)]).amax(0) + q_s
    dres = torch.maximum(r_v.abs().amax(1), r_s.abs().amax(1)) / d_scale
    converged = (pres < tol_feas) & (dres < tol_feas) & (rel_gap < tol)

    W = lam / t
    newton = _Newton(rows, W, u_reg, M, Q)
    mu = gap / rows.m
    Wr_p = W * r_p

    def direction(r_c):
        gr_v, gr_s = rows.G_T(torch.addcdiv(Wr_p, r_c, t, value=-1.0))
        dv, ds = newton.solve(-r_v - gr_v, -r_s - gr_s)
        dt = -(rows.G(dv, ds) + r_p)
        return dv, ds, dt, -torch.addcmul(r_c, lam, dt) / t

    # predictor (affine scaling), then Mehrotra's centring and second-order correction
    tl = t * lam
    dv, ds, dt, dlam = direction(tl)
    alpha = torch.minimum(_max_step(t, dt), _max_step(lam, dlam))[:, None, None]
    mu_aff = (torch.addcmul(t, alpha, dt) * torch.addcmul(lam, alpha, dlam)).flatten(1).sum(1) / rows.m
    sigma = (mu_aff / mu).clamp(0.0, 1.0) ** 3
    dv, ds, dt, dlam = direction(torch.addcmul(tl, dt, dlam) - (sigma * mu)[:, None, None])
    alpha = 0.99 * torch.minimum(_max_step(t, dt), _max_step(lam, dlam))
    # An instance that has converged, whose Newton matrix is not positive definite or whose step overflowed (a
    # stalled instance's row slacks can reach 1e-60 and their weights lam / t overflow) stays where it is.
    finite = (torch.isfinite(dv).all(1) & torch.isfinite(ds).all(1) & torch.isfinite(dt).flatten(1).all(1)
              & torch.isfinite(dlam).flatten(1).all(1))
    move = ~converged & (newton.info == 0) & finite
    a2, a3 = alpha[:, None], alpha[:, None, None]
    step = lambda x, a, dx: _where_instances(move, torch.addcmul(x, a, dx), x)  # noqa: E731
    return step(v, a2, dv), step(s, a2, ds), step(t, a3, dt), step(lam, a3, dlam), converged, rel_gap


def _where_instances(mask, x, y):
    """x where the instance's mask [B] is set, else y (a select, so a NaN in the other branch does not leak)."""
    return torch.where(mask.view(-1, *[1] * (x.dim() - 1)), x, y)


@functools.lru_cache(maxsize=None)
def _compiled_step():
    """_step fused by torch.compile (about 2x fewer milliseconds per iteration on the CPU: the eager step is bound
    by ~300 small kernel launches). Compiled once per process for all batch sizes (dynamic shapes); the first call
    takes ~30 s on a cold cache. If compiling fails, the eager step is used, with a warning."""
    compiled = torch.compile(_step, dynamic=True)

    def step(*args):
        global _COMPILE_FAILED
        if not _COMPILE_FAILED:
            try:
                return compiled(*args)
            except Exception as exc:  # no C++ compiler, unsupported platform, ...
                _COMPILE_FAILED = True
                warnings.warn(f"MPC: torch.compile of the IPM step failed ({type(exc).__name__}: {exc}); "
                              "using the eager step (set mpc compile: false to silence)", RuntimeWarning)
        return _step(*args)

    return step


_COMPILE_FAILED = False


def _graphed(fn):
    """fn as a CUDA graph per input signature: the tensors are copied into static inputs, the graph is replayed,
    and the outputs are cloned (the next replay overwrites them). On a GPU an IPM step is a few dozen small
    kernels, so replaying them as one graph removes the CPU launch cost that otherwise dominates."""

    def step(*args):
        key = (fn, *((a.shape, a.dtype, a.device) if torch.is_tensor(a) else a for a in args))
        graph = _GRAPHS.get(key)
        if graph is None:
            if len(_GRAPHS) >= 16:
                _GRAPHS.pop(next(iter(_GRAPHS)))
            try:
                graph = _GRAPHS[key] = _capture(fn, args)
            except RuntimeError as exc:  # an operation that cannot be captured: run the step as it is
                warnings.warn(f"MPC: CUDA-graph capture of the IPM step failed ({exc}); running it uncaptured",
                              RuntimeWarning)
                graph = _GRAPHS[key] = False
        if graph is False:
            return fn(*args)
        static_in, static_out, g = graph
        for x, a in zip(static_in, args):
            if torch.is_tensor(a):
                x.copy_(a)
        g.replay()
        return tuple(o.clone() for o in static_out)

    return step


def _capture(fn, args):
    static_in = [a.clone() if torch.is_tensor(a) else a for a in args]
    side = torch.cuda.Stream()
    side.wait_stream(torch.cuda.current_stream())
    with torch.cuda.stream(side):  # warm-up (and compilation) outside the capture
        for _ in range(2):
            fn(*static_in)
    torch.cuda.current_stream().wait_stream(side)
    g = torch.cuda.CUDAGraph()
    current = torch.cuda.current_stream()
    try:
        with torch.cuda.graph(g):
            static_out = fn(*static_in)
    finally:
        # a capture that fails leaves torch on the graph's side stream (torch.cuda.graph's __exit__ raises in
        # capture_end before it restores the stream); everything after it, the Warp IPM's inputs and outputs
        # included, would then run out of order with the default stream
        torch.cuda.set_stream(current)
    return static_in, static_out, g


_GRAPHS: dict = {}
