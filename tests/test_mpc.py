"""The Koopman-eNMPC QP layer against a tight independent reference (Clarabel) and finite differences."""
import numpy as np
import pytest
import torch

from training.models.koopman import KoopmanModel
from training.mpc import MPCConfig, condense
from training.mpc.backends import solve_cvxpylayers, solve_ipm, solve_qpth, subset
from training.mpc.ipm import solve as ipm_solve
from training.mpc.policy import KoopmanMPC
from training.mpc.reference import solve_clarabel
from warp_cstr import synthetic_prices

N_INSTANCES = 200
QPTH_INSTANCES = N_INSTANCES


def _subset(ref, n):
    return type(ref)(ref.x[:n], ref.row_slack[:n], ref.objective[:n], ref.solved[:n])


@pytest.fixture(scope="module")
def model(tiny_si_model):
    return tiny_si_model


def instances(n, seed=0):
    """States near and beyond the bounds, storage at 0, 6 and in between, 9-hour windows of the synthetic training
    prices (the same instances on every machine, whether or not the real price file is there)."""
    g = torch.Generator().manual_seed(seed)
    x = 1.4 * (2 * torch.rand(n, 2, generator=g, dtype=torch.float64) - 1)
    S0 = torch.where(torch.arange(n) % 3 == 0, torch.zeros(n, dtype=torch.float64),
                     torch.where(torch.arange(n) % 3 == 1, torch.full((n,), 6.0, dtype=torch.float64),
                                 6 * torch.rand(n, generator=g, dtype=torch.float64)))
    series = synthetic_prices("train")
    starts = torch.randint(0, len(series.prices) - 9, (n,), generator=g)  # (the draws of before the look-ahead cut)
    prices = torch.as_tensor(series.prices)[starts[:, None] + torch.arange(9)]
    return x, S0, prices


def build(model, x, S0, prices, cfg=None, **kw):
    # the torch IPM unless a test names another backend (the default "auto" would take the Warp IPM for these
    # small CPU batches, and the tests of the torch IPM, its compiled step among them, would no longer reach it)
    cfg = cfg or MPCConfig(**{"backend": "ipm", **kw})
    return condense(model.A, model.B, model.C, model.encode(x), S0, prices, cfg)


@pytest.fixture(scope="module")
def problem(model):
    x, S0, prices = instances(N_INSTANCES)
    with torch.no_grad():
        qp = build(model, x, S0, prices)
    return x, S0, prices, qp, solve_clarabel(qp)


def test_instances_exercise_the_slacks(problem):
    *_, qp, ref = problem
    assert ref.solved.all()
    s = ref.x[:, 18:]
    assert (s.max(1) > 1e-6).mean() > 0.3  # many instances violate a soft bound
    assert ((np.abs(ref.v) > 1 - 1e-6).any(1)).mean() > 0.5  # and many have moves at their bounds


@pytest.mark.parametrize("backend", ["ipm", "qpth", "cvxpylayers"])
def test_first_move_matches_reference(model, problem, backend):
    x, S0, prices, qp, ref = problem
    with torch.no_grad():
        if backend == "ipm":
            v, converged, _ = solve_ipm(qp)
        elif backend == "qpth":
            n = QPTH_INSTANCES
            x, S0, prices, ref = x[:n], S0[:n], prices[:n], _subset(ref, n)
            v, converged, _ = solve_qpth(subset(qp, slice(0, n)))
        else:
            v, converged, _ = solve_cvxpylayers(model.A, model.B, model.C, model.encode(x), S0, prices, qp.config)
    assert converged.all()
    err = np.abs(v[:, :2].numpy() - ref.v[:, :2])
    assert err.max() < 1e-4, f"{backend}: worst first-move error {err.max():.2e}"


def test_exact_penalty_matches_reference(model):
    x, S0, prices = instances(64, seed=3)
    with torch.no_grad():
        qp = build(model, x, S0, prices, penalty="exact")
        v, converged, _ = solve_ipm(qp)
    ref = solve_clarabel(qp)
    assert converged.all() and np.abs(v[:, :2].numpy() - ref.v[:, :2]).max() < 1e-4


def test_regulariser_effect_is_small(problem, model):
    *_, qp, ref = problem
    unreg = solve_clarabel(qp, u_reg=0.0)
    obj_without_reg = ref.objective - 0.5 * qp.config.u_reg * (ref.v ** 2).sum(1)
    rel_gap = (obj_without_reg - unreg.objective) / np.maximum(1.0, np.abs(unreg.objective))
    assert rel_gap.max() < 1e-6
    assert np.abs(ref.v[:, :2] - unreg.v[:, :2]).max() < 1e-3


