import pathlib

import pytest
import torch

from warp_cstr import ConfigError, CSTREnv, EnvConfig, load_config, synthetic_prices
from warp_cstr import constants as C

REPO = pathlib.Path(__file__).resolve().parents[1]
PRICES = synthetic_prices("2018-01-01..2018-01-14", seed=3)


def make_env(n=4, seed=0, **kw):
    mode = kw.pop("mode", "train")
    return CSTREnv(n, PRICES, EnvConfig(**kw), mode=mode, seed=seed)


def test_observation_layout_and_reset_distribution():
    env = make_env(n=256, episode_length=24)
    obs = env.observation()
    assert obs.shape == (256, C.OBS_DIM) and obs.dtype == torch.float64
    assert torch.allclose(obs[:, :2], C.scale_x(torch.tensor(C.X_SS, dtype=torch.float64)).expand(256, 2))
    assert (obs[:, 2] >= 1).all() and (obs[:, 2] <= 2).all() and obs[:, 2].std() > 0.2
    prices = torch.as_tensor(PRICES.prices)
    for i in range(5):
        t = int(env.t[i])
        assert 0 <= t <= PRICES.n_hours - 24
        assert torch.equal(obs[i, 3:], prices[t:t + C.PRICE_HORIZON])


def test_storage_cost_and_reward_by_hand():
    env = make_env(n=3, alpha=2e-4, constraint_weight=50.0, penalty="squared")
    S0, t0 = env.S.clone(), env.t.clone()
    action = torch.tensor([[0.5, -1.0], [-1.0, 1.0], [0.0, 0.2]], dtype=torch.float64)
    obs, reward, done, info = env.step(action)
    rho = 1 + 0.2 * action[:, 0]
    F = 350 * (action[:, 1] + 1)
    p = torch.as_tensor(PRICES.prices)[t0]
    assert torch.allclose(info["u"], torch.stack([rho, F], 1))
    assert torch.allclose(obs[:, 2], S0 + (rho - 1.0))  # S+ = S + (rho - rho_ss)/rho_ss * 1 h
    assert torch.allclose(info["cost"], p * F)
    assert torch.allclose(info["steady_state_cost"], p * 390.0)
    assert torch.allclose(info["r_cost"], (390.0 - F) * p)
    x_next = C.unscale_x(obs[:, :2])
    assert torch.allclose(info["x_quarters"][:, -1], x_next)
    assert torch.allclose(info["violation"], env.violation(x_next, obs[:, 2]))
    assert torch.allclose(info["r_con"], 50.0 * (info["violation"] ** 2).sum(1))
    assert torch.allclose(reward, 2e-4 * info["r_cost"] - info["r_con"])
    assert torch.equal(obs[:, 3:], torch.as_tensor(PRICES.prices)[(t0 + 1)[:, None] + torch.arange(9)])
    assert not done.any()


def test_violation_is_relative_to_the_feasible_range():
    env = make_env(n=1)
    c_range, T_range = C.X_UB[0] - C.X_LB[0], C.X_UB[1] - C.X_LB[1]
    x = torch.tensor([[C.X_UB[0] + 0.1 * c_range, C.X_LB[1] - 0.05 * T_range]], dtype=torch.float64)
    v = env.violation(x, torch.tensor([-0.6], dtype=torch.float64))
    assert torch.allclose(v, torch.tensor([[0.1, 0.05, 0.1]], dtype=torch.float64))
    inside = env.violation(torch.tensor([C.X_SS], dtype=torch.float64), torch.tensor([3.0], dtype=torch.float64))
    assert torch.equal(inside, torch.zeros(1, 3, dtype=torch.float64))


def test_constraint_penalty_when_storage_overflows():
    env = make_env(n=2, constraint_weight=10.0, penalty="squared")
    env.S = torch.tensor([5.95, 3.0], dtype=torch.float64)
    _, reward, _, info = env.step(torch.tensor([[1.0, 0.1143], [1.0, 0.1143]], dtype=torch.float64))
    assert info["violation"][0, 2] == pytest.approx(0.15 / 6.0)  # S = 6.15, range 6
    assert info["violation"][1, 2] == 0.0
    assert info["r_con"][0] >= 10.0 * (0.15 / 6.0) ** 2


