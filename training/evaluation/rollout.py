"""Deterministic closed-loop rollouts of a Koopman-eNMPC controller on the Warp plant (no exploration noise):
average reward, economic cost and violations over a batch of training-distribution episodes.

    python training/rollout.py MODEL.pt [MODEL.pt ...] [--num-envs 64] [--seed 12345] [--json OUT.json]

Every model runs on the same episodes (same seed: same start hours and storages), one training episode each.
"""
from __future__ import annotations

import argparse
import json
import pathlib
import sys
from typing import Optional

import torch

from training.common.progress import Progress
from training.models.koopman import KoopmanModel
from training.models.mlp import MLPPolicy
from training.mpc import MPCConfig
from training.mpc.policy import KoopmanMPC
from warp_cstr import CSTREnv, EnvConfig
from warp_cstr import grid as G
from warp_cstr.config import from_dict
from warp_cstr.interrupt import exit_on_interrupt
from warp_cstr.prices import PriceDataError, PriceSeries, resolve_prices
from warp_cstr.processes import get_process


@torch.no_grad()
def evaluate_policy(model: KoopmanModel, prices: PriceSeries, env_config: Optional[EnvConfig] = None,
                    mpc_config: Optional[MPCConfig] = None, num_envs: int = 64, seed: int = 12345,
                    hours: Optional[int] = None, progress: Optional[str] = None) -> dict:
    """Run `num_envs` training-mode episodes (the same starts for the same seed, so that two controllers are
    compared on the same episodes) for `hours` (default one episode) and return

    avg_reward (per environment-hour), economic_cost (total electricity cost over that of steady-state
    production), violation_pct (share of steps ending outside a bound of c, T or S), avg_violation_size (the
    distance outside a bound over the variable's feasible range, averaged over the violations; None without any)
    and solver counts. `progress`, if given, labels a progress line on stderr."""
    env_config = env_config or EnvConfig(process=getattr(model, "extra", {}).get("process", "cstr"),
                                         horizon_hours=known_prices(model, mpc_config))
    env = CSTREnv(num_envs, prices.with_horizon(max(prices.horizon, env_config.horizon_hours)), env_config,
                  mode="train", seed=seed)
    return {**run_episode(env, model, mpc_config, hours, progress), "seed": seed}


def known_prices(model, mpc_config: Optional[MPCConfig] = None) -> int:
    """The known prices a controller's observation carries (issue 41): its MPC's horizon, an MLP policy's from its
    input size (after the states and the storage), else SPEC 2's 9."""
    if isinstance(model, MLPPolicy):
        return model.obs_dim - get_process(getattr(model, "extra", {}).get("process", "cstr")).obs_size(0)
    return mpc_config.horizon_hours if mpc_config is not None else G.PRICE_HORIZON


VIOLATION_THRESHOLDS = {"1e-4": 1e-4, "1e-3": 1e-3, "1e-2": 1e-2}  # relative to the variable's feasible range


@torch.no_grad()
def run_episode(env: CSTREnv, model: KoopmanModel, mpc_config: Optional[MPCConfig] = None,
                hours: Optional[int] = None, progress: Optional[str] = None) -> dict:
    """The controller `model` deterministically on `env` from its current state for `hours` (default: one
    episode); the metrics of evaluate_policy."""
    num_envs = env.num_envs
    hours = hours or env.episode_length
    if hours > env.episode_length:
        raise ValueError(f"hours {hours} exceeds the episode length {env.episode_length}")
    model = model.to(device=env.device, dtype=env.dtype)
    policy = policy_for(model, mpc_config, env.process)
    obs = env.observation()
    reward = cost = ss_cost = violations = size_sum = size_count = 0.0
    above = dict.fromkeys(VIOLATION_THRESHOLDS, 0.0)  # steps violating by more than that share of the range
    bar = Progress(hours, progress or "", "h", enabled=progress is not None)
    for _ in range(hours):
        u, _ = policy(obs)
        obs, r, _, info = env.step(u)
        reward += float(r.sum())
        cost += float(info["cost"].sum())
        ss_cost += float(info["steady_state_cost"].sum())
        violated = info["violation"] > 0  # [N, 3]: c, T, S; the violation is relative to the feasible range
        violations += float(violated.any(1).sum())
        size_sum += float(info["violation"][violated].sum())
        size_count += float(violated.sum())
        worst = info["violation"].amax(1)
        for key, threshold in VIOLATION_THRESHOLDS.items():
            above[key] += float((worst > threshold).sum())
        bar.update()
    bar.close()
    steps = hours * num_envs
    return {"avg_reward": reward / steps, "economic_cost": cost / ss_cost, "violation_pct": 100 * violations / steps,
            "avg_violation_size": size_sum / size_count if size_count else None,
            **{f"violation_pct_gt_{k}": 100 * v / steps for k, v in above.items()},
            "num_envs": num_envs, "hours": hours, **{f"solver_{k}": v for k, v in policy.stats.items()}}


