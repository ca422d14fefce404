"""Warp-simulated CSTR with product storage: plant kernels, prices and a batched differentiable environment."""
from . import constants
from .config import ConfigError, load_config
from .env import CSTREnv, EnvConfig
from .plant import DEFAULT_SUBSTEPS, integrate
from .prices import PriceDataError, PriceSeries, get_prices, load_prices, synthetic_prices

__all__ = [
    "constants", "integrate", "DEFAULT_SUBSTEPS", "CSTREnv", "EnvConfig", "PriceSeries", "PriceDataError",
    "load_prices", "synthetic_prices", "get_prices", "ConfigError", "load_config",
]
