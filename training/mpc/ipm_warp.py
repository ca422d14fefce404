"""The IPM of :mod:`training.mpc.ipm` as one Warp kernel: one thread per QP instance, all iterations inside.

The torch IPM costs about 40 fused kernels per iteration and 15 iterations per solve, so a small batch is bound by
launch and dispatch overhead (batch 1: ~5 ms on the CPU, ~20 ms on an H100). Here the whole Mehrotra loop, the
18x18 Cholesky and the convergence test run in one launch; each instance stops at its own convergence. The
arithmetic is the torch step's, term by term (same start, same centring, same step rule, same tolerances), so the
two agree to round-off; the backward pass is the torch one (:class:`training.mpc.implicit.IPMFunction`), fed with this
solution.

Per-instance working memory lives in global scratch arrays indexed [b, slot, ...]: the row arrays [b, slot, R, n_w]
with R = 2 row kinds (upper, lower) or 3 (with the exact penalty's -s <= 0) and n_w = 18 moves + 105 outputs, the
move and output arrays [b, slot, 18] and [b, slot, 105]; see ipm.py for the formulation. On the CPU they are stored
instance-major (one instance's rows contiguous), on a GPU instance-minor (neighbouring threads read neighbouring
words); the kernel sees the same indices either way.
"""
from __future__ import annotations

import concurrent.futures
import functools

import torch
import warp as wp

from warp_cstr.plant import init as warp_init

from .problem import CondensedQP
from .result import IPMResult

wp.set_module_options({"enable_backward": False})  # differentiated implicitly (implicit.IPMFunction), not by a tape


# slots of the row scratch array [B, N_ROW_SLOTS, 3, n_w]
H, T, LAM, RP, W, DT, DLAM, DT_A, DLAM_A, T_INV = (wp.constant(i) for i in range(10))
N_ROW_SLOTS = 10
# slots of the move scratch [B, N_V_SLOTS, 18] and of the output scratch [B, N_Y_SLOTS, 105]
V, RV, DV, DV_A, RHS, GV = (wp.constant(i) for i in range(6))
N_V_SLOTS = 6
S, RS, DS, DS_A, HS_INV, BETA, PY, TMP = (wp.constant(i) for i in range(8))
N_Y_SLOTS = 8