# --- gradients --------------------------------------------------------------------------------------------------
def _params(model):
    return {"A": model.A, "B": model.B, "C": model.C, **{f"enc{i}": p for i, p in enumerate(model.encoder.parameters())}}


def _first_move_ref(model, params, x, S0, prices):
    """First move of the Clarabel reference for a parameter set, plus its active rows."""
    saved = {k: p.detach().clone() for k, p in _params(model).items()}
    with torch.no_grad():
        for k, p in _params(model).items():
            p.copy_(params[k])
        qp = build(model, x, S0, prices)
        for k, p in _params(model).items():
            p.copy_(saved[k])
    ref = solve_clarabel(qp)
    return ref.v[:, :2], ref.row_slack < 1e-7


FD_EPS = 1e-6
DIRECTIONS = ("x", "prices", "theta")
# A row whose slack t and multiplier lambda both stay above this at the IPM's tolerance is not yet resolved as
# active or inactive (lambda / t ~ 0.1-1, where the QP's curvature in its flat directions is u_reg = 1e-6): there
# the implicit derivative is that of the barrier problem, not of the QP, and differs from it by about min(t, lambda)
# (measured: 2.3e-5 at min(t, lambda) = 2.2e-5). Such instances are left out of the comparison.
UNDECIDED = 1e-6


@pytest.fixture(scope="module")
def fd_problem(model):
    """40 instances with random directions in x, the prices and all model parameters theta; central differences
    of the Clarabel reference's first move (computed once, shared by the checks of right and wrong backwards)."""
    n = 40
    x, S0, prices = instances(n, seed=7)
    g = torch.Generator().manual_seed(11)
    w = torch.randn(n, 2, generator=g, dtype=torch.float64)
    params = {k: p.detach().clone() for k, p in _params(model).items()}
    directions = {k: torch.randn(p.shape, generator=g, dtype=torch.float64) for k, p in params.items()}
    d_prices = torch.randn(n, 9, generator=g, dtype=torch.float64)
    d_x = torch.randn(n, 2, generator=g, dtype=torch.float64)
    _, active0 = _first_move_ref(model, params, x, S0, prices)
    fd, comparable = {}, {}
    for name in DIRECTIONS:
        step = {k: (FD_EPS * directions[k] if name == "theta" else 0) for k in params}
        dx = FD_EPS * d_x if name == "x" else 0.0
        dp = FD_EPS * d_prices if name == "prices" else 0.0
        up, act_up = _first_move_ref(model, {k: params[k] + step[k] for k in params}, x + dx, S0, prices + dp)
        dn, act_dn = _first_move_ref(model, {k: params[k] - step[k] for k in params}, x - dx, S0, prices - dp)
        fd[name] = ((up - dn) * w.numpy()).sum(1) / (2 * FD_EPS)
        # the reference's active set is the same at both ends of the step: no kink inside it
        comparable[name] = (act_up == active0).all(1) & (act_dn == active0).all(1)
    with torch.no_grad():
        res = ipm_solve(build(model, x, S0, prices))
    decided = ~(torch.minimum(res.t, res.lam).flatten(1) > UNDECIDED).any(1).numpy()
    for name in DIRECTIONS:
        comparable[name] &= decided
    return dict(x=x, S0=S0, prices=prices, w=w, directions=directions, d_x=d_x, d_prices=d_prices, fd=fd,
                comparable=comparable)


def _directional_derivatives(model, prob):
    """The IPM backward's derivative of w_i . v_i[:2] along the three directions, per instance (one backward each,
    so that a shared parameter's gradient holds one instance only)."""
    x, S0, prices, w = prob["x"], prob["S0"], prob["prices"], prob["w"]
    params = _params(model)
    for p in params.values():
        p.requires_grad_(True)
    try:
        xg, pg = x.clone().requires_grad_(), prices.clone().requires_grad_()
        v, converged, _ = solve_ipm(build(model, xg, S0, pg))
        assert converged.all()
        out = {name: np.zeros(len(x)) for name in DIRECTIONS}
        for i in range(len(x)):
            grads = torch.autograd.grad((v[i, :2] * w[i]).sum(), [xg, pg, *params.values()], retain_graph=True,
                                        allow_unused=True)
            gx, gp, *gparams = [torch.zeros(()) if t is None else t for t in grads]
            out["x"][i] = float((gx[i] * prob["d_x"][i]).sum())
            out["prices"][i] = float((gp[i] * prob["d_prices"][i]).sum())
            out["theta"][i] = float(sum((gq * prob["directions"][k]).sum() for gq, k in zip(gparams, params)))
    finally:
        for p in params.values():
            p.requires_grad_(False)
    return out


