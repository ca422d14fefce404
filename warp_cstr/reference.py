"""Independent implementations of the plant: plain-PyTorch RK4 (same scheme as the Warp kernel, used by the
tests and the benchmark) and a tight-tolerance scipy reference."""
from __future__ import annotations

import numpy as np
import torch

from . import constants as C
from .processes import get_process


def cstr_rhs(x, rho, F, params=None):
    """dx/dt of SPEC section 1 for x = (c, T) along the last axis; works on torch tensors and numpy arrays (rho
    and F: numbers or arrays of x's batch shape). params: the plant parameters (V, k, N, T_f, T_c, alpha_c) along
    the last axis, one row per state or one for all (default: the nominal ones). The CSTR process's own definition
    (warp_cstr/processes/cstr.py)."""
    process = get_process("cstr")
    return process.rhs_array(x, None, params, inputs=[rho, F])


def integrate_torch(x: torch.Tensor, u: torch.Tensor, substeps: int, params=None, process=None) -> torch.Tensor:
    """The Warp kernel's scheme in plain PyTorch: [N, n_x], [N, n_u] (and parameter rows [N, n_p]) ->
    [N, 4, n_x] (default process: the CSTR)."""
    process = process or get_process()
    inputs = [u[:, j] for j in range(process.n_u)]  # split once: each input's gradient sums in one place
    f = lambda state: process.rhs_array(state, None, params, inputs=inputs)  # noqa: E731
    h = C.DT_QUARTER / substeps
    out = []
    for _q in range(C.N_QUARTERS):
        for _s in range(substeps):
            k1 = f(x)
            k2 = f(x + 0.5 * h * k1)
            k3 = f(x + 0.5 * h * k2)
            k4 = f(x + h * k3)
            x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        out.append(x)
    return torch.stack(out, 1)


def integrate_scipy(x: np.ndarray, u: np.ndarray, rtol: float = 1e-10, atol: float = 1e-13,
                    params=None) -> np.ndarray:
    """Tight-tolerance reference (solve_ivp, DOP853): [N, 2], [N, 2] (and parameter rows [N, 6]) -> [N, 4, 2]."""
    from scipy.integrate import solve_ivp

    t_eval = C.DT_QUARTER * np.arange(1, C.N_QUARTERS + 1)
    out = np.empty((len(x), C.N_QUARTERS, 2))
    rows = np.broadcast_to(C.NOMINAL_PARAMETERS if params is None else np.asarray(params, float), (len(x), 6))
    for i, (xi, ui, pi) in enumerate(zip(np.asarray(x, float), np.asarray(u, float), rows)):
        sol = solve_ivp(lambda _t, y: cstr_rhs(y, ui[0], ui[1], pi), (0.0, C.DT_CTRL), xi, method="DOP853",
                        t_eval=t_eval, rtol=rtol, atol=atol)
        out[i] = sol.y.T
    return out