@pytest.mark.parametrize("penalty", ["relu_sq", "squared"])
@pytest.mark.parametrize("var", [0, 1, 2])  # c, T, S
@pytest.mark.parametrize("where", ["inside", "lower", "upper", "below", "above", "grazing above"])
def test_constraint_penalty_and_its_gradient_by_hand(penalty, var, where):
    """r_con at, inside and outside each bound, and its derivative with respect to the variable, against the
    hand formulas: relu_sq = w/3 (4 v + 4 v^2) per variable (slope 4 w / (3 range) at the bound), squared = w v^2
    (slope zero at the bound)."""
    w = 2.0
    env = make_env(n=1, penalty=penalty, constraint_weight=w)
    lb, ub = (C.X_LB + (C.S_LB,))[var], (C.X_UB + (C.S_UB,))[var]
    span = ub - lb
    d = {"inside": -0.3 * span, "lower": 0.0, "upper": 0.0, "below": 0.1 * span, "above": 0.1 * span,
         "grazing above": 1e-9 * span}[where]
    value = {"inside": ub + d, "lower": lb, "upper": ub, "below": lb - d, "above": ub + d,
             "grazing above": ub + d}[where]
    sign = -1.0 if where in ("below", "lower") else 1.0
    mid = [(a + b) / 2 for a, b in zip(C.X_LB + (C.S_LB,), C.X_UB + (C.S_UB,))]
    state = torch.tensor([value if i == var else mid[i] for i in range(3)], dtype=torch.float64, requires_grad=True)
    x, S = state[None, :2], state[None, 2]
    r_con = env.constraint_penalty(x, S, env.violation(x, S))[0]
    (grad,) = torch.autograd.grad(r_con, state)
    v = max(d, 0.0) / span if where not in ("lower", "upper", "inside") else 0.0
    if penalty == "relu_sq":
        expected, slope = w / 3 * (4 * v + 4 * v**2), (w / 3 * (4 + 8 * v) / span if v > 0 else 0.0)
    else:
        expected, slope = w * v**2, w * 2 * v / span
    assert float(r_con.detach()) == pytest.approx(expected, rel=1e-9, abs=1e-15)
    assert float(grad[var]) == pytest.approx(sign * slope, rel=1e-6, abs=1e-12)
    assert all(float(grad[i]) == 0.0 for i in range(3) if i != var)
    if where == "grazing above":  # the point of relu_sq: a graze costs at the first order
        assert (slope > 1.0 / span) == (penalty == "relu_sq")


def test_the_penalty_is_named_and_checked():
    assert EnvConfig().penalty == "relu_sq" and EnvConfig().alpha == 2.5e-5 and EnvConfig().constraint_weight == 1.0
    with pytest.raises(ValueError, match="penalty must be one of"):
        EnvConfig(penalty="cubic")


def test_linear_constraint_weight_adds_the_violation_itself():
    actions = torch.tensor([[1.0, 0.1143], [1.0, 0.1143]], dtype=torch.float64)
    infos = []
    for w1 in (0.0, 7.0):
        env = make_env(n=2, constraint_weight=10.0, constraint_linear_weight=w1, penalty="squared")
        env.S = torch.tensor([5.95, 3.0], dtype=torch.float64)
        infos.append(env.step(actions)[3])
    v = infos[0]["violation"].sum(dim=1)
    assert torch.allclose(infos[1]["r_con"] - infos[0]["r_con"], 7.0 * v, rtol=1e-12, atol=0)
    assert v[0] > 0 and v[1] == 0
    with pytest.raises(ValueError, match="constraint_linear_weight"):
        make_env(n=1, constraint_linear_weight=-1.0)


def test_auto_reset_keeps_terminal_observation():
    env = make_env(n=4, episode_length=3)
    a = torch.zeros(4, 2, dtype=torch.float64)
    for _ in range(2):
        obs, _, done, info = env.step(a)
        assert not done.any() and torch.equal(obs, info["terminal_obs"])
    S_before = env.S.clone()
    obs, _, done, info = env.step(a)
    assert done.all()
    assert torch.allclose(info["terminal_obs"][:, 2], S_before)  # u~0 = 0: storage unchanged
    assert not torch.allclose(info["terminal_obs"][:, :2], obs[:, :2])
    assert torch.allclose(C.unscale_x(obs[:, :2]), torch.tensor(C.X_SS, dtype=torch.float64).expand(4, 2))
    assert ((obs[:, 2] >= 1) & (obs[:, 2] <= 2)).all()
    assert env.steps == 0
    _, _, done, _ = env.step(a)
    assert not done.any()


