"""The NMPC reference (training/evaluation/nmpc.py): its prediction model is the Warp plant, and its solution is optimal
and consistent with the soft bounds."""
import numpy as np
import pytest
import torch

from training.evaluation.nmpc import NMPC, NMPCConfig, _quarter_hour_model
from training.mpc.problem import N_TRANSITIONS, hour_of, layout_of
from warp_cstr import constants as C
from warp_cstr import integrate
from warp_cstr.processes import get_process

N_V, N_Y, N_X = layout_of("cstr").n_v, layout_of("cstr").n_y, 2  # the CSTR's 18 moves, 105 bounds, 2 states


def test_prediction_model_is_the_plant():
    f = _quarter_hour_model(get_process("cstr").substeps)
    g = torch.Generator().manual_seed(0)
    for _ in range(5):
        x = C.unscale_x(1.3 * (2 * torch.rand(1, 2, generator=g, dtype=torch.float64) - 1))
        u = C.unscale_u(2 * torch.rand(1, 2, generator=g, dtype=torch.float64) - 1)
        reference = integrate(x, u)[0].numpy()
        xs, us = C.scale_x(x[0].numpy()), C.scale_u(u[0].numpy())
        for q in range(C.N_QUARTERS):
            xs = np.asarray(f(xs, us)).ravel()
            assert np.allclose(C.unscale_x(xs), reference[q], rtol=1e-13, atol=1e-14)


def solve_plan(ctl, obs):
    u0 = ctl(torch.as_tensor(obs, dtype=torch.float64)[None])
    return u0, ctl._prev


@pytest.mark.parametrize("penalty", ["quadratic", "exact"])
def test_plan_is_consistent_and_cheap_hours_get_the_coolant(penalty):
    ctl = NMPC(NMPCConfig(penalty=penalty))
    prices = np.array([60, 60, 60, 10, 10, 60, 60, 60, 60.0])
    obs = np.r_[0.0, 0.0, 3.0, prices]
    u0, x = solve_plan(ctl, obs)
    assert ctl.failures == 0
    v = x[:N_V].reshape(-1, 2)
    X = x[N_V:N_V + N_X * N_TRANSITIONS].reshape(-1, 2)
    s = x[N_V + N_X * N_TRANSITIONS:]
    assert u0.shape == (1, 2) and np.allclose(u0[0].numpy(), v[0])
    # the planned states are the model's prediction of the planned moves
    f = _quarter_hour_model(get_process("cstr").substeps)
    xs = obs[:2]
    for k in range(N_TRANSITIONS):
        xs = np.asarray(f(xs, v[hour_of(k)])).ravel()
        assert np.allclose(xs, X[k], atol=1e-7)
    # slacks cover exactly the bound violations of the plan (within the solver tolerance)
    S = obs[2] + np.cumsum([0.05 * v[hour_of(k), 0] for k in range(N_TRANSITIONS)])
    lower = np.r_[-np.ones(2 * N_TRANSITIONS), np.zeros(N_TRANSITIONS)]
    lower[-1] = 1.0
    upper = np.r_[np.ones(2 * N_TRANSITIONS), np.full(N_TRANSITIONS, 6.0)]
    y = np.r_[X.ravel(), S]
    assert s.shape == (N_Y,)
    assert np.allclose(s, np.maximum(np.maximum(y - upper, lower - y), 0), atol=1e-6)
    # more coolant in the cheap hours than in the dear ones
    assert v[3:5, 1].mean() > v[[0, 1, 2, 5, 6, 7], 1].mean() + 0.1


def test_bad_observation_and_config_are_refused():
    with pytest.raises(ValueError, match="penalty"):
        NMPCConfig(penalty="linear")
    ctl = NMPC()
    with pytest.raises(ValueError, match="shape"):
        ctl(torch.zeros(2, 12, dtype=torch.float64))
    obs = torch.zeros(1, 12, dtype=torch.float64)
    obs[0, 4] = float("nan")
    with pytest.raises(ValueError, match="finite"):
        ctl(obs)


def test_a_longer_plan_reads_the_window_prices_and_refuses_a_feed_out_of_step():
    """hours=12 (issue 41): the plan's prices beyond the observation's nine come from the evaluated series, which
    must agree with the observation; the plan is consistent with the longer storage rows, and at the end of the
    series the last price is held."""
    from warp_cstr.prices import synthetic_prices
    prices = synthetic_prices("2018-04-02..2018-04-03")
    ctl = NMPC(NMPCConfig(hours=12, penalty="exact"))
    obs = torch.as_tensor(np.r_[0.0, 0.0, 3.0, prices.prices[:9]], dtype=torch.float64)[None]
    with pytest.raises(ValueError, match="needs the window's prices beyond the observation's 9"):
        ctl(obs)
    ctl.set_prices(prices)
    u0 = ctl(obs)
    assert ctl.failures == 0 and u0.shape == (1, 2) and ctl._prev[:24].shape == (24,)  # 12 moves of 2 inputs
    with pytest.raises(ValueError, match="price feed at hour 1 does not match"):
        ctl(obs)  # hour 1's observation would carry prices[1:10]
    np.testing.assert_array_equal(ctl._plan_prices(prices.prices[1:10])[:9], prices.prices[1:10])
    ctl._hour = prices.prices.shape[0] - 9  # the series' last nine prices: the last one is held three more hours
    tail = ctl._plan_prices(prices.prices[-9:])
    np.testing.assert_array_equal(tail, np.r_[prices.prices[-9:], np.full(3, prices.prices[-1])])


