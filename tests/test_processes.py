"""The checks every registered process gets for free (issue 36): its two right-hand sides agree, the Warp gradients
match finite differences, the steady state is a fixed point inside the bounds; and the registry."""
import numpy as np
import pytest
import torch
import toy_process  # noqa: F401  (registers the heated tank, a process defined outside the package)

from warp_cstr import processes
from warp_cstr.plant import integrate, nominal_parameters, warp_rhs
from warp_cstr.process import Process, Variable
from warp_cstr.reference import integrate_torch

PROCESSES = processes.names()


def random_points(process: Process, n: int, seed: int, spread: float = 0.2):
    """States within 1.2x the bounds' range around them, inputs within the bounds, parameters within +-10 %."""
    g = torch.Generator().manual_seed(seed)
    rand = lambda *shape: torch.rand(*shape, generator=g, dtype=torch.float64)  # noqa: E731
    lb, ub = torch.tensor(process.x_lb, dtype=torch.float64), torch.tensor(process.x_ub, dtype=torch.float64)
    x = lb - spread * (ub - lb) + (1 + 2 * spread) * (ub - lb) * rand(n, process.n_x)
    ulb, uub = torch.tensor(process.u_lb, dtype=torch.float64), torch.tensor(process.u_ub, dtype=torch.float64)
    u = ulb + (uub - ulb) * rand(n, process.n_u)
    params = nominal_parameters(n, process=process) * (0.9 + 0.2 * rand(n, process.n_p))
    return x, u, params


@pytest.mark.parametrize("name", PROCESSES)
def test_the_warp_and_the_array_right_hand_sides_agree(name):
    process = processes.get_process(name)
    x, u, params = random_points(process, 256, seed=1)
    warp = warp_rhs(x, u, params, process)
    array = process.rhs_array(x, u, params)
    scale = array.abs().max(0).values.clamp_min(1e-300)
    assert torch.allclose(warp / scale, array / scale, rtol=0, atol=1e-12), (warp - array).abs().max()
    nominal = process.rhs_array(x, u)  # the nominal parameters, as numbers rather than rows
    assert torch.allclose(warp_rhs(x, u, process=process) / scale, nominal / scale, rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", PROCESSES)
def test_the_casadi_right_hand_side_is_the_same_equations(name):
    casadi = pytest.importorskip("casadi")
    process = processes.get_process(name)
    x, u, params = random_points(process, 16, seed=2)
    xs, us, ps = casadi.SX.sym("x", process.n_x), casadi.SX.sym("u", process.n_u), casadi.SX.sym("p", process.n_p)
    f = casadi.Function("f", [xs, us, ps], [process.rhs_casadi(xs, us, ps)])
    for i in range(len(x)):
        got = np.asarray(f(x[i].numpy(), u[i].numpy(), params[i].numpy())).ravel()
        want = process.rhs_array(x[i].numpy(), u[i].numpy(), params[i].numpy())
        # (round-off relative to the largest rate: a rate that cancels, like the van de Vusse's dc_B, keeps it)
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-14 * max(1.0, float(np.abs(want).max())))


@pytest.mark.parametrize("name", PROCESSES)
def test_the_warp_plant_matches_the_plain_torch_scheme_and_finite_differences(name):
    process = processes.get_process(name)
    x, u, params = random_points(process, 8, seed=3, spread=0.05)
    n = 2 if process.substeps <= 4 else process.substeps  # (a stiff process's RK4 is stable only with its own)
    assert torch.allclose(integrate(x, u, n, params, process), integrate_torch(x, u, n, params, process),
                          rtol=1e-12, atol=1e-14)
    x.requires_grad_(), u.requires_grad_()
    w = torch.randn(8, 4, process.n_x, generator=torch.Generator().manual_seed(4), dtype=torch.float64)
    loss = lambda a, b: (integrate(a, b, n, params, process) * w).sum()  # noqa: E731
    gx, gu = torch.autograd.grad(loss(x, u), (x, u))
    for grad, arg, which in ((gx, x, 0), (gu, u, 1)):
        scale = (torch.tensor(process.x_ub) - torch.tensor(process.x_lb) if which == 0
                 else torch.tensor(process.u_ub) - torch.tensor(process.u_lb)).to(torch.float64)
        for j in range(arg.shape[1]):
            h = 1e-5 * float(scale[j])  # (round-off of states of order 100, like the van de Vusse temperatures)
            step = torch.zeros_like(arg)
            step[:, j] = h
            with torch.no_grad():
                args_p = (x + step, u) if which == 0 else (x, u + step)
                args_m = (x - step, u) if which == 0 else (x, u - step)
                # per environment: the loss is a sum over environments, each depending on its own row only
                fd = ((integrate(*args_p, n, params, process) - integrate(*args_m, n, params, process)) * w
                      ).sum((1, 2)) / (2 * h)
            assert torch.allclose(grad[:, j], fd, rtol=1e-5, atol=1e-8 * float(fd.abs().max())), (which, j)


