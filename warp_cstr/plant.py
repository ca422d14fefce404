"""The Warp kernel of a process (the CSTR of SPEC section 1 by default) and its bridge to torch.

One thread integrates one environment over one control step (1 h, zero-order hold) with explicit RK4 on the
process's Warp right-hand side (:class:`warp_cstr.process.Process`) and a static number of substeps per 15 minutes,
writing the state at the four quarter-hour points. The loops are unrolled (``wp.static``) so that Warp's adjoint is
exact. Each environment has its own plant parameters (a row of the process's parameters, for the CSTR ``V, k, N,
T_f, T_c, alpha_c``, the nominal ones by default), so that a batch can hold mismatched plants. The generic kernel
gives the CSTR bit for bit what its own kernel gave (tests/test_processes.py).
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
from .process import Process, WarpTypes
from .processes import get_process

# RK4 substeps per 15 minutes. Measured error after one hour against solve_ivp (rtol 1e-10), states within
# 1.2x the bounds, controls within bounds: see docs/plant.md and benchmarks/plant_error.py.
DEFAULT_SUBSTEPS = 4
# Warp unrolls a static loop only up to wp.config.max_unroll (16) iterations; beyond that the adjoint of the
# loop-carried state would be wrong. More substeps (a stiff process's) run as two nested unrolled loops, so a count
# above 16 must be a product of two numbers up to 16 (32 = 2 x 16).
UNROLL = 16
MAX_SUBSTEPS = UNROLL * UNROLL
N_PARAMETERS = len(C.PLANT_PARAMETERS)  # a row of the CSTR's plant parameters per environment

_SCALARS = {torch.float32: wp.float32, torch.float64: wp.float64}


@functools.lru_cache(maxsize=None)
def warp_types(process: Process, scalar) -> WarpTypes:
    """The process's vector types for one scalar type (made once: Warp matches types by identity)."""
    vector = lambda n: wp.types.vector(length=n, dtype=scalar)  # noqa: E731
    return WarpTypes(scalar, vector(process.n_x), vector(process.n_u), vector(process.n_p))


@functools.lru_cache(maxsize=None)
def _kernel(process: Process, scalar, substeps: int):
    """Build (once per process, dtype and substep count) the kernel integrating one control step of `process`:
    one thread per environment, RK4 on the process's Warp right-hand side, the state written at every quarter
    hour."""
    t = warp_types(process, scalar)
    vec_x, vec_u, vec_p = t.vec_x, t.vec_u, t.vec_p
    rhs = process.warp_rhs(t)
    # Computed here, in Python double precision: arithmetic on Python numbers inside a kernel runs in float32
    # (Warp's default literal type), even in a float64 kernel.
    h_sub = C.DT_QUARTER / substeps
    outer, inner = unrolled_loops(substeps)

    @wp.func
    def rk4_step(x: vec_x, u: vec_u, p: vec_p, h: scalar) -> vec_x:
        k1 = rhs(x, u, p)
        k2 = rhs(x + (h * scalar(0.5)) * k1, u, p)
        k3 = rhs(x + (h * scalar(0.5)) * k2, u, p)
        k4 = rhs(x + h * k3, u, p)
        return x + (h / scalar(6.0)) * (k1 + scalar(2.0) * k2 + scalar(2.0) * k3 + k4)

    @wp.kernel(module="unique")
    def integrate_control_step(
        x0: wp.array(dtype=vec_x), u: wp.array(dtype=vec_u), params: wp.array(dtype=vec_p),
        out: wp.array2d(dtype=vec_x)
    ):
        i = wp.tid()
        h = scalar(h_sub)
        ui = u[i]
        p = params[i]
        x = x0[i]
        for q in range(wp.static(C.N_QUARTERS)):
            for _o in range(wp.static(outer)):
                for _s in range(wp.static(inner)):
                    x = rk4_step(x, ui, p, h)
            out[i, q] = x

    return integrate_control_step


@functools.lru_cache(maxsize=None)
def _rhs_kernel(process: Process, scalar):
    """A kernel that evaluates the process's Warp right-hand side once per row (for checks against its other
    definition)."""
    t = warp_types(process, scalar)
    rhs = process.warp_rhs(t)

    @wp.kernel(module="unique")
    def evaluate(x: wp.array(dtype=t.vec_x), u: wp.array(dtype=t.vec_u), params: wp.array(dtype=t.vec_p),
                 out: wp.array(dtype=t.vec_x)):
        i = wp.tid()
        out[i] = rhs(x[i], u[i], params[i])

    return evaluate


