"""Warp kernels for the CSTR (SPEC section 1) and their bridge to torch.

One thread integrates one environment over one control step (1 h, zero-order hold) with explicit RK4 and a
static number of substeps per 15 minutes, writing the state at the four quarter-hour points. The loops are
unrolled (``wp.static``) so that Warp's adjoint is exact. Each environment has its own plant parameters (a row of
``V, k, N, T_f, T_c, alpha_c``, the nominal ones of SPEC 1 by default), so that a batch can hold mismatched plants.
"""
import contextlib
import functools
import os
import sys
import tempfile
from typing import Optional

import torch
import warp as wp

from . import constants as C

# RK4 substeps per 15 minutes. Measured error after one hour against solve_ivp (rtol 1e-10), states within
# 1.2x the bounds, controls within bounds: see docs/plant.md and benchmarks/plant_error.py.
DEFAULT_SUBSTEPS = 4
# Warp unrolls a static loop only up to wp.config.max_unroll (16) iterations; beyond that the adjoint of the
# loop-carried state would be wrong, so larger counts are refused.
MAX_SUBSTEPS = 16
N_PARAMETERS = len(C.PLANT_PARAMETERS)  # a row of plant parameters per environment

_SCALARS = {torch.float32: wp.float32, torch.float64: wp.float64}


@functools.lru_cache(maxsize=None)
def _kernel(scalar, substeps: int):
    """Build (once per dtype and substep count) the kernel integrating one control step."""
    vec2 = wp.types.vector(length=2, dtype=scalar)
    vec6 = wp.types.vector(length=N_PARAMETERS, dtype=scalar)
    # Computed here, in Python double precision: arithmetic on Python numbers inside a kernel runs in float32
    # (Warp's default literal type), even in a float64 kernel.
    h_sub = C.DT_QUARTER / substeps

    @wp.func
    def cstr_rhs(x: vec2, rho: scalar, F: scalar, p: vec6) -> vec2:
        # p = (1 / V, k, N, T_f, T_c, alpha_c) (kernel_parameters); reaction rate c * k * exp(-N / T); dilution
        # rho / V as a product (one division per evaluation)
        r = x[0] * p[1] * wp.exp(-p[2] / x[1])
        dilution = rho * p[0]
        dc = (scalar(1.0) - x[0]) * dilution - r
        dT = (p[3] - x[1]) * dilution + r - F * p[5] * (x[1] - p[4])
        return vec2(dc, dT)

    @wp.func
    def rk4_step(x: vec2, rho: scalar, F: scalar, p: vec6, h: scalar) -> vec2:
        k1 = cstr_rhs(x, rho, F, p)
        k2 = cstr_rhs(x + (h * scalar(0.5)) * k1, rho, F, p)
        k3 = cstr_rhs(x + (h * scalar(0.5)) * k2, rho, F, p)
        k4 = cstr_rhs(x + h * k3, rho, F, p)
        return x + (h / scalar(6.0)) * (k1 + scalar(2.0) * k2 + scalar(2.0) * k3 + k4)

    @wp.kernel(module="unique")
    def integrate_control_step(
        x0: wp.array2d(dtype=scalar), u: wp.array2d(dtype=scalar), params: wp.array2d(dtype=scalar),
        out: wp.array3d(dtype=scalar)
    ):
        i = wp.tid()
        h = scalar(h_sub)
        rho = u[i, 0]
        F = u[i, 1]
        p = vec6(params[i, 0], params[i, 1], params[i, 2], params[i, 3], params[i, 4], params[i, 5])
        x = vec2(x0[i, 0], x0[i, 1])
        for q in range(wp.static(C.N_QUARTERS)):
            for _s in range(wp.static(substeps)):
                x = rk4_step(x, rho, F, p, h)
            out[i, q, 0] = x[0]
            out[i, q, 1] = x[1]

    return integrate_control_step


