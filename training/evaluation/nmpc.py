"""Economic NMPC with the mechanistic model: the reference controller of the evaluation (issue 6, SPEC 6 and 8).

The same problem as the Koopman eNMPC of ``training/mpc`` with the true plant in place of the surrogate: horizon
9 h on the 15-minute grid (points k = 0..35), nine hourly moves (the last covering the final three transitions),
hard bounds -1 <= u~ <= 1, one slack per soft bound (scaled c and T at k = 1..35 within [-1, 1], storage within
[0, 6], terminal target S_35 >= 1), penalty M s^2 (or M (s + s^2) with penalty "exact"), objective
sum_k (u~_k[1] + 1) p_k + (u_reg / 2) |v|^2.
The plant model is SPEC 1's ODE discretised like the simulator (explicit RK4, ``substeps`` per quarter hour), so
with the default it predicts the Warp plant exactly up to round-off.

Direct multiple shooting: unknowns are the moves, the scaled states at k = 1..35 and the slacks; CasADi builds the
NLP and IPOPT solves it. Each solve starts from the previous solution shifted by one hour. (IPOPT's multiplier
warm start, ``warm_start_init_point``, was measured slower here: 44 to 53 iterations against 24 for the primal
start and 26 cold, on 72 test hours.) If IPOPT does not succeed, the failure is counted and the controller applies
the first move of the previous plan shifted by one hour (on the first step, of IPOPT's last iterate).
"""
from __future__ import annotations

import dataclasses

import numpy as np
import torch

from training.mpc.problem import N_MOVES, N_TRANSITIONS, N_U, N_V, bounds, hour_of, quarter_counts, storage_matrix
from warp_cstr import constants as C
from warp_cstr.interrupt import deferred_interrupts
from warp_cstr.plant import DEFAULT_SUBSTEPS

N_X = 2
N_Y = N_TRANSITIONS * N_X + N_TRANSITIONS  # 70 state rows and 35 storage rows, as in the Koopman QP
SUCCESS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


@dataclasses.dataclass
class NMPCConfig:
    M: float = 1e4  # slack penalty (the Koopman eNMPC's)
    penalty: str = "quadratic"  # "quadratic": M s^2 (the Koopman eNMPC's default); "exact": M (s + s^2)
    u_reg: float = 1e-6  # the Koopman eNMPC's regulariser, so that both solve the same objective
    substeps: int = DEFAULT_SUBSTEPS  # RK4 substeps per quarter hour in the prediction model
    tol: float = 1e-8  # IPOPT tolerance
    max_iter: int = 200  # IPOPT iterations per solve
    warm_start: bool = True

    def __post_init__(self):
        if self.penalty not in ("quadratic", "exact"):
            raise ValueError(f"NMPC: penalty must be 'quadratic' or 'exact', got {self.penalty!r}")
        if self.M <= 0 or self.u_reg < 0:
            raise ValueError("NMPC: M must be positive and u_reg non-negative")
        if not 1 <= self.substeps <= 16:
            raise ValueError(f"NMPC: substeps must be in 1..16, got {self.substeps}")