@functools.lru_cache(maxsize=None)
def _kernel(n_v: int, n_y: int):
    """The IPM kernel for QPs of n_v moves and n_y outputs (the CSTR's 18 and 105), built once per size: the sizes
    are compile-time constants of its loops."""
    NV, NY, NW = n_v, n_y, n_v + n_y  # noqa: N806 (constants, as Warp kernels spell them)

    @wp.func
    def row_sign(r: int) -> wp.float64:
        """The sign of J v in row kind r: +1 (upper), -1 (lower), 0 (the exact penalty's -s <= 0)."""
        if r == 0:
            return wp.float64(1.0)
        if r == 1:
            return wp.float64(-1.0)
        return wp.float64(0.0)


    @wp.func
    def phi_times(phi: wp.array3d(dtype=wp.float64), width: wp.array2d(dtype=wp.int32), pb: int,
                  vec: wp.array3d(dtype=wp.float64), b: int, src: int, ys: wp.array3d(dtype=wp.float64), dst: int):
        """ys[b, dst] = Phi vec[b, src] (the outputs' part of J v)."""
        for k in range(NY):
            acc = wp.float64(0.0)
            for j in range(width[pb, k]):
                acc += phi[pb, k, j] * vec[b, src, j]
            ys[b, dst, k] = acc


    @wp.func
    def activity(b: int, r: int, j: int, vs: wp.array3d(dtype=wp.float64), v_slot: int,
                 ys: wp.array3d(dtype=wp.float64), py_slot: int, s_slot: int) -> wp.float64:
        """Row (r, j) of G (v, s): sign_r (J v)_j - s_j on the outputs, with Phi v already in ys[b, py_slot]."""
        if j < NV:
            return row_sign(r) * vs[b, v_slot, j]
        return row_sign(r) * ys[b, py_slot, j - NV] - ys[b, s_slot, j - NV]


    @wp.func
    def g_transpose(rows: wp.array4d(dtype=wp.float64), b: int, slot: int, n_r: int, phi: wp.array3d(dtype=wp.float64),
                    width: wp.array2d(dtype=wp.int32), pb: int, vs: wp.array3d(dtype=wp.float64), v_dst: int,
                    ys: wp.array3d(dtype=wp.float64), s_dst: int):
        """(v part, s part) of G^T rows[b, slot]: d_v + Phi^T d_y with d = row 0 - row 1, and -sum_r of the outputs."""
        for j in range(NV):
            vs[b, v_dst, j] = rows[b, slot, 0, j] - rows[b, slot, 1, j]
        for k in range(NY):
            d = rows[b, slot, 0, NV + k] - rows[b, slot, 1, NV + k]
            for j in range(width[pb, k]):
                vs[b, v_dst, j] = vs[b, v_dst, j] + phi[pb, k, j] * d
            acc = wp.float64(0.0)
            for r in range(n_r):
                acc -= rows[b, slot, r, NV + k]
            ys[b, s_dst, k] = acc


    @wp.func
    def cholesky(K: wp.array3d(dtype=wp.float64), b: int) -> int:
        """K[b] = L L^T in place (L in the lower triangle); 0, or 1 where K is not numerically positive definite."""
        for j in range(NV):
            d = K[b, j, j]
            for k in range(j):
                d -= K[b, j, k] * K[b, j, k]
            if d <= wp.float64(0.0) or not wp.isfinite(d):
                return 1
            d = wp.sqrt(d)
            K[b, j, j] = d
            for i in range(j + 1, NV):
                acc = K[b, i, j]
                for k in range(j):
                    acc -= K[b, i, k] * K[b, j, k]
                K[b, i, j] = acc / d
        return 0


    @wp.func
    def cholesky_solve(K: wp.array3d(dtype=wp.float64), b: int, vs: wp.array3d(dtype=wp.float64), rhs: int, dst: int):
        """vs[b, dst] = (L L^T)^-1 vs[b, rhs]."""
        for i in range(NV):
            acc = vs[b, rhs, i]
            for k in range(i):
                acc -= K[b, i, k] * vs[b, dst, k]
            vs[b, dst, i] = acc / K[b, i, i]
        for ii in range(NV):
            i = NV - 1 - ii
            acc = vs[b, dst, i]
            for k in range(i + 1, NV):
                acc -= K[b, k, i] * vs[b, dst, k]
            vs[b, dst, i] = acc / K[b, i, i]


    @wp.func
    def complementarity(rows: wp.array4d(dtype=wp.float64), b: int, r: int, j: int, corrector: bool,
                        sigma_mu: wp.float64) -> wp.float64:
        """r_c of row (r, j): t lam (predictor), or t lam + dt_aff dlam_aff - sigma mu (Mehrotra's corrector)."""
        rc = rows[b, T, r, j] * rows[b, LAM, r, j]
        if corrector:
            rc += rows[b, DT_A, r, j] * rows[b, DLAM_A, r, j] - sigma_mu
        return rc


    @wp.func
    def staged(rows: wp.array4d(dtype=wp.float64), b: int, r: int, j: int, corrector: bool,
               sigma_mu: wp.float64) -> wp.float64:
        """W r_p - r_c / t of row (r, j): the rows' part of the Newton right-hand side."""
        return (rows[b, W, r, j] * rows[b, RP, r, j]
                - complementarity(rows, b, r, j, corrector, sigma_mu) * rows[b, T_INV, r, j])


    @wp.func
    def direction(rows: wp.array4d(dtype=wp.float64), vs: wp.array3d(dtype=wp.float64), ys: wp.array3d(dtype=wp.float64),
                  K: wp.array3d(dtype=wp.float64), phi: wp.array3d(dtype=wp.float64), width: wp.array2d(dtype=wp.int32),
                  b: int, pb: int, n_r: int, corrector: bool, sigma_mu: wp.float64, dv: int, ds: int, dt: int,
                  dlam: int) -> wp.float64:
        """The Newton direction of ipm._step's direction() into the slots dv, ds, dt, dlam, and the largest step in
        (0, 1] that keeps t and lam positive, or -1 where the direction is not finite. One pass over the rows builds
        the right-hand side (G^T of the staged rows and the slack elimination in one Phi^T product), one after the
        back substitution gives dt, dlam and the step length."""
        zero = wp.float64(0.0)
        for j in range(NV):
            vs[b, RHS, j] = -vs[b, RV, j] - (staged(rows, b, 0, j, corrector, sigma_mu)
                                              - staged(rows, b, 1, j, corrector, sigma_mu))
        for k in range(NY):
            s_u = staged(rows, b, 0, NV + k, corrector, sigma_mu)
            s_l = staged(rows, b, 1, NV + k, corrector, sigma_mu)
            g_s = -(s_u + s_l)
            if n_r == 3:
                g_s -= staged(rows, b, 2, NV + k, corrector, sigma_mu)
            r_s = -ys[b, RS, k] - g_s
            ys[b, TMP, k] = r_s
            coef = ys[b, BETA, k] * r_s * ys[b, HS_INV, k] - (s_u - s_l)
            for j in range(width[pb, k]):
                vs[b, RHS, j] = vs[b, RHS, j] + phi[pb, k, j] * coef
        cholesky_solve(K, b, vs, RHS, dv)
        finite = bool(True)
        for j in range(NV):
            finite = finite and wp.isfinite(vs[b, dv, j])
        phi_times(phi, width, pb, vs, b, dv, ys, PY)
        for k in range(NY):
            d_s = (ys[b, TMP, k] + ys[b, BETA, k] * ys[b, PY, k]) * ys[b, HS_INV, k]
            ys[b, ds, k] = d_s
            finite = finite and wp.isfinite(d_s)
        alpha = wp.float64(1.0)
        for r in range(n_r):
            for j in range(NW):
                d_t = -(activity(b, r, j, vs, dv, ys, PY, ds) + rows[b, RP, r, j])
                d_l = -(complementarity(rows, b, r, j, corrector, sigma_mu) + rows[b, LAM, r, j] * d_t) * rows[
                    b, T_INV, r, j]
                rows[b, dt, r, j] = d_t
                rows[b, dlam, r, j] = d_l
                finite = finite and wp.isfinite(d_t) and wp.isfinite(d_l)
                if d_t < zero:
                    alpha = wp.min(alpha, -rows[b, T, r, j] / d_t)
                if d_l < zero:
                    alpha = wp.min(alpha, -rows[b, LAM, r, j] / d_l)
        if not finite:
            return wp.float64(-1.0)
        return alpha


    @wp.kernel(enable_backward=False, module="unique")
    def ipm_kernel(phi: wp.array3d(dtype=wp.float64), width: wp.array2d(dtype=wp.int32), y0: wp.array2d(dtype=wp.float64), c: wp.array2d(dtype=wp.float64),
                   quad: wp.array3d(dtype=wp.float64), has_quad: int, lower: wp.array1d(dtype=wp.float64), upper: wp.array1d(dtype=wp.float64), u_reg: wp.float64,
                   M: wp.float64, n_r: int, tol: wp.float64, tol_feas: wp.float64, max_iter: int,
                   rows: wp.array4d(dtype=wp.float64), vs: wp.array3d(dtype=wp.float64), ys: wp.array3d(dtype=wp.float64),
                   K: wp.array3d(dtype=wp.float64), converged: wp.array1d(dtype=wp.int32),
                   iterations: wp.array1d(dtype=wp.int32), rel_gap_out: wp.array1d(dtype=wp.float64)):
        b = wp.tid()
        pb = b
        if phi.shape[0] == 1:
            pb = 0
        zero = wp.float64(0.0)
        one = wp.float64(1.0)
        two_M = wp.float64(2.0) * M
        q_s = zero
        if n_r == 3:
            q_s = M
        m = wp.float64(n_r * NW)
        # rows' right-hand sides h and the scales of the convergence test
        h_scale = zero
        c_scale = zero
        for j in range(NW):
            hu = one
            hl = one
            hn = one
            if j >= NV:
                hu = upper[j - NV] - y0[b, j - NV]
                hl = y0[b, j - NV] - lower[j - NV]
                hn = zero
            rows[b, H, 0, j] = hu
            rows[b, H, 1, j] = hl
            h_scale = wp.max(h_scale, wp.max(wp.abs(hu), wp.abs(hl)))
            if n_r == 3:
                rows[b, H, 2, j] = hn
                h_scale = wp.max(h_scale, wp.abs(hn))
        h_scale = one + h_scale
        for j in range(NV):
            c_scale = wp.max(c_scale, wp.abs(c[b, j]))
        # start: zero moves, slacks 1 beyond each output's violation, t = h - G(v, s), lam = M / t
        for j in range(NV):
            vs[b, V, j] = zero
        for k in range(NY):
            ys[b, S, k] = wp.max(wp.max(y0[b, k] - upper[k], lower[k] - y0[b, k]), zero) + one
            ys[b, PY, k] = zero
        for r in range(n_r):
            for j in range(NW):
                t0 = rows[b, H, r, j] - activity(b, r, j, vs, V, ys, PY, S)
                rows[b, T, r, j] = t0
                rows[b, LAM, r, j] = M / t0

        done = int(0)
        n_iter = int(0)
        rel_gap = zero
        for it in range(max_iter + 1):
            # residuals and the convergence test at the current point (ipm._step)
            phi_times(phi, width, pb, vs, b, V, ys, PY)
            pres = zero
            gap = zero
            for r in range(n_r):
                for j in range(NW):
                    t = rows[b, T, r, j]
                    lam = rows[b, LAM, r, j]
                    rp = activity(b, r, j, vs, V, ys, PY, S) + t - rows[b, H, r, j]
                    rows[b, RP, r, j] = rp
                    pres = wp.max(pres, wp.abs(rp))
                    gap += t * lam
                    t_inv = one / t  # and the row weights W = lam / t of this point's Newton matrix
                    rows[b, T_INV, r, j] = t_inv
                    rows[b, W, r, j] = lam * t_inv
            g_transpose(rows, b, LAM, n_r, phi, width, pb, vs, GV, ys, RS)
            obj = zero
            gv_max = zero
            rv_max = zero
            for j in range(NV):
                v = vs[b, V, j]
                gv_max = wp.max(gv_max, wp.abs(vs[b, GV, j]))
                rv = u_reg * v + c[b, j] + vs[b, GV, j]
                obj += c[b, j] * v + wp.float64(0.5) * u_reg * v * v
                if has_quad == 1:  # the learned terminal cost's curvature (1/2) v^T Q v, Q shared by the batch
                    qv = zero
                    for i in range(NV):
                        qv += quad[0, j, i] * vs[b, V, i]
                    rv += qv
                    obj += wp.float64(0.5) * qv * v
                vs[b, RV, j] = rv
                rv_max = wp.max(rv_max, wp.abs(rv))
            gs_max = zero
            tms_max = zero
            rs_max = zero
            for k in range(NY):
                s = ys[b, S, k]
                gs_max = wp.max(gs_max, wp.abs(ys[b, RS, k]))
                two_M_s = two_M * s
                tms_max = wp.max(tms_max, two_M_s)
                rs = two_M_s + q_s + ys[b, RS, k]
                ys[b, RS, k] = rs
                rs_max = wp.max(rs_max, wp.abs(rs))
                obj += wp.float64(0.5) * two_M_s * s + q_s * s
            rel_gap = gap / (one + wp.abs(obj))
            d_scale = one + wp.max(wp.max(c_scale, gv_max), wp.max(gs_max, tms_max)) + q_s
            if pres / h_scale < tol_feas and wp.max(rv_max, rs_max) / d_scale < tol_feas and rel_gap < tol:
                done = 1
            if done == 1 or it == max_iter:
                break

            # the reduced Newton matrix: u_reg I + diag(W_u + W_l)_moves + Phi^T diag(omega) Phi
            for k in range(NY):
                wu = rows[b, W, 0, NV + k]
                wl = rows[b, W, 1, NV + k]
                wn = zero
                if n_r == 3:
                    wn = rows[b, W, 2, NV + k]
                hs_inv = one / (two_M + wu + wl + wn)
                ys[b, HS_INV, k] = hs_inv
                ys[b, BETA, k] = wu - wl
                ys[b, PY, k] = ((wu + wl) * (two_M + wn) + wp.float64(4.0) * wu * wl) * hs_inv  # omega, staged in PY
            for i in range(NV):
                for j in range(i + 1):
                    acc = zero
                    for k in range(NY):  # only the leading width[k] columns of Phi's row k are nonzero (causality)
                        if width[pb, k] > i:
                            acc += phi[pb, k, i] * ys[b, PY, k] * phi[pb, k, j]
                    if has_quad == 1:
                        acc += quad[0, i, j]
                    K[b, i, j] = acc
                K[b, i, i] = K[b, i, i] + u_reg + rows[b, W, 0, i] + rows[b, W, 1, i]
            info = cholesky(K, b)
            mu = gap / m
            ok = info == 0
            alpha = zero
            if ok:
                # predictor (affine scaling), then Mehrotra's centring and second-order correction
                a_aff = direction(rows, vs, ys, K, phi, width, b, pb, n_r, False, zero, DV_A, DS_A, DT_A, DLAM_A)
                ok = a_aff >= zero
                if ok:
                    mu_aff = zero
                    for r in range(n_r):
                        for j in range(NW):
                            mu_aff += ((rows[b, T, r, j] + a_aff * rows[b, DT_A, r, j])
                                       * (rows[b, LAM, r, j] + a_aff * rows[b, DLAM_A, r, j]))
                    sigma = wp.clamp(mu_aff / m / mu, zero, one)
                    sigma = sigma * sigma * sigma
                    alpha = direction(rows, vs, ys, K, phi, width, b, pb, n_r, True, sigma * mu, DV, DS, DT, DLAM)
                    # a step that overflowed (a stalled instance's weights lam / t can) leaves the instance where it is
                    ok = alpha >= zero
                    alpha = wp.float64(0.99) * alpha
            if ok:
                for j in range(NV):
                    vs[b, V, j] = vs[b, V, j] + alpha * vs[b, DV, j]
                for k in range(NY):
                    ys[b, S, k] = ys[b, S, k] + alpha * ys[b, DS, k]
                for r in range(n_r):
                    for j in range(NW):
                        rows[b, T, r, j] = rows[b, T, r, j] + alpha * rows[b, DT, r, j]
                        rows[b, LAM, r, j] = rows[b, LAM, r, j] + alpha * rows[b, DLAM, r, j]
            n_iter += 1
        converged[b] = done
        iterations[b] = n_iter
        rel_gap_out[b] = rel_gap

    return ipm_kernel


