"""The condensed Koopman-eNMPC QP of SPEC section 6.

Horizon 9 h on the 15-minute grid: points k = 0..35, transitions k = 0..34 with z_{k+1} = A z_k + B u_k and
u_k = v_{hour(k)}, hour(k) = min(k // 4, 8): nine hourly moves v (18 unknowns), the last one covering the final
three transitions. Every soft bound pairs one slack with one output y_j, affine in the moves:

    y = Phi v + y0,   lower_j - s_j <= y_j <= upper_j + s_j

with y the 70 outputs C z_k (k = 1..35, bounds +-1) and the 35 storages S_k = S_0 + 0.05 sum_{i<k} u_i[0]
(bounds [0, 6]; at k = 35 the terminal target S_35 >= 1 replaces the redundant S_35 >= 0). The objective is
c^T v + (u_reg / 2) |v|^2 + M sum_j s_j^2 (``quadratic``) or M sum_j (s_j + s_j^2) with s >= 0 (``exact``), where
c holds the hourly prices times the quarter hours each move covers: sum_k (u_k[1] + 1) p_k up to a constant.
In all: 123 unknowns and 246 inequality rows (351 with ``exact``).
"""
from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import numpy as np
import torch

from warp_cstr import constants as C

N_POINTS = 36  # k = 0..35
N_TRANSITIONS = N_POINTS - 1
N_MOVES = C.PRICE_HORIZON  # 9 hourly moves
N_U = 2
N_V = N_MOVES * N_U  # 18
STORAGE_RATE = C.DT_QUARTER / C.rho_ss * (C.U_UB[0] - C.U_LB[0]) / 2  # dS per quarter hour and unit of u~0: 0.05
TERMINAL_STORAGE = 1.0


