import numpy as np
import torch

from warp_cstr import constants as C
from warp_cstr.reference import cstr_rhs


def test_scaling_maps_bounds_to_unit_box_and_back():
    x = torch.tensor([C.X_LB, C.X_UB, C.X_SS], dtype=torch.float64)
    xs = C.scale_x(x)
    assert torch.allclose(xs[0], torch.tensor([-1.0, -1.0], dtype=torch.float64))
    assert torch.allclose(xs[1], torch.tensor([1.0, 1.0], dtype=torch.float64))
    assert torch.allclose(C.unscale_x(xs), x)
    u = C.unscale_u(np.array([[0.5, -0.2]]))
    assert np.allclose(u, [[1 + 0.2 * 0.5, 350 * (-0.2 + 1)]])  # SPEC: rho = 1 + 0.2 u0, F = 350 (u1 + 1)
    assert np.allclose(C.scale_u(u), [[0.5, -0.2]])


def test_steady_state_is_near_a_fixed_point():
    residual = cstr_rhs(np.array(C.X_SS), C.rho_ss, C.F_ss)
    assert np.abs(residual).max() < 1e-4  # SPEC: residual about 3e-5
