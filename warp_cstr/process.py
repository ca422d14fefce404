"""A process: everything the method needs to know about one plant, in one object (issue 36; do-mpc's split: a user
writes only the model, the simulator and the controllers read it).

A :class:`Process` names its states and inputs (units, bounds, and so the scaling to [-1, 1]), its steady state,
its physical parameters, its right-hand side dx/dt = f(x, u, p) and its economics. The right-hand side is written
twice, since Warp compiles only its own typed functions:

- ``warp_rhs(types)``: returns a ``wp.func`` ``(x: vec_x, u: vec_u, p: vec_p) -> vec_x`` for the scalar and
  vector types given (``types.scalar``, ``types.vec_x``, ...), which :mod:`warp_cstr.plant`'s generic RK4 kernel
  integrates with tape gradients;
- ``rhs(x, u, p, exp)``: the same equations on lists of components, one definition that serves numpy, torch and
  CasADi alike (the reference integrators and the NMPC): `exp` is the backend's exponential.

`tests/test_processes.py` checks every registered process for free: the two right-hand sides agree to 1e-12 at
random states, the Warp gradients match finite differences, the steady state is a fixed point, and the bounds
contain it.
"""
from __future__ import annotations

import dataclasses
from typing import Callable, Optional, Sequence


@dataclasses.dataclass(frozen=True)
class Variable:
    """A state or an input: its name (as the code and the metrics write it), unit and bounds. The bounds also scale
    it: x~ = 2 (x - lb) / (ub - lb) - 1 is -1 and 1 at them."""

    name: str
    unit: str
    lb: float
    ub: float
    description: str = ""

    def __post_init__(self):
        if not self.lb < self.ub:
            raise ValueError(f"variable {self.name}: need lb < ub, got [{self.lb}, {self.ub}]")


@dataclasses.dataclass(frozen=True)
class Storage:
    """A product storage that production fills and a constant demand drains, in hours of nominal production:
    dS/dt = fill(u) per control step; bounds [lb, ub]; the MPC's terminal target S_end >= terminal_target."""

    name: str
    unit: str
    lb: float
    ub: float
    terminal_target: float
    fill: Callable  # u (physical, [..., n_u]) -> the storage's change over one control step


@dataclasses.dataclass(frozen=True)
class Process:
    name: str
    description: str
    states: tuple[Variable, ...]
    inputs: tuple[Variable, ...]
    x_ss: tuple[float, ...]  # steady state (physical units)
    u_ss: tuple[float, ...]
    parameters: tuple[str, ...]  # names of the physical parameters (plant_factor, plant_spread, the robustness grid)
    nominal: tuple[float, ...]  # their nominal values
    rhs: Callable  # (x: list, u: list, p: list, exp) -> list: dx/dt, one definition for numpy, torch and CasADi
    warp_rhs: Callable  # (WarpTypes) -> wp.func (x: vec_x, u: vec_u, p: vec_p) -> vec_x
    # cost of one control step = price * sum_j price_weights[j] * u_j * dt: the economic stage cost, linear in the
    # inputs (so the MPC's objective is linear), e.g. the CSTR's coolant flow F bought at the electricity price
    price_weights: tuple[float, ...]
    storage: Optional[Storage] = None
    constrained: Optional[tuple[str, ...]] = None  # the states whose bounds count as violations (None: all)
    # the Warp kernel's parameter rows from the physical ones (e.g. the CSTR's 1 / V, so that the kernel multiplies)
    kernel_parameters: Optional[Callable] = None

    def __post_init__(self):
        n_x, n_u = len(self.states), len(self.inputs)
        for what, values, n in (("x_ss", self.x_ss, n_x), ("u_ss", self.u_ss, n_u),
                                ("price_weights", self.price_weights, n_u), ("nominal", self.nominal,
                                                                           len(self.parameters))):
            if len(values) != n:
                raise ValueError(f"process {self.name}: {what} has {len(values)} values for {n}")
        names = [v.name for v in self.states + self.inputs] + list(self.parameters)
        if len(set(names)) != len(names):
            raise ValueError(f"process {self.name}: names must be unique, got {names}")
        unknown = set(self.constrained or ()) - {v.name for v in self.states}
        if unknown:
            raise ValueError(f"process {self.name}: constrained names unknown states {sorted(unknown)}")

    # --- sizes and bounds -------------------------------------------------------------------------------------
    @property
    def n_x(self) -> int:
        return len(self.states)

    @property
    def n_u(self) -> int:
        return len(self.inputs)

    @property
    def n_p(self) -> int:
        return len(self.parameters)

    @property
    def x_lb(self) -> tuple[float, ...]:
        return tuple(v.lb for v in self.states)

    @property
    def x_ub(self) -> tuple[float, ...]:
        return tuple(v.ub for v in self.states)

    @property
    def u_lb(self) -> tuple[float, ...]:
        return tuple(v.lb for v in self.inputs)

    @property
    def u_ub(self) -> tuple[float, ...]:
        return tuple(v.ub for v in self.inputs)

    def rhs_array(self, x, u, p: Optional[Sequence] = None, inputs: Optional[list] = None):
        """dx/dt along the last axis of numpy arrays or torch tensors (u: inputs along the last axis, or `inputs`:
        one number or array per input; p: parameters along the last axis, or None: the nominal ones)."""
        import numpy as np
        import torch

        is_torch = isinstance(x, torch.Tensor)
        p = self.nominal if p is None else [p[..., j] for j in range(self.n_p)]
        inputs = [u[..., j] for j in range(self.n_u)] if inputs is None else inputs
        dx = self.rhs([x[..., i] for i in range(self.n_x)], inputs, list(p), torch.exp if is_torch else np.exp)
        return (torch.stack if is_torch else np.stack)(dx, -1)

    def rhs_casadi(self, x, u, p: Optional[Sequence] = None):
        """dx/dt as a CasADi column (x, u: CasADi vectors; p: values or symbols, default the nominal ones)."""
        import casadi as ca

        p = self.nominal if p is None else p
        return ca.vertcat(*self.rhs([x[i] for i in range(self.n_x)], [u[j] for j in range(self.n_u)],
                                    [p[j] for j in range(self.n_p)], ca.exp))


@dataclasses.dataclass(frozen=True)
class WarpTypes:
    """The Warp types a process's warp_rhs is built for (one set per dtype)."""

    scalar: type
    vec_x: type
    vec_u: type
    vec_p: type