def hour_of(k: int) -> int:
    return min(k // C.N_QUARTERS, N_MOVES - 1)


BACKENDS = ("ipm", "warp", "auto", "qpth", "cvxpylayers")
# Backend "auto": the Warp IPM for CPU batches up to this many instances per torch thread (it launches once per
# thread), else the torch IPM. Measured (docs/mpc.md): one thread, warp ahead to 48, level at 64, behind at 128; two
# threads, ahead at 128.
AUTO_WARP_BATCH_PER_THREAD = 64


def auto_takes_warp(batch: int, device: torch.device) -> bool:
    """Whether backend "auto" solves a batch with the Warp IPM (else the torch IPM)."""
    return device.type == "cpu" and batch <= AUTO_WARP_BATCH_PER_THREAD * torch.get_num_threads()


class Margins(NamedTuple):
    """The bounds' margins (MPCConfig's backoff_*), as one hashable value: a new margin is a field here, its
    MPCConfig field and its line in bounds(); the formulations and the cvxpylayers cache take it as it is."""

    c: float = 0.0
    T: float = 0.0
    S: float = 0.0
    c_lower_extra: float = 0.0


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
    backoff_c: float = 0.0  # the predicted scaled c is kept within +-(1 - backoff_c) (a margin for model error)
    backoff_T: float = 0.0  # likewise the predicted scaled T
    backoff_S: float = 0.0  # the planned storage kept this share of its half-range (3 h) inside [S_LB, S_UB]
    # a further margin at c's lower bound only (-(1 - backoff_c - backoff_c_lower_extra)): a faster plant than the
    # model's pushes c through its lower bound, a slower one through the upper (docs/robustness.md)
    backoff_c_lower_extra: float = 0.0
    storage_weight: float = 1.0  # the storage slacks' penalty per hour relative to the (scaled) c and T slacks'
    # Offset-free MPC (training/mpc/offset.py): the predicted c and T shifted by a disturbance estimated from the last
    # hour's prediction error, filtered with this gain (1: the last error itself). Off by default.
    offset_free: bool = False
    offset_free_gain: float = 1.0

    def __post_init__(self):
        if self.penalty not in ("quadratic", "exact"):
            raise ValueError(f"penalty must be 'quadratic' or 'exact', got {self.penalty!r}")
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {', '.join(map(repr, BACKENDS))}, got {self.backend!r}")
        if self.fallback not in ("cvxpylayers", "qpth", "none"):
            raise ValueError(f"fallback must be 'cvxpylayers', 'qpth' or 'none', got {self.fallback!r}")
        if self.M <= 0 or self.u_reg <= 0 or self.storage_weight <= 0:
            raise ValueError("M, u_reg and storage_weight must be positive")
        if not 0.0 < self.offset_free_gain <= 1.0:
            raise ValueError(f"offset_free_gain must be in (0, 1], got {self.offset_free_gain!r}")
        for name in ("backoff_c", "backoff_T", "backoff_S"):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise ValueError(f"{name} must be in [0, 1) (a share of the scaled half-range), got "
                                 f"{getattr(self, name)!r}")
        if not 0.0 <= self.backoff_c_lower_extra < 1.0 - self.backoff_c:
            raise ValueError(f"backoff_c_lower_extra must be in [0, 1 - backoff_c) = [0, {1.0 - self.backoff_c:g}) "
                             f"(c's lower margin, backoff_c plus it, must stay below 1), got "
                             f"{self.backoff_c_lower_extra!r}")

    @property
    def margins(self) -> Margins:
        return Margins(self.backoff_c, self.backoff_T, self.backoff_S, self.backoff_c_lower_extra)

    def check_trainable(self, algorithm: str) -> None:
        """Refuse the settings `algorithm`'s trainer cannot train through (yet)."""
        if self.offset_free and algorithm != "shac":
            raise ValueError(f"mpc.offset_free cannot be trained with {algorithm} (its rollouts do not carry the "
                             "disturbance estimate across steps and resets; SHAC's do); evaluate a trained controller "
                             "with --mpc offset_free=true")


@dataclasses.dataclass
class CondensedQP:
    """A batch of condensed QPs. Phi may be shared by the batch (leading dimension 1)."""

    Phi: torch.Tensor  # [B or 1, 105, 18] output sensitivities to the moves
    y0: torch.Tensor  # [B, 105] outputs under zero moves
    c: torch.Tensor  # [B, 18] linear cost of the moves
    lower: torch.Tensor  # [105]
    upper: torch.Tensor  # [105]
    config: MPCConfig

    @property
    def batch(self) -> int:
        return self.y0.shape[0]


@functools.lru_cache(maxsize=None)
def storage_matrix(dtype, device) -> torch.Tensor:
    """H [35, 18]: S_k - S_0 = H v for k = 1..35 (only the u~0 component of each move enters). Cached: it is
    constant, and built element by element."""
    H = np.zeros((N_TRANSITIONS, N_V))
    for k in range(1, N_POINTS):
        for i in range(k):
            H[k - 1, N_U * hour_of(i)] += STORAGE_RATE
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
def markov_map(dtype, device) -> torch.Tensor:
    """T [35, 9, 35]: T[k-1, j, m] counts the transitions i < k of hour j with k - 1 - i = m, so that the block of
    output k and move j is sum_m T[k-1, j, m] C A^m B."""
    T = np.zeros((N_TRANSITIONS, N_MOVES, N_TRANSITIONS))
    for k in range(1, N_POINTS):
        for i in range(k):
            T[k - 1, hour_of(i), k - 1 - i] += 1.0
    return torch.as_tensor(T, dtype=dtype, device=device)


def quarter_counts() -> list[int]:
    """How many of the 35 transitions each hourly move covers: 4, ..., 4, 3."""
    counts = [0] * N_MOVES
    for k in range(N_TRANSITIONS):
        counts[hour_of(k)] += 1
    return counts


def model_terms(A: torch.Tensor, B: torch.Tensor, C_out: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """What the QP takes from the model alone: CP = C A^k (k = 0..35) [36, 2, 8] and Phi [1, 105, 18]. Without
    autograd (evaluation, deployment) the last model's terms are reused while A, B and C are unchanged (same
    tensors, same versions): the same numbers, without a dozen small products per controller step."""
    key = tuple((x, x._version) for x in (A, B, C_out))
    cached = _MODEL_TERMS.get("last")
    if not torch.is_grad_enabled() and cached is not None and all(
            x is y and v == w for (x, v), (y, w) in zip(key, cached[0])):
        return cached[1]
    dtype, device = A.dtype, A.device
    P = matrix_powers(A, N_POINTS)  # A^0 .. A^35
    CP = C_out @ P  # [36, 2, 8]
    # forced response: y_k = sum_{i<k} C A^(k-1-i) B v_hour(i), gathered from the Markov parameters C A^m B
    markov = CP[:-1] @ B  # [35, 2, 2]
    Phi_y = torch.einsum("kjm,mab->kajb", markov_map(dtype, device), markov).reshape(-1, N_V)  # [70, 18]
    H = storage_matrix(dtype, device)
    Phi = torch.cat([Phi_y, H], 0).unsqueeze(0)  # [1, 105, 18]
    if not torch.is_grad_enabled():
        _MODEL_TERMS["last"] = (key, (CP, Phi))
    return CP, Phi


_MODEL_TERMS: dict = {}


def condense(A: torch.Tensor, B: torch.Tensor, C_out: torch.Tensor, z0: torch.Tensor, S0: torch.Tensor,
             prices: torch.Tensor, config: MPCConfig, d: torch.Tensor | None = None) -> CondensedQP:
    """Build the condensed QP (differentiable in A, B, C, z0, S0, the prices and d).

    A [8, 8], B [8, 2], C_out [2, 8] (shared by the batch), z0 [B, 8], S0 [B], prices [B, 9] (EUR/MWh); d [B, 2]
    an output disturbance added to the predicted scaled (c, T) at every k (offset-free MPC; None: none).
    """
    dtype, device = z0.dtype, z0.device
    CP, Phi = model_terms(A, B, C_out)
    # free response y_k = C A^k z0, k = 1..35, ordered (k, output)
    Y0 = (z0 @ CP[1:].reshape(-1, A.shape[0]).T)  # [B, 70]
    if d is not None:
        Y0 = Y0 + d.repeat(1, N_TRANSITIONS)  # (k, output) order: d_c, d_T, d_c, d_T, ...
    y0 = torch.cat([Y0, S0[:, None].expand(-1, N_TRANSITIONS)], 1)
    counts = torch.tensor(quarter_counts(), dtype=dtype, device=device)
    # only the coolant move u~1 costs: sum_k (u_k[1] + 1) p_k = sum_j counts_j p_j v_j[1] + const
    c = torch.stack([torch.zeros_like(prices), prices * counts], -1).reshape(-1, N_V)
    lower, upper = bounds(dtype, device, config.margins)
    if config.storage_weight != 1.0:
        # the storage rows in units of 1 / storage_weight: their slacks cost storage_weight^2 (and, with the exact
        # penalty, storage_weight) times as much per hour of storage
        w = torch.ones(Phi.shape[1], dtype=dtype, device=device)
        w[2 * N_TRANSITIONS:] = config.storage_weight
        Phi, y0, lower, upper = Phi * w[:, None], y0 * w, lower * w, upper * w
    return CondensedQP(Phi, y0, c, lower, upper, config)


def bounds(dtype, device, margins: Margins = Margins()) -> tuple[torch.Tensor, torch.Tensor]:
    """The soft bounds of the 105 outputs: scaled (c, T) at k = 1..35 within +-(1 - margin) (c's lower bound by
    margins.c_lower_extra further in), then the storage within [S_LB, S_UB] narrowed by margins.S of its half-range
    (the terminal storage bound stays, unless tighter)."""
    margin = torch.tensor([margins.c, margins.T]).repeat(N_TRANSITIONS)  # (k, output) order: c, T, c, T, ...
    margin_lower = margin + torch.tensor([margins.c_lower_extra, 0.0]).repeat(N_TRANSITIONS)
    margin_S = margins.S * (C.S_UB - C.S_LB) / 2
    lower = torch.cat([margin_lower - 1.0, torch.full((N_TRANSITIONS,), C.S_LB + margin_S)]).to(dtype=dtype,
                                                                                                 device=device)
    lower[-1] = max(TERMINAL_STORAGE, C.S_LB + margin_S)
    upper = torch.cat([1.0 - margin, torch.full((N_TRANSITIONS,), C.S_UB - margin_S)]).to(dtype=dtype, device=device)
    return lower, upper


def dense(qp: CondensedQP) -> tuple[torch.Tensor, ...]:
    """The same QP as min 0.5 x^T Q x + p^T x s.t. G x <= h over x = (v, s), for generic solvers (batched)."""
    cfg, B = qp.config, qp.batch
    Phi = qp.Phi.expand(B, -1, -1)
    n_s = Phi.shape[1]
    dtype, device = qp.y0.dtype, qp.y0.device
    q_diag = torch.cat([torch.full((N_V,), cfg.u_reg), torch.full((n_s,), 2 * cfg.M)]).to(dtype=dtype, device=device)
    Q = torch.diag(q_diag).expand(B, -1, -1)
    p = torch.cat([qp.c, torch.full((B, n_s), cfg.M if cfg.penalty == "exact" else 0.0, dtype=dtype,
                                    device=device)], 1)
    I_v = torch.eye(N_V, dtype=dtype, device=device).expand(B, -1, -1)
    I_s = torch.eye(n_s, dtype=dtype, device=device).expand(B, -1, -1)
    Z_vs = torch.zeros(B, N_V, n_s, dtype=dtype, device=device)
    rows = [torch.cat([I_v, Z_vs], 2), torch.cat([-I_v, Z_vs], 2), torch.cat([Phi, -I_s], 2),
            torch.cat([-Phi, -I_s], 2)]
    ones = torch.ones(B, N_V, dtype=dtype, device=device)
    h = [ones, ones, qp.upper - qp.y0, qp.y0 - qp.lower]
    if cfg.penalty == "exact":
        rows.append(torch.cat([Z_vs.transpose(1, 2), -I_s], 2))
        h.append(torch.zeros(B, n_s, dtype=dtype, device=device))
    return Q, p, torch.cat(rows, 1), torch.cat(h, 1)