def _gradient_mismatches(model, prob):
    """(direction, instance, analytical, finite difference) wherever they disagree, over the comparable instances."""
    an = _directional_derivatives(model, prob)
    bad = []
    for name in DIRECTIONS:
        for i in np.flatnonzero(prob["comparable"][name]):
            # directional derivatives are O(1) here; the floor covers a saturated move's ~0 (barrier noise 1e-6)
            if abs(an[name][i] - prob["fd"][name][i]) > 1e-5 + 1e-3 * abs(prob["fd"][name][i]):
                bad.append((name, int(i), an[name][i], prob["fd"][name][i]))
    return bad


def test_gradients_match_finite_differences(model, fd_problem):
    assert _gradient_mismatches(model, fd_problem) == []
    checked = sum(int(c.sum()) for c in fd_problem["comparable"].values())
    assert checked >= 0.75 * 3 * len(fd_problem["x"]), f"only {checked} (instance, direction) pairs comparable"


@pytest.mark.parametrize("wrong", ["Phi", "y0", "c"])
def test_the_gradient_check_fails_on_a_wrong_backward(model, fd_problem, monkeypatch, wrong):
    """The check above can fail: a backward whose gradient to one input is 1 % off is caught."""
    from training.mpc import implicit

    right = implicit.IPMFunction.backward
    position = {"Phi": 0, "y0": 1, "c": 2}[wrong]

    def backward(ctx, *grads):
        out = list(right(ctx, *grads))
        out[position] = 1.01 * out[position]
        return tuple(out)

    monkeypatch.setattr(implicit.IPMFunction, "backward", staticmethod(backward))
    assert len(_gradient_mismatches(model, fd_problem)) >= 3


def test_backends_agree_on_gradients(model):
    n = 12
    x, S0, prices = instances(n, seed=5)
    grads = {}
    for backend in ("ipm", "qpth", "cvxpylayers"):
        pol = KoopmanMPC(model, MPCConfig(backend=backend))
        pg = prices.clone().requires_grad_()
        xg = x.clone().requires_grad_()
        obs = torch.cat([xg, S0[:, None], pg], 1)
        u, info = pol(obs)
        grads[backend] = torch.autograd.grad(u.sum(), (xg, pg))
    assert max(g.abs().max() for g in grads["ipm"]) > 1e-2  # not only pinned moves with zero gradients
    for other in ("qpth", "cvxpylayers"):
        for a, b in zip(grads["ipm"], grads[other]):
            # cvxpylayers' derivative (diffcp, dense) carries ~1e-4 noise where the exact gradient is zero:
            # tolerances relative to the gradient's scale
            assert torch.allclose(a, b, rtol=1e-3, atol=1e-3 * a.abs().max()), (other, (a - b).abs().max())


def test_bad_observations_and_batch_sizes(model):
    pol = KoopmanMPC(model)
    x, S0, prices = instances(1)
    obs = torch.cat([x, S0[:, None], prices], 1)
    u, info = pol(obs)
    assert u.shape == (1, 2) and info["converged"].all()
    with pytest.raises(ValueError, match="NaN or inf"):
        pol(torch.where(torch.arange(12) == 4, float("nan"), obs))
    with pytest.raises(ValueError, match=r"shape \[B, 12\]"):
        pol(obs[:, :11])
    x, S0, prices = instances(4096, seed=9)
    with torch.no_grad():
        u, info = pol(torch.cat([x, S0[:, None], prices], 1))
    assert u.shape == (4096, 2) and info["not_converged"] == 0 and u.abs().max() <= 1 + 1e-9


def test_compiled_ipm_matches_eager(model, problem):
    """The default (torch.compile) IPM step and the eager one take the same iterates."""
    x, S0, prices, qp, _ = problem
    results = {}
    for compiled in (False, True):
        q = build(model, x[:64], S0[:64], prices[:64], compile=compiled)
        with torch.no_grad():
            results[compiled] = solve_ipm(q)
    (v_e, ok_e, it_e), (v_c, ok_c, it_c) = results[False], results[True]
    assert ok_e.all() and ok_c.all()
    assert (it_e - it_c).abs().max() <= 1
    assert (v_e - v_c).abs().max() < 1e-4


@pytest.mark.parametrize("fallback", ["qpth", "cvxpylayers"])
def test_fallback_resolves_instances_the_ipm_did_not_converge_on(model, fallback):
    x, S0, prices = instances(3, seed=11)
    obs = torch.cat([x, S0[:, None], prices], 1)
    u_ref, _ = KoopmanMPC(model)(obs)
    pol = KoopmanMPC(model, MPCConfig(max_iter=3, fallback=fallback))  # too few iterations: none converges
    ob = obs.clone().requires_grad_()
    u, info = pol(ob)
    assert info["not_converged"] == 3 and pol.stats["fallbacks"] == 3
    assert (u - u_ref).abs().max() < 1e-4
    (g,) = torch.autograd.grad(u.sum(), ob)
    assert torch.isfinite(g).all() and g.abs().sum() > 0
    u_none, info = KoopmanMPC(model, MPCConfig(max_iter=3, fallback="none"))(obs)
    assert not info["converged"].any()  # flagged, returned as they are


