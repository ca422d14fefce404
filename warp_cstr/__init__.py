"""Warp-simulated CSTR with product storage: plant kernels, prices and a batched differentiable environment.

The Warp parts (``integrate``, ``CSTREnv``) are imported on first use, so that constants, prices and configs load
without Warp (the MPC layer needs only those)."""
import importlib

from . import constants
from .config import ConfigError, load_config
from .prices import PriceDataError, PriceSeries, get_prices, load_prices, resolve_prices, synthetic_prices

_LAZY = {"CSTREnv": "env", "EnvConfig": "env", "integrate": "plant", "DEFAULT_SUBSTEPS": "plant"}

__all__ = [
    "constants", "integrate", "DEFAULT_SUBSTEPS", "CSTREnv", "EnvConfig", "PriceSeries", "PriceDataError",
    "load_prices", "synthetic_prices", "get_prices", "resolve_prices", "ConfigError", "load_config",
]


def _register_gym_ids() -> None:
    """The Gymnasium ids of the package's processes (gymnasium.make_vec("warp_cstr/CSTR-v0", num_envs=64)), by
    name only: nothing of Warp is imported before an environment is made (warp_cstr.gym_env)."""
    try:
        import gymnasium
    except ImportError:  # (the RL parts are optional for the plant alone)
        return
    if "warp_cstr/CSTR-v0" not in gymnasium.registry:
        gymnasium.register("warp_cstr/CSTR-v0", entry_point="warp_cstr.gym_env:WarpGymEnv",
                           vector_entry_point="warp_cstr.gym_env:WarpVectorEnv", kwargs={"process": "cstr"})


_register_gym_ids()


def __getattr__(name):
    if name in _LAZY:
        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
