"""Error of the Warp RK4 plant after one control step against solve_ivp (rtol 1e-10), per substep count.

States uniform within 1.2 times the bounds (scaled [-1.2, 1.2]), controls uniform within their bounds.
Prints a table and writes JSON (default runs/bench/plant_error.json).
"""
from __future__ import annotations

import argparse
import json
import pathlib

import numpy as np
import torch

from warp_cstr import constants as C
from warp_cstr import integrate
from warp_cstr.reference import integrate_scipy


def random_states_controls(n: int, seed: int, margin: float = 1.2):
    g = torch.Generator().manual_seed(seed)
    x = C.unscale_x(margin * (2 * torch.rand(n, 2, generator=g, dtype=torch.float64) - 1))
    u = C.unscale_u(2 * torch.rand(n, 2, generator=g, dtype=torch.float64) - 1)
    return x, u


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--n", type=int, default=200)
    p.add_argument("--substeps", type=int, nargs="+", default=[1, 2, 3, 4, 6, 8])
    p.add_argument("--json", default="runs/bench/plant_error.json")
    a = p.parse_intermixed_args()
    x, u = random_states_controls(a.n, seed=0)
    ref = integrate_scipy(x.numpy(), u.numpy())
    rows = []
    for s in a.substeps:
        row = {"substeps_per_15min": s}
        for name, dt in (("float64", torch.float64), ("float32", torch.float32)):
            out = integrate(x.to(dt), u.to(dt), substeps=s).double().numpy()
            rel = np.abs(out - ref) / np.abs(ref)
            row[f"max_rel_err_1h_{name}"] = float(rel[:, -1].max())
            row[f"max_rel_err_quarters_{name}"] = float(rel.max())
        rows.append(row)
    print(f"{'substeps/15min':>15} {'f64 max rel err (1 h)':>22} {'f64 (all quarters)':>19} {'f32 (1 h)':>11}")
    for r in rows:
        print(f"{r['substeps_per_15min']:>15} {r['max_rel_err_1h_float64']:>22.3e} "
              f"{r['max_rel_err_quarters_float64']:>19.3e} {r['max_rel_err_1h_float32']:>11.3e}")
    out = pathlib.Path(a.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"n": a.n, "reference": "solve_ivp DOP853 rtol 1e-10 atol 1e-13", "rows": rows},
                              indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
