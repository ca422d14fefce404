"""The limit: the perfect-foresight optimum of a price window (issue 41, step 1).

    python training/limit.py [--window test] [--prices auto] [--bounds hours|quarters] [--no-jit] [--out results/reference/limit_test]

The true model (the process's equations, RK4 as the simulator integrates them), every price of the window known,
the same start as the test episode (steady state, empty storage), hard bounds (no violation) and the storage
ending no lower than it started: one large NLP over the whole window (CasADi and IPOPT, direct multiple shooting
on the quarter-hour grid, the hourly moves held for four quarters). Its cost is the lowest any controller can reach
on that window; every controller's share of the limit's saving is (1 - cost) / (1 - limit).

`--bounds hours` (default) bounds the states at the end of each hour, where SPEC 8 counts violations;
`quarters` at every quarter hour, as the MPCs plan. The check: the optimal moves are replayed on the Warp plant
(warp_cstr.CSTREnv, test mode), whose cost must equal the NLP's and whose trajectory must violate nothing; the
replay's trajectory and metrics are what is written (evaluate.py's format, controller "limit"), so that
training/report.py puts the limit into Table 1 beside the other references.
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import shutil
import sys
import tempfile
import time

import numpy as np
import torch

from training.evaluation.evaluate import metrics_from_rows, write_outputs
from training.evaluation.nmpc import _quarter_hour_model
from warp_cstr import CSTREnv, EnvConfig
from warp_cstr import grid as G
from warp_cstr.interrupt import deferred_interrupts, exit_on_interrupt
from warp_cstr.prices import PriceDataError, PriceSeries, resolve_prices
from warp_cstr.process import Process
from warp_cstr.processes import get_process

BOUNDS = ("hours", "quarters")


def quarter_hour_function(substeps: int, process: Process, jit: bool = False):
    """The NMPC's quarter-hour step (CasADi), compiled with the system's C compiler if `jit` (the same numbers, about
    3x faster over four weeks: 51 s against 140 s, measured 2026-12-19)."""
    import casadi as ca

    f = _quarter_hour_model(substeps, process)
    if not jit:
        return f
    xs, us = f.sx_in()
    # CasADi writes the generated C file and the compiled library into its work directory, the current one by
    # default: a temporary folder instead, removed as soon as the library is loaded (the process keeps its mapping),
    # so that no run leaves jit_tmp*.c files behind, not even one killed mid-solve (where atexit never runs)
    work = tempfile.mkdtemp(prefix="warp_cstr_jit_")
    before = ca.GlobalOptions.getTempWorkDir()
    ca.GlobalOptions.setTempWorkDir(work + os.sep)
    try:
        return ca.Function(f.name(), [xs, us], [f(xs, us)],
                           {"jit": True, "compiler": "shell", "jit_options": {"flags": ["-O1"], "verbose": False}})
    finally:
        ca.GlobalOptions.setTempWorkDir(before)
        shutil.rmtree(work, ignore_errors=True)


def solve_limit(prices: np.ndarray, process: Process, bounds: str = "hours", substeps: int | None = None,
                tol: float = 1e-9, max_iter: int = 3000, jit: bool = False, log=print) -> dict:
    """The NLP over len(prices) hours; returns the scaled moves [H, n_u], its cost and IPOPT's statistics. The
    model is RK4 with `substeps` per quarter hour, default the process's (the simulator's: the CSTR's 4)."""
    import casadi as ca  # (lazy: only the NMPC and this study need CasADi)

    if bounds not in BOUNDS:
        raise ValueError(f"bounds must be one of {BOUNDS}, got {bounds!r}")
    H, q, n_x, n_u = len(prices), G.N_QUARTERS, process.n_x, process.n_u
    f = quarter_hour_function(substeps or process.substeps, process, jit).map(H * q)
    U = ca.MX.sym("U", n_u, H)  # scaled hourly moves
    X = ca.MX.sym("X", n_x, H * q)  # scaled states at the quarter hours 1 .. 4H
    x0 = ca.DM(process.scale_x(np.array(process.x_ss)))
    starts = ca.horzcat(x0, X[:, :-1])
    U_q = ca.repmat(U, q, 1).reshape((n_u, H * q))  # each hour's move held for its four quarters
    defects = ca.vec(f(starts, U_q) - X)
    u_lb, u_ub = np.array(process.u_lb), np.array(process.u_ub)
    U_phys = ca.DM(u_lb) + 0.5 * (U + 1) * ca.DM(u_ub - u_lb)  # [n_u, H]
    priced = sum(w * U_phys[j, :] for j, w in enumerate(process.price_weights) if w != 0)
    cost = ca.dot(ca.DM(prices).T, priced) * G.DT_CTRL
    g, lbg, ubg = [defects], [np.zeros(n_x * H * q)], [np.zeros(n_x * H * q)]
    st = process.storage
    S = ca.MX.sym("S", 1, H if st is not None else 0)  # the storage at the hour ends 1 .. H (empty at the start)
    if st is not None:
        # S_t = S_(t-1) + fill_t as sparse constraints (a cumulative sum of the moves would make the KKT matrix's
        # storage block dense: 4536^2 / 2 entries, and the solve hours long), within its bounds, ending no lower
        # than it started
        fill = (sum(r * U_phys[j, :] for j, r in enumerate(st.rates) if r != 0) - st.demand) * G.DT_CTRL
        g.append((S - ca.horzcat(ca.DM.zeros(1, 1), S[:, :-1]) - fill).T)
        lbg.append(np.zeros(H))
        ubg.append(np.zeros(H))
    # the bounded states within [-1, 1] (scaled), at the hour ends or at every quarter hour
    constrained = list(process.constrained_states)
    x_lb = np.full((n_x, H * q), -np.inf)
    x_ub = np.full((n_x, H * q), np.inf)
    points = np.arange(q - 1, H * q, q) if bounds == "hours" else np.arange(H * q)
    for i in constrained:
        x_lb[i, points], x_ub[i, points] = -1.0, 1.0
    ss_cost = float(np.sum(prices) * process.steady_state_priced * G.DT_CTRL)
    nlp = {"x": ca.vertcat(ca.vec(U), ca.vec(X), ca.vec(S)), "f": cost / ss_cost, "g": ca.vertcat(*g)}
    opts = {"print_time": False, "ipopt": {"print_level": 0, "sb": "yes", "tol": tol, "max_iter": max_iter,
                                            "bound_relax_factor": 0.0, "honor_original_bounds": "yes"}}
    solver = ca.nlpsol("limit", "ipopt", nlp, opts)
    u_ss = process.scale_u(np.array(process.u_ss))
    n_s = S.numel()
    guess = np.r_[np.tile(u_ss, H), np.zeros(n_x * H * q), np.zeros(n_s)]
    s_lb, s_ub = (np.full(n_s, st.lb), np.full(n_s, st.ub)) if st is not None else (np.zeros(0), np.zeros(0))
    if n_s:
        s_lb[-1] = max(st.lb, 0.0)  # the storage ends no lower than its start, empty (the test episode's)
    n_var = n_u * H + n_x * H * q + n_s
    log(f"limit: one NLP over {H} h ({n_var} unknowns, {sum(len(a) for a in lbg)} constraints), bounds at the "
        f"{bounds}")
    t0 = time.perf_counter()
    with deferred_interrupts():
        sol = solver(x0=guess, lbx=np.r_[-np.ones(n_u * H), x_lb.T.ravel(), s_lb],
                     ubx=np.r_[np.ones(n_u * H), x_ub.T.ravel(), s_ub], lbg=np.concatenate(lbg), ubg=np.concatenate(ubg))
    stats = solver.stats()
    x = np.asarray(sol["x"]).ravel()
    return {"moves": x[:n_u * H].reshape(H, n_u), "economic_cost": float(sol["f"]),
            "status": stats["return_status"], "iterations": int(stats.get("iter_count", -1)),
            "seconds": time.perf_counter() - t0, "success": bool(stats["success"])}


