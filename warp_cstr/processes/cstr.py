"""The case study: a CSTR whose coolant flow follows electricity prices, with a product storage (SPEC 1 and 3).

States (c, T), inputs (rho, F), storage S in hours of nominal production; the numbers are those of
:mod:`warp_cstr.constants` (SPEC 1).
"""
import warp as wp

from .. import constants as C
from ..process import Process, Storage, Variable, WarpTypes
from . import register


def rhs(x, u, p, exp):
    """dx/dt of SPEC 1 on components: x = (c, T), u = (rho, F), p = (V, k, N, T_f, T_c, alpha_c)."""
    c, T = x
    rho, F = u
    V, k, N, T_f, T_c, alpha_c = p
    r = c * k * exp(-N / T)
    dilution = rho * (1.0 / V)  # a product, as in the Warp kernel, so that both round alike
    return [(1.0 - c) * dilution - r, (T_f - T) * dilution + r - F * alpha_c * (T - T_c)]


def casadi_rhs(x, u, p, exp):
    """rhs() as the NMPC has always written it ((1 - c) rho / V: a division, associated left to right), so that the
    NMPC's committed results stay bit for bit; it agrees with rhs() to round-off (tests/test_processes.py)."""
    c, T = x
    rho, F = u
    V, k, N, T_f, T_c, alpha_c = p
    r = c * k * exp(-N / T)
    return [(1 - c) * rho / V - r, (T_f - T) * rho / V + r - F * alpha_c * (T - T_c)]


def warp_rhs(t: WarpTypes):
    # (no `from __future__ import annotations` in a module of Warp functions: Warp reads the annotations as types)
    scalar, vec_x, vec_u, vec_p = t.scalar, t.vec_x, t.vec_u, t.vec_p

    @wp.func
    def cstr_rhs(x: vec_x, u: vec_u, p: vec_p) -> vec_x:
        # p = (1 / V, k, N, T_f, T_c, alpha_c) (kernel_parameters): the dilution rho / V as a product
        r = x[0] * p[1] * wp.exp(-p[2] / x[1])
        dilution = u[0] * p[0]
        dc = (scalar(1.0) - x[0]) * dilution - r
        dT = (p[3] - x[1]) * dilution + r - u[1] * p[5] * (x[1] - p[4])
        return vec_x(dc, dT)

    return cstr_rhs


def kernel_parameters(rows):
    """Physical rows (V, k, N, T_f, T_c, alpha_c) -> the kernel's (1 / V in place of V), in the rows' dtype."""
    rows = rows.clone()
    rows[:, 0] = 1.0 / rows[:, 0]
    return rows


CSTR = register(Process(
    name="cstr",
    description="CSTR with price-following coolant flow and a product storage (Mayfrank et al.; SPEC 1)",
    states=(Variable("c", "-", C.X_LB[0], C.X_UB[0], "product concentration"),
            Variable("T", "-", C.X_LB[1], C.X_UB[1], "reactor temperature")),
    inputs=(Variable("rho", "-", C.U_LB[0], C.U_UB[0], "production rate"),
            Variable("F", "-", C.U_LB[1], C.U_UB[1], "coolant flow")),
    x_ss=C.X_SS, u_ss=C.U_SS,
    parameters=C.PLANT_PARAMETERS, nominal=C.NOMINAL_PARAMETERS,
    rhs=rhs, warp_rhs=warp_rhs, casadi_rhs=casadi_rhs,
    price_weights=(0.0, 1.0),
    # S in hours of nominal production: dS/dt = rho / rho_ss - 1 (SPEC 3)
    storage=Storage("S", "h", C.S_LB, C.S_UB, terminal_target=1.0, rates=(1.0 / C.rho_ss, 0.0), demand=1.0),
    kernel_parameters=kernel_parameters,
))