Actor = KoopmanModel | MLPPolicy  # what a SHAC or PPO run trains (its `policy` setting) and a controller file holds


def policy_for(actor: Actor, mpc_config: Optional[MPCConfig], process) -> torch.nn.Module:
    """The policy obs -> (u~, info) of a trained actor: the Koopman model inside its eNMPC; an MLP policy, or any
    other policy module (e.g. training.evaluation.nmpc.NMPCBatch), itself."""
    if not isinstance(actor, KoopmanModel):
        return actor
    return KoopmanMPC(actor, mpc_config, process)


def policy_kind(actor) -> str:
    """The `policy` setting that trained an actor or its policy: mlp for an MLP policy, else koopman_mpc."""
    return "mlp" if isinstance(actor, MLPPolicy) else "koopman_mpc"


def load_controller(path) -> tuple[Actor, Optional[MPCConfig]]:
    """A saved controller and the MPC settings stored beside it (None: the defaults, or no MPC): a Koopman model
    (an SI model, a Koopman-SHAC or -PPO controller) or an MLP policy (policy=mlp)."""
    if controller_kind(path) == "mlp_policy":
        return MLPPolicy.load(path), None
    model = KoopmanModel.load(path)
    mpc = model.extra.get("mpc")
    return model, from_dict(MPCConfig, mpc) if mpc else None


def controller_kind(path) -> Optional[str]:
    """The kind a controller file says it holds (None where it cannot be read: the loader then says why)."""
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception:  # noqa: BLE001 (a missing or damaged file: KoopmanModel.load names the problem)
        return None
    return blob.get("kind") if isinstance(blob, dict) else None


def evaluate_file(path, prices: PriceSeries, env_config=None, **kw) -> dict:
    """evaluate_policy for a saved Koopman model, with its stored MPC settings."""
    model, mpc = load_controller(path)
    return evaluate_policy(model, prices, env_config, mpc, **kw)


@exit_on_interrupt("rollout", "nothing was written")
def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("models", nargs="+", type=pathlib.Path)
    p.add_argument("--num-envs", type=int, default=64)
    p.add_argument("--seed", type=int, default=12345)
    p.add_argument("--prices", default="auto")
    p.add_argument("--json", type=pathlib.Path, default=None)
    a = p.parse_intermixed_args(argv)
    try:
        prices = resolve_prices(a.prices, "train")
        controllers = {str(path): load_controller(path) for path in a.models}  # every file readable, first
    except (FileNotFoundError, ValueError, PriceDataError) as e:
        sys.exit(f"rollout: {e}")
    rows = {}
    print(f"{'model':<48} {'avg reward':>11} {'economic cost':>14} {'violations [%]':>15} {'avg size':>9}")
    for path in a.models:
        model, mpc = controllers[str(path)]
        r = rows[str(path)] = evaluate_policy(model, prices, None, mpc, num_envs=a.num_envs, seed=a.seed,
                                              progress=f"rollout {path}")
        size = f"{r['avg_violation_size']:.1e}" if r["avg_violation_size"] is not None else "-"
        print(f"{str(path):<48} {r['avg_reward']:>11.4f} {r['economic_cost']:>14.4f} {r['violation_pct']:>15.2f} "
              f"{size:>9}", flush=True)
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