@functools.lru_cache(maxsize=4)
def _scratch(B: int, n_r: int, n_v: int, n_y: int, device: str, instance_minor: bool):
    """Scratch arrays per (batch, row kinds, device), reused across calls (the solve returns copies). Indexed
    [b, ...] everywhere; on a GPU they are stored instance-minor (b the fastest index), so that neighbouring threads
    touch neighbouring words (coalesced), on the CPU instance-major (one instance's rows contiguous)."""
    def empty(*shape, dtype=torch.float64):
        if instance_minor:
            return torch.empty(*shape, B, dtype=dtype, device=device).permute(len(shape), *range(len(shape)))
        return torch.empty(B, *shape, dtype=dtype, device=device)

    arrays = (empty(N_ROW_SLOTS, n_r, n_v + n_y), empty(N_V_SLOTS, n_v), empty(N_Y_SLOTS, n_y), empty(n_v, n_v),
              empty(dtype=torch.int32), empty(dtype=torch.int32), empty())
    return arrays, [wp.from_torch(x, return_ctype=True) for x in arrays]  # the whole batch's, made once


def row_widths(Phi: torch.Tensor) -> torch.Tensor:
    """[B or 1, n_y] int32: 1 + the last nonzero column of each row of Phi (an output depends only on the moves
    before it, so about half of Phi is zero; the kernel skips those entries exactly)."""
    nonzero = (Phi != 0).flip(-1)
    return torch.where(nonzero.any(-1), Phi.shape[-1] - nonzero.int().argmax(-1), 0).to(torch.int32)