def test_outputs_are_freed_with_their_graph(model):
    import weakref

    x, S0, prices = instances(4, seed=2)
    v, _, _ = solve_ipm(build(model, x, S0, prices.clone().requires_grad_()))  # the autograd node's own output
    ref = weakref.ref(v)
    del v
    assert ref() is None  # freed by reference counting alone, without waiting for the cycle collector


@pytest.mark.parametrize("backend", ["ipm", "warp"])
def test_instances_where_the_ipm_stalls_get_valid_answers_and_finite_gradients(backend):
    """Eight exact-penalty QPs from SHAC rollouts on which the IPM stalled at round-off (degenerate bounds). On
    them qpth returned moves up to 0.46 outside [-1, 1], and the compiled IPM's iterate of one overflowed to NaN,
    which made the gradient of the shared A, B, C NaN for the whole batch."""
    import pathlib

    from training.models.koopman import KoopmanModel

    data = torch.load(pathlib.Path(__file__).parent / "data" / "stalled_exact_qps.pt")
    model = KoopmanModel()
    with torch.no_grad():
        for name in ("A", "B", "C"):
            getattr(model, name).copy_(data[name])
    cfg = MPCConfig(penalty="exact", backend=backend)
    z0, S0, prices = data["z0"], data["S0"], data["prices"]
    with torch.no_grad():
        ref = solve_clarabel(condense(model.A, model.B, model.C, z0, S0, prices, cfg))
    assert ref.solved.all()

    v, converged, _ = solve_ipm(condense(model.A, model.B, model.C, z0, S0, prices, cfg))
    assert torch.isfinite(v).all()
    v[:, :2].sum().backward()
    assert all(torch.isfinite(p.grad).all() for p in (model.A, model.B, model.C))
    model.zero_grad()

    pol = KoopmanMPC(model, cfg)
    u, info = pol.solve(z0.clone().requires_grad_(), S0, prices)
    assert info["not_converged"] > 0  # (the reason for this test; if the IPM learns to converge here, drop it)
    assert (u.abs() <= 1 + 1e-9).all()
    # These QPs are degenerate: the Warp IPM's round-off lets it converge on one of them (instance 6) at a point
    # whose objective is within 1.2e-10 relative of Clarabel's but whose first move differs by 1e-2 (a flat
    # direction). So: the first move as Clarabel's, or the whole plan as good as Clarabel's.
    with torch.no_grad():
        plan = v.detach()  # the IPM's own answer, before the fallback
        qp = condense(model.A, model.B, model.C, z0, S0, prices, cfg)
        y = plan @ qp.Phi[0].T + qp.y0
        viol = torch.clamp(torch.maximum(y - qp.upper, qp.lower - y), min=0)
        objective = (qp.c * plan).sum(1) + 0.5 * cfg.u_reg * (plan * plan).sum(1) + cfg.M * (viol + viol ** 2).sum(1)
    ref_obj = torch.as_tensor(ref.objective)
    same_move = (u - torch.as_tensor(ref.x[:, :2])).abs().amax(1) < 1e-4
    as_good = (objective - ref_obj) <= 1e-9 * (1 + ref_obj.abs())
    assert (same_move | (as_good & converged)).all()
    assert same_move.float().mean() >= 7 / 8
    u.sum().backward()
    assert all(torch.isfinite(p.grad).all() for p in (model.A, model.B, model.C))


# The Warp IPM (backend "warp", training/mpc/ipm_warp.py): the torch IPM's iteration in one kernel.

@pytest.mark.parametrize("penalty", ["quadratic", "exact"])
def test_warp_ipm_matches_the_torch_ipm(model, problem, penalty):
    from training.mpc import ipm_warp

    x, S0, prices, qp, _ = problem
    with torch.no_grad():
        qp = build(model, x, S0, prices, penalty=penalty)
    ours, theirs = ipm_warp.solve(qp), ipm_solve(qp)
    assert ours.converged.all() and theirs.converged.all()
    assert (ours.v - theirs.v).abs().max() < 1e-8
    assert (ours.s - theirs.s).abs().max() < 1e-8
    # the same iterates up to round-off, so (nearly) always the same stopping iteration
    assert (ours.iterations == theirs.iterations).float().mean() > 0.95