def warp_rhs(x: torch.Tensor, u: torch.Tensor, params: Optional[torch.Tensor] = None,
             process: Optional[Process] = None) -> torch.Tensor:
    """dx/dt [N, n_x] of the process's Warp function at physical states, inputs and parameter rows (default
    nominal); not differentiable (the plant's gradients come from :func:`integrate`)."""
    process = process or get_process()
    init()
    _check_inputs(x, u, process)
    params = nominal_parameters(x.shape[0], x.dtype, x.device, process) if params is None else params
    rows = kernel_parameters(params, x.dtype, process)
    t = warp_types(process, _SCALARS[x.dtype])
    out = torch.empty_like(x)
    wrap = lambda v, d: wp.from_torch(v.detach().contiguous(), dtype=d)  # noqa: E731
    wp.launch(_rhs_kernel(process, t.scalar), dim=x.shape[0],
              inputs=[wrap(x, t.vec_x), wrap(u, t.vec_u), wrap(rows, t.vec_p)], outputs=[wrap(out, t.vec_x)],
              device=wp.device_from_torch(x.device))
    return out


def kernel_parameters(params: torch.Tensor, dtype: torch.dtype, process: Process = None) -> torch.Tensor:
    """Physical parameter rows [N, n_p] -> the kernel's rows (the process's kernel_parameters; the CSTR's have
    1 / V in place of V), made in float64 and then cast, so that the nominal rows equal the constants the kernel
    once had built in."""
    process = process or get_process()
    rows = params.to(torch.float64).clone()
    if process.kernel_parameters is not None:
        rows = process.kernel_parameters(rows)
    return rows.to(dtype)


def nominal_parameters(n: int, dtype=torch.float64, device="cpu", process: Process = None) -> torch.Tensor:
    """[n, n_p] rows of the process's nominal parameters (physical values; the CSTR's: SPEC 1)."""
    process = process or get_process()
    return torch.tensor(process.nominal, dtype=dtype, device=device).expand(n, process.n_p).clone()


@functools.lru_cache(maxsize=16)
def _nominal_kernel_parameters(n: int, dtype: torch.dtype, device: torch.device, process: Process) -> torch.Tensor:
    """The kernel's nominal rows, made once per batch size, dtype, device and process (the kernel only reads
    them): no new tensor, and on a GPU no host-to-device copy, per call."""
    return kernel_parameters(nominal_parameters(n, device=device, process=process), dtype, process)


def check_parameters(params: torch.Tensor, n: int, process: Process = None) -> None:
    """Parameter rows must be a finite [n, n_p] tensor, each parameter of its nominal value's sign (SPEC 1's CSTR
    parameters are all positive; the van de Vusse's exothermic heats of reaction are negative)."""
    process = process or get_process()
    if not isinstance(params, torch.Tensor):
        raise TypeError(f"integrate: params must be a torch.Tensor, got {type(params).__name__}")
    if tuple(params.shape) != (n, process.n_p):
        raise ValueError(f"integrate: params must have shape [{n}, {process.n_p}] (one row of "
                         f"{', '.join(process.parameters)} per environment), got {list(params.shape)}")
    if not torch.isfinite(params).all():
        raise ValueError("integrate: params must be finite (found NaN or inf)")
    sign = torch.tensor([1.0 if v > 0 else -1.0 for v in process.nominal], dtype=params.dtype, device=params.device)
    if not (params * sign > 0).all():
        bad = sorted({process.parameters[j] for j in (params * sign <= 0).nonzero()[:, 1].tolist()})
        raise ValueError(f"integrate: a plant parameter must keep its nominal value's sign (and not be 0), got "
                         f"otherwise for {', '.join(bad)}")


def _check_inputs(x: torch.Tensor, u: torch.Tensor, process: Process) -> None:
    for name, t, n in (("x", x, process.n_x), ("u", u, process.n_u)):
        if not isinstance(t, torch.Tensor):
            raise TypeError(f"integrate: {name} must be a torch.Tensor, got {type(t).__name__}")
        if t.ndim != 2 or t.shape[1] != n:
            raise ValueError(f"integrate: {name} must have shape [N, {n}], got {list(t.shape)}")
        if t.dtype not in _SCALARS:
            raise TypeError(f"integrate: {name} must be float32 or float64, got {t.dtype}")
    if x.shape[0] != u.shape[0]:
        raise ValueError(f"integrate: x and u must have the same batch size, got {x.shape[0]} and {u.shape[0]}")
    if x.dtype != u.dtype or x.device != u.device:
        raise ValueError(f"integrate: x and u must share dtype and device, got {x.dtype}/{x.device} "
                         f"and {u.dtype}/{u.device}")
    if not (torch.isfinite(x).all() and torch.isfinite(u).all()):
        raise ValueError("integrate: x and u must be finite (found NaN or inf)")


def _wrap(t: torch.Tensor, dtype):
    # Own, zeroed gradient buffers so that tape.zero() never touches a tensor the caller holds.
    return wp.from_torch(t, dtype=dtype, requires_grad=True, grad=torch.zeros_like(t))


