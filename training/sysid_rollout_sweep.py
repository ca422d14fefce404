"""Choose the rollout length of the SI loss by the validation error at the MPC's 9-hour horizon.

    python training/sysid_rollout_sweep.py --steps 1 4 12 36 [KEY=VALUE ...]

Runs training/sysid.py's ten-seed training once per rollout length (runs/sysid/rollout_<K>/), then prints a table
of the selected models' open-loop RMSE (scaled) at 1, 3 and 9 h and writes runs/sysid/rollout_sweep.json.
"""
from __future__ import annotations

import argparse
import json
import pathlib

from warp_cstr.config import load_config

from training.sysid import SysIdConfig, run


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, nargs="+", default=[1, 4, 12, 36])
    p.add_argument("--config", default=None)
    p.add_argument("overrides", nargs="*")
    a = p.parse_args(argv)
    rows = []
    for k in a.steps:
        cfg = load_config(SysIdConfig, a.config, [*a.overrides, f"loss.rollout_steps={k}", f"name=rollout_{k}"])
        print(f"=== rollout_steps = {k}")
        m = run(cfg)
        rows.append({"rollout_steps": k, "val_loss": m["val_loss"], "seconds": m["seconds"],
                     "all_starts": m["prediction_rmse_scaled"],
                     "in_bounds_starts": m["prediction_rmse_scaled_in_bounds_starts"]})
    print(f"\n{'K':>4} {'1h c':>8} {'1h T':>8} {'3h c':>8} {'3h T':>8} {'9h c':>8} {'9h T':>8} "
          f"{'9h c (in-bounds starts)':>24} {'9h T':>8} {'time [s]':>9}")
    for r in rows:
        e, b = r["all_starts"], r["in_bounds_starts"]
        print(f"{r['rollout_steps']:>4} " + " ".join(f"{e[h][v]:>8.3f}" for h in ("1h", "3h", "9h") for v in "cT")
              + f" {b['9h']['c']:>24.3f} {b['9h']['T']:>8.3f} {r['seconds']:>9.0f}")
    out = pathlib.Path(SysIdConfig().out_dir) / "rollout_sweep.json"
    out.write_text(json.dumps(rows, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
