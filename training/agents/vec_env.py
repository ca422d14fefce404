"""The PPO baseline's Stable-Baselines3 VecEnv: a thin adapter over the Gymnasium vector environment of
:mod:`warp_cstr.gym_env` (one Warp batch of any process, numpy in and out).

CSTRVecEnv: all ``num_envs`` environments as an SB3 ``VecEnv``: SB3's list of per-environment infos
(``terminal_observation`` and Monitor-style ``episode`` statistics at an episode's end, plus the episode's
``economic_cost`` and ``violation_pct``) from Gymnasium's dict of arrays. CSTRGymEnv: one environment as a
``gymnasium.Env`` (warp_cstr.gym_env.WarpGymEnv, for the checkers and single-environment tools). Observations are
float32 (the CSTR's ``[c~, T~, S, p_t .. p_t+8]``); actions the scaled inputs in [-1, 1] (clipped by the
environment).
"""
from __future__ import annotations

from typing import Optional

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from warp_cstr import EnvConfig
from warp_cstr.gym_env import WarpGymEnv, WarpVectorEnv, spaces
from warp_cstr.prices import PriceSeries

__all__ = ["CSTRVecEnv", "CSTRGymEnv", "spaces"]


class CSTRVecEnv(VecEnv):
    def __init__(self, num_envs: int, prices: PriceSeries, config: Optional[EnvConfig] = None, mode: str = "train",
                 seed: Optional[int] = None, starts=None):
        self.vector = WarpVectorEnv(num_envs, prices=prices, mode=mode, config=config, seed=seed, starts=starts)
        self.env = self.vector.env  # the CSTREnv batch itself
        self.render_mode = None
        super().__init__(num_envs, self.vector.single_observation_space, self.vector.single_action_space)
        self._actions: Optional[np.ndarray] = None

    # --- VecEnv -----------------------------------------------------------------------------------------------
    def reset(self) -> np.ndarray:
        # after seed(s): the draws restart from s (one generator for all)
        obs, _ = self.vector.reset(seed=self._seeds[0])
        self._reset_seeds()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async()")
        actions, self._actions = self._actions, None
        obs, reward, _, truncated, info = self.vector.step(actions)
        infos = [{} for _ in range(self.num_envs)]
        if truncated.any():
            ep = info["episode"]
            for i in np.flatnonzero(truncated):
                infos[i] = {"terminal_observation": info["final_obs"][i], "TimeLimit.truncated": True,
                            "episode": {"r": float(ep["r"][i]), "l": int(ep["l"][i]), "t": float(ep["t"][i])},
                            "economic_cost": float(info["economic_cost"][i]),
                            "violation_pct": float(info["violation_pct"][i])}
        return obs, reward, truncated, infos

    def close(self) -> None:
        pass

    def get_attr(self, attr_name, indices=None):
        return [getattr(self, attr_name)] * len(self._indices(indices))

    def set_attr(self, attr_name, value, indices=None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name, *args, indices=None, **kwargs):
        return [getattr(self, method_name)(*args, **kwargs)] * len(self._indices(indices))

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False] * len(self._indices(indices))

    def _indices(self, indices):
        if indices is None:
            return range(self.num_envs)
        return [indices] if isinstance(indices, int) else indices

    # --- state for checkpoints --------------------------------------------------------------------------------
    def state_dict(self) -> dict:
        return self.vector.state_dict()

    def load_state_dict(self, state: dict) -> np.ndarray:
        """Restore the environments; returns their observation (what reset() would have returned)."""
        return self.vector.load_state_dict(state)


class CSTRGymEnv(WarpGymEnv):
    """One environment as a Gymnasium env, on given prices (its process: the config's)."""

    def __init__(self, prices: PriceSeries, config: Optional[EnvConfig] = None, mode: str = "train"):
        super().__init__(prices=prices, config=config, mode=mode)
