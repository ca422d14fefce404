"""Profile one forward+backward of the QP layer (torch.profiler table, sorted by device or CPU time).

    python benchmarks/profile_mpc.py [--device cuda] [--batch 4096] [--rows 25] [--backend ipm]

The torch IPM by default: the profiler sees its individual operations (the Warp IPM is one opaque kernel).
"""
from __future__ import annotations

import argparse
import pathlib
import time

import torch
from bench_mpc import instances
from torch.profiler import ProfilerActivity, profile

from training.models.koopman import KoopmanModel
from training.mpc import MPCConfig
from training.mpc.policy import KoopmanMPC
from training.mpc.problem import BACKENDS


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="cpu")
    p.add_argument("--batch", type=int, default=64)
    p.add_argument("--rows", type=int, default=25)
    p.add_argument("--backend", default="ipm", choices=BACKENDS, help="mpc.backend")
    p.add_argument("--model", default="runs/sysid/default/model.pt")
    a = p.parse_intermixed_args()
    dev = torch.device(a.device)
    path = pathlib.Path(a.model)
    model = (KoopmanModel.load(path) if path.is_file() else KoopmanModel(seed=0)).to(dev)
    pol = KoopmanMPC(model, MPCConfig(backend=a.backend))
    obs = instances(a.batch, dev)

    def fwd_bwd():
        ob = obs.clone().requires_grad_()
        u, _ = pol(ob)
        torch.autograd.grad(u.sum(), [ob, *model.parameters()])

    for _ in range(3):
        fwd_bwd()
    sync = torch.cuda.synchronize if dev.type == "cuda" else (lambda: None)
    sync()
    t0 = time.perf_counter()
    fwd_bwd()
    sync()
    wall = time.perf_counter() - t0
    activities = [ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if dev.type == "cuda" else [])
    with profile(activities=activities) as prof:
        fwd_bwd()
        sync()
    key = "device_time_total" if dev.type == "cuda" else "self_cpu_time_total"
    print(prof.key_averages().table(sort_by=key, row_limit=a.rows))
    if dev.type == "cuda":  # the share of the wall time that kernels run: the rest is launch overhead and host work
        kernels = [e for e in prof.events() if e.device_type.name == "CUDA"]
        busy = sum(e.time_range.elapsed_us() for e in kernels) / 1e6
        print(f"one forward+backward at batch {a.batch} ({a.backend}): {wall * 1e3:.2f} ms wall (unprofiled), "
              f"{len(kernels)} kernels, {busy * 1e3:.2f} ms of kernel time ({100 * busy / wall:.0f} % of the wall "
              f"time; the rest is launch overhead and host work)")


if __name__ == "__main__":
    main()
