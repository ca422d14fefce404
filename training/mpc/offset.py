"""Offset-free MPC for the Koopman controllers (issue 26): an output disturbance estimated from the last hour's
prediction error and carried through the horizon.

Neither the Koopman model nor the NMPC corrects itself from what it observes, so a constant plant mismatch becomes a
constant bias of the predicted c and T. The standard remedy models the mismatch as a disturbance d on the outputs,
y_k = C z_k + d for k = 1..35, estimated from the prediction error of the hour just past:

    e_t = x~_t - C z_(t|t-1),   d_t = d_(t-1) + g (e_t - d_(t-1))   (g = MPCConfig.offset_free_gain; d_0 = 0)

with z_(t|t-1) the latent state the model predicted for hour t from the previous observation and the move applied.
d enters the QP as a parameter (the outputs' free response, ``problem.condense``), so the controller stays
differentiable in the model's parameters. SHAC trains through it: the estimate is carried across the steps of a
window (and its gradient with it), detached between windows, reset with the episodes and kept in the checkpoint.
"""
from __future__ import annotations

import torch

from warp_cstr import grid as G


class OffsetEstimator:
    """The disturbance estimate of a batch of controllers, one row per environment; reset it between episodes."""

    def __init__(self, gain: float):
        self.gain = gain
        self.reset()

    def reset(self) -> None:
        self.d = None  # [B, n_x] estimate of the output disturbance (the scaled states: the CSTR's c, T)
        self._prediction = None  # [B, n_x] C z_(t|t-1): the model's prediction of the next measurement

    def estimate(self, x_scaled: torch.Tensor) -> torch.Tensor:
        """d_t from the measurement x~_t [B, n_x] (zero at the first step, or when the batch changes)."""
        if self._prediction is None or self._prediction.shape != x_scaled.shape:
            self.d = torch.zeros_like(x_scaled)
        else:
            self.d = self.d + self.gain * (x_scaled - self._prediction - self.d)
        return self.d

    @property
    def prediction(self) -> torch.Tensor | None:
        """C z_(t|t-1) [B, n_x]: the model's prediction of the next measurement (None before the first step)."""
        return self._prediction

    def detach(self) -> None:
        """Cut the estimate's graph (SHAC, between windows); its value goes on."""
        self.d, self._prediction = (None if t is None else t.detach() for t in (self.d, self._prediction))

    def state_dict(self) -> dict:
        """The estimate and the pending prediction (None before the first step of an episode), detached."""
        return {"d": _detached(self.d), "prediction": _detached(self._prediction)}

    def load_state_dict(self, state: dict) -> None:
        self.d, self._prediction = state["d"], state["prediction"]

    def predict(self, model, z0: torch.Tensor, u0: torch.Tensor) -> None:
        """Remember C z_(t+1|t): the model's state after the hour of move u0 [B, n_u] from z0 [B, nz]."""
        z = z0
        for _ in range(G.N_QUARTERS):
            z = model.step(z, u0)
        self.expect(model.decode(z))

    def expect(self, prediction: torch.Tensor) -> None:
        """Remember the prediction [B, n_x] of the next measurement from any model (the NMPC gives its mechanistic
        model's)."""
        self._prediction = prediction


def _detached(t):
    return None if t is None else t.detach().clone()