@pytest.mark.parametrize("name", PROCESSES)
def test_the_steady_state_is_a_fixed_point_inside_the_bounds(name):
    process = processes.get_process(name)
    assert all(v.lb < s < v.ub for v, s in zip(process.states, process.x_ss)), "x_ss outside the state bounds"
    assert all(v.lb <= s <= v.ub for v, s in zip(process.inputs, process.u_ss)), "u_ss outside the input bounds"
    x = torch.tensor([process.x_ss], dtype=torch.float64)
    u = torch.tensor([process.u_ss], dtype=torch.float64)
    after = integrate(x, u, process=process)[0, -1]
    drift = (after - x[0]).abs() / (torch.tensor(process.x_ub) - torch.tensor(process.x_lb))
    assert float(drift.max()) < 1e-3, f"the steady state moves {drift.tolist()} of the range in an hour"
    if process.storage is not None:
        st = process.storage
        assert st.lb <= st.terminal_target <= st.ub
        assert abs(float(st.fill(u)[0])) < 1e-12, "steady production must neither fill nor drain the storage"


def test_the_cstr_process_is_spec_1():
    from warp_cstr import constants as C

    cstr = processes.get_process("cstr")
    assert cstr.x_lb == C.X_LB and cstr.u_ub == C.U_UB and cstr.nominal == C.NOMINAL_PARAMETERS
    assert cstr.parameters == C.PLANT_PARAMETERS and cstr.storage.ub == C.S_UB and cstr.price_weights == (0.0, 1.0)
    assert processes.get_process() is cstr  # the default


def test_the_registry_refuses_unknown_names_and_duplicates():
    with pytest.raises(ValueError, match=r"unknown process 'cstrr' \(did you mean cstr\?\); known: cstr"):
        processes.get_process("cstrr")
    cstr = processes.get_process("cstr")
    clone = Process(**{**cstr.__dict__})  # another object under the same name
    with pytest.raises(ValueError, match="registered already"):
        processes.register(clone)
    with pytest.raises(ValueError, match="need lb < ub"):
        Variable("z", "-", 1.0, 1.0)
    with pytest.raises(ValueError, match="x_ss has 1 values for 2"):
        Process(**{**cstr.__dict__, "name": "bad", "x_ss": (0.1,)})


def test_an_environment_runs_any_registered_process():
    """The env reads its process: the toy tank (one state, one input, no storage) steps like the CSTR."""
    from warp_cstr import CSTREnv, EnvConfig, synthetic_prices

    env = CSTREnv(3, synthetic_prices("train"), EnvConfig(process="heated_tank", episode_length=4), seed=0)
    assert env.obs_dim == 1 + 9 and env.observation().shape == (3, 10)
    assert torch.allclose(env.observation()[:, 0], torch.zeros(3, dtype=torch.float64))  # T_ss scales to 0
    action = torch.zeros(3, 1, dtype=torch.float64, requires_grad=True)  # Q~ = 0: 8 kW, the steady state
    obs, reward, _, info = env.step(action)
    assert torch.allclose(info["cost"], info["steady_state_cost"]) and info["violation"].shape == (3, 1)
    assert torch.allclose(obs[:, 0], torch.zeros(3, dtype=torch.float64), atol=1e-12)
    reward.sum().backward()
    assert action.grad.shape == (3, 1) and torch.isfinite(action.grad).all()
    with pytest.raises(ValueError, match="unknown process 'tank'"):
        EnvConfig(process="tank")
    with pytest.raises(ValueError, match="unknown plant parameter.*known: tau, C_th, T_in"):
        EnvConfig(process="heated_tank", plant_factor={"k": 1.05})
