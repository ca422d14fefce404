"""Batched, differentiable CSTR environment with product storage (SPEC section 3), on torch tensors.

Observation ``[c~, T~, S, p_t .. p_{t+8}]`` (scaled state, storage in hours, prices in EUR/MWh); action the scaled
controls ``u~`` in [-1, 1]^2 held for one hour; reward ``r_t = alpha * r_cost_t - r_con_t`` with the penalty
``r_con_t = w * mean over (c, T, S) of relu(x~^2 - 1)`` (``relu_sq``, SPEC 3 revised) or the first SPEC's
``w * sum of v^2`` (``squared``; v the violation over the variable's range), plus an optional linear term. The next
observation and the reward are differentiable with respect to the action and the previous state; call
:meth:`CSTREnv.detach` to cut the graph (between SHAC windows).

Beyond the paper (issue 26): each environment can hold its own plant (SPEC 1's parameters times fixed factors,
optionally drawn anew at each reset), and the observed c and T can carry Gaussian measurement noise. The reward,
the violations and the state the plant integrates stay the true ones.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Optional, Sequence

import numpy as np
import torch

from . import grid as G
from .plant import check_substeps, integrate_unchecked, kernel_parameters
from .prices import PriceSeries, check_horizon
from .process import Process
from .processes import get_process
from .reference import integrate_torch

_DTYPES = {"float64": torch.float64, "float32": torch.float32}
PENALTIES = ("relu_sq", "squared")


@dataclasses.dataclass
class EnvConfig:
    """Environment settings; the reward weights are hyperparameters (SPEC 3, choice)."""

    alpha: float = 2.5e-5  # weight of the cost reward r_cost [EUR/MWh * 1/h * h] (the group's default)
    constraint_weight: float = 1.0  # w, the weight of the penalty r_con
    # r_con: "relu_sq" = mean over (c, T, S) of relu(x~^2 - 1), x~ scaled so that the bounds are -1 and 1 (SPEC 3,
    # the group's form: 4 v + 4 v^2 per variable at a violation v, slope 4 at the bound); "squared" = sum of v^2
    # (the first SPEC: slope zero at the bound, so that grazes are all but free; kept for the comparison)
    penalty: str = "relu_sq"
    # Weight on the sum of the violations themselves, added to r_con beside w times either form (0: none).
    constraint_linear_weight: float = 0.0
    episode_length: int = 168  # hours per training episode (one week); test episodes cover the whole window
    storage_init: tuple[float, float] = (1.0, 2.0)  # training resets draw S uniformly from this interval
    substeps: Optional[int] = None  # RK4 substeps per 15 minutes (None: the process's; the CSTR's 4)
    plant: str = "warp"  # "warp" (the Warp kernels) or "torch" (the plain-PyTorch reference RK4)
    dtype: str = "float64"
    device: str = "cpu"
    # Plant-model mismatch and measurement noise (default: the nominal plant, exact measurements). Keys are SPEC 1's
    # parameters (V, k, N, T_f, T_c, alpha_c).
    # plant_factor: fixed factors on the nominal values, e.g. {k: 1.05} (a plant whose reaction is 5 % faster).
    plant_factor: dict[str, float] = dataclasses.field(default_factory=dict)
    # plant_spread: relative half-widths, drawn uniformly per environment at each reset, e.g. {k: 0.1}: k times
    # U(0.9, 1.1) (times its plant_factor). In mode "validate" every reset draws the same plants.
    plant_spread: dict[str, float] = dataclasses.field(default_factory=dict)
    # measurement_noise: standard deviation of the Gaussian noise on the observed c and T, as a share of each one's
    # range (X_UB - X_LB), drawn anew for every observation.
    measurement_noise: float = 0.0
    process: str = "cstr"  # the plant (warp_cstr.processes): its states, inputs, bounds, economics and equations
    # the known prices an observation carries, p_t .. p_t+h-1 (SPEC 2's 9; issue 41); the price series must reach
    # that far (resolve_prices(..., horizon=h)), and an MPC controller plans as many hourly moves
    horizon_hours: int = G.PRICE_HORIZON

    def __post_init__(self):
        process = get_process(self.process)  # (an unknown name is refused, with the known ones)
        if self.penalty not in PENALTIES:
            raise ValueError(f"penalty must be one of {PENALTIES}, got {self.penalty!r}")
        if self.plant not in ("warp", "torch"):
            raise ValueError(f"plant must be 'warp' or 'torch', got {self.plant!r}")
        if self.dtype not in _DTYPES:
            raise ValueError(f"dtype must be one of {sorted(_DTYPES)}, got {self.dtype!r}")
        if self.episode_length < 1:
            raise ValueError(f"episode_length must be >= 1, got {self.episode_length}")
        lo, hi = self.storage_init
        st = process.storage
        if st is not None and not st.lb <= lo <= hi <= st.ub:
            raise ValueError(f"storage_init must satisfy {st.lb} <= low <= high <= {st.ub}, got {self.storage_init}")
        if min(self.alpha, self.constraint_weight, self.constraint_linear_weight) < 0:
            raise ValueError("alpha, constraint_weight and constraint_linear_weight must be >= 0")
        if self.substeps is None:
            self.substeps = process.substeps
        check_substeps(self.substeps, "env")
        check_horizon(self.horizon_hours)
        self.plant_factor = check_plant_factor(self.plant_factor, process)
        self.plant_spread = check_plant_spread(self.plant_spread, process)
        check_noise(self.measurement_noise)
        try:
            torch.device(self.device)
        except RuntimeError:
            raise ValueError(f"device must be 'cpu', 'cuda' or 'cuda:N', got {self.device!r}") from None


def fold_process(data: dict) -> dict:
    """A trainer config's top-level `process` key (`process=toy` on the command line) carried into its env section,
    before the env's settings are checked against that process, and its `horizon_hours` (the known prices, issue
    41) into its env and mpc sections (what warp_cstr.config.from_dict calls first)."""
    out = dict(data)
    for key, sections in (("process", ("env",)), ("horizon_hours", ("env", "mpc"))):
        if key not in data:
            continue
        for section in sections:
            values = dict(out.get(section) or {})
            if values.setdefault(key, data[key]) != data[key]:
                raise ValueError(f"{key} {data[key]!r} and {section}.{key} {values[key]!r} disagree: set one of them")
            out[section] = values
    return out


def check_process(config) -> None:
    """A trainer config's process and its env's are one, and its known prices those of its env and its MPC (they
    disagree only where set apart in Python)."""
    if config.env.process != config.process:
        raise ValueError(f"process {config.process!r} and env.process {config.env.process!r} disagree")
    hours = getattr(config, "horizon_hours", G.PRICE_HORIZON)
    if not config.env.horizon_hours == hours == getattr(config, "mpc", config.env).horizon_hours:
        raise ValueError(f"horizon_hours {hours}, env.horizon_hours {config.env.horizon_hours} and mpc.horizon_hours "
                         f"{getattr(config, 'mpc', config.env).horizon_hours} disagree: set horizon_hours alone")


def check_plant_factor(mapping, process: Optional[Process] = None) -> dict[str, float]:
    """EnvConfig.plant_factor checked: the process's parameters (default the CSTR's), finite factors > 0."""
    return _check_parameter_map("plant_factor", mapping, lambda v: v > 0.0,
                                "a factor > 0 (a factor <= 0 would flip the parameter's sign or zero it)", process)


def check_plant_spread(mapping, process: Optional[Process] = None) -> dict[str, float]:
    """EnvConfig.plant_spread checked: the process's parameters, finite relative half-widths in [0, 1)."""
    return _check_parameter_map("plant_spread", mapping, lambda v: 0.0 <= v < 1.0,
                                "a relative half-width in [0, 1) (1 or more would let the parameter reach 0 or change "
                                "sign)", process)