def test_test_mode_runs_the_whole_window_from_empty_storage():
    env = make_env(n=2, mode="test")
    assert env.episode_length == PRICES.n_hours
    assert (env.S == 0).all() and (env.t == 0).all()
    a = torch.zeros(2, 2, dtype=torch.float64)
    for h in range(PRICES.n_hours):
        _, _, done, info = env.step(a)
        assert int(info["hour"][0]) == h
    assert done.all() and (env.t == 0).all() and (env.S == 0).all()


def test_same_seed_same_trajectory():
    def rollout(seed):
        env = make_env(n=8, seed=seed, episode_length=5)
        g = torch.Generator().manual_seed(0)
        obs_seq = [env.observation()]
        for _ in range(12):  # crosses two automatic resets
            obs, _, _, _ = env.step(2 * torch.rand(8, 2, generator=g, dtype=torch.float64) - 1)
            obs_seq.append(obs)
        return torch.stack(obs_seq)

    assert torch.equal(rollout(7), rollout(7))
    assert not torch.equal(rollout(7), rollout(8))
    env = make_env(n=8, seed=7)
    first = env.observation()
    env.step(torch.zeros(8, 2, dtype=torch.float64))
    assert torch.equal(env.reset(seed=7), first)


def test_warp_and_torch_plants_agree():
    envs = [make_env(n=6, seed=1, plant=p) for p in ("warp", "torch")]
    a = torch.tensor([[0.3, -0.7]], dtype=torch.float64).expand(6, 2)
    for _ in range(5):
        (o1, r1, _, _), (o2, r2, _, _) = (e.step(a) for e in envs)
        assert torch.allclose(o1, o2, rtol=1e-12, atol=1e-12) and torch.allclose(r1, r2, rtol=1e-10, atol=1e-12)


def reward_sum(env, actions, x0, S0, seed=5):
    env.reset(seed=seed)
    env.x, env.S = C.unscale_x(x0), S0
    total = 0.0
    for a in actions:
        _, r, _, _ = env.step(a)
        total = total + r.sum()
    return total


def test_reward_gradient_matches_central_differences():
    # start near the bounds so that the constraint penalty is active and differentiated too
    env = make_env(n=2, alpha=1e-4, constraint_weight=1e3, seed=5)
    actions = torch.tensor([[[0.9, -0.8], [-0.95, 0.6]], [[0.7, -0.9], [-0.9, 0.3]], [[0.2, 0.5], [-0.8, -0.4]]],
                           dtype=torch.float64, requires_grad=True)
    x0 = torch.tensor([[0.9, 0.95], [-0.9, -0.95]], dtype=torch.float64, requires_grad=True)
    S0 = torch.tensor([5.8, 0.3], dtype=torch.float64, requires_grad=True)
    inputs = (actions, x0, S0)
    grads = torch.autograd.grad(reward_sum(env, *inputs), inputs)
    assert all(g.abs().max() > 0 for g in grads)
    eps = 1e-6
    for k, grad in enumerate(grads):
        for i in range(grad.numel()):
            def f(delta):
                args = [v.detach().clone() for v in inputs]
                args[k].view(-1)[i] += delta
                return float(reward_sum(env, *args))
            fd = (f(eps) - f(-eps)) / (2 * eps)
            assert grad.flatten()[i].item() == pytest.approx(fd, rel=1e-5, abs=1e-7)


def test_penalty_is_active_in_the_gradient_check():
    env = make_env(n=2, seed=5)
    env.x = C.unscale_x(torch.tensor([[0.9, 0.95], [-0.9, -0.95]], dtype=torch.float64))
    env.S = torch.tensor([5.8, 0.3], dtype=torch.float64)
    _, _, _, info = env.step(torch.tensor([[0.9, -0.8], [-0.95, 0.6]], dtype=torch.float64))
    assert (info["r_con"] > 0).all()


def test_actions_are_clipped():
    e1, e2 = make_env(n=2, seed=2), make_env(n=2, seed=2)
    a = torch.tensor([[3.0, -2.0], [1.5, 0.5]], dtype=torch.float64, requires_grad=True)
    o1, r1, _, _ = e1.step(a)
    o2, r2, _, _ = e2.step(a.detach().clamp(-1, 1))
    assert torch.equal(o1, o2) and torch.equal(r1, r2)
    r1.sum().backward()
    assert a.grad[0].eq(0).all() and a.grad[1, 0] == 0 and a.grad[1, 1] != 0


