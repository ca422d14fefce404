"""The condensed Koopman-eNMPC QP of SPEC section 6, for any process (its shape: :class:`Layout`).

Horizon 9 h on the 15-minute grid: points k = 0..35, transitions k = 0..34 with z_{k+1} = A z_k + B u_k and
u_k = v_{hour(k)}, hour(k) = min(k // 4, 8): nine hourly moves v (18 unknowns), the last one covering the final
three transitions. Every soft bound pairs one slack with one output y_j, affine in the moves:

    y = Phi v + y0,   lower_j - s_j <= y_j <= upper_j + s_j

with y the 70 outputs C z_k (k = 1..35, bounds +-1) and the 35 storages S_k = S_0 + 0.05 sum_{i<k} u_i[0]
(bounds [0, 6]; at k = 35 the terminal target S_35 >= 1 replaces the redundant S_35 >= 0). The objective is
c^T v + (u_reg / 2) |v|^2 + M sum_j s_j^2 (``quadratic``) or M sum_j (s_j + s_j^2) with s >= 0 (``exact``), where
c holds the hourly prices times the quarter hours each move covers: sum_k (u_k[1] + 1) p_k up to a constant.
In all: 123 unknowns and 246 inequality rows (351 with ``exact``). These are the CSTR's numbers; another process
has its own (:func:`layout_of`): n_u inputs per move, its constrained states as outputs, its storage rows if it has
a storage, and the cost of its priced inputs.
"""
from __future__ import annotations

import dataclasses
import functools
import re
from typing import Optional

import numpy as np
import torch

from warp_cstr import grid as G
from warp_cstr.prices import check_horizon
from warp_cstr.process import Process
from warp_cstr.processes import DEFAULT as DEFAULT_PROCESS
from warp_cstr.processes import get_process

N_MOVES = G.PRICE_HORIZON  # 9 hourly moves
N_POINTS = N_MOVES * G.N_QUARTERS  # k = 0..35
N_TRANSITIONS = N_POINTS - 1


