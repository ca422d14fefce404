"""Case-study constants and scaling (SPEC section 1).

Every number of the CSTR case study lives here; the rest of the code imports it. Names follow the SPEC:
states x = (c, T), controls u = (rho, F), storage S in hours of nominal production, time in hours.
"""
from __future__ import annotations

# --- plant parameters (SPEC 1) -------------------------------------------------------------------------
V = 20.0
k = 300.0  # 1/h
N = 5.0  # dimensionless activation energy
T_f = 0.3947
T_c = 0.3816
alpha_c = 1.95e-4
# The parameters a plant can hold per environment (warp_cstr.plant, EnvConfig.plant_factor / plant_spread), in the
# order of the kernel's parameter rows.
PLANT_PARAMETERS = ("V", "k", "N", "T_f", "T_c", "alpha_c")
NOMINAL_PARAMETERS = (V, k, N, T_f, T_c, alpha_c)

# --- steady state ----------------------------------------------------------------------------------------
c_ss = 0.1367
T_ss = 0.7293
rho_ss = 1.0
F_ss = 390.0

# --- bounds (physical units) -------------------------------------------------------------------------------
X_LB = (0.9 * c_ss, 0.8 * T_ss)  # (c, T)
X_UB = (1.1 * c_ss, 1.2 * T_ss)
U_LB = (0.8, 0.0)  # (rho, F)
U_UB = (1.2, 700.0)
S_LB = 0.0
S_UB = 6.0
V_LB = X_LB + (S_LB,)  # the constrained variables (c, T, S)
V_UB = X_UB + (S_UB,)

# --- time grid (shared by every process: warp_cstr.grid) ---------------------------------------------------
from .grid import DT_CTRL, DT_QUARTER, N_QUARTERS, PRICE_HORIZON, from_scaled, to_scaled  # noqa: E402,F401
from .grid import bound_distance as _bound_distance  # noqa: E402

X_SS = (c_ss, T_ss)
U_SS = (rho_ss, F_ss)
OBS_DIM = 2 + 1 + PRICE_HORIZON  # [c~, T~, S, p_t .. p_{t+8}]


def bound_distance(value, lb=V_LB, ub=V_UB):
    """Distance outside [lb, ub] over the range ub - lb along the last axis, zero inside (SPEC 8's violation size;
    by default of (c, T, S))."""
    return _bound_distance(value, lb, ub)


def scale_x(x):
    """Physical state (c, T) -> scaled state in [-1, 1] at the bounds."""
    return to_scaled(x, X_LB, X_UB)


def unscale_x(x_scaled):
    return from_scaled(x_scaled, X_LB, X_UB)


def scale_u(u):
    """Physical controls (rho, F) -> scaled controls; rho = 1 + 0.2 u~0, F = 350 (u~1 + 1)."""
    return to_scaled(u, U_LB, U_UB)


def unscale_u(u_scaled):
    return from_scaled(u_scaled, U_LB, U_UB)
