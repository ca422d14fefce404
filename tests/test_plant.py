import numpy as np
import pytest
import torch

from warp_cstr import DEFAULT_SUBSTEPS, integrate
from warp_cstr import constants as C
from warp_cstr.plant import nominal_parameters
from warp_cstr.reference import integrate_scipy, integrate_torch


def random_batch(n, seed=0, margin=1.2, dtype=torch.float64):
    """States within `margin` times the bounds (scaled units), controls within bounds, physical units."""
    g = torch.Generator().manual_seed(seed)
    x = C.unscale_x(margin * (2 * torch.rand(n, 2, generator=g, dtype=torch.float64) - 1))
    u = C.unscale_u(2 * torch.rand(n, 2, generator=g, dtype=torch.float64) - 1)
    return x.to(dtype), u.to(dtype)


def perturbed_parameters(n, seed=0, spread=0.1):
    """Plant parameter rows with every parameter drawn within +-spread of its nominal value (mismatched plants)."""
    g = torch.Generator().manual_seed(100 + seed)
    return nominal_parameters(n) * (1 + spread * (2 * torch.rand(n, 6, generator=g, dtype=torch.float64) - 1))


# the plant tests run on the nominal plant and on plants whose parameters differ per environment
PLANTS = pytest.mark.parametrize("perturbed", [False, True], ids=["nominal", "perturbed"])


def params_for(n, perturbed, seed=0):
    return perturbed_parameters(n, seed) if perturbed else None


@PLANTS
def test_matches_solve_ivp_float64(perturbed):
    x, u = random_batch(120)
    p = params_for(120, perturbed)
    out = integrate(x, u, params=p)
    assert out.shape == (120, 4, 2) and out.dtype == torch.float64
    ref = integrate_scipy(x.numpy(), u.numpy(), rtol=1e-10, params=None if p is None else p.numpy())
    rel = np.abs(out.numpy() - ref) / np.abs(ref)
    # RK4's truncation error grows with the kinetics: a plant with N 9 % low and T 20 % above its bound reacts
    # several times faster than the nominal one (measured: 6.0e-6 at worst of these 120, against 4e-7 nominal)
    tol = 1e-5 if perturbed else 1e-6
    assert rel[:, -1].max() < tol
    assert rel.max() < tol  # every quarter-hour point, not only the last


def test_float32_close_to_float64():
    x, u = random_batch(64, seed=1)
    out32 = integrate(x.float(), u.float())
    assert out32.dtype == torch.float32
    assert torch.allclose(out32.double(), integrate(x, u), rtol=1e-5, atol=0)


@PLANTS
def test_matches_plain_torch_rk4(perturbed):
    x, u = random_batch(50, seed=2)
    p = params_for(50, perturbed, seed=2)
    for substeps in (1, 3, DEFAULT_SUBSTEPS):  # 3: a step size that is not a power of two
        assert torch.allclose(integrate(x, u, substeps, params=p), integrate_torch(x, u, substeps, p), rtol=1e-13,
                              atol=0)


@PLANTS
def test_gradcheck_float64(perturbed):
    x, u = random_batch(3, seed=3)
    x.requires_grad_()
    u.requires_grad_()
    p = params_for(3, perturbed, seed=3)
    assert torch.autograd.gradcheck(lambda a, b: integrate(a, b, 2, params=p), (x, u), eps=1e-6, atol=1e-8,
                                    rtol=1e-6)


@PLANTS
def test_gradients_match_plain_torch_autograd(perturbed):
    x, u = random_batch(17, seed=4)
    w = torch.randn(17, 4, 2, dtype=torch.float64)
    p = params_for(17, perturbed, seed=4)
    grads = []
    for f in (lambda a, b: integrate(a, b, params=p), lambda a, b: integrate_torch(a, b, DEFAULT_SUBSTEPS, p)):
        a, b = x.clone().requires_grad_(), u.clone().requires_grad_()
        (f(a, b) * w).sum().backward()
        grads.append((a.grad, b.grad))
    for gw, gt in zip(*grads):
        assert torch.allclose(gw, gt, rtol=1e-10, atol=1e-14)


def test_repeated_backward_does_not_accumulate_or_share_buffers():
    x, u = random_batch(5, seed=5)
    x.requires_grad_()
    u.requires_grad_()
    out = integrate(x, u)
    g1 = torch.autograd.grad(out.sum(), (x, u), retain_graph=True)
    g2 = torch.autograd.grad(out.sum(), (x, u), retain_graph=True)
    g3 = torch.autograd.grad((2 * out).sum(), (x, u))
    for a, b, c in zip(g1, g2, g3):
        assert torch.equal(a, b)
        assert torch.allclose(c, 2 * a)
    # a second, independent call leaves the first call's gradients untouched
    out2 = integrate(x, u)
    torch.autograd.grad(out2[:, -1, 0].sum(), (x, u))
    assert torch.equal(g1[0], g2[0])
    assert x.grad is None and u.grad is None


