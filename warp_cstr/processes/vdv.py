"""The second process: the van de Vusse reactor (A -> B -> C, 2 A -> D) as a demand-response case (SPEC 10).

do-mpc's CSTR example (Klatt and Engell 1998) with its parameters; the cooling is bought as electricity by a chiller
of COP 3, the on-spec product B goes through a storage drained by a constant demand. States (c_A, c_B, T_R, T_K),
inputs (F, Q); the choices and the measurements behind them are in SPEC 10.
"""
import warp as wp

from ..process import Process, Storage, Variable, WarpTypes
from . import register

# fixed parameters (do-mpc's); the named ones below are perturbable (plant_factor, plant_spread, robustness grid)
E_AB, E_BC, E_AD = 9758.3, 9758.3, 8560.0  # activation energies over R [K]
RHO, C_P = 0.9342, 3.01  # density [kg/l], heat capacity [kJ/(kg K)] of the reacting mixture
C_PK, M_K = 2.0, 5.0  # coolant heat capacity [kJ/(kg K)] and mass [kg]
A_R, V_R = 0.215, 10.01  # jacket area [m^2], reactor volume [l]
KELVIN = 273.15
PARAMETERS = ("k0_ab", "k0_bc", "k0_ad", "H_ab", "H_bc", "H_ad", "K_w", "T_in", "c_A0")
NOMINAL = (1.287e12, 1.287e12, 9.043e9, 4.2, -11.0, -41.85, 4032.0, 130.0, 5.1)
COP = 3.0  # the chiller's coefficient of performance (choice, a typical one)
F_SS, Q_SS = 25.0, -5600.0  # steady-state inputs [1/h], [kJ/h] (SPEC 10)
# the fixed point at (F_SS, Q_SS), to 13 digits: a residual below 1e-8 (round-off of terms of order 1e4)
X_SS = (1.478144031773, 0.9931386459457, 134.332975764, 127.8730274436)


def rhs(x, u, p, exp):
    """dx/dt of SPEC 10 on components: x = (c_A, c_B, T_R, T_K), u = (F, Q), p = PARAMETERS."""
    c_A, c_B, T_R, T_K = x
    F, Q = u
    k0_ab, k0_bc, k0_ad, H_ab, H_bc, H_ad, K_w, T_in, c_A0 = p
    inv_T = 1.0 / (T_R + KELVIN)
    k_1 = k0_ab * exp(-E_AB * inv_T)
    k_2 = k0_bc * exp(-E_BC * inv_T)
    k_3 = k0_ad * exp(-E_AD * inv_T)
    r_1, r_2, r_3 = k_1 * c_A, k_2 * c_B, k_3 * (c_A * c_A)
    exchange = K_w * A_R * (T_K - T_R)  # heat from the jacket into the reactor [kJ/h]
    return [F * (c_A0 - c_A) - r_1 - r_3,
            r_1 - r_2 - F * c_B,
            F * (T_in - T_R) - (r_1 * H_ab + r_2 * H_bc + r_3 * H_ad) * (1.0 / (RHO * C_P))
            + exchange * (1.0 / (RHO * C_P * V_R)),
            (Q - exchange) * (1.0 / (M_K * C_PK))]


def warp_rhs(t: WarpTypes):
    # (no `from __future__ import annotations` in a module of Warp functions: Warp reads the annotations as types)
    scalar, vec_x, vec_u, vec_p = t.scalar, t.vec_x, t.vec_u, t.vec_p
    # Python doubles folded here: a Python number inside a kernel would be a float32 literal
    kelvin, e_ab, e_bc, e_ad = scalar(KELVIN), scalar(E_AB), scalar(E_BC), scalar(E_AD)
    inv_rho_cp, inv_rho_cp_v, inv_mk_cpk, a_r = (scalar(1.0 / (RHO * C_P)), scalar(1.0 / (RHO * C_P * V_R)),
                                                 scalar(1.0 / (M_K * C_PK)), scalar(A_R))

    @wp.func
    def vdv_rhs(x: vec_x, u: vec_u, p: vec_p) -> vec_x:
        inv_T = scalar(1.0) / (x[2] + kelvin)
        r_1 = p[0] * wp.exp(-e_ab * inv_T) * x[0]
        r_2 = p[1] * wp.exp(-e_bc * inv_T) * x[1]
        r_3 = p[2] * wp.exp(-e_ad * inv_T) * (x[0] * x[0])
        exchange = p[6] * a_r * (x[3] - x[2])
        dc_A = u[0] * (p[8] - x[0]) - r_1 - r_3
        dc_B = r_1 - r_2 - u[0] * x[1]
        dT_R = u[0] * (p[7] - x[2]) - (r_1 * p[3] + r_2 * p[4] + r_3 * p[5]) * inv_rho_cp + exchange * inv_rho_cp_v
        dT_K = (u[1] - exchange) * inv_mk_cpk
        return vec_x(dc_A, dc_B, dT_R, dT_K)

    return vdv_rhs


VDV = register(Process(
    name="vdv",
    description="van de Vusse reactor with price-following cooling and a product storage (do-mpc's CSTR; SPEC 10)",
    states=(Variable("c_A", "mol/l", 0.5, 2.5, "concentration of A (scaling only)"),
            Variable("c_B", "mol/l", 0.8, 1.2, "concentration of the product B (quality: c_B >= 0.8)"),
            Variable("T_R", "degC", 125.0, 135.0, "reactor temperature (safety: T_R <= 135)"),
            Variable("T_K", "degC", 95.0, 140.0, "jacket temperature (scaling only)")),
    inputs=(Variable("F", "1/h", 10.0, 40.0, "feed rate over the reactor volume"),
            Variable("Q", "kJ/h", -8500.0, 0.0, "heat into the jacket (negative: removed by the chiller)")),
    x_ss=X_SS, u_ss=(F_SS, Q_SS),
    parameters=PARAMETERS, nominal=NOMINAL,
    rhs=rhs, warp_rhs=warp_rhs,
    # the chiller's electric power in W, -Q / (3.6 COP): an hour at p EUR/MWh costs p P micro-euros
    price_weights=(0.0, -1.0 / (3.6 * COP)),
    # on-spec product in hours of demand: dS/dt = F / F_ss - 1 (the CSTR's bounds and target)
    storage=Storage("S", "h", 0.0, 6.0, terminal_target=1.0, rates=(1.0 / F_SS, 0.0), demand=1.0),
    constrained=("c_B", "T_R"),
    substeps=32,
))