def hour_of(k: int, hours: int = N_MOVES) -> int:
    """The hourly move that quarter-hour transition k belongs to (the last move covers the last three)."""
    return min(k // G.N_QUARTERS, hours - 1)


def transitions(hours: int = N_MOVES) -> int:
    """The quarter-hour transitions of a plan of `hours` hourly moves: points k = 0 .. 4 hours - 1 (the QP's 35)."""
    return hours * G.N_QUARTERS - 1


@dataclasses.dataclass(frozen=True)
class Layout:
    """The QP's shape and constants for one process: its inputs, the outputs with bounds (the constrained states,
    scaled), the storage rows and the linear cost. Built from the process by :func:`layout_of`."""

    process: str
    n_u: int
    outputs: tuple[int, ...]  # the model outputs (states) that are bounded, in the order of their rows
    output_names: tuple[str, ...]
    # per scaled input and quarter hour, per unit of price: the cost vector's weights (the largest is 1)
    cost_weights: tuple[float, ...]
    storage_name: Optional[str] = None  # None: no storage rows
    storage_rates: tuple[float, ...] = ()  # dS per quarter hour and unit of each scaled input (the CSTR's: 0.05, 0)
    storage_drift: float = 0.0  # dS per quarter hour at u~ = 0
    storage_lb: float = 0.0
    storage_ub: float = 0.0
    storage_target: float = 0.0  # S_35 >= this (SPEC 6's terminal target)
    hours: int = N_MOVES  # the plan's hourly moves, one per known price (MPCConfig.horizon_hours; SPEC 6: 9)

    @property
    def n_transitions(self) -> int:  # the CSTR's 35 at 9 h
        return transitions(self.hours)

    @property
    def n_v(self) -> int:  # unknown moves: the CSTR's 18
        return self.hours * self.n_u

    @property
    def n_out(self) -> int:
        return len(self.outputs)

    @property
    def n_y(self) -> int:  # bounded outputs: the CSTR's 105 = 35 x (c, T) + 35 storages
        return self.n_transitions * (self.n_out + (self.storage_name is not None))

    @property
    def bounded_names(self) -> tuple[str, ...]:
        """The names the margins (MPCConfig.backoff) may refer to."""
        return self.output_names + ((self.storage_name,) if self.storage_name else ())


@functools.lru_cache(maxsize=None)
def layout_of(process: Process | str = DEFAULT_PROCESS, hours: int = N_MOVES) -> Layout:
    """The QP layout of a process (or of a registered process's name) for a plan of `hours` hourly moves."""
    process = get_process(process) if isinstance(process, str) else process
    half = [(v.ub - v.lb) / 2 for v in process.inputs]
    priced = [w * h for w, h in zip(process.price_weights, half)]
    scale = max(abs(w) for w in priced) if any(priced) else 1.0
    cost_weights = tuple(w / scale for w in priced)
    outputs = process.constrained_states
    storage = {}
    st = process.storage
    if st is not None:
        mid = [(v.lb + v.ub) / 2 for v in process.inputs]
        drift = G.DT_QUARTER * (sum(r * m for r, m in zip(st.rates, mid)) - st.demand)
        storage = dict(storage_name=st.name, storage_drift=drift, storage_lb=st.lb, storage_ub=st.ub,
                       storage_target=st.terminal_target,
                       storage_rates=tuple(G.DT_QUARTER * r * (v.ub - v.lb) / 2
                                           for r, v in zip(st.rates, process.inputs)))
    return Layout(process=process.name, n_u=process.n_u, outputs=outputs,
                  output_names=tuple(process.states[i].name for i in outputs), cost_weights=cost_weights, **storage,
                  hours=check_horizon(hours))


BACKENDS = ("ipm", "warp", "auto", "qpth", "cvxpylayers")
# Backend "auto": the Warp IPM for CPU batches up to this many instances per torch thread (it launches once per
# thread), else the torch IPM. Measured (docs/mpc.md): one thread, warp ahead to 48, level at 64, behind at 128; two
# threads, ahead at 128.
AUTO_WARP_BATCH_PER_THREAD = 64
# ... for QPs of up to this many moves (the CSTR's 9-hour plan). The kernel's cost grows faster with the plan's
# length than the torch IPM's (docs/mpc.md, "The known-price horizon as a setting"; batch 64, one thread): idle,
# 1.11x faster than the torch IPM at 9 h and 1.40x slower at 12 h (24 moves); beside a sweep, 2.5x slower at 24 h.
# At batch 1 it stays ahead (2.5x, 4.0x, 1.2x). So longer plans take it only for one instance per thread (the
# deployed step).
AUTO_WARP_MAX_MOVES = 18


def auto_takes_warp(batch: int, device: torch.device, n_v: int) -> bool:
    """Whether backend "auto" solves a batch of QPs of `n_v` moves with the Warp IPM (else the torch IPM)."""
    per_thread = AUTO_WARP_BATCH_PER_THREAD if n_v <= AUTO_WARP_MAX_MOVES else 1
    return device.type == "cpu" and batch <= per_thread * torch.get_num_threads()


@dataclasses.dataclass
class MPCConfig:
    M: float = 1e4  # slack penalty
    penalty: str = "quadratic"  # "quadratic": M s^2 (the paper's); "exact": M (s + s^2), s >= 0
    u_reg: float = 1e-6  # (u_reg / 2) |v|^2 makes the objective strictly convex (docs/mpc.md: its measured effect)
    backend: str = "auto"  # "auto" (default: "warp" for small CPU batches, else "ipm", the faster of the two:
    # docs/mpc.md), "ipm" (the torch IPM), "warp" (the same IPM as one Warp kernel), "qpth", "cvxpylayers"
    tol: float = 1e-10  # IPM: relative duality gap at which an instance has converged ...
    tol_feas: float = 1e-9  # ... with relative primal and dual residuals below this (1e-10 is round-off level)
    max_iter: int = 40  # IPM iterations (every instance measured converged within 21; a stalled one stops here)
    compile: bool = True  # IPM: fuse each iteration with torch.compile (~2x faster on the CPU; ~30 s on first use)
    cuda_graphs: bool = False  # IPM on a GPU: replay each iteration as a CUDA graph (experimental, not yet measured)
    fallback: str = "qpth"  # what solves an instance the IPM did not converge on: "qpth", "cvxpylayers", "none"
    # Margins for model error, per bounded variable of the process (a constrained state or the storage, by name),
    # each a share of the variable's half-range: the predicted scaled state kept within +-(1 - margin), the planned
    # storage that share of its half-range inside its bounds. Written flat as users write them: backoff_c=0.05
    # (the CSTR's c), backoff_S=0.05 (its storage).
    backoff: dict[str, float] = dataclasses.field(default_factory=dict)
    # a further margin at the lower bound only (backoff_c_lower_extra=0.25: c's lower bound at -(1 - 0.05 - 0.25)):
    # a faster plant than the model's pushes the CSTR's c through its lower bound, a slower one through the upper
    # (docs/robustness.md)
    backoff_lower_extra: dict[str, float] = dataclasses.field(default_factory=dict)
    storage_weight: float = 1.0  # the storage slacks' penalty per hour relative to the (scaled) c and T slacks'
    # Offset-free MPC (training/mpc/offset.py): the predicted c and T shifted by a disturbance estimated from the last
    # hour's prediction error, filtered with this gain (1: the last error itself). Off by default.
    offset_free: bool = False
    offset_free_gain: float = 1.0
    # The plan's hourly moves, one per known price: the observation must carry as many (EnvConfig.horizon_hours;
    # a trainer's horizon_hours sets both). SPEC 6's 9 by default; issue 41.
    horizon_hours: int = N_MOVES

    def __post_init__(self):
        if self.penalty not in ("quadratic", "exact"):
            raise ValueError(f"penalty must be 'quadratic' or 'exact', got {self.penalty!r}")
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {', '.join(map(repr, BACKENDS))}, got {self.backend!r}")
        if self.fallback not in ("cvxpylayers", "qpth", "none"):
            raise ValueError(f"fallback must be 'cvxpylayers', 'qpth' or 'none', got {self.fallback!r}")
        if self.M <= 0 or self.u_reg <= 0 or self.storage_weight <= 0:
            raise ValueError("M, u_reg and storage_weight must be positive")
        check_horizon(self.horizon_hours)
        if not 0.0 < self.offset_free_gain <= 1.0:
            raise ValueError(f"offset_free_gain must be in (0, 1], got {self.offset_free_gain!r}")
        # a margin of zero is no margin: left out, so that backoff_c=0 and no setting are one configuration
        self.backoff = {k: float(v) for k, v in self.backoff.items() if v != 0}
        self.backoff_lower_extra = {k: float(v) for k, v in self.backoff_lower_extra.items() if v != 0}
        for name, value in self.backoff.items():
            if not 0.0 <= value < 1.0:
                raise ValueError(f"backoff_{name} must be in [0, 1) (a share of the scaled half-range), got {value!r}")
        for name, value in self.backoff_lower_extra.items():
            room = 1.0 - self.backoff.get(name, 0.0)
            if not 0.0 <= value < room:
                raise ValueError(f"backoff_{name}_lower_extra must be in [0, 1 - backoff_{name}) = [0, {room:g}) "
                                 f"({name}'s lower margin, backoff_{name} plus it, must stay below 1), got {value!r}")

    @staticmethod
    def fold_keys(data: dict) -> dict:
        """The flat margin keys users write (backoff_<name>=m, backoff_<name>_lower_extra=m) folded into the
        backoff dicts (warp_cstr.config.from_dict calls this before it reads the fields)."""
        out = {k: v for k, v in data.items() if not _flat_margin(k)}
        for key, value in data.items():
            if (match := _flat_margin(key)) is not None:
                field = "backoff_lower_extra" if match.group(2) else "backoff"
                out[field] = {**(out.get(field) or {}), match.group(1): value}
        return out

    def with_settings(self, settings: dict | None) -> "MPCConfig":
        """This config with the fields in `settings` replaced (flat margin keys merged into the margins); an
        unknown field is refused by name, and the values are checked."""
        if not settings:
            return self
        settings = self.fold_keys(dict(settings))
        known = [f.name for f in dataclasses.fields(MPCConfig)]
        unknown = sorted(set(settings) - set(known))
        if unknown:
            raise ValueError(f"unknown MPC setting(s) {', '.join(unknown)}; known: {', '.join(known)} (margins: "
                             "backoff_<variable>, backoff_<variable>_lower_extra)")
        for field in ("backoff", "backoff_lower_extra"):
            if field in settings:
                settings[field] = {**getattr(self, field), **settings[field]}
        return dataclasses.replace(self, **settings)

    def __getattr__(self, name: str):
        """The flat margin names as attributes (cfg.backoff_c: the margin of c, 0 if none)."""
        match = _flat_margin(name)
        margins = self.__dict__.get("backoff_lower_extra" if match and match.group(2) else "backoff")
        if match is None or margins is None:
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        return margins.get(match.group(1), 0.0)

    @property
    def margins(self) -> tuple:
        """The margins as one hashable value (the cvxpylayers cache's key)."""
        return tuple(sorted(self.backoff.items())), tuple(sorted(self.backoff_lower_extra.items()))

    def check_margins(self, layout: "Layout") -> None:
        """Refuse margins of variables the process does not bound, naming the ones it does."""
        unknown = sorted((set(self.backoff) | set(self.backoff_lower_extra)) - set(layout.bounded_names))
        if unknown:
            raise ValueError(f"mpc margins name unknown variable(s) {', '.join(unknown)} of process "
                             f"{layout.process}; its bounded variables: {', '.join(layout.bounded_names)}")
        if layout.storage_name in self.backoff_lower_extra:
            raise ValueError(f"backoff_{layout.storage_name}_lower_extra: the storage takes one margin "
                             f"(backoff_{layout.storage_name})")

    def check_trainable(self, algorithm: str) -> None:
        """Refuse the settings `algorithm`'s trainer cannot train through (yet)."""
        if self.offset_free and algorithm != "shac":
            raise ValueError(f"mpc.offset_free cannot be trained with {algorithm} (its rollouts do not carry the "
                             "disturbance estimate across steps and resets; SHAC's do); evaluate a trained controller "
                             "with --mpc offset_free=true")


_DATACLASS_INIT = MPCConfig.__init__


def _init_with_flat_margins(self, *args, **kwargs):
    """MPCConfig(backoff_c=0.05, ...): the flat margin keys accepted by the constructor (and dataclasses.replace)."""
    _DATACLASS_INIT(self, *args, **MPCConfig.fold_keys(kwargs))


MPCConfig.__init__ = _init_with_flat_margins


def _flat_margin(key: str):
    """backoff_<name> or backoff_<name>_lower_extra (not the dict fields themselves) as a match, else None."""
    if key in ("backoff", "backoff_lower_extra") or not isinstance(key, str):
        return None
    return re.fullmatch(r"backoff_(.+?)(_lower_extra)?", key)


@dataclasses.dataclass
class CondensedQP:
    """A batch of condensed QPs. Phi may be shared by the batch (leading dimension 1)."""

    Phi: torch.Tensor  # [B or 1, n_y, n_v] output sensitivities to the moves (the CSTR's [B or 1, 105, 18])
    y0: torch.Tensor  # [B, n_y] outputs under zero moves
    c: torch.Tensor  # [B, n_v] linear cost of the moves
    lower: torch.Tensor  # [n_y]
    upper: torch.Tensor  # [n_y]
    config: MPCConfig
    # a further quadratic cost of the moves, (1/2) v^T Q v, Q [1, n_v, n_v] positive semidefinite and shared by the
    # batch: the learned terminal cost's (training/models/terminal.py); None: none (SPEC 6's QP)
    Q: Optional[torch.Tensor] = None

    @property
    def n_v(self) -> int:
        return self.c.shape[1]

    @property
    def batch(self) -> int:
        return self.y0.shape[0]


@functools.lru_cache(maxsize=None)
def storage_matrix(layout: Layout, dtype, device, hours: int | None = None) -> torch.Tensor:
    """H [35, n_v]: S_k - S_0 - k drift = H v for k = 1..35 (the CSTR's: only the u~0 component of each move
    enters); for a plan of other `hours` (the NMPC's), [4 hours - 1, hours n_u]. Cached: it is constant, and built
    element by element."""
    hours = hours or layout.hours
    n = transitions(hours)
    H = np.zeros((n, hours * layout.n_u))
    for k in range(1, n + 1):
        for i in range(k):
            for j, rate in enumerate(layout.storage_rates):
                if rate != 0:
                    H[k - 1, layout.n_u * hour_of(i, hours) + j] += rate
    return torch.as_tensor(H, dtype=dtype, device=device)


def matrix_powers(A: torch.Tensor, n: int) -> torch.Tensor:
    """[n, nz, nz]: A^0 .. A^(n-1), by doubling (log2(n) batched products instead of n)."""
    P = torch.eye(A.shape[0], dtype=A.dtype, device=A.device)[None]
    A_k = A  # A^len(P)
    while P.shape[0] < n:
        P = torch.cat([P, P @ A_k], 0)
        A_k = A_k @ A_k
    return P[:n]


@functools.lru_cache(maxsize=None)
def markov_map(dtype, device, hours: int = N_MOVES) -> torch.Tensor:
    """T [35, 9, 35] (at 9 h; [n, hours, n] with n = 4 hours - 1): T[k-1, j, m] counts the transitions i < k of hour
    j with k - 1 - i = m, so that the block of output k and move j is sum_m T[k-1, j, m] C A^m B."""
    n = transitions(hours)
    T = np.zeros((n, hours, n))
    for k in range(1, n + 1):
        for i in range(k):
            T[k - 1, hour_of(i, hours), k - 1 - i] += 1.0
    return torch.as_tensor(T, dtype=dtype, device=device)


def quarter_counts(hours: int = N_MOVES) -> list[int]:
    """How many of the 35 transitions (of a plan of `hours` moves) each hourly move covers: 4, ..., 4, 3."""
    counts = [0] * hours
    for k in range(transitions(hours)):
        counts[hour_of(k, hours)] += 1
    return counts


def model_terms(A: torch.Tensor, B: torch.Tensor, C_out: torch.Tensor,
                layout: Layout | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """What the QP takes from the model alone: CP = C A^k (k = 0..35) of the bounded outputs [36, n_out, nz] (the
    CSTR's [36, 2, 8]) and Phi [1, n_y, n_v]. Without
    autograd (evaluation, deployment) the last model's terms are reused while A, B and C are unchanged (same
    tensors, same versions): the same numbers, without a dozen small products per controller step."""
    layout = layout or layout_of()
    key = tuple((x, x._version) for x in (A, B, C_out)) + (layout,)
    cached = _MODEL_TERMS.get("last")
    if not torch.is_grad_enabled() and cached is not None and all(
            x is y and v == w for (x, v), (y, w) in zip(key[:3], cached[0][:3])) and cached[0][3] == layout:
        return cached[1]
    dtype, device = A.dtype, A.device
    if C_out.shape[0] != layout.n_out:  # only the bounded outputs enter the QP
        C_out = C_out[list(layout.outputs)]
    P = matrix_powers(A, layout.n_transitions + 1)  # A^0 .. A^35
    CP = C_out @ P  # [36, n_out, nz]
    # forced response: y_k = sum_{i<k} C A^(k-1-i) B v_hour(i), gathered from the Markov parameters C A^m B
    markov = CP[:-1] @ B  # [35, n_out, n_u]
    Phi = torch.einsum("kjm,mab->kajb", markov_map(dtype, device, layout.hours), markov
                       ).reshape(-1, layout.n_v)  # [70, 18]
    if layout.storage_name is not None:
        Phi = torch.cat([Phi, storage_matrix(layout, dtype, device, layout.hours)], 0)
    Phi = Phi.unsqueeze(0)  # [1, 105, 18]
    if not torch.is_grad_enabled():
        _MODEL_TERMS["last"] = (key, (CP, Phi))
    return CP, Phi


_MODEL_TERMS: dict = {}


def condense(A: torch.Tensor, B: torch.Tensor, C_out: torch.Tensor, z0: torch.Tensor, S0: torch.Tensor | None,
             prices: torch.Tensor, config: MPCConfig, d: torch.Tensor | None = None,
             layout: Layout | None = None, terminal=None) -> CondensedQP:
    """Build the condensed QP (differentiable in A, B, C, z0, S0, the prices and d).

    A [nz, nz], B [nz, n_u], C_out [n_x, nz] (shared by the batch), z0 [B, nz], S0 [B] (None for a process without
    storage), prices [B, 9] (EUR/MWh); d [B, n_x] an output disturbance added to the predicted scaled states at
    every k (offset-free MPC; None: none). layout: the process's (default the default process's, the CSTR).
    terminal: a learned terminal cost of the plan's last latent state and storage (training.models.terminal; its
    linear() and factor()), added to the objective, the target kept; None: none.
    """
    layout = layout or layout_of()
    dtype, device = z0.dtype, z0.device
    CP, Phi = model_terms(A, B, C_out, layout)
    # free response y_k = C A^k z0, k = 1..35, ordered (k, output)
    Y0 = (z0 @ CP[1:].reshape(-1, A.shape[0]).T)  # [B, 70]
    if d is not None:
        d = d if d.shape[1] == layout.n_out else d[:, list(layout.outputs)]
        Y0 = Y0 + d.repeat(1, layout.n_transitions)  # (k, output) order: d_c, d_T, d_c, d_T, ...
    if layout.storage_name is not None:
        S = S0[:, None].expand(-1, layout.n_transitions)
        if layout.storage_drift != 0:  # (the CSTR's storage does not drift at u~ = 0)
            S = S + layout.storage_drift * torch.arange(1, layout.n_transitions + 1, dtype=dtype, device=device)
        Y0 = torch.cat([Y0, S], 1)
    counts = torch.tensor(quarter_counts(layout.hours), dtype=dtype, device=device)
    # the priced inputs' cost, sum_k w . (u_k + 1) p_k = sum_j counts_j p_j w . v_j + const (the CSTR's: only its
    # coolant move u~1 costs, with weight 1)
    per_move = prices * counts
    c = torch.stack([torch.zeros_like(prices) if w == 0 else per_move if w == 1.0 else w * per_move
                     for w in layout.cost_weights], -1).reshape(-1, layout.n_v)
    Q = None
    if terminal is not None:
        c, Q = terminal_terms(A, B, z0, S0, c, terminal, layout)
    lower, upper = bounds(dtype, device, config, layout, layout.hours)
    if config.storage_weight != 1.0 and layout.storage_name is not None:
        # the storage rows in units of 1 / storage_weight: their slacks cost storage_weight^2 (and, with the exact
        # penalty, storage_weight) times as much per hour of storage
        w = torch.ones(Phi.shape[1], dtype=dtype, device=device)
        w[layout.n_out * layout.n_transitions:] = config.storage_weight
        Phi, Y0, lower, upper = Phi * w[:, None], Y0 * w, lower * w, upper * w
    return CondensedQP(Phi, Y0, c, lower, upper, config, Q)


def terminal_state_map(A: torch.Tensor, B: torch.Tensor, z0: torch.Tensor, S0: torch.Tensor | None,
                       layout: Layout) -> tuple[torch.Tensor, torch.Tensor]:
    """The plan's last point w_N = (z_N, S_N) (N = 35 at 9 h; S_N = 0 without a storage) as Gamma v + w0: Gamma
    [nz + 1, n_v] (shared by the batch), w0 [B, nz + 1] (under zero moves)."""
    dtype, device = z0.dtype, z0.device
    N = layout.n_transitions
    P = matrix_powers(A, N + 1)  # A^0 .. A^N
    # z_N = A^N z0 + sum_{i<N} A^(N-1-i) B v_hour(i): the markov map's last row with the latent Markov terms A^m B
    gamma_z = torch.einsum("jm,mab->ajb", markov_map(dtype, device, layout.hours)[N - 1], P[:-1] @ B
                           ).reshape(A.shape[0], layout.n_v)
    zN = z0 @ P[N].T
    if layout.storage_name is None:
        gamma_S, SN = torch.zeros_like(gamma_z[0]), torch.zeros_like(zN[:, 0])
    else:
        gamma_S = storage_matrix(layout, dtype, device, layout.hours)[N - 1]
        SN = S0 + N * layout.storage_drift
    return torch.cat([gamma_z, gamma_S[None]], 0), torch.cat([zN, SN[:, None]], 1)


def terminal_terms(A, B, z0, S0, c, terminal, layout: Layout) -> tuple[torch.Tensor, torch.Tensor]:
    """The learned terminal cost q^T w_N + (1/2)|F^T w_N|^2 in the moves: c + Gamma^T (q + F F^T w0) and
    Q = (Gamma^T F)(Gamma^T F)^T [1, n_v, n_v] (the constant q^T w0 + (1/2)|F^T w0|^2 does not move the plan)."""
    gamma, w0 = terminal_state_map(A, B, z0, S0, layout)
    q, F = terminal.linear(), terminal.factor()
    c = c + (q + (w0 @ F) @ F.T) @ gamma
    R = gamma.T @ F  # [n_v, nz + 1]
    return c, (R @ R.T).unsqueeze(0)


def bounds(dtype, device, config: MPCConfig | None = None,
           layout: Layout | None = None, hours: int | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """The soft bounds of the outputs: the scaled bounded states at k = 1..35 (of a plan of `hours` moves: 1 .. 4
    hours - 1) within +-(1 - margin) (a lower bound by its backoff_lower_extra further in), then the storage within
    its bounds narrowed by its margin's share of its half-range (the terminal target stays, unless tighter)."""
    config, layout = config or MPCConfig(), layout or layout_of()
    config.check_margins(layout)
    names, n = layout.output_names, transitions(hours or layout.hours)
    # (made in float32 and then cast, as they always were: committed results depend on these very numbers)
    margin = torch.tensor([config.backoff.get(name, 0.0) for name in names]).repeat(n)  # (k, output) order
    margin_lower = margin + torch.tensor([config.backoff_lower_extra.get(name, 0.0) for name in names]).repeat(n)
    lower, upper = [margin_lower - 1.0], [1.0 - margin]
    if layout.storage_name is not None:
        margin_S = config.backoff.get(layout.storage_name, 0.0) * (layout.storage_ub - layout.storage_lb) / 2
        lower.append(torch.full((n,), layout.storage_lb + margin_S))
        upper.append(torch.full((n,), layout.storage_ub - margin_S))
    lower = torch.cat(lower).to(dtype=dtype, device=device)
    upper = torch.cat(upper).to(dtype=dtype, device=device)
    if layout.storage_name is not None:
        lower[-1] = max(layout.storage_target, layout.storage_lb + margin_S)
    return lower, upper


def dense(qp: CondensedQP) -> tuple[torch.Tensor, ...]:
    """The same QP as min 0.5 x^T Q x + p^T x s.t. G x <= h over x = (v, s), for generic solvers (batched)."""
    cfg, B = qp.config, qp.batch
    Phi = qp.Phi.expand(B, -1, -1)
    n_s = Phi.shape[1]
    dtype, device = qp.y0.dtype, qp.y0.device
    n_v = qp.n_v
    q_diag = torch.cat([torch.full((n_v,), cfg.u_reg), torch.full((n_s,), 2 * cfg.M)]).to(dtype=dtype, device=device)
    Q = torch.diag(q_diag).expand(B, -1, -1)
    if qp.Q is not None:  # the learned terminal cost's curvature in the moves
        Q = Q + torch.nn.functional.pad(qp.Q, (0, n_s, 0, n_s))
    p = torch.cat([qp.c, torch.full((B, n_s), cfg.M if cfg.penalty == "exact" else 0.0, dtype=dtype,
                                    device=device)], 1)
    I_v = torch.eye(n_v, dtype=dtype, device=device).expand(B, -1, -1)
    I_s = torch.eye(n_s, dtype=dtype, device=device).expand(B, -1, -1)
    Z_vs = torch.zeros(B, n_v, n_s, dtype=dtype, device=device)
    rows = [torch.cat([I_v, Z_vs], 2), torch.cat([-I_v, Z_vs], 2), torch.cat([Phi, -I_s], 2),
            torch.cat([-Phi, -I_s], 2)]
    ones = torch.ones(B, n_v, dtype=dtype, device=device)
    h = [ones, ones, qp.upper - qp.y0, qp.y0 - qp.lower]
    if cfg.penalty == "exact":
        rows.append(torch.cat([Z_vs.transpose(1, 2), -I_s], 2))
        h.append(torch.zeros(B, n_s, dtype=dtype, device=device))
    return Q, p, torch.cat(rows, 1), torch.cat(h, 1)