def test_warp_ipm_threads_and_per_instance_models_give_the_same_answer(model, problem):
    from training.mpc import ipm_warp

    *_, qp, _ = problem
    one = ipm_warp.solve(qp, threads=1)
    split = ipm_warp.solve(qp, threads=3)  # three launches on slices of the batch, side by side
    assert torch.equal(one.v, split.v) and torch.equal(one.iterations, split.iterations)
    own = ipm_warp.solve(type(qp)(qp.Phi.expand(qp.batch, -1, -1), qp.y0, qp.c, qp.lower, qp.upper, qp.config))
    assert torch.equal(one.v, own.v)
    minor = ipm_warp.solve(qp, threads=2, instance_minor=True)  # the GPU's scratch layout, here on the CPU
    assert torch.equal(one.v, minor.v) and torch.equal(one.lam, minor.lam)
    # the kernel reads no scratch word it has not written: a GPU's allocator hands back old values, not zeros
    n_r = 3 if qp.config.penalty == "exact" else 2
    for layout in (False, True):
        for array in ipm_warp._scratch(qp.batch, n_r, qp.n_v, qp.y0.shape[1], "cpu", layout)[0]:
            array.fill_(float("nan") if array.dtype == torch.float64 else -7)
        assert torch.equal(one.v, ipm_warp.solve(qp, threads=1, instance_minor=layout).v)


def test_warp_backend_gradients_match_the_torch_ipm(model):
    x, S0, prices = instances(24, seed=3)
    grads = {}
    for backend in ("ipm", "warp"):
        xg, pg = x.clone().requires_grad_(), prices.clone().requires_grad_()
        u, info = KoopmanMPC(model, MPCConfig(backend=backend)).forward(torch.cat([xg, S0[:, None], pg], 1))
        assert info["converged"].all()
        grads[backend] = torch.autograd.grad(u.sum(), (xg, pg))
    for a, b in zip(grads["ipm"], grads["warp"]):
        assert (a - b).abs().max() <= 1e-4 * a.abs().max()


def test_warp_ipm_rejects_what_it_was_not_built_for(problem):
    from training.mpc import ipm_warp

    *_, qp, _ = problem
    with pytest.raises(TypeError, match="float64"):
        ipm_warp.solve(type(qp)(qp.Phi.float(), qp.y0.float(), qp.c.float(), qp.lower, qp.upper, qp.config))
    with pytest.raises(ValueError, match="backend must be"):
        MPCConfig(backend="wrap")


@pytest.mark.cuda
@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_warp_ipm_on_cuda_matches_the_cpu(model, problem):
    from training.mpc import ipm_warp

    *_, qp, _ = problem
    cpu = ipm_warp.solve(qp)
    on_cuda = lambda: type(qp)(*(t.cuda() for t in (qp.Phi, qp.y0, qp.c, qp.lower, qp.upper)), qp.config)  # noqa: E731
    gpu = ipm_warp.solve(on_cuda())
    assert gpu.converged.all()
    assert (gpu.v.cpu() - cpu.v).abs().max() < 1e-8
    side = torch.cuda.Stream()  # torch on a side stream (inputs copied there): the kernel must run in its order
    with torch.cuda.stream(side):
        on_side = ipm_warp.solve(on_cuda()).v.cpu()
    assert (on_side - cpu.v).abs().max() < 1e-8


@pytest.mark.cuda
@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_a_failed_cuda_graph_capture_leaves_torch_on_its_stream():
    from training.mpc.ipm import _capture

    before = torch.cuda.current_stream()
    x = torch.ones(4, device="cuda")
    with pytest.raises(RuntimeError):
        _capture(lambda a: (a * float(a.sum()),), (x,))  # a host sync: not capturable
    assert torch.cuda.current_stream() == before


def test_model_terms_are_reused_only_while_the_model_is_unchanged():
    from training.models.koopman import KoopmanModel
    from training.mpc.problem import model_terms

    m = KoopmanModel(seed=0)
    with torch.no_grad():
        first = model_terms(m.A, m.B, m.C)
        assert model_terms(m.A, m.B, m.C)[1] is first[1]  # reused
        m.A.mul_(0.9)  # an in-place update, as an optimiser's step
        changed = model_terms(m.A, m.B, m.C)
    assert changed[1] is not first[1] and not torch.equal(changed[1], first[1])
    with_grad = model_terms(m.A, m.B, m.C)  # with autograd on: computed afresh, in the graph
    assert with_grad[1].requires_grad and torch.equal(with_grad[1].detach(), changed[1])


