"""The van de Vusse process (SPEC 10, issue 37) against an independent implementation: do-mpc's equations as its
example writes them, integrated by scipy; and the numbers SPEC 10 states (the steady state, the least cooling
that holds the bounds, the stiffness that sets 32 substeps)."""
import numpy as np
import pytest
import torch
from scipy.integrate import solve_ivp
from scipy.optimize import brentq, fsolve

from warp_cstr.plant import integrate
from warp_cstr.processes import get_process

VDV = get_process("vdv")


def do_mpc_rhs(x, F, Q_dot, alpha=1.0, beta=1.0):
    """do-mpc's examples/CSTR/template_model.py, term for term (its names, its association)."""
    K0_ab, K0_bc, K0_ad = 1.287e12, 1.287e12, 9.043e9
    E_A_ab, E_A_bc, E_A_ad = 9758.3, 9758.3, 8560.0
    H_R_ab, H_R_bc, H_R_ad = 4.2, -11.0, -41.85
    Rou, Cp, Cp_k, A_R, V_R, m_k, T_in, K_w, C_A0 = 0.9342, 3.01, 2.0, 0.215, 10.01, 5.0, 130.0, 4032.0, 5.1
    C_a, C_b, T_R, T_K = x
    K_1 = beta * K0_ab * np.exp((-E_A_ab) / (T_R + 273.15))
    K_2 = K0_bc * np.exp((-E_A_bc) / (T_R + 273.15))
    K_3 = K0_ad * np.exp((-alpha * E_A_ad) / (T_R + 273.15))
    T_dif = T_R - T_K
    return np.array([
        F * (C_A0 - C_a) - K_1 * C_a - K_3 * (C_a ** 2),
        -F * C_b + K_1 * C_a - K_2 * C_b,
        ((K_1 * C_a * H_R_ab + K_2 * C_b * H_R_bc + K_3 * (C_a ** 2) * H_R_ad) / (-Rou * Cp)) + F * (T_in - T_R)
        + (((K_w * A_R) * (-T_dif)) / (Rou * Cp * V_R)),
        (Q_dot + K_w * A_R * T_dif) / (m_k * Cp_k)])


def steady(F, Q):
    return fsolve(lambda x: do_mpc_rhs(x, F, Q), [1.2, 0.9, 134.0, 125.0], xtol=1e-12)


def random_hourly_inputs(hours: int, seed: int):
    g = np.random.default_rng(seed)
    return np.stack([g.uniform(10.0, 40.0, hours),
                     g.uniform(-8500.0, 0.0, hours)], 1)


def rk4_numpy(x0, inputs, substeps):
    """Explicit RK4 on do-mpc's equations, the simulator's step (h = 15 min / substeps), every quarter hour."""
    x, h, out = np.array(x0, dtype=float), 0.25 / substeps, []
    for F, Q in inputs:
        f = lambda y: do_mpc_rhs(y, F, Q)  # noqa: E731
        for _ in range(4):
            for _ in range(substeps):
                k1 = f(x)
                k2 = f(x + 0.5 * h * k1)
                k3 = f(x + 0.5 * h * k2)
                k4 = f(x + h * k3)
                x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            out.append(x)
    return np.array(out)


def warp_trajectory(x0, inputs, substeps=None):
    x = torch.tensor([x0], dtype=torch.float64)
    out = []
    for F, Q in inputs:
        quarters = integrate(x, torch.tensor([[F, Q]], dtype=torch.float64), substeps, process=VDV)
        out.append(quarters[0])
        x = quarters[:, -1]
    return torch.cat(out).numpy()


RANGE = np.array(VDV.x_ub) - np.array(VDV.x_lb)


def test_the_right_hand_side_is_do_mpcs():
    g = np.random.default_rng(0)
    for _ in range(200):
        x = np.array(VDV.x_lb) + RANGE * g.uniform(-0.2, 1.2, 4)
        F, Q = g.uniform(10, 40), g.uniform(-8500, 0)
        ours = np.array(VDV.rhs(list(x), [F, Q], list(VDV.nominal), np.exp))
        theirs = do_mpc_rhs(x, F, Q)
        np.testing.assert_allclose(ours, theirs, rtol=1e-12, atol=1e-12 * np.abs(theirs).max())