def _quarter_hour_model(substeps: int):
    """CasADi function (x~, u~) -> x~ after 15 minutes (scaled in and out), SPEC 1's ODE with RK4."""
    import casadi as ca  # (lazy: only the NMPC reference needs CasADi)

    xs, us = ca.SX.sym("x", N_X), ca.SX.sym("u", N_U)
    lb_x, ub_x = ca.DM(C.X_LB), ca.DM(C.X_UB)
    x = lb_x + 0.5 * (xs + 1) * (ub_x - lb_x)
    rho, F = (C.U_LB[i] + 0.5 * (us[i] + 1) * (C.U_UB[i] - C.U_LB[i]) for i in range(N_U))

    def rhs(x):
        r = x[0] * C.k * ca.exp(-C.N / x[1])
        return ca.vertcat((1 - x[0]) * rho / C.V - r, (C.T_f - x[1]) * rho / C.V + r - F * C.alpha_c * (x[1] - C.T_c))

    h = C.DT_QUARTER / substeps
    for _ in range(substeps):
        k1 = rhs(x)
        k2 = rhs(x + 0.5 * h * k1)
        k3 = rhs(x + 0.5 * h * k2)
        k4 = rhs(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("quarter_hour", [xs, us], [2 * (x - lb_x) / (ub_x - lb_x) - 1])


class NMPC:
    """obs [1, 12] (scaled c, T, storage, nine prices) -> first move u~ [1, 2]; keeps solver statistics."""

    def __init__(self, config: NMPCConfig | None = None):
        import casadi as ca

        self.config = cfg = config or NMPCConfig()
        f = _quarter_hour_model(cfg.substeps)
        v = ca.SX.sym("v", N_V)  # moves (u~0, u~1) per hour
        X = ca.SX.sym("X", N_X, N_TRANSITIONS)  # scaled states at k = 1..35
        s = ca.SX.sym("s", N_Y)  # one slack per soft bound
        x0, S0, p = ca.SX.sym("x0", N_X), ca.SX.sym("S0"), ca.SX.sym("p", N_MOVES)
        move = lambda k: v[N_U * hour_of(k): N_U * hour_of(k) + N_U]  # noqa: E731
        defects = [f(x0 if k == 0 else X[:, k - 1], move(k)) - X[:, k] for k in range(N_TRANSITIONS)]
        H = storage_matrix(torch.float64, torch.device("cpu")).numpy()
        y = ca.vertcat(ca.reshape(X, -1, 1), S0 + ca.mtimes(ca.DM(H), v))  # ordered (k, output), then storages
        counts = quarter_counts()
        objective = (sum(counts[j] * p[j] * v[N_U * j + 1] for j in range(N_MOVES))
                     + 0.5 * cfg.u_reg * ca.dot(v, v) + cfg.M * ca.dot(s, s)
                     + (cfg.M * ca.sum1(s) if cfg.penalty == "exact" else 0))
        g = ca.vertcat(*defects, y + s, y - s)
        n_defects = N_TRANSITIONS * N_X
        lower, upper = (b.numpy() for b in bounds(torch.float64, torch.device("cpu")))  # the Koopman QP's rows
        self._lbg = np.r_[np.zeros(n_defects), lower, np.full(N_Y, -np.inf)]
        self._ubg = np.r_[np.zeros(n_defects), np.full(N_Y, np.inf), upper]
        self._lbx = np.r_[-np.ones(N_V), np.full(N_X * N_TRANSITIONS, -np.inf), np.zeros(N_Y)]
        self._ubx = np.r_[np.ones(N_V), np.full(N_X * N_TRANSITIONS + N_Y, np.inf)]
        opts = {"print_time": False, "ipopt": {"print_level": 0, "sb": "yes", "tol": cfg.tol,
                                                "max_iter": cfg.max_iter}}
        nlp = {"x": ca.vertcat(v, ca.reshape(X, -1, 1), s), "p": ca.vertcat(x0, S0, p), "f": objective, "g": g}
        self._solver = ca.nlpsol("nmpc", "ipopt", nlp, opts)
        self._prev = None  # the last plan (primal solution)
        self.solves = self.failures = 0
        self.iterations: list[int] = []

    def __call__(self, obs: torch.Tensor) -> torch.Tensor:
        o = obs.detach().cpu().double().numpy()
        if o.shape != (1, C.OBS_DIM) or not np.isfinite(o).all():
            raise ValueError(f"NMPC: expects one finite observation of shape [1, {C.OBS_DIM}], got {tuple(o.shape)}")
        param = o[0]
        warm = self._prev is not None and self.config.warm_start
        x_init = self._shift(self._prev) if warm else self._initial_guess(param)
        with deferred_interrupts():  # a Ctrl-C inside IPOPT stops the run after the solve, not as a failure
            sol = self._solver(x0=x_init, p=param, lbx=self._lbx, ubx=self._ubx, lbg=self._lbg, ubg=self._ubg)
        stats = self._solver.stats()
        self.solves += 1
        self.iterations.append(int(stats.get("iter_count", -1)))
        x = np.asarray(sol["x"]).ravel()
        if stats["return_status"] not in SUCCESS:
            self.failures += 1
            if self._prev is not None:  # the previous plan, one hour on
                x = self._shift(self._prev)
        self._prev = x
        return torch.as_tensor(np.clip(x[:N_U], -1, 1), dtype=obs.dtype, device=obs.device)[None]

    def statistics(self) -> dict:
        it = np.array(self.iterations)
        return {"nmpc_solves": self.solves, "nmpc_failures": self.failures,
                "nmpc_iterations_mean": float(it.mean()) if it.size else None,
                "nmpc_iterations_max": int(it.max()) if it.size else None}

    @staticmethod
    def _initial_guess(param: np.ndarray) -> np.ndarray:
        """Steady-state moves; states held at the current one; zero slacks."""
        u_ss = C.scale_u(np.array(C.U_SS))
        return np.r_[np.tile(u_ss, N_MOVES), np.tile(param[:N_X], N_TRANSITIONS), np.zeros(N_Y)]

    @staticmethod
    def _shift(x: np.ndarray) -> np.ndarray:
        """A plan one hour on: moves by one, points (states and their slacks) by four, the tail repeating the
        last entry."""
        q, n = C.N_QUARTERS, N_X * N_TRANSITIONS

        def roll(block, width, by):
            b = block.reshape(-1, width)
            return np.concatenate([b[by:], np.repeat(b[-1:], by, 0)]).ravel()

        s = x[N_V + n:]  # 70 state slacks (k, output), then 35 storage slacks
        return np.r_[roll(x[:N_V], N_U, 1), roll(x[N_V:N_V + n], N_X, q), roll(s[:n], N_X, q), roll(s[n:], 1, q)]