def test_backoff_tightens_the_predicted_c_and_T_bounds_in_every_formulation(model):
    x, S0, prices = instances(6, seed=5)
    cfg = MPCConfig(backoff_c=0.2, backoff_T=0.1)
    with torch.no_grad():
        qp = build(model, x, S0, prices, cfg)
        res = ipm_solve(qp)
        v_cvx = solve_cvxpylayers(model.A, model.B, model.C, model.encode(x), S0, prices, cfg)[0]
        v_plain = ipm_solve(build(model, x, S0, prices)).v
    assert res.converged.all()
    y = res.v @ qp.Phi[0].T + qp.y0
    bound = torch.tensor([0.8, 0.9], dtype=y.dtype).repeat(35)
    assert (y[:, :70].abs() <= bound + res.s[:, :70] + 1e-6).all()  # (the IPM's primal tolerance)
    assert (v_cvx[:, :2] - res.v[:, :2]).abs().max() < 1e-4  # the uncondensed formulation backs off the same way
    assert (v_plain - res.v).abs().max() > 1e-3  # and the margin changes the plan
    with pytest.raises(ValueError, match="backoff_c must be in"):
        MPCConfig(backoff_c=1.0)


def test_lower_c_margin_moves_only_c_lower_bound_in_every_formulation(model):
    from training.mpc.problem import bounds

    lower, upper = bounds(torch.float64, "cpu", MPCConfig(backoff_c=0.05, backoff_T=0.1, backoff_c_lower_extra=0.25))
    plain_lower, plain_upper = bounds(torch.float64, "cpu", MPCConfig(backoff_c=0.05, backoff_T=0.1))
    assert torch.allclose(lower[:70:2], torch.tensor(-0.7, dtype=torch.float64))  # c: -(1 - 0.05 - 0.25)
    assert torch.equal(lower[1:70:2], plain_lower[1:70:2])  # T's bounds, c's upper and the storage's as they were
    assert torch.equal(upper, plain_upper) and torch.equal(lower[70:], plain_lower[70:])
    x, S0, prices = instances(6, seed=5)
    cfg = MPCConfig(backoff_c=0.05, backoff_c_lower_extra=0.25, penalty="exact")
    with torch.no_grad():
        qp = build(model, x, S0, prices, cfg)
        res = ipm_solve(qp)
        v_cvx = solve_cvxpylayers(model.A, model.B, model.C, model.encode(x), S0, prices, cfg)[0]
        v_sym = ipm_solve(build(model, x, S0, prices, MPCConfig(backoff_c=0.05, penalty="exact"))).v
    assert res.converged.all()
    y = res.v @ qp.Phi[0].T + qp.y0
    assert (y[:, :70:2] >= -0.7 - res.s[:, :70:2] - 1e-6).all()
    assert (v_cvx[:, :2] - res.v[:, :2]).abs().max() < 1e-4  # the uncondensed formulation moves the same bound
    assert (v_sym - res.v).abs().max() > 1e-3  # and the margin changes the plan
    assert MPCConfig().backoff_lower_extra == {}  # off by default: the bounds as before
    assert MPCConfig.fold_keys({"backoff_c_lower_extra": 0.25, "backoff_c": 0.05}) == {
        "backoff_lower_extra": {"c": 0.25}, "backoff": {"c": 0.05}}  # the flat keys users write
    with pytest.raises(ValueError, match="backoff_c_lower_extra must be in"):
        MPCConfig(backoff_c=0.5, backoff_c_lower_extra=0.5)  # c's lower margin would reach the bound's middle
    with pytest.raises(ValueError, match="backoff_c_lower_extra must be in"):
        MPCConfig(backoff_c_lower_extra=-0.1)


def test_storage_backoff_narrows_the_planned_storage_in_every_formulation(model):
    from training.mpc.problem import N_TRANSITIONS, bounds, layout_of

    lower, upper = bounds(torch.float64, "cpu", MPCConfig(backoff_S=0.1))  # 0.3 h of the 6 h store on each side
    assert torch.allclose(lower[-N_TRANSITIONS:-1], torch.tensor(0.3, dtype=torch.float64))
    assert lower[-1] == layout_of("cstr").storage_target == 1.0
    assert torch.allclose(upper[-N_TRANSITIONS:], torch.tensor(5.7, dtype=torch.float64))
    assert torch.equal(bounds(torch.float64, "cpu", MPCConfig(backoff_S=0.5))[0][-1],
                       torch.tensor(1.5, dtype=torch.float64))
    x, S0, prices = instances(6, seed=11)
    S0 = torch.full_like(S0, 0.05)  # nearly empty: the margin binds at once
    cfg = MPCConfig(backoff_S=0.1, penalty="exact")
    with torch.no_grad():
        qp = build(model, x, S0, prices, cfg)
        res = ipm_solve(qp)
        v_cvx = solve_cvxpylayers(model.A, model.B, model.C, model.encode(x), S0, prices, cfg)[0]
        v_plain = ipm_solve(build(model, x, S0, prices, MPCConfig(penalty="exact"))).v
    assert res.converged.all()
    S_plan = (res.v @ qp.Phi[0].T + qp.y0)[:, 2 * N_TRANSITIONS:]
    assert (S_plan[:, :-1] >= 0.3 - res.s[:, 2 * N_TRANSITIONS:-1] - 1e-6).all()
    assert (v_cvx[:, :2] - res.v[:, :2]).abs().max() < 1e-4  # the uncondensed formulation narrows it the same way
    assert (v_plain - res.v).abs().max() > 1e-3  # and the margin changes the plan
    with pytest.raises(ValueError, match="backoff_S must be in"):
        MPCConfig(backoff_S=1.0)