def test_the_warp_plant_follows_do_mpcs_equations_over_a_week_of_random_inputs():
    """The Warp kernel against RK4 on do-mpc's equations written out here: the same scheme and step, so what is
    left is the right-hand side's round-off (to 1e-8 of each state's range over 168 hours)."""
    inputs = random_hourly_inputs(168, seed=1)
    ours = warp_trajectory(VDV.x_ss, inputs)
    theirs = rk4_numpy(VDV.x_ss, inputs, VDV.substeps)
    err = np.abs(ours - theirs) / RANGE
    assert err.max() < 1e-8, err.max(0)


def test_32_substeps_track_a_tight_reference_integrator():
    """SPEC 10's choice: with 32 RK4 substeps per quarter hour the plant stays within 5e-5 of each state's range
    of DOP853 (rtol 1e-12) over a day of random hourly inputs; 4 (the CSTR's) diverge."""
    inputs = random_hourly_inputs(24, seed=2)
    x, ref = np.array(VDV.x_ss), []
    for F, Q in inputs:
        for _ in range(4):
            x = solve_ivp(lambda t, y: do_mpc_rhs(y, F, Q), (0.0, 0.25), x, method="DOP853", rtol=1e-12,
                          atol=1e-12).y[:, -1]
            ref.append(x)
    err = np.abs(warp_trajectory(VDV.x_ss, inputs) - np.array(ref)) / RANGE
    assert VDV.substeps == 32 and err.max() < 5e-5, err.max(0)
    x = torch.tensor([VDV.x_ss], dtype=torch.float64)  # the CSTR's 4 substeps: h |lambda| up to 7, RK4 blows up
    for F, Q in inputs:
        x = integrate(x, torch.tensor([[F, Q]], dtype=torch.float64), 4, process=VDV)[:, -1]
        if not torch.isfinite(x).all() or x.abs().max() > 1e6:
            break
    assert not torch.isfinite(x).all() or x.abs().max() > 1e6


def test_the_steady_state_of_spec_10():
    x = np.array(VDV.x_ss)
    assert VDV.u_ss == (25.0, -5600.0)
    assert np.abs(do_mpc_rhs(x, 25.0, -5600.0)).max() < 1e-8
    np.testing.assert_allclose(x, [1.47814, 0.99314, 134.333, 127.873], rtol=1e-5)
    assert 135.0 - x[2] == pytest.approx(0.667, abs=1e-3)  # the margin below the temperature limit
    assert VDV.steady_state_priced == pytest.approx(5600 / 10.8)  # the chiller's 518.5 W
    assert [v.name for v in VDV.bounded] == ["c_B", "T_R", "S"]


def least_cooling(F, T_max, c_B_min):
    """The least heat removal [kJ/h, as a negative Q] whose steady state holds T_R <= T_max and c_B >= c_B_min."""
    margin = lambda Q: min(T_max - steady(F, Q)[2], steady(F, Q)[1] - c_B_min)  # noqa: E731
    return 0.0 if margin(0.0) >= 0 else brentq(margin, -8500.0, 0.0, xtol=1e-6)


def test_why_the_temperature_limit_is_135():
    """SPEC 10's reason: at 140 degC the least cooling hardly grows with production; at 135 it does."""
    at_140 = [least_cooling(F, 140.0, 0.0) for F in (20, 40)]
    assert at_140 == pytest.approx([-1476, -2019], abs=1)
    at_135 = [least_cooling(F, 135.0, 0.8) for F in (10, 15, 20, 25, 30, 40)]
    assert at_135 == pytest.approx([-4334, -3450, -4269, -5147, -5938, -7280], abs=1)


def test_the_plant_is_stiff_and_c_B_stays_below_its_upper_bound():
    largest, c_B_max = 0.0, 0.0
    for F in np.linspace(10, 40, 7):
        for Q in np.linspace(-8500, 0, 7):
            x = steady(F, Q)
            J = np.array([(do_mpc_rhs(x + e, F, Q) - do_mpc_rhs(x - e, F, Q)) / 2e-6 for e in np.eye(4) * 1e-6]).T
            largest = max(largest, np.abs(np.linalg.eigvals(J)).max())
            c_B_max = max(c_B_max, x[1])
    assert 150 < largest < 175  # SPEC 10: up to -168 /h, so h |lambda| < 2.79 needs >= 16 substeps
    assert c_B_max < 1.12 < VDV.states[1].ub
