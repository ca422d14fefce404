"""A plain neural-network policy (issue 40; the paper's code has one, its results are left out of the paper): an
MLP from the observation to the scaled moves, bounded by tanh, the alternative to the Koopman eNMPC that SHAC and
PPO train the same way (same observation, reward and exploration noise).

    u~ = tanh( net( (obs - shift) / scale ) + atanh(u~_ss) )

The observation is normalised by fixed buffers, not running statistics, so that a controller file is one
function: the scaled states pass as they are (already in [-1, 1]), the storage is centred on its bounds and
divided by its half-range, the prices take the mean and standard deviation of the run's training window. The
last layer starts at zero weights, so that an untrained policy holds the steady state (atanh(u~_ss) is a fixed
bias) instead of a random move: the same start for every seed of the output, the hidden layers drawn by the seed.
"""
from __future__ import annotations

import dataclasses
import math
import pathlib

import torch
from torch import nn

from training.common.checkpoint import atomic_save, load_kind
from warp_cstr.config import from_dict, to_dict

ACTIVATIONS = {"elu": nn.ELU, "tanh": nn.Tanh, "relu": nn.ReLU}
U_SS_LIMIT = 0.999  # |u~_ss| is clipped to this before atanh (a steady input on its bound would give inf)


@dataclasses.dataclass
class MLPConfig:
    """The network's hidden layers (a run's `mlp:` section); its input and output sizes are the process's."""

    hidden: tuple[int, ...] = (64, 64)
    activation: str = "elu"

    def __post_init__(self):
        self.hidden = tuple(self.hidden)
        if not self.hidden or any(not isinstance(h, int) or h < 1 for h in self.hidden):
            raise ValueError(f"mlp.hidden must be a non-empty list of positive layer sizes, got {list(self.hidden)}")
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"mlp.activation must be one of {', '.join(ACTIVATIONS)}, got {self.activation!r}")


class MLPPolicy(nn.Module):
    """obs [B, obs_dim] -> (u~ [B, n_u] in (-1, 1), {}), differentiable in the observation and the weights; the
    interface of training.mpc.policy.KoopmanMPC (stats, offset, reset, applied) without the MPC."""

    offset = None  # no offset-free correction: there is no model to correct

    def __init__(self, config: MLPConfig, obs_dim: int, n_u: int, shift: torch.Tensor | None = None,
                 scale: torch.Tensor | None = None, u_ss: torch.Tensor | None = None, seed: int | None = None,
                 dtype=torch.float64):
        super().__init__()
        cfg = self.config = config
        if obs_dim < 1 or n_u < 1:
            raise ValueError(f"MLPPolicy needs obs_dim and n_u >= 1 (the process's), got {obs_dim} and {n_u}")
        self.obs_dim, self.n_u = obs_dim, n_u
        g = torch.Generator().manual_seed(seed) if seed is not None else None
        sizes = (obs_dim, *cfg.hidden)
        layers: list[nn.Module] = []
        for n_in, n_out in zip(sizes[:-1], sizes[1:]):
            layers += [_linear(n_in, n_out, dtype, g), ACTIVATIONS[cfg.activation]()]
        last = _linear(sizes[-1], n_u, dtype, g)
        with torch.no_grad():
            last.weight.zero_()
            last.bias.zero_()
        self.net = nn.Sequential(*layers, last)
        vec = lambda v, n, fill: (torch.full((n,), fill, dtype=dtype) if v is None  # noqa: E731
                                  else torch.as_tensor(v, dtype=dtype).reshape(n).clone())
        self.register_buffer("obs_shift", vec(shift, obs_dim, 0.0))
        self.register_buffer("obs_scale", vec(scale, obs_dim, 1.0))
        if not (torch.isfinite(self.obs_scale).all() and (self.obs_scale > 0).all()):
            raise ValueError(f"MLPPolicy: the observation scale must be finite and > 0, got {self.obs_scale.tolist()}")
        u0 = vec(u_ss, n_u, 0.0).clamp(-U_SS_LIMIT, U_SS_LIMIT)
        self.register_buffer("u_bias", torch.atanh(u0))
        self.stats = {"solves": 0}

    @property
    def dtype(self) -> torch.dtype:
        return self.u_bias.dtype

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, dict]:
        if not isinstance(obs, torch.Tensor) or obs.dim() != 2 or obs.shape[1] != self.obs_dim:
            shape = list(obs.shape) if hasattr(obs, "shape") else type(obs).__name__
            raise ValueError(f"MLPPolicy: observation must have shape [B, {self.obs_dim}], got {shape}")
        if not torch.isfinite(obs).all():
            raise ValueError("MLPPolicy: observation holds NaN or inf")
        self.stats["solves"] += obs.shape[0]
        x = (obs.to(self.dtype) - self.obs_shift) / self.obs_scale
        return torch.tanh(self.net(x) + self.u_bias), {}

    def reset(self) -> None:
        """(A new episode: nothing to forget.)"""

    def applied(self, u: torch.Tensor) -> None:
        """(The move the plant got: nothing to correct.)"""

    # --- persistence (the format of KoopmanModel's, another kind) --------------------------------------------
    def save(self, path: str | pathlib.Path, **extra) -> None:
        atomic_save({"kind": "mlp_policy", "config": to_dict(self.config), "obs_dim": self.obs_dim, "n_u": self.n_u,
                     "state_dict": self.state_dict(), "dtype": str(self.dtype).split(".")[-1], "extra": extra}, path)

    @classmethod
    def load(cls, path: str | pathlib.Path) -> "MLPPolicy":
        blob = load_kind(path, "mlp_policy", "MLP policy", remedy="a SHAC or PPO run with policy=mlp writes one")
        policy = cls(from_dict(MLPConfig, blob["config"], f"{path}: config"), blob["obs_dim"], blob["n_u"],
                     dtype=getattr(torch, blob["dtype"]))
        policy.load_state_dict(blob["state_dict"])
        policy.extra = blob.get("extra", {})
        return policy


