"""Step the batched environment with a simple policy and print what happened.

    python -m warp_cstr --num-envs 64 --hours 168 --policy steady
    python -m warp_cstr --prices prices.csv --mode test --policy random

Prices: --prices auto (the default) takes the file that `python -m warp_cstr.fetch` wrote, or $WARP_CSTR_PRICE_FILE,
and synthetic prices when there is none; --prices synthetic always takes the synthetic ones.
"""
from __future__ import annotations

import argparse
import sys
import time

import torch

from .config import ConfigError, load_config
from .env import CSTREnv, EnvConfig
from .interrupt import exit_on_interrupt
from .prices import PriceDataError, resolve_prices


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


@exit_on_interrupt("warp_cstr", "stopped")
def main(argv=None) -> None:
    # `python -m warp_cstr` names itself so; the console script warp-cstr-simulate keeps its own name
    prog = "python -m warp_cstr" if sys.argv[0].endswith("__main__.py") else None
    p = argparse.ArgumentParser(prog=prog, description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--num-envs", type=positive_int, default=64)
    p.add_argument("--hours", type=positive_int, default=168, help="control steps to run")
    p.add_argument("--policy", choices=["steady", "random"], default="steady",
                   help="steady: steady-state controls; random: uniform scaled controls")
    p.add_argument("--mode", choices=["train", "test"], default="train")
    p.add_argument("--prices", default="auto",
                   help="OPSD CSV, 'synthetic', or 'auto' (default: the fetched file if any, else synthetic)")
    p.add_argument("--config", default=None, help="env YAML (default: built-in defaults = configs/env.yaml)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("overrides", nargs="*", help="config overrides KEY=VALUE, e.g. plant=torch")
    a = p.parse_intermixed_args(argv)
    try:
        cfg = load_config(EnvConfig, a.config, a.overrides)
        prices = resolve_prices(a.prices, a.mode, log=lambda line: print(line, file=sys.stderr),
                                horizon=cfg.horizon_hours)
        env = CSTREnv(a.num_envs, prices, cfg, mode=a.mode, seed=a.seed)
    except (ConfigError, PriceDataError, ValueError, FileNotFoundError) as e:
        sys.exit(f"warp_cstr: {e}")
    dtype, device = env.dtype, env.device
    process = env.process  # (process=NAME among the overrides picks another than the CSTR)
    steady = process.scale_u(torch.tensor(process.u_ss, dtype=dtype, device=device)).expand(a.num_envs, process.n_u)
    g = torch.Generator(device=device).manual_seed(a.seed)
    reward = cost = ss_cost = 0.0
    violated = 0
    start = time.perf_counter()
    with torch.no_grad():
        for _ in range(a.hours):
            action = steady if a.policy == "steady" else 2 * torch.rand(a.num_envs, process.n_u, generator=g,
                                                                       dtype=dtype, device=device) - 1
            _, r, _, info = env.step(action)
            reward += float(r.sum())
            cost += float(info["cost"].sum())
            ss_cost += float(info["steady_state_cost"].sum())
            violated += int((info["violation"] > 0).any(dim=1).sum())
    elapsed = time.perf_counter() - start
    steps = a.hours * a.num_envs
    print(f"prices: {prices.source}, {a.mode} window from {prices.start}, {prices.n_hours} h")
    print(f"{a.num_envs} envs x {a.hours} h of {process.name}, policy {a.policy}, plant {cfg.plant} ({cfg.dtype}, "
          f"{cfg.device})")
    print(f"mean reward per step {reward / steps:+.4f}  economic cost {cost / ss_cost:.4f}  "
          f"violating steps {100 * violated / steps:.2f} %")
    print(f"{steps / elapsed:,.0f} env-steps/s")


if __name__ == "__main__":
    main()