@pytest.mark.parametrize(
    "action, err, match",
    [
        (torch.zeros(3, 2), ValueError, r"shape \[2, 2\]"),
        (torch.tensor([[0.0, float("nan")], [0.0, 0.0]]), ValueError, r"NaN or inf \(environments \[0\]\)"),
        (torch.tensor([[0.0, 0.0], [float("inf"), 0.0]]), ValueError, r"NaN or inf \(environments \[1\]\)"),
        ([[0.0, 0.0], [0.0, 0.0]], TypeError, "torch.Tensor"),
    ],
)
def test_bad_actions_raise(action, err, match):
    with pytest.raises(err, match=match):
        make_env(n=2).step(action)


def test_detach_cuts_the_graph():
    env = make_env(n=2)
    a = torch.zeros(2, 2, dtype=torch.float64, requires_grad=True)
    env.step(a)
    assert env.x.requires_grad and env.S.requires_grad
    env.detach()
    assert not env.x.requires_grad and not env.S.requires_grad
    _, r, _, _ = env.step(torch.zeros(2, 2, dtype=torch.float64))
    assert not r.requires_grad


def test_config_file_matches_defaults_and_refuses_unknown_keys(tmp_path):
    assert load_config(EnvConfig, REPO / "configs" / "env.yaml") == EnvConfig()
    assert load_config(EnvConfig, None, ["alpha=0.5", "storage_init=[0.5, 1.5]"]).storage_init == (0.5, 1.5)
    bad = tmp_path / "env.yaml"
    bad.write_text("alpha: 1.0\nconstraint_wieght: 3\n")
    with pytest.raises(ConfigError, match="unknown key.*constraint_wieght"):
        load_config(EnvConfig, bad)
    with pytest.raises(ConfigError, match="alpha: expected a number"):
        load_config(EnvConfig, None, ["alpha=lots"])
    with pytest.raises(ConfigError, match="plant must be"):
        load_config(EnvConfig, None, ["plant=jax"])


def test_bad_env_arguments():
    with pytest.raises(ValueError, match="episode_length 999 h exceeds"):
        CSTREnv(2, PRICES, EnvConfig(episode_length=999))
    with pytest.raises(ValueError, match="num_envs"):
        CSTREnv(0, PRICES)
    with pytest.raises(TypeError, match="PriceSeries"):
        CSTREnv(2, [1.0, 2.0])


@pytest.mark.cuda
@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_cuda_env_matches_cpu_env_with_gradients():
    results = []
    for device in ("cpu", "cuda"):
        env = make_env(n=64, seed=4, device=device)
        a = torch.linspace(-1, 1, 128, dtype=torch.float64).view(64, 2).to(device).requires_grad_()
        total = 0.0
        for _ in range(3):
            obs, r, _, _ = env.step(a)
            total = total + r.sum() + obs[:, :3].sum()
        (grad,) = torch.autograd.grad(total, a)
        results.append((obs.cpu(), grad.cpu()))
    (o1, g1), (o2, g2) = results
    assert torch.allclose(o1, o2, rtol=1e-12, atol=1e-12) and torch.allclose(g1, g2, rtol=1e-9, atol=1e-12)


def test_exponent_without_dot_is_a_number():
    assert load_config(EnvConfig, None, ["alpha=3e-3"]).alpha == 3e-3


def test_state_dict_restores_the_environments_exactly_and_refuses_another_batch():
    prices = synthetic_prices("train")
    a = CSTREnv(3, prices, EnvConfig(episode_length=6), seed=1)
    a.step(torch.zeros(3, 2, dtype=torch.float64))
    state = a.state_dict()
    b = CSTREnv(3, prices, EnvConfig(episode_length=6), seed=2)
    b.load_state_dict(state)
    for env in (a, b):  # the same next steps, automatic resets included
        env.trace = [env.step(torch.full((3, 2), 0.1, dtype=torch.float64))[0] for _ in range(7)]
    assert all(torch.equal(x, y) for x, y in zip(a.trace, b.trace))
    with pytest.raises(ValueError, match="holds 3 environments, not 4"):
        CSTREnv(4, prices, EnvConfig(episode_length=6), seed=0).load_state_dict(state)


# --- plant-model mismatch and measurement noise (issue 26) ------------------------------------------------------
def steps(env, n_steps=6, seed=0):
    g = torch.Generator().manual_seed(seed)
    return [env.step(2 * torch.rand(env.num_envs, 2, generator=g, dtype=torch.float64) - 1) for _ in range(n_steps)]


