"""What every process shares: the time grid, the price look-ahead and the scaling to [-1, 1] (SPEC 3 and 6).

A process (warp_cstr.process) brings its own variables and bounds; the grid on which the plant is sampled and the
controllers plan is the method's, not the plant's.
"""
from __future__ import annotations

import numpy as np
import torch

DT_CTRL = 1.0  # h, one control step (zero-order hold)
N_QUARTERS = 4  # the simulator reports the state at the four 15-minute points of a control step
DT_QUARTER = DT_CTRL / N_QUARTERS
PRICE_HORIZON = 9  # the controller knows the prices of hours t .. t+8


def _like(ref, values):
    """`values` as an array of the same kind, dtype and device as `ref` (torch tensor or numpy array)."""
    if isinstance(ref, torch.Tensor):
        return torch.as_tensor(values, dtype=ref.dtype, device=ref.device)
    return np.asarray(values, dtype=np.asarray(ref).dtype if np.asarray(ref).dtype.kind == "f" else float)


def to_scaled(value, lb, ub):
    """Linear map of [lb, ub] to [-1, 1] along the last axis: x~ = 2 (x - lb) / (ub - lb) - 1."""
    lb, ub = _like(value, lb), _like(value, ub)
    return 2.0 * (value - lb) / (ub - lb) - 1.0


def from_scaled(scaled, lb, ub):
    """Inverse of :func:`to_scaled`."""
    lb, ub = _like(scaled, lb), _like(scaled, ub)
    return lb + 0.5 * (scaled + 1.0) * (ub - lb)


def bound_distance(value, lb, ub):
    """Distance outside [lb, ub] over the range ub - lb along the last axis, zero inside (SPEC 8's violation
    size)."""
    lb, ub = _like(value, lb), _like(value, ub)
    relu = torch.relu if isinstance(value, torch.Tensor) else (lambda a: np.maximum(a, 0.0))
    return (relu(lb - value) + relu(value - ub)) / (ub - lb)