def kernel_parameters(params: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
    """Physical parameter rows [N, 6] (V, k, N, T_f, T_c, alpha_c) -> the kernel's rows (1 / V in place of V), made
    in float64 and then cast, so that the nominal rows equal the constants the kernel once had built in."""
    rows = params.to(torch.float64).clone()
    rows[:, 0] = 1.0 / rows[:, 0]
    return rows.to(dtype)


def nominal_parameters(n: int, dtype=torch.float64, device="cpu") -> torch.Tensor:
    """[n, 6] rows of the nominal parameters of SPEC 1 (physical values)."""
    return torch.tensor(C.NOMINAL_PARAMETERS, dtype=dtype, device=device).expand(n, N_PARAMETERS).clone()


@functools.lru_cache(maxsize=16)
def _nominal_kernel_parameters(n: int, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    """The kernel's nominal rows, made once per batch size, dtype and device (the kernel only reads them): no new
    tensor, and on a GPU no host-to-device copy, per call."""
    return kernel_parameters(nominal_parameters(n, device=device), dtype)


def check_parameters(params: torch.Tensor, n: int) -> None:
    """Parameter rows must be a finite, positive [n, 6] tensor (every parameter of SPEC 1 is positive)."""
    if not isinstance(params, torch.Tensor):
        raise TypeError(f"integrate: params must be a torch.Tensor, got {type(params).__name__}")
    if tuple(params.shape) != (n, N_PARAMETERS):
        raise ValueError(f"integrate: params must have shape [{n}, {N_PARAMETERS}] (one row of "
                         f"{', '.join(C.PLANT_PARAMETERS)} per environment), got {list(params.shape)}")
    if not torch.isfinite(params).all():
        raise ValueError("integrate: params must be finite (found NaN or inf)")
    if not (params > 0).all():
        bad = sorted({C.PLANT_PARAMETERS[j] for j in (params <= 0).nonzero()[:, 1].tolist()})
        raise ValueError(f"integrate: plant parameters must be positive, got a value <= 0 of {', '.join(bad)}")


def _check_inputs(x: torch.Tensor, u: torch.Tensor) -> None:
    for name, t in (("x", x), ("u", u)):
        if not isinstance(t, torch.Tensor):
            raise TypeError(f"integrate: {name} must be a torch.Tensor, got {type(t).__name__}")
        if t.ndim != 2 or t.shape[1] != 2:
            raise ValueError(f"integrate: {name} must have shape [N, 2], got {list(t.shape)}")
        if t.dtype not in _SCALARS:
            raise TypeError(f"integrate: {name} must be float32 or float64, got {t.dtype}")
    if x.shape[0] != u.shape[0]:
        raise ValueError(f"integrate: x and u must have the same batch size, got {x.shape[0]} and {u.shape[0]}")
    if x.dtype != u.dtype or x.device != u.device:
        raise ValueError(f"integrate: x and u must share dtype and device, got {x.dtype}/{x.device} "
                         f"and {u.dtype}/{u.device}")
    if not (torch.isfinite(x).all() and torch.isfinite(u).all()):
        raise ValueError("integrate: x and u must be finite (found NaN or inf)")


def _wrap(t: torch.Tensor):
    # Own, zeroed gradient buffers so that tape.zero() never touches a tensor the caller holds.
    return wp.from_torch(t, requires_grad=True, grad=torch.zeros_like(t))


class IntegrateFunction(torch.autograd.Function):
    """x [N, 2], u [N, 2] (physical units), the kernel's parameter rows [N, 6] -> states at the quarter hours
    [N, 4, 2], via a recorded wp.Tape (no gradient with respect to the parameters)."""

    @staticmethod
    def forward(ctx, x: torch.Tensor, u: torch.Tensor, substeps: int, params: torch.Tensor):
        kernel = _kernel(_SCALARS[x.dtype], substeps)
        device = wp.device_from_torch(x.device)
        out = torch.empty((x.shape[0], C.N_QUARTERS, 2), dtype=x.dtype, device=x.device)
        params_w = wp.from_torch(params.detach().to(x.dtype).contiguous(), return_ctype=True)
        if not (x.requires_grad or u.requires_grad):
            # No backward will come: launch on views of the inputs, no tape, no gradient buffers.
            args = [wp.from_torch(t.detach().contiguous(), return_ctype=True) for t in (x, u)]
            wp.launch(kernel, dim=x.shape[0], inputs=[*args, params_w], outputs=[wp.from_torch(out, return_ctype=True)],
                      device=device)
            return out
        # Private copies of the inputs: the tape replays them in backward, whatever the caller does meanwhile.
        x_w, u_w = (_wrap(t.detach().contiguous().clone()) for t in (x, u))
        # The tape writes a private buffer: a Warp array kept on ctx that wrapped the returned tensor would make a
        # reference cycle (output -> grad_fn -> ctx -> array -> output) that is never freed.
        out_w = _wrap(torch.empty_like(out))
        params_w = wp.from_torch(params.detach().to(x.dtype).contiguous().clone())
        tape = wp.Tape()
        with tape:
            wp.launch(kernel, dim=x.shape[0], inputs=[x_w, u_w, params_w], outputs=[out_w], device=device)
        ctx.tape, ctx.arrays = tape, (x_w, u_w, params_w, out_w)
        out.copy_(wp.to_torch(out_w))
        return out

    @staticmethod
    def backward(ctx, grad_out: torch.Tensor):
        x_w, u_w, _, out_w = ctx.arrays
        ctx.tape.zero()  # repeated backward calls (retain_graph) must not accumulate
        ctx.tape.backward(grads={out_w: wp.from_torch(grad_out.contiguous())})
        grad_x = wp.to_torch(x_w.grad).clone()
        grad_u = wp.to_torch(u_w.grad).clone()
        return grad_x, grad_u, None, None


def integrate(x: torch.Tensor, u: torch.Tensor, substeps: Optional[int] = None,
              params: Optional[torch.Tensor] = None) -> torch.Tensor:
    """Simulate one control step (1 h) of the CSTR with Warp.

    Args:
        x: [N, 2] states (c, T) in physical units.
        u: [N, 2] controls (rho, F) in physical units, held for the hour.
        substeps: RK4 substeps per 15 minutes (default :data:`DEFAULT_SUBSTEPS`).
        params: [N, 6] plant parameters per environment (V, k, N, T_f, T_c, alpha_c; physical values, positive);
            default the nominal ones of SPEC 1. Not differentiated.

    Returns:
        [N, 4, 2] states at 15, 30, 45 and 60 minutes; ``[:, -1]`` is the state after the hour.
        Differentiable with respect to ``x`` and ``u``.
    """
    _check_inputs(x, u)
    substeps = DEFAULT_SUBSTEPS if substeps is None else int(substeps)
    check_substeps(substeps)
    if params is not None:
        check_parameters(params, x.shape[0])
    return integrate_unchecked(x, u, substeps, None if params is None else kernel_parameters(params, x.dtype))


def check_substeps(substeps: int) -> None:
    if not 1 <= substeps <= MAX_SUBSTEPS:
        raise ValueError(f"integrate: substeps must be in 1..{MAX_SUBSTEPS}, got {substeps}")


def integrate_unchecked(x: torch.Tensor, u: torch.Tensor, substeps: int,
                        kernel_params: Optional[torch.Tensor] = None) -> torch.Tensor:
    """:func:`integrate` without input validation (no device sync), for callers that validated already;
    `kernel_params` are rows of :func:`kernel_parameters` on x's device (None: nominal)."""
    init()
    if kernel_params is None:
        kernel_params = _nominal_kernel_parameters(x.shape[0], x.dtype, x.device)
    return IntegrateFunction.apply(x, u, substeps, kernel_params)


# What Warp's native library prints on a machine without an NVIDIA driver: expected here (the CPU is the default
# device), so not passed on.
_NO_DRIVER = "Could not find or load the NVIDIA CUDA driver"


@contextlib.contextmanager
def _filtered_native_stderr(drop: str):
    """Capture what C code writes to file descriptor 2 and pass on every line but those containing `drop`."""
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile(mode="w+b") as captured:
        os.dup2(captured.fileno(), 2)
        try:
            yield
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            captured.seek(0)
            text = captured.read().decode(errors="replace")
            kept = "".join(line for line in text.splitlines(keepends=True) if drop not in line)
            if kept:
                sys.stderr.write(kept)


@functools.lru_cache(maxsize=None)
def init() -> None:
    """Initialise Warp once (quietly: without its warning that a CPU-only machine has no CUDA driver); needed
    before wp.from_torch."""
    wp.config.log_level = wp.LOG_WARNING
    with _filtered_native_stderr(_NO_DRIVER):
        wp.init()
