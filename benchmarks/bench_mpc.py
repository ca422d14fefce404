"""Forward and forward+backward time of the Koopman-eNMPC QP layer per backend, side by side in one run.

    python benchmarks/bench_mpc.py [--batches 1 64 512] [--backends ipm ipm-eager warp qpth cvxpylayers] [--device cpu]
    python benchmarks/bench_mpc.py --threads 1 --batches 1 64 --backends ipm warp   # the deployed controller's step
    python benchmarks/bench_mpc.py --device cuda --batches 1 64 512 4096 --backends ipm ipm-graphs ipm-eager
    python benchmarks/bench_mpc.py --hours 9 12 24 --batches 1 64 --backends ipm warp   # the known-price horizon
    python benchmarks/bench_mpc.py --batches 1 64 --backends ipm ipm+terminal warp warp+terminal   # terminal cost

Instances: a Koopman model (runs/sysid/default/model.pt if present, else a seeded untrained one), states within
1.3 times the bounds, storage uniform in [0, 6], prices uniform in [20, 60]. The loss of the backward pass is the
sum of the first moves; gradients flow to the observation and the model. Times are medians over repetitions
(the policy's whole call: encoder, condensing, solve, fallback check). Prints a table with ratios against the
torch IPM, qpth and cvxpylayers (those of them that ran), the share of converged instances and the IPM's
iterations, and writes JSON (default runs/bench/bench_mpc_<device>.json). `--hours`: plans of that many hourly moves
(known prices, MPCConfig.horizon_hours; issue 41), each row with its time against the same backend's at the first.
`<backend>+terminal`: the same backend with a learned terminal cost in the model (training/models/terminal.py, its
parameters drawn at 0.1; issue 41, step 5), its gradients included.
"""
from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import pathlib
import statistics
import time
import warnings

import torch

from training.models.koopman import KoopmanModel
from training.mpc import MPCConfig
from training.mpc.policy import KoopmanMPC

REFERENCES = ("ipm", "qpth", "cvxpylayers")  # the ratio columns: forward+backward speed-up over each, if run


def instances(n, device, seed=0, hours=9):
    g = torch.Generator().manual_seed(seed)
    x = 1.3 * (2 * torch.rand(n, 2, generator=g, dtype=torch.float64) - 1)
    S0 = 6 * torch.rand(n, 1, generator=g, dtype=torch.float64)
    prices = 20 + 40 * torch.rand(n, hours, generator=g, dtype=torch.float64)
    return torch.cat([x, S0, prices], 1).to(device)


VARIANTS = {"ipm-eager": MPCConfig(backend="ipm", compile=False),
            "ipm-graphs": MPCConfig(backend="ipm", cuda_graphs=True)}


def with_terminal_cost(model: KoopmanModel) -> KoopmanModel:
    """A copy of the model with a learned terminal cost whose parameters are drawn at 0.1 (seeded)."""
    m = copy.deepcopy(model).with_terminal_cost()
    g = torch.Generator().manual_seed(1)
    with torch.no_grad():
        for p in m.terminal.parameters():
            p.copy_(0.1 * torch.randn(p.shape, generator=g, dtype=p.dtype))
    return m