# On a GPU the kernel agrees with the CPU (H200, 2026-12-19: moves 4.8e-13, gradients 2.4e-10, also right after a
# failed CUDA-graph capture in the same process; docs/mpc.md), so it runs there without a warning; `auto` still takes
# the torch IPM on CUDA, the faster one there.
MIN_CHUNK = 8  # instances per CPU thread: below this, a thread costs more than it saves


@functools.lru_cache(maxsize=None)
def _pool(n: int) -> concurrent.futures.ThreadPoolExecutor:
    return concurrent.futures.ThreadPoolExecutor(n, thread_name_prefix="ipm_warp")


def solve(qp: CondensedQP, threads: int | None = None, instance_minor: bool | None = None) -> IPMResult:
    """ipm.solve's answer from one kernel launch. On the CPU, one launch per thread (default: torch's thread count),
    each on a slice of the batch: Warp runs a CPU launch on one core and releases the GIL meanwhile. Float64 only
    (the tolerances are set for it). instance_minor: the scratch layout (default: on a GPU only)."""
    cfg = qp.config
    if qp.y0.dtype != torch.float64:
        raise TypeError(f"the Warp IPM needs float64 inputs, got {qp.y0.dtype}")
    n_y, n_v = qp.Phi.shape[1:]
    ipm_kernel = _kernel(n_v, n_y)
    warp_init()
    B, device = qp.batch, qp.y0.device
    wp_device = wp.device_from_torch(device)
    n_r = 3 if cfg.penalty == "exact" else 2
    if instance_minor is None:
        instance_minor = device.type == "cuda"
    scratch, scratch_whole = _scratch(B, n_r, n_v, n_y, str(device), instance_minor)
    # on a GPU, launch on torch's current stream: Warp's own stream is ordered only against the legacy default
    # stream, so under torch.cuda.stream(s) (a side stream) the kernel could read inputs not yet written, or torch
    # read the results before the kernel has finished
    stream = wp.stream_from_torch(torch.cuda.current_stream(device)) if device.type == "cuda" else None
    with torch.no_grad():
        phi, width, y0, c = (x.detach().contiguous() for x in (qp.Phi, row_widths(qp.Phi), qp.y0, qp.c))
        # the learned terminal cost's Q [1, n_v, n_v], or a placeholder the kernel does not read
        quad = (torch.zeros(1, 1, 1, dtype=torch.float64, device=device) if qp.Q is None
                else qp.Q.detach().expand(1, n_v, n_v).contiguous())
        quad = (wp.from_torch(quad, return_ctype=True), int(qp.Q is not None))
        shared = phi.shape[0] == 1
        lower, upper = (wp.from_torch(x.detach().contiguous(), return_ctype=True) for x in (qp.lower, qp.upper))
        params = (cfg.u_reg, cfg.M, n_r, cfg.tol, cfg.tol_feas, cfg.max_iter)

        def launch(lo: int, hi: int):
            part = slice(lo, hi)
            per = (phi, width) if shared else (phi[part], width[part])
            wp.launch(ipm_kernel, dim=hi - lo, device=wp_device, stream=stream,
                      inputs=[*(wp.from_torch(x, return_ctype=True) for x in (*per, y0[part], c[part])), *quad,
                              lower, upper, *params],
                      outputs=scratch_whole if hi - lo == B else [wp.from_torch(x[part], return_ctype=True)
                                                                  for x in scratch])

        n_chunks = min(threads or torch.get_num_threads(), B // MIN_CHUNK) if device.type == "cpu" else 1
        if n_chunks > 1:
            wp.load_module(ipm_kernel.module, device=wp_device)  # compile once, before the threads launch
            bounds = [B * i // n_chunks for i in range(n_chunks + 1)]
            for f in [_pool(n_chunks).submit(launch, lo, hi) for lo, hi in zip(bounds[:-1], bounds[1:])]:
                f.result()
        else:
            launch(0, B)
        rows, vs, ys, K, converged, iterations, rel_gap = scratch
        out = lambda x: x.clone(memory_format=torch.contiguous_format)  # noqa: E731
        return IPMResult(out(vs[:, V]), out(ys[:, S]), out(rows[:, T]), out(rows[:, LAM]), converged.bool(),
                         iterations.long(), out(rel_gap))
