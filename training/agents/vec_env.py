"""The batched Warp CSTR environment behind Stable-Baselines3's and Gymnasium's interfaces (numpy in and out).

CSTRVecEnv: all ``num_envs`` environments of one :class:`warp_cstr.CSTREnv` as an SB3 ``VecEnv`` (automatic
resets with ``terminal_observation`` in the info, Monitor-style ``episode`` statistics, plus the episode's
``economic_cost`` and ``violation_pct``). CSTRGymEnv: one environment as a ``gymnasium.Env`` (for the checkers
and for single-environment tools). Observations are float32 ``[c~, T~, S, p_t .. p_t+8]``; actions the scaled
controls in [-1, 1]^2 (clipped by the environment).
"""
from __future__ import annotations

import time
from typing import Optional

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from warp_cstr import CSTREnv, EnvConfig
from warp_cstr.prices import PriceSeries
from warp_cstr.process import Process
from warp_cstr.processes import get_process


def spaces(process: Process | None = None) -> tuple[gym.spaces.Box, gym.spaces.Box]:
    """The observation and action spaces of a process (the CSTR's: 12 and 2)."""
    process = process or get_process()
    obs = gym.spaces.Box(-np.inf, np.inf, shape=(process.obs_dim,), dtype=np.float32)
    act = gym.spaces.Box(-1.0, 1.0, shape=(process.n_u,), dtype=np.float32)
    return obs, act


class CSTRVecEnv(VecEnv):
    def __init__(self, num_envs: int, prices: PriceSeries, config: Optional[EnvConfig] = None, mode: str = "train",
                 seed: Optional[int] = None, starts=None):
        self.env = CSTREnv(num_envs, prices, config, mode=mode, seed=seed, starts=starts)
        self.render_mode = None
        super().__init__(num_envs, *spaces(self.env.process))
        self._actions: Optional[np.ndarray] = None
        self._episode = {k: np.zeros(num_envs) for k in ("reward", "cost", "ss_cost", "violations")}
        self._t0 = time.time()

    # --- VecEnv -----------------------------------------------------------------------------------------------
    def reset(self) -> np.ndarray:
        obs = self.env.reset(self._seeds[0])  # after seed(s): the draws restart from s (one generator for all)
        self._reset_seeds()
        for v in self._episode.values():
            v[:] = 0
        return self._np(obs)

    def step_async(self, actions: np.ndarray) -> None:
        a = np.asarray(actions, dtype=np.float64).reshape(self.num_envs, -1)
        n_u = self.env.process.n_u
        if a.shape[1] != n_u:
            raise ValueError(f"actions must have shape [{self.num_envs}, {n_u}], got {list(np.shape(actions))}")
        self._actions = a

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async()")
        action = torch.as_tensor(self._actions, dtype=self.env.dtype, device=self.env.device)
        self._actions = None
        with torch.no_grad():
            obs, reward, done, info = self.env.step(action)
        reward_np = reward.cpu().numpy()
        ep = self._episode
        ep["reward"] += reward_np
        ep["cost"] += info["cost"].cpu().numpy()
        ep["ss_cost"] += info["steady_state_cost"].cpu().numpy()
        ep["violations"] += (info["violation"] > 0).any(1).cpu().numpy()
        done_np = done.cpu().numpy()
        infos = [{} for _ in range(self.num_envs)]
        if done_np.any():
            terminal = self._np(info["terminal_obs"])
            length = self.env.episode_length
            for i in np.flatnonzero(done_np):
                infos[i] = {"terminal_observation": terminal[i], "TimeLimit.truncated": True,
                            "episode": {"r": float(ep["reward"][i]), "l": length,
                                        "t": round(time.time() - self._t0, 6)},
                            "economic_cost": float(ep["cost"][i] / ep["ss_cost"][i]),
                            "violation_pct": float(100 * ep["violations"][i] / length)}
                for v in ep.values():
                    v[i] = 0
        return self._np(obs), reward_np.astype(np.float32), done_np, infos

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
        return {**self.env.state_dict(), "episode": {k: v.copy() for k, v in self._episode.items()}}

    def load_state_dict(self, state: dict) -> np.ndarray:
        """Restore the environments; returns their observation (what reset() would have returned)."""
        self.env.load_state_dict(state)
        self._episode = {k: v.copy() for k, v in state["episode"].items()}
        return self._np(self.env.observation())

    @staticmethod
    def _np(obs: torch.Tensor) -> np.ndarray:
        return obs.detach().cpu().numpy().astype(np.float32)


class CSTRGymEnv(gym.Env):
    """One CSTR environment as a Gymnasium env (episodes end by truncation after the episode length)."""

    metadata = {"render_modes": []}

    def __init__(self, prices: PriceSeries, config: Optional[EnvConfig] = None, mode: str = "train"):
        self._env = CSTREnv(1, prices, config, mode=mode, seed=0)
        self.observation_space, self.action_space = spaces(self._env.process)

    def reset(self, *, seed: Optional[int] = None, options=None):
        super().reset(seed=seed)
        seed = int(self.np_random.integers(2**31)) if seed is None else seed
        return CSTRVecEnv._np(self._env.reset(seed))[0], {}

    def step(self, action):
        a = torch.as_tensor(np.asarray(action, dtype=np.float64).reshape(1, -1), dtype=self._env.dtype)
        with torch.no_grad():
            obs, reward, done, info = self._env.step(a)
        truncated = bool(done[0])
        if truncated:
            obs = info["terminal_obs"]
        return CSTRVecEnv._np(obs)[0], float(reward[0]), False, truncated, {"cost": float(info["cost"][0])}