def _check_parameter_map(name: str, mapping, valid, what: str, process: Optional[Process]) -> dict[str, float]:
    """A {parameter: number} map checked key by key: known parameter names, finite numbers for which valid() holds."""
    names = (process or get_process()).parameters
    if not isinstance(mapping, dict):
        raise ValueError(f"{name} must be a mapping of plant parameters to numbers (e.g. {{k: 1.05}}), got "
                         f"{mapping!r}")
    unknown = sorted(set(mapping) - set(names))
    if unknown:
        raise ValueError(f"{name}: unknown plant parameter(s) {', '.join(map(str, unknown))}; known: "
                         f"{', '.join(names)}")
    out = {}
    for key, value in mapping.items():
        try:
            value = float(value) if not isinstance(value, bool) else None
        except (TypeError, ValueError):
            value = None
        if value is None or not math.isfinite(value):
            raise ValueError(f"{name}.{key} must be a finite number, got {mapping[key]!r}")
        if not valid(value):
            raise ValueError(f"{name}.{key} must be {what}, got {value}")
        out[key] = value
    return out


def check_noise(noise) -> None:
    if isinstance(noise, bool) or not isinstance(noise, (int, float)) or not 0.0 <= noise <= 1.0:
        raise ValueError(f"measurement_noise must be a share of the range in [0, 1] (e.g. 0.005), got {noise!r}")


