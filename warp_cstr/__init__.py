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


def __getattr__(name):
    if name in _LAZY:
        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