def test_a_terminal_value_replaces_the_target():
    ctl_target, ctl_value = NMPC(NMPCConfig(penalty="exact")), NMPC(NMPCConfig(penalty="exact", terminal="value"))
    prices = np.array([60, 60, 60, 60, 60, 60, 60, 60, 60.0])
    obs = torch.as_tensor(np.r_[0.0, 0.0, 1.5, prices], dtype=torch.float64)[None]
    end = {}
    for name, ctl in (("target", ctl_target), ("value", ctl_value)):
        ctl(obs)
        v = ctl._prev[:N_V].reshape(-1, 2)
        end[name] = 1.5 + sum(0.05 * v[hour_of(k), 0] for k in range(N_TRANSITIONS))
    # with the target the plan ends at S >= 1; valued at zero, the storage drains as fast as the moves allow
    # (the least production, u~0 = -1 throughout: 1.5 - 35 x 0.05 x ... = 0.85)
    assert end["target"] >= 1.0 - 1e-6 and end["value"] < 0.86, end
    for bad, match in (({"terminal_value": 1.0}, "needs terminal=value"), ({"hours": 0}, "hours"),
                       ({"terminal": "free"}, "terminal must be"), ({"terminal": "value", "terminal_value": -1.0},
                                                                    "terminal_value must be")):
        with pytest.raises(ValueError, match=match):
            NMPCConfig(**bad)


def test_evaluate_takes_the_nmpc_settings_and_names_them():
    from training.evaluation.evaluate import default_label, make_controller
    ctl, penalty = make_controller("nmpc", None, penalty="exact", mpc_overrides={"hours": 24})
    assert ctl.config.hours == 24 and penalty == "exact"
    assert default_label("nmpc", "exact", {"hours": 24}) == "nmpc_exact_hours-24"
    assert default_label("nmpc", "exact", {"hours": 9}) == "nmpc_exact"
    with pytest.raises(ValueError, match=r"\(backend\) apply to the Koopman controllers .* the NMPC takes hours"):
        make_controller("nmpc", None, mpc_overrides={"backend": "warp"})
    ctl, _ = make_controller("nmpc", None, mpc_overrides={"backoff_c": 0.05, "offset_free": True})
    assert ctl.config.backoff == {"c": 0.05} and ctl.config.offset_free
    assert default_label("nmpc", "exact", {"backoff_c": 0.05}) == "nmpc_exact_backoff_c-0.05"
    with pytest.raises(ValueError, match="unknown variable"):
        make_controller("nmpc", None, mpc_overrides={"backoff_x": 0.05})


def test_the_remedies_margins_and_offset_free_correction():
    """Issue 38: the NMPC's margins keep its planned c inside +-(1 - margin); its offset-free estimate is zero on
    the plant it models and follows a mismatched plant's one-hour error, and shifts the plan's bounded states."""
    from warp_cstr import CSTREnv, EnvConfig
    from warp_cstr.prices import synthetic_prices
    prices = np.array([60, 60, 60, 10, 10, 60, 60, 60, 60.0])
    obs = torch.as_tensor(np.r_[0.0, 0.0, 3.0, prices], dtype=torch.float64)[None]
    plain, margin = NMPC(NMPCConfig(penalty="exact")), NMPC(NMPCConfig(penalty="exact", backoff={"c": 0.2}))
    for ctl in (plain, margin):
        ctl(obs)
    c_plain = plain._prev[N_V:N_V + N_X * N_TRANSITIONS].reshape(-1, 2)[:, 0]
    c_margin = margin._prev[N_V:N_V + N_X * N_TRANSITIONS].reshape(-1, 2)[:, 0]
    assert np.abs(c_margin).max() <= 0.8 + 1e-6 and np.abs(c_plain).max() > 0.8 + 1e-3
    window = synthetic_prices("2018-04-02..2018-04-02")
    for factor, moved in ((1.0, False), (1.1, True)):
        env = CSTREnv(1, window, EnvConfig(plant_factor={"k": factor}), mode="test")
        ctl, o = NMPC(NMPCConfig(penalty="exact", offset_free=True, offset_free_gain=0.5)), env.observation()
        for _ in range(4):
            o = env.step(ctl(o))[0]
        estimate = ctl._offset.estimate(o[:, :2])[0].numpy()  # (the next call's: the last hour's prediction error)
        assert (np.abs(estimate).max() > 1e-3) == moved, (factor, estimate)
