"""The known-price horizon as a setting (issue 41, step 3): 9 hours by default, 12 and 24 on request. The prices,
the observation, the condensed QP (against the uncondensed one, cvxpylayers), the Warp IPM, the gradients
(against finite differences), the trainers' configs and a SHAC run with its evaluation all follow it."""
import numpy as np
import pytest
import torch

from training.agents.shac import SHACConfig
from training.identification.sysid import SysIdConfig
from training.mpc import MPCConfig, condense
from training.mpc.backends import solve_cvxpylayers, solve_ipm
from training.mpc.ipm import solve as ipm_solve
from training.mpc.ipm_warp import solve as warp_solve
from training.mpc.problem import layout_of, transitions
from warp_cstr import CSTREnv, EnvConfig, load_config, synthetic_prices
from warp_cstr.prices import MAX_HORIZON, resolve_window

LONGER = (12, 24)


def instances(n, hours, seed=0):
    """States near and beyond the bounds, storages at 0, 6 and between, `hours`-long windows of synthetic prices."""
    g = torch.Generator().manual_seed(seed)
    x = 1.4 * (2 * torch.rand(n, 2, generator=g, dtype=torch.float64) - 1)
    S0 = torch.tensor([0.0, 6.0, 3.0, 1.5] * n, dtype=torch.float64)[:n]
    series = synthetic_prices("train", horizon=hours)
    starts = torch.randint(0, series.n_hours, (n,), generator=g)
    return x, S0, torch.as_tensor(series.prices)[starts[:, None] + torch.arange(hours)]


def build(model, x, S0, prices, hours, **kw):
    cfg = MPCConfig(**{"backend": "ipm", "horizon_hours": hours, **kw})
    return condense(model.A, model.B, model.C, model.encode(x), S0, prices, cfg, layout=layout_of("cstr", hours)), cfg


def test_longer_horizons_see_the_same_prices_and_no_test_price_in_training():
    nine, day = synthetic_prices("test"), synthetic_prices("test", horizon=24)
    assert (day.n_hours, day.horizon, len(day.prices)) == (4536, 24, 4536 + 24)
    assert np.array_equal(day.prices[:len(nine.prices)], nine.prices)  # the window's prices whatever the horizon
    train = synthetic_prices("train", horizon=24)
    # the observation after the last step (hour n_hours) reads the series' last price: the hour before the test's
    last_seen = train.start + np.timedelta64(train.n_hours + 24 - 1, "h")
    assert last_seen == resolve_window("test")[0] - np.timedelta64(1, "h") and len(train.prices) == train.n_hours + 24
    assert np.array_equal(train.prices, synthetic_prices("train").prices[:train.n_hours + 24])
    assert nine.with_horizon(24).prices.tolist() == day.prices.tolist()
    with pytest.raises(ValueError, match=f"integer in 1..{MAX_HORIZON}"):
        synthetic_prices("test", horizon=0)


@pytest.mark.parametrize("hours", LONGER)
def test_the_observation_carries_the_known_prices(hours):
    series = synthetic_prices("train", horizon=hours)
    env = CSTREnv(3, series, EnvConfig(horizon_hours=hours), seed=0)
    obs = env.reset()
    assert obs.shape == (3, 3 + hours) and env.obs_dim == 3 + hours
    t = env.t
    assert torch.equal(obs[:, 3:], torch.as_tensor(series.prices)[t[:, None] + torch.arange(hours)])
    with pytest.raises(ValueError, match="look-ahead of 9 h only"):
        CSTREnv(3, synthetic_prices("train"), EnvConfig(horizon_hours=hours))


@pytest.mark.parametrize("hours", LONGER)
def test_the_condensed_qp_matches_the_uncondensed_one_and_the_warp_ipm(tiny_si_model, hours):
    model = tiny_si_model
    x, S0, prices = instances(24, hours, seed=hours)
    with torch.no_grad():
        qp, cfg = build(model, x, S0, prices, hours)
        assert qp.Phi.shape[1:] == (3 * transitions(hours), 2 * hours)  # (c, T, S) rows of 4 h - 1 points
        v, converged, _ = solve_ipm(qp)
        ref, ref_ok, _ = solve_cvxpylayers(model.A, model.B, model.C, model.encode(x), S0, prices, cfg,
                                           layout=layout_of("cstr", hours))
        warp = warp_solve(qp)
    assert converged.all() and ref_ok.all() and warp.converged.all()
    assert (v[:, :2] - ref[:, :2]).abs().max() < 1e-4  # the first move, as the policy applies it
    assert (v.abs() > 1 - 1e-6).any(1).float().mean() > 0.5  # (instances with moves at their bounds)
    assert (warp.v - ipm_solve(qp).v).abs().max() < 1e-8


