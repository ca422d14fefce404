"""Profile one forward+backward of the QP layer (torch.profiler table, sorted by device or CPU time).

    python benchmarks/profile_mpc.py [--device cuda] [--batch 4096] [--rows 25] [--backend ipm]

The torch IPM by default: the profiler sees its individual operations (the Warp IPM is one opaque kernel).
"""
from __future__ import annotations

import argparse
import pathlib

import torch
from torch.profiler import ProfilerActivity, profile

from training.koopman import KoopmanModel
from training.mpc import MPCConfig
from training.mpc.problem import BACKENDS
from training.mpc.policy import KoopmanMPC

from bench_mpc import instances


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="cpu")
    p.add_argument("--batch", type=int, default=64)
    p.add_argument("--rows", type=int, default=25)
    p.add_argument("--backend", default="ipm", choices=BACKENDS, help="mpc.backend")
    p.add_argument("--model", default="runs/sysid/default/model.pt")
    a = p.parse_args()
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
    activities = [ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if dev.type == "cuda" else [])
    with profile(activities=activities) as prof:
        fwd_bwd()
        if dev.type == "cuda":
            torch.cuda.synchronize()
    key = "cuda_time_total" if dev.type == "cuda" else "self_cpu_time_total"
    print(prof.key_averages().table(sort_by=key, row_limit=a.rows))


if __name__ == "__main__":
    main()