def test_a_fixed_factor_gives_that_plant_and_nothing_else():
    from warp_cstr import integrate
    from warp_cstr.plant import nominal_parameters

    nominal, faster = make_env(n=3, seed=2), make_env(n=3, seed=2, plant_factor={"k": 1.05})
    assert faster.perturbed and not nominal.perturbed
    params = nominal_parameters(3)
    params[:, 1] *= 1.05
    assert torch.equal(faster.plant_params, params)
    x0, a = faster.x, torch.full((3, 2), 0.2, dtype=torch.float64)
    _, _, _, info = faster.step(a)
    assert torch.equal(info["x_quarters"], integrate(x0, info["u"], params=params))
    assert not torch.allclose(info["x_quarters"], nominal.step(a)[3]["x_quarters"])
    # the same start hours and storages as the nominal environment of the same seed
    assert torch.equal(faster.t, nominal.t) and torch.equal(faster.S, nominal.S)


def test_the_torch_plant_takes_the_same_parameters():
    envs = [make_env(n=5, seed=1, plant=p, plant_factor={"k": 0.9, "T_f": 1.01}, plant_spread={"N": 0.02})
            for p in ("warp", "torch")]
    assert torch.equal(envs[0].plant_params, envs[1].plant_params)
    for (o1, r1, _, _), (o2, r2, _, _) in zip(steps(envs[0]), steps(envs[1])):
        assert torch.allclose(o1, o2, rtol=1e-12, atol=1e-12) and torch.allclose(r1, r2, rtol=1e-10, atol=1e-12)


def test_spread_draws_a_plant_per_environment_at_each_reset_and_validation_draws_the_same():
    env = make_env(n=200, seed=4, episode_length=3, plant_factor={"k": 1.1}, plant_spread={"k": 0.1, "T_f": 0.01})
    p0 = env.plant_params.clone()
    k, T_f = p0[:, 1] / C.k, p0[:, 3] / C.T_f
    assert (k >= 1.1 * 0.9).all() and (k <= 1.1 * 1.1).all() and k.std() > 0.03
    assert (abs(T_f - 1) <= 0.01).all() and T_f.std() > 0.003
    others = p0[:, [0, 2, 4, 5]]
    assert torch.equal(others, others.new_tensor([C.V, C.N, C.T_c, C.alpha_c]).expand_as(others))
    steps(env, 3)  # an automatic reset: new plants
    assert not torch.equal(env.plant_params, p0)
    again = make_env(n=200, seed=4, episode_length=3, plant_factor={"k": 1.1}, plant_spread={"k": 0.1, "T_f": 0.01})
    assert torch.equal(again.plant_params, p0)  # the same seed, the same plants
    val = CSTREnv(4, PRICES, EnvConfig(episode_length=2, plant_spread={"k": 0.1}), mode="validate", seed=0,
                  starts=[0, 5, 10, 15])
    first = val.plant_params.clone()
    steps(val, 2)
    assert torch.equal(val.plant_params, first) and not torch.equal(first[0], first[1])


def test_measurement_noise_reaches_the_observation_only():
    exact, noisy = make_env(n=2000, seed=3), make_env(n=2000, seed=3, measurement_noise=0.01)
    a = torch.full((2000, 2), 0.1, dtype=torch.float64, requires_grad=True)
    (o1, r1, _, i1), (o2, r2, _, i2) = exact.step(a), noisy.step(a)
    # plant, reward and violations stay true; only the observed c and T differ
    assert torch.equal(r1, r2) and torch.equal(i1["violation"], i2["violation"])
    assert torch.equal(i2["true_obs"], o1) and torch.equal(o1[:, 2:], o2[:, 2:])
    # scaled units: the range is 2 wide, so the standard deviation is 2 * 0.01
    assert abs((o2[:, :2] - o1[:, :2]).std().item() - 0.02) < 0.002
    assert torch.equal(noisy.observation(), noisy.observation())  # one draw per state, not per call
    o2[:, :2].sum().backward()  # differentiable through the noise
    assert torch.isfinite(a.grad).all() and a.grad.abs().sum() > 0


