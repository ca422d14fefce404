"""The learned terminal cost of the plan's last latent state and storage (issue 41, step 5): its condensed terms
against the model's own rollout, every QP backend against Clarabel and the uncondensed cvxpylayers formulation,
gradients against finite differences, a zero cost changing nothing, and SHAC training it."""
import copy

import numpy as np
import pytest
import torch
from conftest import quiet, window_gradient_check
from test_mpc import UNDECIDED, instances

from training.agents.shac import SHAC, SHACConfig, train
from training.common.run_config import load_run
from training.models.koopman import KoopmanModel
from training.mpc import MPCConfig, condense, ipm_warp
from training.mpc.backends import solve_cvxpylayers, solve_ipm, solve_qpth
from training.mpc.ipm import solve as ipm_solve
from training.mpc.policy import KoopmanMPC
from training.mpc.problem import layout_of, terminal_state_map
from training.mpc.reference import solve_clarabel
from warp_cstr import load_config
from warp_cstr.prices import resolve_prices


def with_terminal(model, seed=0, q_std=0.3, L_std=0.2):
    """A copy of `model` with a terminal cost of random (large: it must move the plan) parameters."""
    m = copy.deepcopy(model).with_terminal_cost()
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        m.terminal.q.copy_(q_std * torch.randn(m.terminal.q.shape, generator=g, dtype=torch.float64))
        m.terminal.L.copy_(L_std * torch.randn(m.terminal.L.shape, generator=g, dtype=torch.float64))
    for p in m.parameters():
        p.requires_grad_(True)
    return m


def qp_of(m, x, S0, prices, cfg):
    return condense(m.A, m.B, m.C, m.encode(x), S0, prices, cfg, terminal=m.terminal)