def test_auto_backend_takes_warp_for_small_cpu_batches_and_the_torch_ipm_for_large(model):
    from training.mpc.problem import AUTO_WARP_BATCH_PER_THREAD, AUTO_WARP_MAX_MOVES, auto_takes_warp

    threads = torch.get_num_threads()
    x, S0, prices = instances(AUTO_WARP_BATCH_PER_THREAD * threads + 8, seed=7)
    obs = torch.cat([x, S0[:, None], prices], 1)
    with torch.no_grad():
        first = {b: KoopmanMPC(model, MPCConfig(backend=b))(obs[:4])[0] for b in ("auto", "warp", "ipm")}
        whole = {b: KoopmanMPC(model, MPCConfig(backend=b))(obs)[0] for b in ("auto", "warp", "ipm")}
    assert torch.equal(first["auto"], first["warp"]) and torch.equal(whole["auto"], whole["ipm"])
    assert not torch.equal(whole["warp"], whole["ipm"])  # (the two differ in round-off, so the check can tell)
    # the limit grows with the threads (the Warp IPM launches once per thread); never on a GPU
    cpu = torch.device("cpu")
    assert auto_takes_warp(AUTO_WARP_BATCH_PER_THREAD * threads, cpu, 18)
    assert not auto_takes_warp(AUTO_WARP_BATCH_PER_THREAD * threads + 1, cpu, 18)
    assert not auto_takes_warp(1, torch.device("cuda"), 18)
    # longer plans than 9 hours' take the kernel only for one instance per thread (its cost grows faster)
    assert AUTO_WARP_MAX_MOVES == 18
    for n_v in (24, 48):  # 12 h and 24 h
        assert auto_takes_warp(threads, cpu, n_v=n_v) and not auto_takes_warp(threads + 1, cpu, n_v=n_v)
    assert MPCConfig().backend == "auto"


def test_storage_weight_prices_storage_slacks_alike_in_every_formulation(model):
    x, S0, prices = instances(6, seed=9)
    S0 = torch.full_like(S0, 0.05)  # nearly empty: the plans must dip below empty or produce more
    for penalty in ("quadratic", "exact"):
        cfg = MPCConfig(storage_weight=10.0, penalty=penalty)
        with torch.no_grad():
            qp = build(model, x, S0, prices, cfg)
            res = ipm_solve(qp)
            v_cvx = solve_cvxpylayers(model.A, model.B, model.C, model.encode(x), S0, prices, cfg)[0]
            plain = ipm_solve(build(model, x, S0, prices, penalty=penalty))
        assert res.converged.all()
        assert (v_cvx[:, :2] - res.v[:, :2]).abs().max() < 1e-4
        # the storage slacks (in hours: the scaled rows' slacks / 10) shrink against the plain weighting
        assert (res.s[:, 70:] / 10).sum() < plain.s[:, 70:].sum()
    with pytest.raises(ValueError, match="storage_weight must be positive"):
        MPCConfig(storage_weight=0.0)


# --- offset-free MPC (issue 26) ---------------------------------------------------------------------------------
def test_offset_free_disturbance_shifts_the_predicted_outputs_and_is_differentiable():
    model = KoopmanModel(seed=0)
    g = torch.Generator().manual_seed(1)
    z0 = torch.randn(3, model.A.shape[0], generator=g, dtype=torch.float64)
    S0, prices = torch.full((3,), 2.0, dtype=torch.float64), 50 + torch.rand(3, 9, generator=g, dtype=torch.float64)
    d = torch.tensor([[0.1, -0.2], [0.0, 0.0], [-0.05, 0.3]], dtype=torch.float64, requires_grad=True)
    plain, shifted = (condense(model.A, model.B, model.C, z0, S0, prices, MPCConfig(), dd) for dd in (None, d))
    diff = (shifted.y0 - plain.y0).detach()
    assert torch.allclose(diff[:, :70].reshape(3, 35, 2), d.detach()[:, None, :].expand(3, 35, 2))
    assert torch.equal(diff[:, 70:], torch.zeros(3, 35, dtype=torch.float64))  # the storage rows: no disturbance
    shifted.y0.sum().backward()
    assert torch.allclose(d.grad, torch.full_like(d, 35.0))