def test_perturbed_environments_resume_exactly():
    prices = synthetic_prices("train")
    config = EnvConfig(episode_length=4, plant_spread={"k": 0.1}, measurement_noise=0.005)
    a = CSTREnv(3, prices, config, seed=1)
    steps(a, 2)
    state = a.state_dict()
    b = CSTREnv(3, prices, config, seed=2)
    b.load_state_dict(state)
    ta, tb = steps(a, 7, seed=5), steps(b, 7, seed=5)  # automatic resets included
    assert all(torch.equal(x[0], y[0]) and torch.equal(x[1], y[1]) for x, y in zip(ta, tb))
    assert torch.equal(a.plant_params, b.plant_params)


def test_cases_put_several_plants_in_one_batch():
    env = CSTREnv(3, PRICES, EnvConfig(), mode="test", seed=0,
                  plant_factors=[{}, {"k": 1.05}, {"T_f": 0.99}], measurement_noises=[0.0, 0.0, 0.01])
    assert env.plant_params[0, 1] == C.k and env.plant_params[1, 1] == 1.05 * C.k
    assert env.plant_params[2, 3] == 0.99 * C.T_f
    obs = env.observation()
    assert torch.equal(obs[0, :2], obs[1, :2]) and not torch.equal(obs[0, :2], obs[2, :2])
    with pytest.raises(ValueError, match="one entry per environment"):
        CSTREnv(3, PRICES, EnvConfig(), mode="test", plant_factors=[{}])


@pytest.mark.parametrize("override, match", [
    ("plant_factor={k: -1.0}", "plant_factor.k must be a factor > 0"),
    ("plant_factor={k: 0}", "plant_factor.k must be a factor > 0"),
    ("plant_factor={kk: 1.1}", "unknown plant parameter.*kk.*known: V, k, N"),
    ("plant_factor={k: fast}", "plant_factor.k must be a finite number"),
    ("plant_factor=1.05", "plant_factor must be a mapping"),
    ("plant_spread={k: -0.1}", r"plant_spread.k must be a relative half-width in \[0, 1\)"),
    ("plant_spread={T_f: 1.0}", r"plant_spread.T_f must be a relative half-width"),
    ("measurement_noise=-0.01", "measurement_noise must be a share of the range"),
    ("measurement_noise=2", "measurement_noise must be a share"),
])
def test_bad_perturbations_are_named(override, match):
    with pytest.raises(ConfigError, match=match):
        load_config(EnvConfig, None, [override])


def test_a_reset_with_a_seed_restarts_the_plant_and_noise_draws():
    env = make_env(n=4, seed=9, episode_length=2, plant_spread={"k": 0.1}, measurement_noise=0.01)
    first_params, first_obs = env.plant_params.clone(), env.observation()
    steps(env, 3)
    assert torch.equal(env.reset(seed=9), first_obs) and torch.equal(env.plant_params, first_params)


def test_own_noise_seeds_make_an_environments_noise_independent_of_its_batch():
    """noise_seeds: each environment's measurement noise from its own generator: the same draws alone and at any
    place in a batch, other seeds other draws, none for an environment without noise; a state_dict goes on alike."""
    prices = synthetic_prices("test")

    def noises(noise_list, seeds, steps=3):
        env = CSTREnv(len(noise_list), prices, mode="test", seed=0, measurement_noises=noise_list, noise_seeds=seeds)
        out = [env._noise.clone()]
        for _ in range(steps):
            env.step(torch.zeros(len(noise_list), 2, dtype=env.dtype))
            out.append(env._noise.clone())
        return torch.stack(out), env

    alone, _ = noises([0.01], [7])
    batch, env = noises([0.02, 0.0, 0.01], [5, None, 7])
    assert torch.equal(batch[:, 2], alone[:, 0]) and (batch[:, 1] == 0).all()
    assert not torch.equal(batch[:, 0] / 2, alone[:, 0])  # seed 5 draws other numbers than seed 7
    state = env.state_dict()
    after = [env.step(torch.zeros(3, 2, dtype=env.dtype)) and env._noise.clone() for _ in range(2)]
    env.load_state_dict(state)
    again = [env.step(torch.zeros(3, 2, dtype=env.dtype)) and env._noise.clone() for _ in range(2)]
    assert all(torch.equal(a, b) for a, b in zip(after, again))
    with pytest.raises(ValueError, match="noise_seeds\\[0\\] is None"):
        CSTREnv(1, prices, mode="test", measurement_noises=[0.01], noise_seeds=[None])
    with pytest.raises(ValueError, match="one entry per environment"):
        CSTREnv(2, prices, mode="test", measurement_noises=[0.01, 0.01], noise_seeds=[1])