def replay(moves: np.ndarray, prices: PriceSeries, process: Process) -> list[dict]:
    """The moves on the Warp plant over the window (test mode: steady start, empty storage), as evaluate.py's
    trajectory rows."""
    env = CSTREnv(1, prices, EnvConfig(process=process.name), mode="test", seed=0)
    rows = []
    with torch.no_grad():
        for hour in range(env.episode_length):
            _, _, _, info = env.step(torch.as_tensor(moves[hour:hour + 1], dtype=torch.float64))
            end = info["true_obs"]
            x = process.unscale_x(end[:, :process.n_x])
            row = {"hour": hour, "utc_timestamp": str(prices.timestamps[hour]) + ":00Z",
                   "price": float(info["price"][0])}
            row.update({v.name: float(info["u"][0, j]) for j, v in enumerate(process.inputs)})
            row.update({v.name: float(x[0, j]) for j, v in enumerate(process.states)})
            if process.storage is not None:
                row[process.storage.name] = float(end[0, process.n_x])
            rows.append(row)
    return rows


def limit(prices: PriceSeries, process: Process, bounds: str = "hours", jit: bool = False,
          log=print) -> tuple[dict, list[dict]]:
    """(metrics, trajectory rows) of the limit on `prices`, checked by the replay."""
    result = solve_limit(np.asarray(prices.prices[:prices.n_hours], dtype=float), process, bounds, jit=jit, log=log)
    if not result["success"]:
        raise RuntimeError(f"limit: IPOPT did not succeed ({result['status']} after {result['iterations']} "
                           "iterations)")
    rows = replay(np.clip(result["moves"], -1.0, 1.0), prices, process)
    metrics = metrics_from_rows(rows, process)
    gap = metrics["economic_cost"] - result["economic_cost"]
    label = "limit" if bounds == "hours" else "limit_quarters"  # (Table 1's limit: SPEC 8 counts at the hour ends)
    metrics.update({"process": process.name, "controller": "limit", "mpc_penalty": None, "label": label,
                    "checkpoint": None, "prices": prices.source, "prices_sha256": prices.sha256,
                    "window_start": str(prices.start), "limit_bounds": bounds,
                    "nlp_economic_cost": result["economic_cost"], "replay_minus_nlp": gap,
                    "ipopt_status": result["status"], "ipopt_iterations": result["iterations"],
                    "ipopt_seconds": result["seconds"], "jit": jit})
    log(f"limit: IPOPT {result['status']} in {result['iterations']} iterations, {result['seconds']:.0f} s; NLP cost "
        f"{result['economic_cost']:.6f}, on the Warp plant {metrics['economic_cost']:.6f} (difference {gap:.1e}), "
        f"violations {metrics['violation_pct']:.2f} %")
    return metrics, rows