def test_offset_free_matches_cvxpylayers_with_the_disturbance(model):
    """The IPM's answer with a disturbance against the independent, un-condensed cvxpylayers formulation (d a
    parameter of its outputs y_k = C z_k + d)."""
    x, S0, prices = instances(6, seed=7)
    d = torch.tensor([[0.3, -0.1], [-0.4, 0.2], [0.0, 0.5], [0.2, 0.2], [-0.1, -0.3], [0.1, 0.0]],
                     dtype=torch.float64)
    cfg = MPCConfig(backend="ipm", penalty="exact")
    with torch.no_grad():
        z0 = model.encode(x)
        res = ipm_solve(condense(model.A, model.B, model.C, z0, S0, prices, cfg, d))
        v_cvx = solve_cvxpylayers(model.A, model.B, model.C, z0, S0, prices, cfg, d=d)[0]
        v_plain = ipm_solve(build(model, x, S0, prices, cfg)).v
    assert res.converged.all()
    assert (v_cvx[:, :2] - res.v[:, :2]).abs().max() < 1e-4
    assert (v_plain - res.v).abs().max() > 1e-3  # and the disturbance changes the plan


def _offset_obs_and_prediction(model, u):
    """Two equal observations at the steady state and the model's prediction of the next c, T for move u."""
    obs = torch.cat([torch.zeros(2, 2, dtype=torch.float64), torch.full((2, 1), 2.0, dtype=torch.float64),
                     torch.full((2, 9), 50.0, dtype=torch.float64)], 1)
    z = model.encode(obs[:, :2])
    for _ in range(4):
        z = model.step(z, u)
    return obs, model.decode(z)


def test_offset_free_policy_estimates_the_last_hours_prediction_error():
    model = KoopmanModel(seed=4)
    policy = KoopmanMPC(model, MPCConfig(backend="ipm", compile=False, offset_free=True, offset_free_gain=0.5))
    with torch.no_grad():
        obs, _ = _offset_obs_and_prediction(model, torch.zeros(2, 2, dtype=torch.float64))
        u0, info = policy(obs)
        assert torch.equal(info["offset"], torch.zeros(2, 2, dtype=torch.float64))  # nothing seen yet
        _, predicted = _offset_obs_and_prediction(model, u0)
        nxt = obs.clone()
        nxt[:, :2] = predicted + torch.tensor([0.1, -0.2], dtype=torch.float64)  # the plant lands off the prediction
        _, info = policy(nxt)
    # d_1 = d_0 + g (e - d_0) with d_0 = 0, g = 0.5
    assert torch.allclose(info["offset"], torch.tensor([[0.05, -0.1]] * 2, dtype=torch.float64), atol=1e-12)
    policy.reset()
    with torch.no_grad():
        assert torch.equal(policy(nxt)[1]["offset"], torch.zeros(2, 2, dtype=torch.float64))
    with pytest.raises(ValueError, match="offset_free_gain"):
        MPCConfig(offset_free_gain=0.0)


def test_ppo_refuses_offset_free_mpc_and_shac_takes_it():
    from training.agents.ppo import PPOConfig
    from training.agents.shac import SHACConfig

    with pytest.raises(ValueError, match="mpc.offset_free cannot be trained with ppo"):
        PPOConfig(mpc=MPCConfig(offset_free=True))
    assert SHACConfig(mpc=MPCConfig(offset_free=True)).mpc.offset_free


def test_offset_free_policy_predicts_from_the_applied_move():
    """A trainer's exploration noise changes the move the plant gets; the next estimate must be the error of the
    prediction from that move, not from the one the MPC returned."""
    model = KoopmanModel(seed=4)
    policy = KoopmanMPC(model, MPCConfig(backend="ipm", compile=False, offset_free=True, offset_free_gain=1.0))
    with torch.no_grad():
        obs, _ = _offset_obs_and_prediction(model, torch.zeros(2, 2, dtype=torch.float64))
        u0, _ = policy(obs)
        u = (u0 + 0.3).clamp(-1, 1)
        policy.applied(u)
        nxt = obs.clone()
        nxt[:, :2] = _offset_obs_and_prediction(model, u)[1]  # the plant did what the model predicts for u
        _, info = policy(nxt)
    assert info["offset"].abs().max() < 1e-12
    state = policy.offset.state_dict()
    policy.offset.reset()
    policy.offset.load_state_dict(state)
    assert torch.equal(policy.offset.d, info["offset"])
