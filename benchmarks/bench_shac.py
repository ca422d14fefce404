"""Time of one SHAC iteration (a window of `horizon` steps of N environments, the actor update and the critic
fit), split by phase, for several N.

    python benchmarks/bench_shac.py [--num-envs 16 64 256] [--device cpu] [--iterations 3] [KEY=VALUE ...]
    python benchmarks/bench_shac.py --num-envs 64 --backends ipm warp      # the QP backends side by side
    python benchmarks/bench_shac.py --num-envs 64 --policies koopman_mpc mlp   # the MLP policy beside the eNMPC

The Koopman actor starts from runs/sysid/default/model.pt if present, else from a seeded untrained Koopman model
(an MLP policy, policy=mlp, from its seeded initial network: it needs no MPC, so the backend does not apply). One
warm-up iteration (kernel and QP-step compilation) precedes the timed ones. Prints a table and writes JSON
(default runs/bench/bench_shac_<device>.json).
"""
from __future__ import annotations

import argparse
import json
import pathlib
import statistics

import torch

from training.agents.shac import SHAC, SHACConfig
from training.common.run_config import load_run
from training.models.koopman import KoopmanModel
from warp_cstr.prices import resolve_prices

PHASES = ("qp_forward", "simulation", "backward", "critic")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--num-envs", type=int, nargs="+", default=[16, 64, 256])
    p.add_argument("--device", default="cpu")
    p.add_argument("--iterations", type=int, default=3, help="timed iterations per N (after one warm-up)")
    p.add_argument("--model", default="runs/sysid/default/model.pt")
    p.add_argument("--json", default=None)
    p.add_argument("--backends", nargs="+", default=[None],
                   help="QP backends side by side (mpc.backend; default: the config's), e.g. ipm warp")
    p.add_argument("--policies", nargs="+", default=[None], choices=["koopman_mpc", "mlp"],
                   help="actors side by side (policy; default: the config's)")
    p.add_argument("overrides", nargs="*", help="SHAC config overrides, e.g. horizon=16")
    a = p.parse_intermixed_args()
    path = pathlib.Path(a.model)
    rows = []
    print(f"{'N':>6} {'policy':>12} {'backend':>8} {'iteration [s]':>14} " + " ".join(f"{k + ' [s]':>16}" for k in PHASES)
          + f" {'env steps/s':>12} {'solver fallbacks':>17}")
    for n, backend, policy in ((n, b, q) for n in a.num_envs for b in a.backends for q in a.policies):
        chosen = ([f"mpc.backend={backend}"] if backend else []) + ([f"policy={policy}"] if policy else [])
        rc, cfg = load_run(SHACConfig, None, [*a.overrides, *chosen, f"num_envs={n}", f"env.device={a.device}"])
        if cfg.policy == "mlp":
            model = None  # (SHAC draws the network from its seed)
        else:
            model = KoopmanModel.load(path) if path.is_file() else KoopmanModel(seed=0)
        prices = resolve_prices(rc.prices, "train", log=lambda *_: None, horizon=cfg.horizon_hours)
        trainer = SHAC(cfg, model, prices, log=lambda *_: None)
        trainer.iterate()  # warm-up
        stats = [trainer.iterate() for _ in range(a.iterations)]
        row = {"num_envs": n, "device": a.device, "policy": cfg.policy,
               "backend": cfg.mpc.backend if cfg.policy == "koopman_mpc" else "-", "horizon": cfg.horizon,
               "horizon_hours": cfg.horizon_hours,
               "iteration_s": statistics.median(s["iteration_s"] for s in stats),
               **{k: statistics.median(s[f"time_{k}"] for s in stats) for k in PHASES},
               "sps": statistics.median(s["sps"] for s in stats),
               "solver_fallbacks": sum(s["solver_fallbacks"] for s in stats)}
        rows.append(row)
        print(f"{n:>6} {row['policy']:>12} {row['backend']:>8} {row['iteration_s']:>14.3f} " + " ".join(f"{row[k]:>16.3f}" for k in PHASES)
              + f" {row['sps']:>12.0f} {row['solver_fallbacks']:>17}", flush=True)
    out = pathlib.Path(a.json or f"runs/bench/bench_shac_{a.device}.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"device": a.device, "threads": torch.get_num_threads(), "rows": rows}, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