@pytest.mark.parametrize("n", [1, 7, 1000])
def test_any_batch_size(n):
    x, u = random_batch(n, seed=n)
    out = integrate(x, u)
    assert out.shape == (n, 4, 2)
    assert torch.isfinite(out).all()


def test_gradient_only_for_inputs_that_need_it():
    x, u = random_batch(4)
    u.requires_grad_()
    integrate(x, u)[:, -1].sum().backward()
    assert u.grad is not None and torch.isfinite(u.grad).all() and x.grad is None


@pytest.mark.parametrize(
    "x, u, match",
    [
        (torch.zeros(3, 3), torch.zeros(3, 2), r"x must have shape \[N, 2\]"),
        (torch.zeros(3, 2), torch.zeros(4, 2), "same batch size"),
        (torch.zeros(3, 2, dtype=torch.int64), torch.zeros(3, 2, dtype=torch.int64), "float32 or float64"),
        (torch.full((2, 2), float("nan")), torch.zeros(2, 2), "finite"),
        (torch.zeros(2, 2), torch.zeros(2, 2, dtype=torch.float64), "share dtype"),
    ],
)
def test_bad_inputs_raise_clear_errors(x, u, match):
    with pytest.raises((ValueError, TypeError), match=match):
        integrate(x, u)


def test_nominal_parameter_rows_give_the_default_plant_exactly_and_others_differ():
    x, u = random_batch(9, seed=8)
    assert torch.equal(integrate(x, u, params=nominal_parameters(9)), integrate(x, u))
    faster = nominal_parameters(9)
    faster[:, 1] *= 1.05  # k
    out = integrate(x, u, params=faster)
    assert not torch.allclose(out, integrate(x, u))
    assert torch.allclose(out, torch.as_tensor(integrate_scipy(x.numpy(), u.numpy(), params=faster.numpy())),
                          rtol=1e-6, atol=0)
    # one row per environment: environment 0 perturbed alone leaves the others as they were
    one = nominal_parameters(9)
    one[0, 3] *= 0.99  # T_f
    out = integrate(x, u, params=one)
    assert not torch.equal(out[0], integrate(x, u)[0]) and torch.equal(out[1:], integrate(x, u)[1:])


@pytest.mark.parametrize("change, match", [
    (lambda p: p[:, :5], r"params must have shape \[4, 6\]"),
    (lambda p: p.index_fill(1, torch.tensor([1]), -300.0), "nominal value.s sign.*k"),
    (lambda p: p.index_fill(1, torch.tensor([4]), float("nan")), "finite"),
])
def test_bad_parameter_rows_raise_clear_errors(change, match):
    x, u = random_batch(4)
    with pytest.raises(ValueError, match=match):
        integrate(x, u, params=change(nominal_parameters(4)))


def test_bad_substeps():
    x, u = random_batch(2)
    with pytest.raises(ValueError, match="substeps"):
        integrate(x, u, substeps=0)
    with pytest.raises(ValueError, match="substeps"):
        integrate(x, u, substeps=17)


@pytest.mark.cuda
@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
@PLANTS
def test_cuda_matches_cpu(perturbed):
    p = params_for(256, perturbed, seed=6)
    for dtype, tol in ((torch.float64, 1e-12), (torch.float32, 1e-5)):
        x, u = random_batch(256, seed=6, dtype=dtype)
        xc, uc = x.cuda().requires_grad_(), u.cuda().requires_grad_()
        out = integrate(xc, uc, params=None if p is None else p.cuda())
        assert out.device.type == "cuda"
        out.sum().backward()
        xr, ur = x.clone().requires_grad_(), u.clone().requires_grad_()
        ref = integrate(xr, ur, params=p)
        ref.sum().backward()
        assert torch.allclose(out.cpu(), ref, rtol=tol, atol=0)
        assert torch.allclose(xc.grad.cpu(), xr.grad, rtol=tol * 10, atol=tol)
        assert torch.allclose(uc.grad.cpu(), ur.grad, rtol=tol * 10, atol=tol)


def test_outputs_are_freed_with_their_graph():
    """No reference cycle through the autograd node keeps an output (and its tape) alive: such a cycle leaked
    memory in long SHAC runs."""
    import weakref

    x = torch.tensor([[0.1, 0.6]] * 3, dtype=torch.float64, requires_grad=True)
    u = torch.tensor([[1.0, 1.0]] * 3, dtype=torch.float64, requires_grad=True)
    out = integrate(x, u)
    ref = weakref.ref(out)
    del out
    assert ref() is None  # freed by reference counting alone, without waiting for the cycle collector