@exit_on_interrupt("limit", "nothing was written")
def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--window", default="test", help='"test", "train" or "START..END"')
    p.add_argument("--prices", default="auto", help="price CSV (default: the fetched file, else synthetic)")
    p.add_argument("--process", default="cstr")
    p.add_argument("--bounds", choices=BOUNDS, default="hours",
                   help="where the states are bounded: at the hour ends (SPEC 8's violations) or every quarter hour")
    p.add_argument("--jit", action=argparse.BooleanOptionalAction, default=None,
                   help="compile the model with the system's C compiler (the same numbers, about 2-3x faster: the "
                   "test episode's NLP takes over an hour without); default: on where gcc is found")
    p.add_argument("--out", type=pathlib.Path, default=None, help="default runs/limit/<window>_<bounds>")
    a = p.parse_intermixed_args(argv)
    try:
        process = get_process(a.process)
        prices = resolve_prices(a.prices, a.window)
        jit = a.jit if a.jit is not None else shutil.which("gcc") is not None
        metrics, rows = limit(prices, process, a.bounds, jit)
    except (FileNotFoundError, ValueError, RuntimeError, PriceDataError) as e:
        sys.exit(f"limit: {e}")
    out = a.out or pathlib.Path("runs/limit") / f"{a.window.replace('..', '_')}_{a.bounds}"
    write_outputs(out, metrics, rows)
    print(json.dumps({k: metrics[k] for k in ("economic_cost", "nlp_economic_cost", "violation_pct",
                                               "ipopt_status", "ipopt_seconds")}))
    print(f"wrote {out}")
