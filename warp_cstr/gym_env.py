"""Every process as a Gymnasium environment (issue 36), so that any RL library can train on it.

    import gymnasium, warp_cstr
    envs = gymnasium.make_vec("warp_cstr/CSTR-v0", num_envs=64)      # the Warp batch underneath, one process
    env = gymnasium.make("warp_cstr/CSTR-v0")                        # one environment

Keyword arguments (both): ``prices`` ("auto": the fetched price file, else synthetic; "synthetic"; or a CSV path),
``window`` ("train", "test" or "START..END"), ``mode`` ("train", "validate", "test"; warp_cstr.env.CSTREnv),
``config`` (an EnvConfig or a mapping of its fields) and ``starts`` (start hours). The ids: ``warp_cstr/CSTR-v0``
for the package's CSTR (registered when warp_cstr is imported) and ``warp_cstr/<name>-v0`` for a process registered
with :func:`register_gym`.

:class:`WarpVectorEnv` is a ``gymnasium.vector.VectorEnv`` over one :class:`~warp_cstr.env.CSTREnv` batch
(numpy in and out, float32 observations and rewards); its episodes run in lockstep and reset in the same step
(``metadata["autoreset_mode"]`` is SAME_STEP): the step that ends them returns the first observation of the next
episode, with the last one in ``infos["final_obs"]`` and the finished episode's return, length, economic cost and
violation share in ``infos["episode"]``, ``infos["economic_cost"]`` and ``infos["violation_pct"]`` (each with its
``_key`` mask). :class:`WarpGymEnv` is one environment as a ``gymnasium.Env`` (episodes end by truncation).
"""
from __future__ import annotations

import dataclasses
import time
from typing import Optional, Union

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .env import CSTREnv, EnvConfig
from .grid import PRICE_HORIZON
from .prices import PriceSeries, resolve_prices
from .process import Process
from .processes import get_process

GYM_IDS = {"cstr": "warp_cstr/CSTR-v0"}  # the package's own (a user's: warp_cstr/<name>-v0)


def spaces(process: Optional[Process] = None, hours: int = PRICE_HORIZON) -> tuple[gym.spaces.Box, gym.spaces.Box]:
    """One environment's observation and action spaces (the CSTR's: 12 and 2). The observation is unbounded (the
    prices are), the actions are the scaled inputs in [-1, 1]."""
    process = process or get_process()
    obs = gym.spaces.Box(-np.inf, np.inf, shape=(process.obs_size(hours),), dtype=np.float32)
    act = gym.spaces.Box(-1.0, 1.0, shape=(process.n_u,), dtype=np.float32)
    return obs, act


def make_env(num_envs: int, process: Union[str, Process, None], prices, window: str, mode: str, config,
             seed: Optional[int], starts) -> CSTREnv:
    """The CSTREnv batch behind the Gymnasium classes, from their keyword arguments."""
    if isinstance(config, dict):
        config = EnvConfig(**config)
    config = config or EnvConfig()
    if process is not None:
        name = process.name if isinstance(process, Process) else process
        config = dataclasses.replace(config, process=name)
    series = prices if isinstance(prices, PriceSeries) else resolve_prices(prices, window, log=lambda *_: None,
                                                                         horizon=config.horizon_hours)
    return CSTREnv(num_envs, series, config, mode=mode, seed=seed, starts=starts)


def to_numpy(obs: torch.Tensor) -> np.ndarray:
    return obs.detach().cpu().numpy().astype(np.float32)


