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
from typing import Optional

import numpy as np
import torch

from training.mpc.offset import OffsetEstimator
from training.mpc.problem import (
    Layout,
    MPCConfig,
    bounds,
    hour_of,
    layout_of,
    quarter_counts,
    storage_matrix,
    transitions,
)
from warp_cstr import grid as G
from warp_cstr.interrupt import deferred_interrupts
from warp_cstr.process import Process
from warp_cstr.processes import get_process

SUCCESS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


@dataclasses.dataclass
class NMPCConfig:
    M: float = 1e4  # slack penalty (the Koopman eNMPC's)
    penalty: str = "quadratic"  # "quadratic": M s^2 (the Koopman eNMPC's default); "exact": M (s + s^2)
    u_reg: float = 1e-6  # the Koopman eNMPC's regulariser, so that both solve the same objective
    substeps: Optional[int] = None  # RK4 substeps per quarter hour in the prediction model (None: the process's)
    tol: float = 1e-8  # IPOPT tolerance
    max_iter: int = 200  # IPOPT iterations per solve
    warm_start: bool = True
    # The known prices (issue 41): the plan's hourly moves. The observation carries 9 (SPEC 3); a longer plan
    # reads the rest from the evaluated price series (set_prices), as a plant that knows the next day's prices would.
    hours: int = G.PRICE_HORIZON
    # The plan's end: "target", the storage's soft terminal target (S_end >= its target, SPEC 6), or "value", a
    # linear terminal value of the storage instead, minus terminal_value * S_end in the objective's units (the
    # objective per hour is sum_j w_j p u~_j over its quarters: EUR/MWh times scaled move and quarter hours)
    terminal: str = "target"
    terminal_value: float = 0.0
    # The Koopman controllers' remedies (issue 38), with the same meaning (training/mpc/problem.py MPCConfig):
    # margins per bounded variable (backoff_c=0.05 on the command line) and the offset-free correction, here the
    # filtered one-hour prediction error of the NMPC's own mechanistic model, added to its predicted states
    backoff: dict = dataclasses.field(default_factory=dict)
    backoff_lower_extra: dict = dataclasses.field(default_factory=dict)
    offset_free: bool = False
    offset_free_gain: float = 1.0

    def __post_init__(self):
        if self.penalty not in ("quadratic", "exact"):
            raise ValueError(f"NMPC: penalty must be 'quadratic' or 'exact', got {self.penalty!r}")
        if self.M <= 0 or self.u_reg < 0:
            raise ValueError("NMPC: M must be positive and u_reg non-negative")
        if self.substeps is not None and not (isinstance(self.substeps, int) and 1 <= self.substeps <= 64):
            raise ValueError(f"NMPC: substeps must be an integer in 1..64 (or None: the process's), got "
                             f"{self.substeps!r}")
        if not isinstance(self.hours, int) or not 1 <= self.hours <= 48:
            raise ValueError(f"NMPC: hours (the known prices, the plan's moves) must be an integer in 1..48, got "
                             f"{self.hours!r}")
        if self.terminal not in ("target", "value"):
            raise ValueError(f"NMPC: terminal must be 'target' or 'value', got {self.terminal!r}")
        if not (np.isfinite(self.terminal_value) and self.terminal_value >= 0):
            raise ValueError(f"NMPC: terminal_value must be finite and >= 0, got {self.terminal_value!r}")
        if self.terminal_value and self.terminal != "value":
            raise ValueError("NMPC: terminal_value needs terminal=value (the target's plan has no terminal value)")
        self.margins_config()  # (the margins' and the gain's ranges, checked as the Koopman controllers' are)

    def margins_config(self) -> MPCConfig:
        """The margins and the correction as an MPCConfig: the bounds are built, and checked, as the QP's."""
        return MPCConfig(backoff=dict(self.backoff), backoff_lower_extra=dict(self.backoff_lower_extra),
                         offset_free=self.offset_free, offset_free_gain=self.offset_free_gain)