def initial_policy(config: MLPConfig, process, prices, seed: int, dtype=torch.float64) -> MLPPolicy:
    """A new MLP policy for `process`: its observation normalised on `prices` (the run's training window, whose
    look-ahead is the observation's known prices), holding the steady state until trained; the hidden layers drawn
    from `seed`."""
    shift, scale = observation_normalisation(process, prices)
    u_ss = process.scale_u(torch.tensor([process.u_ss], dtype=torch.float64))[0]
    return MLPPolicy(config, process.obs_size(prices.horizon), process.n_u, shift, scale, u_ss, seed=seed,
                     dtype=dtype)


def observation_normalisation(process, prices) -> tuple[torch.Tensor, torch.Tensor]:
    """(shift, scale) [obs_dim] of the fixed normalisation: states as they are, the storage on its bounds, the
    prices by the mean and standard deviation of `prices` (a PriceSeries: the run's training window)."""
    shift, scale = [0.0] * process.n_x, [1.0] * process.n_x
    if process.storage is not None:
        s = process.storage
        shift.append(0.5 * (s.lb + s.ub))
        scale.append(0.5 * (s.ub - s.lb))
    p = torch.as_tensor(prices.prices, dtype=torch.float64)
    std = float(p.std())
    n_p = prices.horizon
    shift += [float(p.mean())] * n_p
    scale += [std if math.isfinite(std) and std > 0 else 1.0] * n_p
    return torch.tensor(shift, dtype=torch.float64), torch.tensor(scale, dtype=torch.float64)


def _linear(n_in: int, n_out: int, dtype, g: torch.Generator | None) -> nn.Linear:
    lin = nn.Linear(n_in, n_out, dtype=dtype)
    bound = 1.0 / n_in**0.5  # PyTorch's default, drawn from our generator so that a seed fixes the network
    with torch.no_grad():
        lin.weight.uniform_(-bound, bound, generator=g)
        lin.bias.uniform_(-bound, bound, generator=g)
    return lin
