"""Env step and plant, forward and forward+backward: the Warp plant beside the plain-PyTorch RK4 of the same scheme.

    python benchmarks/bench_env.py                      # CPU, N = 64, 512, 4096
    python benchmarks/bench_env.py --device cuda        # GPU, N up to 65,536

Both run in one process, side by side, so the ratio (torch time / warp time) is robust to machine noise.
Each time is the best of a few interleaved rounds. env-steps/s is N over the first plant's time.
Prints a table and writes JSON (default runs/bench/bench_env_<device>.json).
"""
from __future__ import annotations

import argparse
import json
import pathlib
import platform
import time

import torch

from warp_cstr import CSTREnv, EnvConfig, get_prices, integrate
from warp_cstr import constants as C
from warp_cstr.reference import integrate_torch


def timed(fn, device: torch.device, min_time: float = 0.2, min_reps: int = 3) -> float:
    """Mean seconds per call over at least `min_reps` calls and `min_time` seconds, after one warm-up call."""
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    fn()
    sync()
    reps, start = 0, time.perf_counter()
    while reps < min_reps or time.perf_counter() - start < min_time:
        fn()
        reps += 1
    sync()
    return (time.perf_counter() - start) / reps


def bench_plant(n, plant, dtype, device, substeps):
    g = torch.Generator().manual_seed(0)
    x = C.unscale_x(2 * torch.rand(n, 2, generator=g, dtype=dtype) - 1).to(device)
    u = C.unscale_u(2 * torch.rand(n, 2, generator=g, dtype=dtype) - 1).to(device)
    f = integrate if plant == "warp" else integrate_torch

    def fwd():
        with torch.no_grad():
            f(x, u, substeps)

    xg, ug = x.clone().requires_grad_(), u.clone().requires_grad_()

    def fwd_bwd():
        torch.autograd.grad(f(xg, ug, substeps)[:, -1].sum(), (xg, ug))

    return timed(fwd, device), timed(fwd_bwd, device)


def bench_env(n, plant, prices, dtype, device):
    cfg = EnvConfig(plant=plant, dtype=str(dtype).split(".")[-1], device=str(device))
    env = CSTREnv(n, prices, cfg, seed=0)
    a = torch.full((n, 2), 0.1, dtype=dtype, device=device)

    def fwd():
        with torch.no_grad():
            env.step(a)

    ag = a.clone().requires_grad_()

    def fwd_bwd():
        obs, reward, _, _ = env.step(ag)
        torch.autograd.grad(reward.sum() + obs[:, :3].sum(), ag)
        env.detach()

    return timed(fwd, device), timed(fwd_bwd, device)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="cpu")
    p.add_argument("--sizes", type=int, nargs="+", default=None)
    p.add_argument("--dtype", choices=["float64", "float32"], default="float64")
    p.add_argument("--plants", nargs="+", default=["warp", "torch"], choices=["warp", "torch"])
    p.add_argument("--prices", default=None, help="OPSD CSV (default: the synthetic training-window prices)")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: all cores)")
    p.add_argument("--rounds", type=int, default=3, help="best of this many interleaved timing rounds")
    p.add_argument("--json", default=None)
    a = p.parse_intermixed_args()
    device = torch.device(a.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise SystemExit("--device cuda: no CUDA device available")
    if a.threads:
        torch.set_num_threads(a.threads)
    sizes = a.sizes or ([64, 512, 4096] if device.type == "cpu" else [512, 4096, 16384, 65536])
    dtype = getattr(torch, a.dtype)
    prices = get_prices(a.prices, "train")
    substeps = EnvConfig().substeps
    parts = ("plant_fwd", "plant_fwd_bwd", "env_fwd", "env_fwd_bwd")
    rows = []
    print(f"{'N':>7} {'part':<14}" + "".join(f"{pl + ' [ms]':>12}" for pl in a.plants)
          + (f"{'torch/warp':>12}" if len(a.plants) == 2 else "") + f"{'env-steps/s':>14}")
    for n in sizes:
        # Best of `rounds`, the plants interleaved, so that both see the same machine load.
        best: dict[str, float] = {}
        for _ in range(a.rounds):
            for plant in a.plants:
                times = bench_plant(n, plant, dtype, device, substeps) + bench_env(n, plant, prices, dtype, device)
                for part, t in zip(parts, times):
                    key = f"{part}_s_{plant}"
                    best[key] = min(best.get(key, float("inf")), t)
        row = {"n": n, **best}
        for part in parts:
            if len(a.plants) == 2:
                row[f"{part}_ratio"] = row[f"{part}_s_torch"] / row[f"{part}_s_warp"]
            row[f"{part}_env_steps_per_s"] = {pl: n / row[f"{part}_s_{pl}"] for pl in a.plants}
            print(f"{n:>7} {part:<14}" + "".join(f"{row[f'{part}_s_{pl}'] * 1e3:>12.3f}" for pl in a.plants)
                  + (f"{row[f'{part}_ratio']:>11.2f}x" if len(a.plants) == 2 else "")
                  + f"{row[f'{part}_env_steps_per_s'][a.plants[0]]:>14.3e}", flush=True)
        rows.append(row)
    out = pathlib.Path(a.json or f"runs/bench/bench_env_{device.type}.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    meta = {"device": device.type, "device_name": torch.cuda.get_device_name(device) if device.type == "cuda"
            else platform.processor() or platform.machine(), "dtype": a.dtype, "substeps": substeps,
            "torch_threads": torch.get_num_threads(), "prices": prices.source, "torch": torch.__version__}
    out.write_text(json.dumps({"meta": meta, "rows": rows}, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