@pytest.mark.parametrize("hours", LONGER)
def test_gradients_match_finite_differences_at_longer_horizons(tiny_si_model, hours):
    """The IPM backward's derivative of the first move along random directions in the state and the prices against
    central differences of the IPM's own solution, where the active set is the same at both ends of the step."""
    model = tiny_si_model
    x, S0, prices = instances(16, hours, seed=100 + hours)
    g = torch.Generator().manual_seed(5)
    d_x, d_p, w = (torch.randn(t.shape, generator=g, dtype=torch.float64) for t in (x, prices, x))
    xg, pg = x.clone().requires_grad_(), prices.clone().requires_grad_()
    v, converged, _ = solve_ipm(build(model, xg, S0, pg, hours)[0])
    assert converged.all()
    eps, compared = 1e-6, 0
    for i in range(len(x)):
        gx, gp = torch.autograd.grad((v[i, :2] * w[i]).sum(), [xg, pg], retain_graph=True)
        analytical = float((gx[i] * d_x[i]).sum() + (gp[i] * d_p[i]).sum())
        ends = []
        with torch.no_grad():
            for sign in (1, -1):
                qp = build(model, x[i:i + 1] + sign * eps * d_x[i], S0[i:i + 1], prices[i:i + 1] + sign * eps * d_p[i],
                           hours)[0]
                res = ipm_solve(qp)
                ends.append((res.v[0, :2], (res.t < 1e-7).flatten()))
            base = ipm_solve(build(model, x[i:i + 1], S0[i:i + 1], prices[i:i + 1], hours)[0])
        active = (base.t < 1e-7).flatten()
        undecided = bool((torch.minimum(base.t, base.lam) > 1e-6).any())
        if undecided or not all(torch.equal(a, active) for _, a in ends):
            continue
        fd = float(((ends[0][0] - ends[1][0]) * w[i]).sum()) / (2 * eps)
        assert abs(analytical - fd) < 1e-5 + 1e-3 * abs(fd), (i, analytical, fd)
        compared += 1
    assert compared >= 8, f"only {compared} of {len(x)} instances comparable"


def test_a_trainers_horizon_sets_its_env_and_mpc_and_the_si_loss_follows():
    cfg = load_config(SHACConfig, None, ["horizon_hours=12"])
    assert (cfg.horizon_hours, cfg.env.horizon_hours, cfg.mpc.horizon_hours) == (12, 12, 12)
    assert load_config(SHACConfig, None, []).mpc.horizon_hours == 9
    with pytest.raises(Exception, match="disagree"):
        load_config(SHACConfig, None, ["horizon_hours=12", "mpc.horizon_hours=24"])
    with pytest.raises(Exception, match="integer in 1..48"):
        load_config(SHACConfig, None, ["horizon_hours=72"])
    assert load_config(SysIdConfig, None, ["horizon_hours=24"]).loss.rollout_steps == 96
    assert load_config(SysIdConfig, None, []).loss.rollout_steps == 36


def test_a_shac_run_at_12_hours_trains_and_evaluates_with_its_horizon(init_model, tmp_path):
    from training.agents.shac import train
    from training.common.run_config import RunConfig
    from training.evaluation.evaluate import evaluate

    cfg = load_config(SHACConfig, None, ["horizon_hours=12", "num_envs=4", "horizon=4", "iterations=2",
                                         "critic_iterations=2", "critic_minibatches=2", "env.episode_length=8",
                                         "mpc.compile=false", "validation.weeks=2"])
    run = RunConfig(name="h12", out_dir=str(tmp_path), init_model=str(init_model), prices="synthetic")
    train(cfg, tmp_path / "h12", run=run, log=lambda *_: None)
    metrics, rows = evaluate("shac", synthetic_prices("2018-04-02..2018-04-03"), str(tmp_path / "h12" / "selected.pt"))
    assert len(rows) == 48 and 0 < metrics["economic_cost"] < 2