def _quarter_hour_model(substeps: int, process: Process | None = None):
    """CasADi function (x~, u~) -> x~ after 15 minutes (scaled in and out): the process's ODE (the CSTR's SPEC 1)
    with RK4, as the simulator integrates it."""
    import casadi as ca  # (lazy: only the NMPC reference needs CasADi)

    process = process or get_process()
    xs, us = ca.SX.sym("x", process.n_x), ca.SX.sym("u", process.n_u)
    lb_x, ub_x = ca.DM(process.x_lb), ca.DM(process.x_ub)
    x = lb_x + 0.5 * (xs + 1) * (ub_x - lb_x)
    u_lb, u_ub = process.u_lb, process.u_ub
    u = [u_lb[i] + 0.5 * (us[i] + 1) * (u_ub[i] - u_lb[i]) for i in range(process.n_u)]

    def rhs(x):
        return process.rhs_casadi(x, u)

    h = G.DT_QUARTER / substeps
    for _ in range(substeps):
        k1 = rhs(x)
        k2 = rhs(x + 0.5 * h * k1)
        k3 = rhs(x + 0.5 * h * k2)
        k4 = rhs(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("quarter_hour", [xs, us], [2 * (x - lb_x) / (ub_x - lb_x) - 1])


class NMPC:
    """obs [1, obs_dim] (the CSTR's [1, 12]: scaled c, T, storage, nine prices) -> first move u~ [1, n_u]; keeps
    solver statistics. The process: `process` (default the default process, the CSTR)."""

    def __init__(self, config: NMPCConfig | None = None, process: Process | str | None = None):
        import casadi as ca

        self.config = cfg = config or NMPCConfig()
        self.process = process = get_process(process or "cstr") if not isinstance(process, Process) else process
        self.layout = layout = layout_of(process)
        H_h = cfg.hours  # the plan's hourly moves (9: the Koopman eNMPC's)
        self.n_transitions = n_t = transitions(H_h)
        n_x, n_u = process.n_x, process.n_u
        self.n_v = n_v = H_h * n_u
        self.n_y = n_y = n_t * (layout.n_out + (layout.storage_name is not None))
        self.substeps = cfg.substeps or process.substeps  # the simulator's, unless set: the true model
        f = _quarter_hour_model(self.substeps, process)
        v = ca.SX.sym("v", n_v)  # moves (the CSTR's u~0, u~1) per hour
        X = ca.SX.sym("X", n_x, n_t)  # scaled states at k = 1..35
        s = ca.SX.sym("s", n_y)  # one slack per soft bound
        x0, p = ca.SX.sym("x0", n_x), ca.SX.sym("p", H_h)
        d = ca.SX.sym("d", n_x) if cfg.offset_free else None  # the output disturbance (offset-free), scaled
        S0 = ca.SX.sym("S0") if layout.storage_name is not None else None
        move = lambda k: v[n_u * hour_of(k, H_h): n_u * hour_of(k, H_h) + n_u]  # noqa: E731
        defects = [f(x0 if k == 0 else X[:, k - 1], move(k)) - X[:, k] for k in range(n_t)]
        outputs = X if layout.n_out == n_x else X[list(layout.outputs), :]
        if d is not None:  # the predicted bounded states shifted by the estimate, at every point of the plan
            outputs = outputs + ca.repmat(d[list(layout.outputs)], 1, n_t)
        y = [ca.reshape(outputs, -1, 1)]  # ordered (k, output), then storages
        S = None
        if S0 is not None:
            H = storage_matrix(layout, torch.float64, torch.device("cpu"), H_h).numpy()
            S = S0 + ca.mtimes(ca.DM(H), v)
            if layout.storage_drift != 0:
                S = S + ca.DM(layout.storage_drift * np.arange(1, n_t + 1))
            y.append(S)
        y = ca.vertcat(*y)
        counts = quarter_counts(H_h)
        cost = [(j, i, w) for j in range(H_h) for i, w in enumerate(layout.cost_weights) if w != 0]
        objective = (sum(counts[j] * p[j] * v[n_u * j + i] if w == 1.0 else counts[j] * p[j] * v[n_u * j + i] * w
                         for j, i, w in cost)
                     + 0.5 * cfg.u_reg * ca.dot(v, v) + cfg.M * ca.dot(s, s)
                     + (cfg.M * ca.sum1(s) if cfg.penalty == "exact" else 0))
        if cfg.terminal == "value":
            if S is None:
                raise ValueError(f"NMPC: terminal=value values the storage, and process {process.name} has none")
            objective = objective - cfg.terminal_value * S[-1]
        g = ca.vertcat(*defects, y + s, y - s)
        n_defects = n_t * n_x
        lower, upper = (b.numpy() for b in bounds(torch.float64, torch.device("cpu"), cfg.margins_config(),
                                                  layout=layout, hours=H_h))
        if cfg.terminal == "value":
            lower[-1] = layout.storage_lb  # (a value instead of the target: the last storage only within its bounds)
        self._lbg = np.r_[np.zeros(n_defects), lower, np.full(n_y, -np.inf)]
        self._ubg = np.r_[np.zeros(n_defects), np.full(n_y, np.inf), upper]
        self._lbx = np.r_[-np.ones(n_v), np.full(n_x * n_t, -np.inf), np.zeros(n_y)]
        self._ubx = np.r_[np.ones(n_v), np.full(n_x * n_t + n_y, np.inf)]
        opts = {"print_time": False, "ipopt": {"print_level": 0, "sb": "yes", "tol": cfg.tol,
                                                "max_iter": cfg.max_iter}}
        params = ca.vertcat(x0, p) if S0 is None else ca.vertcat(x0, S0, p)  # the observation, as it comes
        if d is not None:
            params = ca.vertcat(params, d)
        self._f = f
        # offset-free: the Koopman controllers' estimator, fed with the mechanistic model's one-hour predictions
        self._offset = OffsetEstimator(cfg.offset_free_gain) if cfg.offset_free else None
        self._n_state = n_x + (S0 is not None)  # the observation's states and storage, before its prices
        nlp = {"x": ca.vertcat(v, ca.reshape(X, -1, 1), s), "p": params, "f": objective, "g": g}
        self._solver = ca.nlpsol("nmpc", "ipopt", nlp, opts)
        self._prev = None  # the last plan (primal solution)
        self.solves = self.failures = 0
        self.iterations: list[int] = []
        self._feed, self._hour = None, 0  # a longer plan's prices (set_prices) and the hour of the next call

    def set_prices(self, prices) -> None:
        """The evaluated window's PriceSeries, from which a plan longer than the observation's prices reads the
        rest; the calls are then the window's hours in order from its first. Beyond the series' end (its lookahead
        holds 9 hours after the window) the last price is held."""
        self._feed, self._hour = np.asarray(prices.prices, dtype=np.float64), 0

    def _plan_prices(self, observed: np.ndarray) -> np.ndarray:
        """The plan's `hours` prices: the observation's first ones, and for a longer plan the rest from the feed,
        which must agree with the observation (a feed out of step with the episode is refused)."""
        hours, n_obs = self.config.hours, observed.shape[0]
        if hours <= n_obs:
            return observed[:hours]
        if self._feed is None:
            raise ValueError(f"NMPC: a plan of {hours} h needs the window's prices beyond the observation's {n_obs} "
                             "(NMPC.set_prices; evaluate.py sets them)")
        ahead = self._feed[self._hour:self._hour + hours]
        if ahead.shape[0] < n_obs or not np.allclose(ahead[:n_obs], observed, rtol=1e-9, atol=1e-9):
            raise ValueError(f"NMPC: the price feed at hour {self._hour} does not match the observation's prices: "
                             "set_prices must get the evaluated window, and the calls go hour by hour from its start")
        return np.r_[ahead, np.full(hours - ahead.shape[0], ahead[-1])]

    def __call__(self, obs: torch.Tensor) -> torch.Tensor:
        o = obs.detach().cpu().double().numpy()
        if o.shape != (1, self.process.obs_dim) or not np.isfinite(o).all():
            raise ValueError(f"NMPC: expects one finite observation of shape [1, {self.process.obs_dim}] (process "
                             f"{self.process.name}), got {tuple(o.shape)}")
        param = o[0]
        n = self._n_state
        param = np.r_[param[:n], self._plan_prices(param[n:])]
        self._hour += 1
        if self._offset is not None:
            d = self._offset.estimate(torch.as_tensor(param[None, :self.process.n_x]))
            param = np.r_[param, d[0].numpy()]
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
        u0 = np.clip(x[:self.process.n_u], -1, 1)
        if self._offset is not None:  # the model's state after the hour of the applied move: the next prediction
            xs = param[:self.process.n_x]
            for _ in range(G.N_QUARTERS):
                xs = np.asarray(self._f(xs, u0)).ravel()
            self._offset.expect(torch.as_tensor(xs[None]))
        return torch.as_tensor(u0, dtype=obs.dtype, device=obs.device)[None]

    def statistics(self) -> dict:
        it = np.array(self.iterations)
        return {"nmpc_solves": self.solves, "nmpc_failures": self.failures,
                "nmpc_iterations_mean": float(it.mean()) if it.size else None,
                "nmpc_iterations_max": int(it.max()) if it.size else None}

    def _initial_guess(self, param: np.ndarray) -> np.ndarray:
        """Steady-state moves; states held at the current one; zero slacks."""
        process = self.process
        u_ss = process.scale_u(np.array(process.u_ss))
        return np.r_[np.tile(u_ss, self.config.hours), np.tile(param[:process.n_x], self.n_transitions),
                     np.zeros(self.n_y)]

    def _shift(self, x: np.ndarray) -> np.ndarray:
        """A plan one hour on: moves by one, points (states and their slacks) by four, the tail repeating the
        last entry."""
        layout: Layout = self.layout
        n_x, n_u, n_v = self.process.n_x, layout.n_u, self.n_v
        q, n, n_s = G.N_QUARTERS, n_x * self.n_transitions, layout.n_out * self.n_transitions

        def roll(block, width, by):
            b = block.reshape(-1, width)
            return np.concatenate([b[by:], np.repeat(b[-1:], by, 0)]).ravel()

        s = x[n_v + n:]  # the bounded states' slacks (k, output), then the storage's
        storage = [roll(s[n_s:], 1, q)] if layout.storage_name is not None else []
        return np.concatenate([roll(x[:n_v], n_u, 1), roll(x[n_v:n_v + n], n_x, q), roll(s[:n_s], layout.n_out, q),
                               *storage])


class NMPCBatch(torch.nn.Module):
    """One NMPC per environment of a batch, as a policy obs [B, obs_dim] -> (u~ [B, n_u], {}): what
    training.evaluation.rollout.run_episode replays (training/backoff.py's margins for the NMPC, issue 38)."""

    offset = None  # (run_episode's policy interface: the NMPC's own correction lives inside each controller)

    def __init__(self, num_envs: int, config: NMPCConfig | None = None, process: Process | str | None = None):
        super().__init__()
        self.controllers = [NMPC(config, process) for _ in range(num_envs)]

    @property
    def stats(self) -> dict:
        return {"solves": sum(c.solves for c in self.controllers),
                "failures": sum(c.failures for c in self.controllers)}

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, dict]:
        if obs.shape[0] != len(self.controllers):
            raise ValueError(f"NMPCBatch: {len(self.controllers)} controllers, got a batch of {obs.shape[0]}")
        return torch.cat([c(obs[i:i + 1]) for i, c in enumerate(self.controllers)]), {}

