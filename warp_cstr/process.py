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

from .grid import PRICE_HORIZON, bound_distance, from_scaled, to_scaled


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
    """A product storage that production fills and a demand drains, linear in the inputs (so that the MPC's storage
    rows stay linear): dS/dt = sum_j rates[j] u_j - demand, u physical. Its bounds [lb, ub] count as violations;
    the MPC's plan ends with S_end >= terminal_target (SPEC 6)."""

    name: str
    unit: str
    lb: float
    ub: float
    terminal_target: float
    rates: tuple[float, ...]  # dS/dt per unit of each input (zero for inputs that do not produce)
    demand: float  # dS/dt drained whatever the inputs (the CSTR's: one hour of nominal production per hour)

    def __post_init__(self):
        if not self.lb < self.ub:
            raise ValueError(f"storage {self.name}: need lb < ub, got [{self.lb}, {self.ub}]")
        if not self.lb <= self.terminal_target <= self.ub:
            raise ValueError(f"storage {self.name}: terminal_target {self.terminal_target} outside [{self.lb}, "
                             f"{self.ub}]")

    def fill(self, u, dt: float = 1.0):
        """The storage's change over `dt` hours at the physical inputs u [..., n_u]."""
        terms = [u[..., j] if r == 1.0 else r * u[..., j] for j, r in enumerate(self.rates) if r != 0]
        rate = sum(terms[1:], terms[0]) - self.demand
        return rate if dt == 1.0 else rate * dt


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
    # the system-identification data settings of this process (DataConfig fields, e.g. {"hours": 48}); a run's own
    # data.* settings win. Empty: the defaults (chosen for the CSTR, docs/sysid.md)
    sysid_data: dict = dataclasses.field(default_factory=dict, hash=False, compare=False)
    # the right-hand side for CasADi, where it must differ from `rhs` in its rounding (None: `rhs` itself). The
    # CSTR's keeps the NMPC's original association, (1 - c) rho / V, so that its committed results stay bit for bit.
    casadi_rhs: Optional[Callable] = None
    # RK4 substeps per quarter hour of the simulator, the SI data and the true-model NMPC (a stiff plant needs
    # more; the CSTR's 4: docs/plant.md). Above 16, a product of two numbers up to 16 (Warp unrolls 16 at most).
    substeps: int = 4

    def __post_init__(self):
        n_x, n_u = len(self.states), len(self.inputs)
        for what, values, n in (("x_ss", self.x_ss, n_x), ("u_ss", self.u_ss, n_u),
                                ("price_weights", self.price_weights, n_u), ("nominal", self.nominal,
                                                                           len(self.parameters))):
            if len(values) != n:
                raise ValueError(f"process {self.name}: {what} has {len(values)} values for {n}")
        if self.storage is not None and len(self.storage.rates) != n_u:
            raise ValueError(f"process {self.name}: storage rates has {len(self.storage.rates)} values for {n_u}")
        if self.storage is not None and not any(self.storage.rates):
            raise ValueError(f"process {self.name}: no input fills the storage (rates all zero)")
        names = [v.name for v in self.states + self.inputs] + list(self.parameters)
        names += [self.storage.name] if self.storage is not None else []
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

    @property
    def constrained_states(self) -> tuple[int, ...]:
        """Indices of the states whose bounds count as violations (all, unless `constrained` names some)."""
        names = self.constrained or tuple(v.name for v in self.states)
        return tuple(i for i, v in enumerate(self.states) if v.name in names)

    @property
    def bounded(self) -> tuple:
        """The variables whose bounds count as violations, in the order of the violation columns: the constrained
        states, then the storage (if any)."""
        return tuple(self.states[i] for i in self.constrained_states) + ((self.storage,) if self.storage else ())

    @property
    def obs_dim(self) -> int:
        """The observation's length with the default nine known prices (obs_size for another horizon)."""
        return self.obs_size(PRICE_HORIZON)

    def obs_size(self, hours: int = PRICE_HORIZON) -> int:
        """The observation's length: the scaled states, the storage (if any), `hours` known prices."""
        return self.n_x + (self.storage is not None) + hours

    def split_obs(self, obs):
        """(scaled states [..., n_x], storage [...] or None, prices [..., hours]) of observations; the known prices
        are what follows the storage (nine by default, EnvConfig.horizon_hours)."""
        n_x, n_s = self.n_x, int(self.storage is not None)
        S = obs[..., n_x] if n_s else None
        return obs[..., :n_x], S, obs[..., n_x + n_s:]

    def check_obs(self, obs, who: str, hours: int = PRICE_HORIZON) -> None:
        """A clear error for observations that are not a finite [B, obs_size(hours)] tensor or array."""
        import numpy as np
        import torch

        shape = tuple(obs.shape) if hasattr(obs, "shape") else None
        size = self.obs_size(hours)
        if shape is None or len(shape) != 2 or shape[1] != size:
            raise ValueError(f"{who}: observation must have shape [B, {size}] (process {self.name}, {hours} known "
                             f"prices), got {list(shape) if shape is not None else type(obs).__name__}")
        finite = torch.isfinite(obs).all(1) if isinstance(obs, torch.Tensor) else np.isfinite(obs).all(1)
        if not finite.all():
            bad = (~finite).nonzero()[0] if not isinstance(obs, torch.Tensor) else (~finite).nonzero().flatten()
            raise ValueError(f"{who}: observation holds NaN or inf (rows {[int(i) for i in bad[:10]]})")

    # --- scaling (the bounds at -1 and 1) ----------------------------------------------------------------------
    def scale_x(self, x):
        return to_scaled(x, self.x_lb, self.x_ub)

    def unscale_x(self, x_scaled):
        return from_scaled(x_scaled, self.x_lb, self.x_ub)

    def scale_u(self, u):
        return to_scaled(u, self.u_lb, self.u_ub)

    def unscale_u(self, u_scaled):
        return from_scaled(u_scaled, self.u_lb, self.u_ub)

    def violation(self, bounded):
        """Distance outside the bounds of the bounded variables [..., n_b] (states then storage, physical), each
        over its range: SPEC 8's violation size."""
        return bound_distance(bounded, [v.lb for v in self.bounded], [v.ub for v in self.bounded])

    def priced(self, u):
        """sum_j price_weights[j] u_j [...] at physical inputs u [..., n_u]: what one unit of price costs per hour
        (zero weights left out, so that the CSTR's is exactly its F)."""
        terms = [u[..., j] if w == 1.0 else w * u[..., j] for j, w in enumerate(self.price_weights) if w != 0]
        if not terms:
            return 0.0 * u[..., 0]
        return sum(terms[1:], terms[0])

    @property
    def steady_state_priced(self) -> float:
        """priced() at the steady state, in Python double precision (the CSTR's: F_ss)."""
        return sum(w * u for w, u in zip(self.price_weights, self.u_ss))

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
        rhs = self.casadi_rhs or self.rhs
        return ca.vertcat(*rhs([x[i] for i in range(self.n_x)], [u[j] for j in range(self.n_u)],
                               [p[j] for j in range(self.n_p)], ca.exp))


@dataclasses.dataclass(frozen=True)
class WarpTypes:
    """The Warp types a process's warp_rhs is built for (one set per dtype)."""

    scalar: type
    vec_x: type
    vec_u: type
    vec_p: type
