"""Koopman surrogate of SPEC section 5 (Korda and Mezic structure).

On scaled states x~ and controls u~, one step = 15 minutes:  z0 = psi(x~),  z+ = A z + B u~,  x~ = C z,
with the encoder psi a small tanh network 2 -> 4 -> 6 -> 8.
"""
from __future__ import annotations

import dataclasses
import pathlib

import torch
from torch import nn

from training.common.checkpoint import atomic_save, load_kind
from training.models.terminal import TerminalCost
from warp_cstr.config import from_dict, to_dict


@dataclasses.dataclass
class KoopmanConfig:
    state_dim: int = 2
    control_dim: int = 2
    latent_dim: int = 8
    hidden: tuple[int, ...] = (4, 6)
    A_init_std: float = 0.01  # A = I + N(0, A_init_std^2) at initialisation ("near identity")
    BC_init_std: float = 0.1  # B, C ~ N(0, BC_init_std^2)
    # a learned terminal cost of the MPC plan's last latent state and storage (training/models/terminal.py; issue
    # 41): trained by SHAC (terminal_cost=true), saved with the model, used by the MPC whenever the model has one
    terminal_cost: bool = False


class KoopmanModel(nn.Module):
    def __init__(self, config: KoopmanConfig | None = None, seed: int | None = None, dtype=torch.float64):
        super().__init__()
        self.config = cfg = config or KoopmanConfig()
        g = torch.Generator().manual_seed(seed) if seed is not None else None
        sizes = (cfg.state_dim, *cfg.hidden, cfg.latent_dim)
        layers: list[nn.Module] = []
        for i, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:])):
            lin = nn.Linear(n_in, n_out, dtype=dtype)
            _init_linear(lin, g)
            layers += [lin] if i == len(sizes) - 2 else [lin, nn.Tanh()]
        self.encoder = nn.Sequential(*layers)
        eye = torch.eye(cfg.latent_dim, dtype=dtype)
        self.A = nn.Parameter(eye + cfg.A_init_std * torch.randn(eye.shape, generator=g, dtype=dtype))
        self.B = nn.Parameter(cfg.BC_init_std * torch.randn(cfg.latent_dim, cfg.control_dim, generator=g, dtype=dtype))
        self.C = nn.Parameter(cfg.BC_init_std * torch.randn(cfg.state_dim, cfg.latent_dim, generator=g, dtype=dtype))
        self.terminal = TerminalCost(cfg.latent_dim, dtype) if cfg.terminal_cost else None

    def with_terminal_cost(self) -> "KoopmanModel":
        """This model with a (new, nearly zero) learned terminal cost, unless it has one; in place."""
        if self.terminal is None:
            self.config = dataclasses.replace(self.config, terminal_cost=True)
            self.terminal = TerminalCost(self.config.latent_dim, self.A.dtype).to(self.A.device)
        return self

    # --- the model ----------------------------------------------------------------------------------------
    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """psi: scaled state [..., 2] -> latent [..., 8]."""
        return self.encoder(x)

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """C: latent [..., 8] -> scaled state [..., 2]."""
        return z @ self.C.T

    def step(self, z: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """One 15-minute step z+ = A z + B u~ ([..., 8], [..., 2])."""
        return z @ self.A.T + u @ self.B.T

    def rollout_latent(self, z0: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """z0 [B, 8], u [B, K, 2] -> predicted latents z_1 .. z_K [B, K, 8]."""
        zs, z = [], z0
        for k in range(u.shape[1]):
            z = self.step(z, u[:, k])
            zs.append(z)
        return torch.stack(zs, 1)

    def rollout(self, x0: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """Open-loop prediction: x~0 [B, 2], u~ [B, K, 2] -> x~_1 .. x~_K [B, K, 2]."""
        return self.decode(self.rollout_latent(self.encode(x0), u))

    # --- persistence ----------------------------------------------------------------------------------------
    def save(self, path: str | pathlib.Path, **extra) -> None:
        """Parameters and the config that built them; `extra` (JSON-able) is stored beside them. Atomic."""
        atomic_save({"kind": "koopman", "config": to_dict(self.config), "state_dict": self.state_dict(),
                     "dtype": str(self.A.dtype).split(".")[-1], "extra": extra}, path)

    @classmethod
    def load(cls, path: str | pathlib.Path) -> "KoopmanModel":
        blob = load_kind(path, "koopman", "Koopman model",
                         remedy="make it again (python training/sysid.py writes SI models; a training run writes "
                                "its selected.pt)")
        model = cls(from_dict(KoopmanConfig, blob["config"], f"{path}: config"), dtype=getattr(torch, blob["dtype"]))
        model.load_state_dict(blob["state_dict"])
        model.extra = blob.get("extra", {})
        return model


def _init_linear(lin: nn.Linear, g: torch.Generator | None) -> None:
    # PyTorch's default (uniform +-1/sqrt(fan_in)), drawn from our generator so that a seed fixes the model.
    bound = 1.0 / lin.in_features**0.5
    with torch.no_grad():
        lin.weight.uniform_(-bound, bound, generator=g)
        lin.bias.uniform_(-bound, bound, generator=g)