class IntegrateFunction(torch.autograd.Function):
    """x [N, 2], u [N, 2] (physical units), the kernel's parameter rows [N, 6] -> states at the quarter hours
    [N, 4, 2], via a recorded wp.Tape (no gradient with respect to the parameters)."""

    @staticmethod
    def forward(ctx, x: torch.Tensor, u: torch.Tensor, substeps: int, params: torch.Tensor, process: Process):
        scalar = _SCALARS[x.dtype]
        kernel, t = _kernel(process, scalar, substeps), warp_types(process, scalar)
        device = wp.device_from_torch(x.device)
        out = torch.empty((x.shape[0], C.N_QUARTERS, process.n_x), dtype=x.dtype, device=x.device)
        params_w = wp.from_torch(params.detach().to(x.dtype).contiguous(), dtype=t.vec_p, return_ctype=True)
        if not (x.requires_grad or u.requires_grad):
            # No backward will come: launch on views of the inputs, no tape, no gradient buffers.
            args = [wp.from_torch(v.detach().contiguous(), dtype=d, return_ctype=True)
                    for v, d in ((x, t.vec_x), (u, t.vec_u))]
            wp.launch(kernel, dim=x.shape[0], inputs=[*args, params_w],
                      outputs=[wp.from_torch(out, dtype=t.vec_x, return_ctype=True)], device=device)
            return out
        # Private copies of the inputs: the tape replays them in backward, whatever the caller does meanwhile.
        x_w, u_w = (_wrap(v.detach().contiguous().clone(), d) for v, d in ((x, t.vec_x), (u, t.vec_u)))
        # The tape writes a private buffer: a Warp array kept on ctx that wrapped the returned tensor would make a
        # reference cycle (output -> grad_fn -> ctx -> array -> output) that is never freed.
        out_w = _wrap(torch.empty_like(out), t.vec_x)
        params_w = wp.from_torch(params.detach().to(x.dtype).contiguous().clone(), dtype=t.vec_p)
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
        ctx.tape.backward(grads={out_w: wp.from_torch(grad_out.contiguous(), dtype=out_w.dtype)})
        grad_x = wp.to_torch(x_w.grad).clone()
        grad_u = wp.to_torch(u_w.grad).clone()
        return grad_x, grad_u, None, None, None


def integrate(x: torch.Tensor, u: torch.Tensor, substeps: Optional[int] = None,
              params: Optional[torch.Tensor] = None, process: Optional[Process] = None) -> torch.Tensor:
    """Simulate one control step (1 h) of a process with Warp (default the CSTR).

    Args:
        x: [N, n_x] states in physical units (the CSTR's: c, T).
        u: [N, n_u] inputs in physical units, held for the hour (the CSTR's: rho, F).
        substeps: RK4 substeps per 15 minutes (default: the process's, the CSTR's :data:`DEFAULT_SUBSTEPS`).
        params: [N, n_p] plant parameters per environment (physical values, positive; the CSTR's: V, k, N, T_f,
            T_c, alpha_c); default the nominal ones. Not differentiated.
        process: the process (default: the registry's default, the CSTR).

    Returns:
        [N, 4, n_x] states at 15, 30, 45 and 60 minutes; ``[:, -1]`` is the state after the hour.
        Differentiable with respect to ``x`` and ``u``.
    """
    process = process or get_process()
    _check_inputs(x, u, process)
    substeps = process.substeps if substeps is None else int(substeps)
    check_substeps(substeps)
    if params is not None:
        check_parameters(params, x.shape[0], process)
    return integrate_unchecked(x, u, substeps, None if params is None else kernel_parameters(params, x.dtype, process),
                               process)


def check_substeps(substeps: int, who: str = "integrate") -> None:
    if not isinstance(substeps, int) or not 1 <= substeps <= MAX_SUBSTEPS:
        raise ValueError(f"{who}: substeps must be an integer in 1..{MAX_SUBSTEPS}, got {substeps!r}")
    unrolled_loops(substeps, who)


def unrolled_loops(substeps: int, who: str = "integrate") -> tuple[int, int]:
    """(outer, inner) with outer * inner = substeps and inner <= UNROLL, outer as small as possible: the kernel's
    two nested static loops (outer = 1 up to 16 substeps)."""
    for outer in range(1, UNROLL + 1):
        if substeps % outer == 0 and substeps // outer <= UNROLL:
            return outer, substeps // outer
    raise ValueError(f"{who}: substeps above {UNROLL} must be a product of two integers up to {UNROLL} (Warp unrolls "
                     f"{UNROLL} at most), e.g. 24, 32 or 64; got {substeps}")


def integrate_unchecked(x: torch.Tensor, u: torch.Tensor, substeps: int,
                        kernel_params: Optional[torch.Tensor] = None, process: Optional[Process] = None) -> torch.Tensor:
    """:func:`integrate` without input validation (no device sync), for callers that validated already;
    `kernel_params` are rows of :func:`kernel_parameters` on x's device (None: nominal)."""
    init()
    process = process or get_process()
    if kernel_params is None:
        kernel_params = _nominal_kernel_parameters(x.shape[0], x.dtype, x.device, process)
    return IntegrateFunction.apply(x, u, substeps, kernel_params, process)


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
