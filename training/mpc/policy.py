"""The Koopman-eNMPC policy: observation [B, obs_dim] -> first move u~_0 [B, n_u] (the CSTR's [B, 12] -> [B, 2]),
differentiable in the observation and in the Koopman model's parameters (encoder, A, B, C)."""
from __future__ import annotations

import logging

import torch
from torch import nn

from training.models.koopman import KoopmanModel
from warp_cstr.process import Process
from warp_cstr.processes import get_process

from . import backends
from .offset import OffsetEstimator
from .problem import MPCConfig, condense, layout_of

log = logging.getLogger(__name__)

HARD_BOUND_TOL = 1e-6  # a fallback answer with a move beyond [-1, 1] by more than this is not a solution


class KoopmanMPC(nn.Module):
    """Solve the SPEC section 6 QP for every observation of the batch and return the first hourly move.

    Instances the IPM does not converge on are re-solved with ``config.fallback`` (qpth by default: exact, and
    about 40 ms per instance forward and backward, against 0.6 s for cvxpylayers' dense derivative) and counted
    in :attr:`stats`; with ``fallback="none"`` they are returned as they are, flagged in
    ``info["converged"]``. qpth reports no status, and on the degenerate instances where the IPM stalls it can
    return moves outside the hard bounds (measured with the exact penalty, docs/mpc.md): such answers are
    re-solved with cvxpylayers (Clarabel) and counted as ``fallback_rejected``.
    With ``config.offset_free`` the policy is stateful (training/mpc/offset.py): each call estimates the output
    disturbance from the previous call's prediction, assuming the move it returned was applied (a trainer that
    perturbs the move tells it with :meth:`applied`); call :meth:`reset` at the start of every episode.
    """

    def __init__(self, model: KoopmanModel, config: MPCConfig | None = None, process: Process | str | None = None):
        super().__init__()
        self.model, self.config = model, config or MPCConfig()
        # the process the model was identified on (its file says which; before issue 36 every model was the CSTR's)
        process = process or getattr(model, "extra", {}).get("process") or "cstr"
        self.process = get_process(process) if isinstance(process, str) else process
        self.layout = layout_of(self.process, self.config.horizon_hours)
        self.config.check_margins(self.layout)
        cfg = model.config
        if (cfg.state_dim, cfg.control_dim) != (self.process.n_x, self.process.n_u):
            raise ValueError(f"the Koopman model has {cfg.state_dim} states and {cfg.control_dim} inputs, process "
                             f"{self.process.name} {self.process.n_x} and {self.process.n_u}: a model of another "
                             "process")
        self.stats = {"solves": 0, "not_converged": 0, "fallbacks": 0, "fallback_rejected": 0}
        # the same counts per instance of the batch (one row per environment; started anew when the batch size
        # changes), so that an evaluation of several plants in one batch reports each plant's own (issue 38)
        self.instance_stats: dict[str, torch.Tensor] | None = None
        self.offset = OffsetEstimator(self.config.offset_free_gain) if self.config.offset_free else None
        self._z0 = None  # the last call's latent state (offset-free MPC: predict() from it with the applied move)

    def reset(self) -> None:
        """Forget the disturbance estimate (offset-free MPC) at the start of an episode."""
        if self.offset is not None:
            self.offset.reset()

    def applied(self, u: torch.Tensor) -> None:
        """The move [B, n_u] the plant got after the last call (exploration noise, clipping): the disturbance
        estimate predicts from it instead of from the returned move."""
        if self.offset is not None:
            self.offset.predict(self.model, self._z0, u)

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, dict]:
        _check_obs(obs, self.process, self.config.horizon_hours)
        x_scaled, S0, prices = self.process.split_obs(obs)
        z0 = self.model.encode(x_scaled)
        if self.offset is None:
            return self.solve(z0, S0, prices)
        d = self.offset.estimate(x_scaled)
        u0, info = self.solve(z0, S0, prices, d)
        self._z0 = z0
        self.offset.predict(self.model, z0, u0)
        return u0, {**info, "offset": d}

    def solve(self, z0: torch.Tensor, S0: torch.Tensor, prices: torch.Tensor,
              d: torch.Tensor | None = None) -> tuple[torch.Tensor, dict]:
        """The first move from the initial latent state z0 [B, nz], storage S0 [B] (None without a storage) and
        hourly prices [B, 9] (and the output disturbance d [B, n_x] of offset-free MPC)."""
        m, cfg, layout = self.model, self.config, self.layout
        batch = z0.shape[0]
        if self.instance_stats is None or self.instance_stats["solves"].shape[0] != batch:
            self.instance_stats = {k: torch.zeros(batch, dtype=torch.long, device=z0.device) for k in self.stats}
        if cfg.backend == "cvxpylayers":
            v, converged, iterations = backends.solve_cvxpylayers(m.A, m.B, m.C, z0, S0, prices, cfg, d=d,
                                                                  layout=layout, terminal=m.terminal)
        else:
            qp = condense(m.A, m.B, m.C, z0, S0, prices, cfg, d, layout=layout, terminal=m.terminal)
            solve = backends.solve_qpth if cfg.backend == "qpth" else backends.solve_ipm  # "ipm", "warp", "auto"
            v, converged, iterations = solve(qp)
            v = self._fallback(v, converged, qp, z0, S0, prices, d)
        n_bad = int((~converged).sum())
        self.stats["solves"] += batch
        self.stats["not_converged"] += n_bad
        self.instance_stats["solves"] += 1
        self.instance_stats["not_converged"] += (~converged).to(device=z0.device, dtype=torch.long)
        return v[:, :layout.n_u], {"converged": converged, "iterations": iterations, "not_converged": n_bad}

    def _fallback(self, v, converged, qp, z0, S0, prices, d=None):
        bad = (~converged).nonzero().squeeze(1)
        if len(bad) == 0 or self.config.fallback == "none":
            if len(bad):
                log.warning("MPC: %d of %d instances did not converge (no fallback)", len(bad), len(v))
            return v
        m, cfg = self.model, self.config
        log.warning("MPC: %d of %d instances did not converge; re-solving them with %s", len(bad), len(v),
                    cfg.fallback)
        self.stats["fallbacks"] += len(bad)
        self.instance_stats["fallbacks"][bad.to(self.instance_stats["fallbacks"].device)] += 1
        cvx = lambda i: backends.solve_cvxpylayers(  # noqa: E731
            m.A, m.B, m.C, z0[i], None if S0 is None else S0[i], prices[i], cfg, d=None if d is None else d[i],
            layout=self.layout, terminal=m.terminal)[0]
        if cfg.fallback == "cvxpylayers":
            return v.index_copy(0, bad, cvx(bad))
        v_bad = backends.solve_qpth(backends.subset(qp, bad))[0]
        rejected = (~torch.isfinite(v_bad).all(1) | (v_bad.detach().abs() > 1.0 + HARD_BOUND_TOL).any(1)).nonzero()
        if len(rejected):
            rejected = rejected.squeeze(1)
            log.warning("MPC: qpth's answer to %d of them leaves the hard bounds on the moves; re-solving those "
                        "with cvxpylayers", len(rejected))
            self.stats["fallback_rejected"] += len(rejected)
            self.instance_stats["fallback_rejected"][bad[rejected].to(z0.device)] += 1
            v_bad = v_bad.index_copy(0, rejected, cvx(bad[rejected]))
        return v.index_copy(0, bad, v_bad)


def _check_obs(obs, process: Process, hours: int) -> None:
    if not isinstance(obs, torch.Tensor):
        raise TypeError(f"KoopmanMPC: observation must be a torch.Tensor, got {type(obs).__name__}")
    process.check_obs(obs, "KoopmanMPC", hours)
