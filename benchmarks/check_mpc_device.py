"""The MPC layer on another device against the CPU: first moves and gradients of the same instances.

    python benchmarks/check_mpc_device.py --device cuda [--batch 256] [--hours 9 12 24]

The reference is the eager torch IPM on the CPU; the rows are the torch IPM (eager, compiled, compiled with CUDA
graphs) and the Warp IPM on the device, for plans of each `--hours` known prices (MPCConfig.horizon_hours).
"""
from __future__ import annotations

import argparse
import pathlib

import torch
from bench_mpc import instances

from training.models.koopman import KoopmanModel
from training.mpc import MPCConfig
from training.mpc.policy import KoopmanMPC


def first_moves_and_grads(model, obs, compile_, graphs=False, backend="ipm", hours=9):
    obs = obs.clone().requires_grad_()
    cfg = MPCConfig(backend=backend, compile=compile_, cuda_graphs=graphs, horizon_hours=hours)
    u, info = KoopmanMPC(model, cfg)(obs)
    (g,) = torch.autograd.grad(u.sum(), obs)
    return u.detach().cpu(), g.cpu(), info


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="cuda")
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--model", default="runs/sysid/default/model.pt")
    p.add_argument("--rows", nargs="+", default=["ipm", "ipm-compiled", "ipm-graphs", "warp"],
                   choices=["ipm", "ipm-compiled", "ipm-graphs", "warp"],
                   help="which rows (a failed CUDA-graph capture can spoil the CUDA context for later rows)")
    p.add_argument("--hours", type=int, nargs="+", default=[9], help="known prices (the plan's hourly moves)")
    a = p.parse_intermixed_args()
    path = pathlib.Path(a.model)
    model = KoopmanModel.load(path) if path.is_file() else KoopmanModel(seed=0)
    dev = torch.device(a.device)
    rows = {"ipm": ("ipm", False, False), "ipm-compiled": ("ipm", True, False), "ipm-graphs": ("ipm", True, True),
            "warp": ("warp", False, False)}
    for hours in a.hours:
        obs = instances(a.batch, torch.device("cpu"), hours=hours)
        u_ref, g_ref, _ = first_moves_and_grads(model, obs, False, hours=hours)
        for backend, compile_, graphs in (rows[r] for r in a.rows):
            u, g, info = first_moves_and_grads(model.to(dev), obs.to(dev), compile_, graphs and dev.type == "cuda",
                                               backend, hours)
            model.to("cpu")
            print(f"{a.device} {hours} h backend={backend} compile={compile_} cuda_graphs={graphs}: "
                  f"converged {float(info['converged'].float().mean()):.3f}, "
                  f"max |u - u_cpu| {float((u - u_ref).abs().max()):.2e}, "
                  f"max |grad - grad_cpu| {float((g - g_ref).abs().max()):.2e} "
                  f"(grad scale {float(g_ref.abs().max()):.2e})", flush=True)


if __name__ == "__main__":
    main()