def test_terminal_map_is_the_models_rollout(tiny_si_model):
    """Gamma v + w0 is (z_N, S_N) of the plan v: the model stepped 35 quarter hours, the storage summed."""
    m, layout = tiny_si_model, layout_of()
    x, S0, _ = instances(5)
    g = torch.Generator().manual_seed(1)
    v = 2 * torch.rand(5, layout.hours, layout.n_u, generator=g, dtype=torch.float64) - 1
    with torch.no_grad():
        z0 = m.encode(x)
        gamma, w0 = terminal_state_map(m.A, m.B, z0, S0, layout)
        w = v.reshape(5, -1) @ gamma.T + w0
        u = v[:, [min(k // 4, layout.hours - 1) for k in range(layout.n_transitions)]]  # [5, 35, 2]
        z_N = m.rollout_latent(z0, u)[:, -1]
        S_N = S0 + (u[..., 0] * layout.storage_rates[0] + layout.storage_drift).sum(1)
    assert torch.allclose(w[:, :-1], z_N, atol=1e-12) and torch.allclose(w[:, -1], S_N, atol=1e-12)


@pytest.mark.parametrize("penalty", ["quadratic", "exact"])
def test_every_backend_solves_the_qp_with_the_terminal_cost(tiny_si_model, penalty):
    """The torch IPM against Clarabel on the dense QP, the Warp IPM against the torch IPM, qpth, and the
    uncondensed cvxpylayers QP (the terminal cost written on its own latent variables): first moves."""
    m = with_terminal(tiny_si_model)
    x, S0, prices = instances(24)
    cfg = MPCConfig(backend="ipm", penalty=penalty)
    with torch.no_grad():
        qp = qp_of(m, x, S0, prices, cfg)
        ref = solve_clarabel(qp)
        v, converged, _ = solve_ipm(qp)
        warp, torch_ipm = ipm_warp.solve(qp), ipm_solve(qp)
        v_qpth = solve_qpth(qp)[0]
        v_cvx = solve_cvxpylayers(m.A, m.B, m.C, m.encode(x), S0, prices, cfg, terminal=m.terminal)[0]
        plain = solve_ipm(condense(m.A, m.B, m.C, m.encode(x), S0, prices, cfg))[0]
    # tol 1e-10 is near the round-off floor of these instances: on an AMD EPYC (AVX2) with other jobs running, one
    # of the 24 (instance 6) once stopped at max_iter unconverged; its last iterate's move is still checked below
    assert ref.solved.all() and int(converged.sum()) >= len(converged) - 1
    assert (v[:, :2] - plain[:, :2]).abs().max() > 0.1  # the cost moves the plan's first move
    assert np.abs(v[:, :2].numpy() - ref.v[:, :2]).max() < 1e-4
    # the torch IPM's iterates up to round-off: close moves where both stop at the same iteration (measured: 1e-9
    # on the machines the test was written on, 3.2e-7 on an AMD EPYC with AVX2 only; one of 24 stopped one
    # iteration later there, 19 against 18: 6.5e-7 apart)
    same = warp.iterations == torch_ipm.iterations
    assert same.float().mean() > 0.9 and (warp.v - v)[same].abs().max() < 1e-6 and (warp.v - v).abs().max() < 1e-5
    assert np.abs(v_qpth[:, :2].numpy() - ref.v[:, :2]).max() < 1e-4
    assert np.abs(v_cvx[:, :2].numpy() - ref.v[:, :2]).max() < 1e-4


def test_a_zero_terminal_cost_changes_nothing(tiny_si_model):
    m = with_terminal(tiny_si_model, q_std=0.0, L_std=0.0)
    x, S0, prices = instances(16)
    cfg = MPCConfig(backend="ipm", penalty="exact")
    with torch.no_grad():
        v = solve_ipm(qp_of(m, x, S0, prices, cfg))[0]
        plain = solve_ipm(condense(m.A, m.B, m.C, m.encode(x), S0, prices, cfg))[0]
    assert torch.equal(v, plain)


@pytest.mark.parametrize("backend", ["ipm", "warp"])
def test_gradients_through_the_terminal_cost_match_finite_differences(tiny_si_model, backend):
    """d(a weighted sum of the first moves)/d(q, L, A) along random directions, against central differences,
    on the instances whose rows are all decided (test_mpc's UNDECIDED rule: elsewhere the implicit derivative is
    the barrier problem's). The first move is a vertex of the plan's polytope on most instances, where the terminal
    cost does not move it (measured: 2 of 32 instances move); a curved cost and 64 instances give a few that do."""
    m = with_terminal(tiny_si_model, q_std=0.05, L_std=0.5)
    x, S0, prices = instances(64, seed=3)
    cfg = MPCConfig(backend=backend, penalty="exact")
    with torch.no_grad():
        res = ipm_solve(qp_of(m, x, S0, prices, cfg))
    decided = ~(torch.minimum(res.t, res.lam).flatten(1) > UNDECIDED).any(1)
    assert decided.sum() >= 32
    weights = torch.randn(64, 2, generator=torch.Generator().manual_seed(1), dtype=torch.float64) * decided[:, None]

    def loss():
        v, converged, _ = solve_ipm(qp_of(m, x, S0, prices, cfg))
        assert converged.all()
        return (v[:, :2] * weights).sum()

    g = torch.Generator().manual_seed(5)
    params = [m.terminal.q, m.terminal.L, m.A]
    grads = torch.autograd.grad(loss(), params)
    for p, grad in zip(params, grads):
        d = torch.randn(p.shape, generator=g, dtype=p.dtype)
        d /= d.norm()
        with torch.no_grad():
            p += 1e-6 * d
            up = loss().item()
            p -= 2e-6 * d
            down = loss().item()
            p += 1e-6 * d
        numeric, analytic = (up - down) / 2e-6, float((grad * d).sum())
        assert abs(analytic) > 1e-3
        assert abs(numeric - analytic) <= 1e-3 * abs(numeric), (numeric, analytic)  # (measured: 2e-4, 5e-4)


def test_the_controller_file_keeps_its_terminal_cost_and_the_policy_uses_it(tiny_si_model, tmp_path):
    m = with_terminal(tiny_si_model)
    m.save(tmp_path / "c.pt")
    loaded = KoopmanModel.load(tmp_path / "c.pt")
    assert loaded.config.terminal_cost and torch.equal(loaded.terminal.L, m.terminal.L)
    x, S0, prices = instances(8)
    obs = torch.cat([x, S0[:, None], prices], 1)
    with torch.no_grad():
        u = KoopmanMPC(loaded, MPCConfig(backend="ipm"))(obs)[0]
        u_plain = KoopmanMPC(tiny_si_model, MPCConfig(backend="ipm"))(obs)[0]
    assert (u - u_plain).abs().max() > 0.1


TINY = ["num_envs=4", "horizon=4", "iterations=3", "checkpoint_every=2", "critic_iterations=2",
        "critic_minibatches=2", "env.episode_length=6"]


def test_shac_trains_the_terminal_cost_and_its_controller_has_it(init_model, tmp_path):
    run, cfg = load_run(SHACConfig, None, TINY + [f"init_model={init_model}", f"out_dir={tmp_path}", "name=run",
                                                   "terminal_cost=true"])
    trainer = train(cfg, tmp_path / "run", run=run, log=quiet)
    q = trainer.model.terminal.q.detach()
    assert q.abs().max() > 0.5 * cfg.terminal_lr  # moved by its own learning rate (Adam: ~lr a step)
    assert [g["lr"] for g in trainer.actor_opt.param_groups] == [cfg.actor_lr, cfg.terminal_lr]
    assert KoopmanModel.load(tmp_path / "run" / "selected.pt").terminal is not None
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    tags = EventAccumulator(str(tmp_path / "run")).Reload().Tags()["scalars"]
    assert "charts/terminal_storage_value" in tags and "charts/terminal_curvature" in tags
    resumed = train(cfg, tmp_path / "run", run=run, resume=True, log=quiet)  # (nothing left to run)
    assert torch.equal(resumed.model.terminal.q, trainer.model.terminal.q)


def test_shac_actor_gradient_through_the_terminal_cost(tiny_si_model):
    cfg = load_config(SHACConfig, None, ["num_envs=2", "noise_std=0", "horizon=4", "env.episode_length=3",
                                         "terminal_cost=true"])
    trainer = SHAC(cfg, with_terminal(tiny_si_model, q_std=0.05, L_std=0.05), resolve_prices("auto", log=quiet),
                   log=quiet)
    analytic, numeric = window_gradient_check(trainer, eps=1e-5)
    assert abs(analytic) > 1e-6
    assert abs(numeric - analytic) <= 1e-3 * abs(analytic) + 1e-7, (numeric, analytic)


def test_terminal_cost_is_refused_for_the_mlp_policy():
    with pytest.raises(ValueError, match="terminal_cost"):
        load_config(SHACConfig, None, ["policy=mlp", "terminal_cost=true"])