def timed(fn, device, reps):
    """Median seconds per call over reps calls (after one warm-up call), and the last output."""
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    fn()
    sync()
    times = []
    for _ in range(reps):
        start = time.perf_counter()
        out = fn()
        sync()
        times.append(time.perf_counter() - start)
    return statistics.median(times), out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--batches", type=int, nargs="+", default=[1, 64, 512])
    p.add_argument("--backends", nargs="+", default=["ipm", "ipm-eager", "warp", "qpth", "cvxpylayers"],
                   help="ipm-eager: the default IPM without torch.compile; ipm-graphs: with mpc.cuda_graphs (CUDA); "
                        "warp: the same IPM as one Warp kernel")
    p.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's own choice)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--model", default="runs/sysid/default/model.pt")
    p.add_argument("--json", default=None)
    p.add_argument("--hours", type=int, nargs="+", default=[9], help="known prices (the plan's hourly moves)")
    a = p.parse_intermixed_args()
    warnings.filterwarnings("ignore")
    if a.threads:
        torch.set_num_threads(a.threads)
    device = torch.device(a.device)
    path = pathlib.Path(a.model)
    model = (KoopmanModel.load(path) if path.is_file() else KoopmanModel(seed=0)).to(device)
    terminal_model = with_terminal_cost(model)
    rows = []
    print(f"{'hours':>5} {'batch':>6} {'backend':<12} {'fwd [ms]':>10} {'fwd+bwd [ms]':>13} {'converged':>10} "
          f"{'iters':>9} {'vs ipm':>8} {'vs qpth':>8} {'vs cvxpylayers':>15} {f'vs {a.hours[0]} h':>8}")
    first: dict = {}
    for hours, n in ((h, n) for h in a.hours for n in a.batches):
        obs = instances(n, device, hours=hours)
        results = {}
        for backend in a.backends:
            name, terminal = backend.removesuffix("+terminal"), backend.endswith("+terminal")
            cfg = VARIANTS[name] if name in VARIANTS else MPCConfig(backend=name)
            cfg = dataclasses.replace(cfg, horizon_hours=hours)
            pol = KoopmanMPC(terminal_model if terminal else model, cfg)
            reps = max(5, 256 // n) if name.startswith("ipm") or name == "warp" else 1
            with torch.no_grad():
                t_fwd, (u, info) = timed(lambda: pol(obs), device, reps)

            def fwd_bwd():
                ob = obs.clone().requires_grad_()
                u, info = pol(ob)
                torch.autograd.grad(u.sum(), [ob, *pol.model.parameters()])
                return u, info

            t_fb, _ = timed(fwd_bwd, device, reps)
            if backend == "ipm-graphs":
                from training.mpc import ipm
                failed = sum(g is False for g in ipm._GRAPHS.values())
                if failed or not ipm._GRAPHS:
                    print(f"  ipm-graphs: {failed} of {len(ipm._GRAPHS)} step signatures ran uncaptured")
            it = info["iterations"]
            results[backend] = {"hours": hours, "batch": n, "backend": backend, "fwd_s": t_fwd, "fwd_bwd_s": t_fb,
                                "converged": float(info["converged"].float().mean()),
                                "iterations_mean": float(it.float().mean()) if (it >= 0).all() else None,
                                "iterations_max": int(it.max()) if (it >= 0).all() else None}
        for r in results.values():
            for ref in REFERENCES:
                if ref in results:
                    r[f"speedup_vs_{ref}"] = results[ref]["fwd_bwd_s"] / r["fwd_bwd_s"]
            its = f"{r['iterations_mean']:.1f}/{r['iterations_max']}" if r["iterations_mean"] is not None else "-"
            ratios = [f"{r[f'speedup_vs_{ref}']:.2f}x" if f"speedup_vs_{ref}" in r else "-" for ref in REFERENCES]
            base = first.setdefault((n, r["backend"]), r["fwd_bwd_s"])  # the first horizon's time
            r[f"time_vs_{a.hours[0]}h"] = r["fwd_bwd_s"] / base
            print(f"{hours:>5} {n:>6} {r['backend']:<12} {r['fwd_s'] * 1e3:>10.1f} {r['fwd_bwd_s'] * 1e3:>13.1f} "
                  f"{r['converged']:>10.3f} {its:>9} {ratios[0]:>8} {ratios[1]:>8} {ratios[2]:>15} "
                  f"{r[f'time_vs_{a.hours[0]}h']:>7.2f}x", flush=True)
            rows.append(r)
    out = pathlib.Path(a.json or f"runs/bench/bench_mpc_{device.type}.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"device": str(device), "threads": torch.get_num_threads(), "rows": rows}, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
