"""The SHAC critic: an MLP value function on normalised observations, and its TD-lambda targets (SPEC 7)."""
from __future__ import annotations

import torch
from torch import nn


class RunningMeanStd(nn.Module):
    """Running mean and variance of observations (parallel-batch update), kept as buffers so that they are
    checkpointed with the critic."""

    def __init__(self, dim: int, dtype=torch.float64, epsilon: float = 1e-4):
        super().__init__()
        self.register_buffer("mean", torch.zeros(dim, dtype=dtype))
        self.register_buffer("var", torch.ones(dim, dtype=dtype))
        self.register_buffer("count", torch.tensor(epsilon, dtype=dtype))

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        x = x.reshape(-1, x.shape[-1]).to(self.mean.dtype)
        n, mean, var = x.shape[0], x.mean(0), x.var(0, unbiased=False)
        total = self.count + n
        delta = mean - self.mean
        self.mean += delta * n / total
        self.var.copy_((self.var * self.count + var * n + delta**2 * self.count * n / total) / total)
        self.count.copy_(total)

    def normalize(self, x: torch.Tensor, clip: float = 5.0) -> torch.Tensor:
        return ((x - self.mean) / torch.sqrt(self.var + 1e-8)).clamp(-clip, clip)


class Critic(nn.Module):
    """V(obs): observation normalisation, then an MLP with ELU activations (hidden [64, 64] by default)."""

    def __init__(self, obs_dim: int, hidden: tuple[int, ...] = (64, 64), dtype=torch.float64):
        super().__init__()
        self.obs_rms = RunningMeanStd(obs_dim, dtype)
        layers: list[nn.Module] = []
        sizes = (obs_dim, *hidden)
        for n_in, n_out in zip(sizes[:-1], sizes[1:]):
            layers += [nn.Linear(n_in, n_out, dtype=dtype), nn.ELU()]
        layers.append(nn.Linear(sizes[-1], 1, dtype=dtype))
        self.net = nn.Sequential(*layers)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(self.obs_rms.normalize(obs)).squeeze(-1)


@torch.no_grad()
def td_lambda_targets(rewards: torch.Tensor, next_values: torch.Tensor, dones: torch.Tensor, gamma: float,
                      lam: float) -> torch.Tensor:
    """TD(lambda) returns of a window: rewards, next_values (V of the state each step reached: of the terminal
    observation where an episode ended), dones, all [h, N]. Per step

        G_i = r_i + gamma * ((1 - lambda) V(s_{i+1}) + lambda G_{i+1}),

    with G_{i+1} replaced by V(s_{i+1}) at the window's end and where the episode ended at step i (the next
    step belongs to a new episode)."""
    h = rewards.shape[0]
    targets = torch.empty_like(rewards)
    G_next = next_values[-1]
    for i in reversed(range(h)):
        cont = (~dones[i]).to(rewards.dtype) if i < h - 1 else torch.zeros_like(rewards[i])
        bootstrap = (1.0 - lam * cont) * next_values[i] + lam * cont * G_next
        targets[i] = G_next = rewards[i] + gamma * bootstrap
    return targets