class WarpVectorEnv(VectorEnv):
    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(self, num_envs: int = 64, process: Union[str, Process, None] = None, prices="auto",
                 window: str = "train", mode: str = "train", config=None, seed: Optional[int] = None, starts=None,
                 env: Optional[CSTREnv] = None):
        self.env = env or make_env(num_envs, process, prices, window, mode, config, seed, starts)
        self.num_envs = self.env.num_envs
        self.single_observation_space, self.single_action_space = spaces(self.env.process, self.env.config.horizon_hours)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.render_mode = None
        self._episode = {k: np.zeros(self.num_envs) for k in ("reward", "cost", "ss_cost", "violations")}
        self._t0 = time.time()

    def reset(self, *, seed: Optional[int] = None, options=None):
        """Reset every environment (a seed restarts the draws of start hours, storages and perturbations)."""
        if seed is not None and not isinstance(seed, int):
            seed = int(seed[0])  # (one generator drives the batch: the first seed of a list)
        obs = self.env.reset(seed)
        for v in self._episode.values():
            v[:] = 0
        return to_numpy(obs), {}

    def step(self, actions):
        a = np.asarray(actions, dtype=np.float64).reshape(self.num_envs, -1)
        n_u = self.env.process.n_u
        if a.shape[1] != n_u:
            raise ValueError(f"actions must have shape [{self.num_envs}, {n_u}], got {list(np.shape(actions))}")
        action = torch.as_tensor(a, dtype=self.env.dtype, device=self.env.device)
        with torch.no_grad():
            obs, reward, done, info = self.env.step(action)
        reward_np = reward.cpu().numpy()
        ep = self._episode
        ep["reward"] += reward_np
        ep["cost"] += info["cost"].cpu().numpy()
        ep["ss_cost"] += info["steady_state_cost"].cpu().numpy()
        ep["violations"] += (info["violation"] > 0).any(1).cpu().numpy()
        done_np = done.cpu().numpy()
        infos = {"cost": info["cost"].cpu().numpy(), "_cost": np.ones(self.num_envs, bool)}
        if done_np.any():
            length = self.env.episode_length
            infos.update({
                "final_obs": to_numpy(info["terminal_obs"]), "_final_obs": done_np.copy(),
                "episode": {"r": np.where(done_np, ep["reward"], 0.0), "l": np.where(done_np, length, 0),
                            "t": np.full(self.num_envs, round(time.time() - self._t0, 6))},
                "_episode": done_np.copy(),
                "economic_cost": np.where(done_np, ep["cost"] / np.where(done_np, ep["ss_cost"], 1.0), 0.0),
                "_economic_cost": done_np.copy(),
                "violation_pct": np.where(done_np, 100 * ep["violations"] / length, 0.0),
                "_violation_pct": done_np.copy()})
            for v in ep.values():
                v[done_np] = 0
        truncated = done_np  # episodes end at their length: a time limit, not a terminal state
        return to_numpy(obs), reward_np.astype(np.float32), np.zeros(self.num_envs, bool), truncated, infos

    def close_extras(self, **kwargs) -> None:
        pass

    # --- state for checkpoints ----------------------------------------------------------------------------------
    def state_dict(self) -> dict:
        return {**self.env.state_dict(), "episode": {k: v.copy() for k, v in self._episode.items()}}

    def load_state_dict(self, state: dict) -> np.ndarray:
        """Restore the environments; returns their observation (what reset() would have returned)."""
        self.env.load_state_dict(state)
        self._episode = {k: v.copy() for k, v in state["episode"].items()}
        return to_numpy(self.env.observation())


class WarpGymEnv(gym.Env):
    """One environment of a process as a Gymnasium env (episodes end by truncation after the episode length)."""

    metadata = {"render_modes": []}

    def __init__(self, process: Union[str, Process, None] = None, prices="auto", window: str = "train",
                 mode: str = "train", config=None, starts=None):
        self._env = make_env(1, process, prices, window, mode, config, 0, starts)
        self.observation_space, self.action_space = spaces(self._env.process, self._env.config.horizon_hours)

    def reset(self, *, seed: Optional[int] = None, options=None):
        super().reset(seed=seed)
        seed = int(self.np_random.integers(2**31)) if seed is None else seed
        return to_numpy(self._env.reset(seed))[0], {}

    def step(self, action):
        a = torch.as_tensor(np.asarray(action, dtype=np.float64).reshape(1, -1), dtype=self._env.dtype)
        with torch.no_grad():
            obs, reward, done, info = self._env.step(a)
        truncated = bool(done[0])
        if truncated:
            obs = info["terminal_obs"]
        return to_numpy(obs)[0], float(reward[0]), False, truncated, {"cost": float(info["cost"][0])}


def register_gym(process: str, gym_id: Optional[str] = None) -> str:
    """Register a process (by its registry name or module:name spec) as Gymnasium ids; returns the id
    (default warp_cstr/<name>-v0)."""
    name = get_process(process).name
    gym_id = gym_id or GYM_IDS.get(name) or f"warp_cstr/{name}-v0"
    if gym_id not in gym.registry:
        gym.register(gym_id, entry_point="warp_cstr.gym_env:WarpGymEnv",
                     vector_entry_point="warp_cstr.gym_env:WarpVectorEnv", kwargs={"process": process})
    return gym_id
