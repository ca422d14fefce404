"""A third process for the plug-in tests (issue 36): a heated water tank whose electric heater follows the prices.
Defined here, outside the package, as a user would define their own: one state, one input, no storage (the tank's
heat is the storage). Importing this module registers it as "heated_tank".

    dT/dt = (T_in - T) / tau + Q / C_th        T [degC], Q [kW] bought at the electricity price

With tau = 2 h, C_th = 0.4 kWh/K and T_in = 20 degC, the steady state at Q = 8 kW is T = 60 degC.
"""
import warp as wp

from warp_cstr.process import Process, Variable, WarpTypes
from warp_cstr.processes import get_process, names, register


def rhs(x, u, p, exp):
    (T,), (Q,), (tau, C_th, T_in) = x, u, p
    return [(T_in - T) / tau + Q / C_th]


def warp_rhs(t: WarpTypes):
    vec_x, vec_u, vec_p = t.vec_x, t.vec_u, t.vec_p

    @wp.func
    def tank_rhs(x: vec_x, u: vec_u, p: vec_p) -> vec_x:
        return vec_x((p[2] - x[0]) / p[0] + u[0] / p[1])

    return tank_rhs


HEATED_TANK = Process(
    name="heated_tank",
    description="a heated water tank whose heater follows electricity prices (the plug-in test's toy)",
    states=(Variable("T", "degC", 55.0, 65.0, "water temperature"),),
    inputs=(Variable("Q", "kW", 0.0, 16.0, "heating power"),),
    x_ss=(60.0,), u_ss=(8.0,),
    parameters=("tau", "C_th", "T_in"), nominal=(2.0, 0.4, 20.0),
    rhs=rhs, warp_rhs=warp_rhs,
    price_weights=(1e-3,),  # kW -> MW: cost in EUR per hour at a price in EUR/MWh
)
if "heated_tank" not in names() or get_process("heated_tank") is not HEATED_TANK:
    register(HEATED_TANK, replace=True)
