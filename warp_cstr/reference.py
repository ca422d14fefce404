"""Independent implementations of the plant: plain-PyTorch RK4 (same scheme as the Warp kernel, used by the
tests and the benchmark) and a tight-tolerance scipy reference."""
from __future__ import annotations

import numpy as np
import torch

from . import constants as C


def cstr_rhs(x, rho, F, params=None):
    """dx/dt of SPEC section 1 for x = (c, T) along the last axis; works on torch tensors and numpy arrays.
    params: the plant parameters (V, k, N, T_f, T_c, alpha_c) along the last axis, one row per state or one for
    all (default: the nominal ones)."""
    c, T = x[..., 0], x[..., 1]
    exp = torch.exp if isinstance(x, torch.Tensor) else np.exp
    if params is None:
        V, k, N, T_f, T_c, alpha_c = C.NOMINAL_PARAMETERS
    else:
        V, k, N, T_f, T_c, alpha_c = (params[..., j] for j in range(len(C.PLANT_PARAMETERS)))
    r = c * k * exp(-N / T)
    dilution = rho * (1.0 / V)  # as in the Warp kernel, so that both round alike
    dc = (1.0 - c) * dilution - r
    dT = (T_f - T) * dilution + r - F * alpha_c * (T - T_c)
    stack = torch.stack if isinstance(x, torch.Tensor) else np.stack
    return stack([dc, dT], -1)


def integrate_torch(x: torch.Tensor, u: torch.Tensor, substeps: int, params=None) -> torch.Tensor:
    """The Warp kernel's scheme in plain PyTorch: [N, 2], [N, 2] (and parameter rows [N, 6]) -> [N, 4, 2]."""
    rho, F = u[:, 0], u[:, 1]
    h = C.DT_QUARTER / substeps
    out = []
    for _q in range(C.N_QUARTERS):
        for _s in range(substeps):
            k1 = cstr_rhs(x, rho, F, params)
            k2 = cstr_rhs(x + 0.5 * h * k1, rho, F, params)
            k3 = cstr_rhs(x + 0.5 * h * k2, rho, F, params)
            k4 = cstr_rhs(x + h * k3, rho, F, params)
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