def _perturbation_seed(seed: int) -> int:
    """The seed of an environment's plant and noise draws, derived from (not equal to) its seed."""
    return int(np.random.SeedSequence([seed, 26]).generate_state(1)[0])


def _is_nominal(params: torch.Tensor, process: Process) -> bool:
    """Whether every row of `params` [n, n_p] holds the process's nominal parameters exactly."""
    return torch.equal(params, params.new_tensor(process.nominal).expand_as(params))


def _parameter_row(mapping: dict[str, float], default: float, process: Process) -> list[float]:
    return [mapping.get(name, default) for name in process.parameters]


class CSTREnv:
    """`num_envs` CSTRs with product storage driven by one price series.

    mode "train": steady-state start, S ~ U(storage_init), random start hour (among `starts` if given: the
    allowed start hours), episodes of `episode_length`.
    mode "validate": steady-state start, S at the middle of storage_init, environment i starting at hour
    `starts[i]` at every reset, episodes of `episode_length` (deterministic, for validation rollouts).
    mode "test": steady-state start, S = 0, hour 0, one episode over the whole price window.
    The environments run in lockstep (one episode length, no early termination), so they finish together; they
    are then reset automatically inside :meth:`step`, and ``info["terminal_obs"]`` keeps the observation reached
    before the reset.
    `plant_factors` and `measurement_noises` (one per environment) replace the config's plant_factor and
    measurement_noise environment by environment: several perturbed plants in one batch (evaluate.py's cases).
    `noise_seeds` (one per environment, None for one without noise): each environment's measurement noise from a
    generator of its own, seeded by its entry, so that its draws do not depend on the batch it is in (by default all
    environments draw from one generator: the same batch in the same order sees the same noise).
    """

    def __init__(self, num_envs: int, prices: PriceSeries, config: Optional[EnvConfig] = None,
                 mode: str = "train", seed: Optional[int] = None, starts=None,
                 plant_factors: Optional[Sequence[dict]] = None, measurement_noises: Optional[Sequence[float]] = None,
                 noise_seeds: Optional[Sequence[Optional[int]]] = None):
        if not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if mode not in ("train", "validate", "test"):
            raise ValueError(f"mode must be 'train', 'validate' or 'test', got {mode!r}")
        if not isinstance(prices, PriceSeries):
            raise TypeError(f"prices must be a warp_cstr.prices.PriceSeries, got {type(prices).__name__}")
        self.config = config = config or EnvConfig()
        self.process = process = get_process(config.process)
        self.num_envs, self.mode, self.price_series = num_envs, mode, prices
        self.dtype, self.device = _DTYPES[config.dtype], torch.device(config.device)
        if self.device.type == "cuda" and not torch.cuda.is_available():
            raise ValueError(f"env.device={config.device}: this torch sees no CUDA device (a CPU build, or no GPU); "
                             "use env.device=cpu, or install a CUDA build of torch (README)")
        self.episode_length = config.episode_length if mode != "test" else prices.n_hours
        if self.episode_length > prices.n_hours:
            raise ValueError(f"episode_length {self.episode_length} h exceeds the price window ({prices.n_hours} h)")
        self._starts = self._check_starts(starts, mode, num_envs, prices.n_hours - self.episode_length)
        self.prices = torch.as_tensor(prices.prices, dtype=self.dtype, device=self.device)
        if prices.horizon < config.horizon_hours:
            raise ValueError(f"env.horizon_hours={config.horizon_hours}: the price series has a look-ahead of "
                             f"{prices.horizon} h only; make it with resolve_prices(..., horizon="
                             f"{config.horizon_hours}), so that no price past its window is needed")
        self._horizon = torch.arange(config.horizon_hours, device=self.device)
        # Bounds as device tensors, made once: a per-step host-to-device copy would stall a GPU.
        tensor = lambda v: torch.tensor(v, dtype=self.dtype, device=self.device)  # noqa: E731
        self._x_lb, self._x_ub = tensor(process.x_lb), tensor(process.x_ub)
        self._u_lb, self._u_ub = tensor(process.u_lb), tensor(process.u_ub)
        # the constrained variables (the CSTR's c, T and S), in the order of info["violation"]'s columns
        self._constrained = list(process.constrained_states)
        self._v_lb, self._v_ub = tensor([v.lb for v in process.bounded]), tensor([v.ub for v in process.bounded])
        self._x_ss = tensor(process.x_ss)
        # the steady state's cost per unit price, in Python double precision (the CSTR's: F_ss)
        self._ss_weight = process.steady_state_priced
        self._generator = torch.Generator()
        if seed is None:
            self._generator.seed()
        self._init_perturbations(plant_factors, measurement_noises, seed, noise_seeds)
        self.x = self.S = self.t = None  # set by reset()
        self.steps = 0  # hours into the current episode; all environments step in lockstep
        self.reset(seed)

    def _init_perturbations(self, plant_factors, measurement_noises, seed, noise_seeds=None) -> None:
        """The fixed part of each environment's plant and noise. Their draws come from a generator of their own, so
        that a perturbed run draws the same start hours and storages as a nominal one of the same seed."""
        n, config = self.num_envs, self.config
        factors = [config.plant_factor] * n if plant_factors is None else list(plant_factors)
        noises = [config.measurement_noise] * n if measurement_noises is None else list(measurement_noises)
        for name, values in (("plant_factors", factors), ("measurement_noises", noises)):
            if len(values) != n:
                raise ValueError(f"{name} must hold one entry per environment ({n}), got {len(values)}")
        process = self.process
        rows = [_parameter_row(check_plant_factor(f, process), 1.0, process) for f in factors]
        for noise in noises:
            check_noise(noise)
        nominal = torch.tensor(process.nominal, dtype=torch.float64)
        self._fixed_params = nominal * torch.tensor(rows, dtype=torch.float64)  # [n, n_p], physical
        self._spread = torch.tensor(_parameter_row(config.plant_spread, 0.0, process), dtype=torch.float64)
        self._noise_std = None  # [n, n_x] standard deviation of the measured states, physical; None: exact
        if any(noises):
            share = torch.tensor(noises, dtype=self.dtype, device=self.device)[:, None]
            self._noise_std = share * (self._x_ub - self._x_lb)
        self._perturbation_seed = _perturbation_seed(0 if seed is None else seed)  # (seeded again by reset(seed))
        self._perturbation_generator = torch.Generator()
        if seed is None:
            self._perturbation_generator.seed()
        self._noise = None  # [n, 2] noise of the current measurement, or None
        self._noise_generators = self._own_noise_generators(noise_seeds, noises)
        self._set_plants(self._fixed_params)

    def _own_noise_generators(self, noise_seeds, noises) -> Optional[list]:
        """One (seed, generator) per environment (None for one without noise), or None: the shared generator."""
        if noise_seeds is None:
            return None
        seeds = list(noise_seeds)
        if len(seeds) != self.num_envs:
            raise ValueError(f"noise_seeds must hold one entry per environment ({self.num_envs}), got {len(seeds)}")
        own = []
        for i, (noise_seed, noise) in enumerate(zip(seeds, noises)):
            if noise_seed is None:
                if noise:
                    raise ValueError(f"noise_seeds[{i}] is None, but environment {i} has measurement noise {noise}")
                own.append(None)
            elif isinstance(noise_seed, bool) or not isinstance(noise_seed, int) or noise_seed < 0:
                raise ValueError(f"noise_seeds[{i}] must be a non-negative integer or None, got {noise_seed!r}")
            else:
                seed = _perturbation_seed(noise_seed)
                own.append((seed, torch.Generator().manual_seed(seed)))
        return own

    @property
    def perturbed(self) -> bool:
        """Whether any environment's plant or measurement differs from the nominal, exact one."""
        return bool(self._noise_std is not None or (self._spread > 0).any()
                    or not _is_nominal(self._fixed_params, self.process))

    def _set_plants(self, params: torch.Tensor) -> None:
        self.plant_params = params  # [n, n_p] physical parameters of each environment's plant (float64, CPU)
        self._kernel_params = kernel_parameters(params, self.dtype, self.process).to(self.device)
        # the torch plant's nominal path keeps its Python-number constants (tensors would round differently)
        self._torch_params = None if _is_nominal(params, self.process) else params.to(self.device, self.dtype)

    def _draw_plants(self) -> None:
        if (self._spread > 0).any():
            u = torch.rand(self._fixed_params.shape, generator=self._perturbation_generator, dtype=torch.float64)
            self._set_plants(self._fixed_params * (1.0 + self._spread * (2.0 * u - 1.0)))

    def _measure(self) -> None:
        """Draw the noise of the observation of the current state (none without measurement noise)."""
        if self._noise_std is None:
            return
        n_x = self.process.n_x
        if self._noise_generators is None:
            eps = torch.randn((self.num_envs, n_x), generator=self._perturbation_generator, dtype=self.dtype)
        else:  # each environment from its own generator (none drawn for one without noise)
            eps = torch.stack([torch.zeros(n_x, dtype=self.dtype) if own is None else
                               torch.randn(n_x, generator=own[1], dtype=self.dtype)
                               for own in self._noise_generators])
        self._noise = self._noise_std * eps.to(self.device)

    # --- state ----------------------------------------------------------------------------------------------
    def reset(self, seed: Optional[int] = None) -> torch.Tensor:
        """Reset every environment; a `seed` restarts the draws (later resets and auto-resets continue them)."""
        if seed is not None:
            self._generator.manual_seed(seed)
            self._perturbation_seed = _perturbation_seed(seed)
            self._perturbation_generator.manual_seed(self._perturbation_seed)
        if self.mode == "validate":  # the same plants and noise at every validation
            self._perturbation_generator.manual_seed(self._perturbation_seed)
        if self._noise_generators is not None and (seed is not None or self.mode == "validate"):
            for own in self._noise_generators:  # (their own seeds, whatever the env's)
                if own is not None:
                    own[1].manual_seed(own[0])
        self._draw_plants()
        n = self.num_envs
        x = self._x_ss.expand(n, self.process.n_x).clone()
        lo, hi = self.config.storage_init
        if self.mode == "test":
            S = torch.zeros(n, dtype=self.dtype, device=self.device)
            t = torch.zeros(n, dtype=torch.long, device=self.device)
        elif self.mode == "validate":
            S = torch.full((n,), (lo + hi) / 2, dtype=self.dtype, device=self.device)
            t = self._starts.to(self.device)
        else:
            S = lo + (hi - lo) * torch.rand(n, generator=self._generator, dtype=self.dtype)
            if self._starts is None:
                t = torch.randint(0, self.price_series.n_hours - self.episode_length + 1, (n,),
                                  generator=self._generator)
            else:
                t = self._starts[torch.randint(0, len(self._starts), (n,), generator=self._generator)]
            S, t = S.to(self.device), t.to(self.device)
        self.x, self.S, self.t = x, S, t
        self.steps = 0
        self._measure()
        return self.observation()

    def detach(self) -> None:
        """Cut the autograd graph of the state (between SHAC windows)."""
        self.x, self.S = self.x.detach(), self.S.detach()

    def state_dict(self) -> dict:
        """The environments' state (on the CPU) and their generator: what a checkpoint needs to go on exactly."""
        state = {"x": self.x.detach().cpu(), "S": self.S.detach().cpu(), "t": self.t.cpu(), "steps": self.steps,
                 "generator": self._generator.get_state()}
        if self.perturbed:
            state.update(plant_params=self.plant_params.clone(),
                         perturbation_generator=self._perturbation_generator.get_state(),
                         noise=None if self._noise is None else self._noise.detach().cpu())
            if self._noise_generators is not None:
                state["noise_generators"] = [None if own is None else own[1].get_state()
                                             for own in self._noise_generators]
        return state

    def load_state_dict(self, state: dict) -> None:
        """Restore a state_dict() (of a checkpoint); other keys of `state` are ignored."""
        n = self.num_envs
        for key, shape in (("x", (n, self.process.n_x)), ("S", (n,)), ("t", (n,))):
            if tuple(state[key].shape) != shape:
                raise ValueError(f"environment state {key!r} has shape {list(state[key].shape)}, expected "
                                 f"{list(shape)}: the checkpoint holds {state[key].shape[0]} environments, not {n}")
        self.x, self.S = state["x"].to(self.device, self.dtype), state["S"].to(self.device, self.dtype)
        self.t, self.steps = state["t"].to(self.device), state["steps"]
        self._generator.set_state(state["generator"])
        if "plant_params" in state:
            if tuple(state["plant_params"].shape) != tuple(self._fixed_params.shape):
                raise ValueError(f"environment state 'plant_params' has shape {list(state['plant_params'].shape)}, "
                                 f"expected {list(self._fixed_params.shape)}")
            self._set_plants(state["plant_params"].to(torch.float64))
            self._perturbation_generator.set_state(state["perturbation_generator"])
            noise = state.get("noise")
            self._noise = None if noise is None else noise.to(self.device, self.dtype)
            for own, saved in zip(self._noise_generators or [], state.get("noise_generators") or []):
                if own is not None and saved is not None:
                    own[1].set_state(saved)

    def observation(self) -> torch.Tensor:
        """What the controller sees: the measured state (with its noise, if any), the storage and the prices."""
        x = self.x if self._noise is None else self.x + self._noise
        return self._observe(x, self.S, self.t)

    def true_observation(self) -> torch.Tensor:
        """The observation without measurement noise (the same tensor values as observation() without noise)."""
        return self._observe(self.x, self.S, self.t)

    def _observe(self, x, S, t) -> torch.Tensor:
        forecast = self.prices[t[:, None] + self._horizon]
        storage = [S[:, None]] if self.process.storage is not None else []
        return torch.cat([G.to_scaled(x, self._x_lb, self._x_ub), *storage, forecast], dim=1)

    @property
    def obs_dim(self) -> int:
        """The observation's length: scaled states, the storage (if any), the known prices."""
        return self.process.obs_size(self.config.horizon_hours)

    # --- dynamics -------------------------------------------------------------------------------------------
    def simulate(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """One control step with the configured plant: physical x, u [N, 2] -> quarter-hour states [N, 4, 2]."""
        if self.config.plant == "warp":
            return integrate_unchecked(x, u, self.config.substeps, self._kernel_params, self.process)
        return integrate_torch(x, u, self.config.substeps, self._torch_params, self.process)

    def step(self, action: torch.Tensor):
        """Apply scaled controls `action` [N, 2] (clipped to [-1, 1]) for one hour.

        Returns (obs [N, 12], reward [N], done [N] bool, info). info holds, per environment: ``cost`` (p F dt),
        ``steady_state_cost`` (p F_ss dt), ``r_cost``, ``r_con``, ``violation`` [N, 3] (distance outside the
        bounds of c, T, S over each variable's range), ``terminal_obs`` (the observation reached, before any
        automatic reset; measured, with noise if any), ``true_obs`` (the same without the noise),
        ``x_quarters`` [N, 4, 2] (physical states at the quarter hours), ``u`` (physical
        controls applied), ``price`` and ``hour`` (index into the price window) of the step.
        """
        action = self._check_action(action)
        u_scaled = action.clamp(-1.0, 1.0)
        u = G.from_scaled(u_scaled, self._u_lb, self._u_ub)
        x_quarters = self.simulate(self.x, u)
        x_next = x_quarters[:, -1]
        storage = self.process.storage
        S_next = self.S + storage.fill(u) if storage is not None else self.S
        price = self.prices[self.t]
        cost = price * self.process.priced(u) * G.DT_CTRL  # the economic stage cost (the CSTR's: p F dt)
        steady_state_cost = price * self._ss_weight * G.DT_CTRL
        r_cost = steady_state_cost - cost
        violation = self.violation(x_next, S_next)
        r_con = self.constraint_penalty(x_next, S_next, violation)
        reward = self.config.alpha * r_cost - r_con

        hour = self.t
        self.x, self.S, self.t = x_next, S_next, self.t + 1
        self.steps += 1
        self._measure()
        terminal_obs = obs = self.observation()
        true_obs = terminal_obs if self._noise is None else self.true_observation()
        # Episodes start together and have one length, so they end together (no device sync needed).
        finished = self.steps >= self.episode_length
        done = torch.full((self.num_envs,), finished, dtype=torch.bool, device=self.device)
        if finished:
            obs = self.reset()
        info = {
            "cost": cost, "steady_state_cost": steady_state_cost, "r_cost": r_cost, "r_con": r_con,
            "violation": violation, "terminal_obs": terminal_obs, "true_obs": true_obs, "x_quarters": x_quarters, "u": u,
            "price": price, "hour": hour,
        }
        return obs, reward, done, info

    def constraint_penalty(self, x: torch.Tensor, S: torch.Tensor, violation: torch.Tensor) -> torch.Tensor:
        """r_con [N] of the state reached: w times the configured form, plus the linear term."""
        if self.config.penalty == "relu_sq":
            v = self._bounded(x, S)
            scaled = G.to_scaled(v, self._v_lb, self._v_ub)  # bounds at -1 and 1 (storage: (S - 3) / 3)
            form = torch.relu(scaled**2 - 1).mean(dim=1)
        else:
            form = (violation**2).sum(dim=1)
        r_con = self.config.constraint_weight * form
        if self.config.constraint_linear_weight:
            r_con = r_con + self.config.constraint_linear_weight * violation.sum(dim=1)
        return r_con

    def violation(self, x: torch.Tensor, S: torch.Tensor) -> torch.Tensor:
        """Distance outside the bounds of (c, T, S), each over its feasible range: [N, 3], zero inside."""
        return G.bound_distance(self._bounded(x, S), self._v_lb, self._v_ub)

    def _bounded(self, x: torch.Tensor, S: torch.Tensor) -> torch.Tensor:
        """The constrained variables [N, n_v]: the constrained states, then the storage (if any)."""
        x = x if len(self._constrained) == x.shape[1] else x[:, self._constrained]
        return torch.cat([x, S[:, None]], dim=1) if self.process.storage is not None else x

    @staticmethod
    def _check_starts(starts, mode: str, num_envs: int, last: int) -> Optional[torch.Tensor]:
        """Start hours as a long tensor (None: any), checked against the window and the mode."""
        if starts is None:
            if mode == "validate":
                raise ValueError("mode 'validate' needs the start hours (starts=[...], one per environment)")
            return None
        if mode == "test":
            raise ValueError("mode 'test' starts at hour 0; starts must be None")
        starts = torch.as_tensor(starts, dtype=torch.long).flatten()
        if len(starts) == 0:
            raise ValueError("starts is empty")
        if mode == "validate" and len(starts) != num_envs:
            raise ValueError(f"mode 'validate' needs one start hour per environment ({num_envs}), got {len(starts)}")
        if starts.min() < 0 or starts.max() > last:
            raise ValueError(f"start hours must lie in [0, {last}] (the window less one episode), got "
                             f"{int(starts.min())}..{int(starts.max())}")
        return starts

    def _check_action(self, action) -> torch.Tensor:
        if not isinstance(action, torch.Tensor):
            raise TypeError(f"action must be a torch.Tensor, got {type(action).__name__}")
        if action.shape != (self.num_envs, self.process.n_u):
            raise ValueError(f"action must have shape [{self.num_envs}, {self.process.n_u}], got "
                             f"{list(action.shape)}")
        if not torch.isfinite(action).all():
            bad = (~torch.isfinite(action)).any(dim=1).nonzero().flatten().tolist()
            raise ValueError(f"action holds NaN or inf (environments {bad[:10]})")
        return action.to(dtype=self.dtype, device=self.device)
