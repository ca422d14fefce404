"""Test-episode trajectories of several controllers in one figure: price and coolant flow, c, T and the storage S
with their bounds, over a chosen stretch of hours (evaluate.py's trajectory.csv files).

    python training/plot_trajectories.py EVAL_DIR [EVAL_DIR ...] [--labels SI SHAC ...] [--start 0] [--hours 168]
                                         --out docs/figures/NAME.png

Each EVAL_DIR holds a trajectory.csv (and a metrics.json, whose label, economic cost and violation share name the
curve unless --labels is given); a CSV file may be given instead of its folder (the robustness grid's
runs/robustness/<group>/<run>/<case>.csv). Writes the figure and, beside it, a .json with the plotted numbers, and
prints per controller, over its whole trajectory, the storage it keeps, how often the coolant flow sits at a bound,
where it keeps c (scaled: -1 and 1 at the bounds) and how far it shifts F and rho between the cheaper and the dearer
half of the hours (split at the median price).
"""
from __future__ import annotations

import argparse
import csv
import json
import pathlib
import sys

import numpy as np

from warp_cstr import constants as C

BOUNDS = {"c": (C.X_LB[0], C.X_UB[0]), "T": (C.X_LB[1], C.X_UB[1]), "S": (C.S_LB, C.S_UB)}


def synthetic_note(metrics: list[dict]) -> str:
    """' (synthetic prices: not results)' where a figure's evaluations ran on the generator's prices."""
    return (" (synthetic prices: not results)" if any(str(m.get("prices", "")).startswith("synthetic")
                                                      for m in metrics) else "")


def read_trajectory(folder: pathlib.Path) -> tuple[list[dict], dict]:
    """trajectory.csv (or `folder` itself, a CSV file) as rows of floats (utc_timestamp kept as text) and
    metrics.json ({} if missing)."""
    path = folder if folder.suffix == ".csv" else folder / "trajectory.csv"
    if not path.is_file():
        raise FileNotFoundError(f"no trajectory.csv in {folder} (written by training/evaluate.py)"
                                if path != folder else f"no such file: {folder}")
    with open(path, newline="") as f:
        rows = [{k: (v if k == "utc_timestamp" else float(v)) for k, v in r.items()} for r in csv.DictReader(f)]
    if not rows:
        raise ValueError(f"{path} has no rows")
    metrics_path = path.parent / "metrics.json"
    return rows, json.loads(metrics_path.read_text()) if metrics_path.is_file() else {}


def trajectory_stats(rows: list[dict]) -> dict:
    """How a controller runs the plant over a whole trajectory: the storage it keeps, how often the coolant flow
    sits at a bound, where it keeps the scaled c (mean, 5th percentile) and how far F and rho differ between the
    hours above and at or below the median price."""
    get = lambda k: np.array([r[k] for r in rows])  # noqa: E731
    S, F, rho, price = get("S"), get("F"), get("rho"), get("price")
    c_scaled = C.to_scaled(get("c"), BOUNDS["c"][0], BOUNDS["c"][1])
    span = C.U_UB[1] - C.U_LB[1]
    dear = price > np.median(price)
    return {"hours": len(rows), "S_mean": float(S.mean()), "S_p95": float(np.percentile(S, 95)),
            "S_final": float(S[-1]), "F_at_lower_pct": float(100 * np.mean(F <= C.U_LB[1] + 1e-3 * span)),
            "F_at_upper_pct": float(100 * np.mean(F >= C.U_UB[1] - 1e-3 * span)),
            "c_scaled_mean": float(c_scaled.mean()), "c_scaled_p5": float(np.percentile(c_scaled, 5)),
            "F_cheap_minus_dear": float(F[~dear].mean() - F[dear].mean()),
            "rho_cheap_minus_dear": float(rho[~dear].mean() - rho[dear].mean())}


def plot_trajectories(path: pathlib.Path, series: list[tuple[str, list[dict]]], title: str = "", start: int = 0,
                      hours: int = 336) -> dict:
    """One figure: the first series' price, every series' F, c, T and S over hours [start, start + hours)."""
    for label, full in series:
        if not full[start:start + hours]:
            raise ValueError(f"{label}: no hours in [{start}, {start + hours})")
    import matplotlib  # (lazy: slow to import, and only the figures need it)
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(4, 1, figsize=(9, 8), sharex=True)
    price_ax, flow_ax = axes[0], axes[0].twinx()
    blob = {"title": title, "start": start, "hours": hours, "series": {}, "whole_trajectory": {}}
    for i, (label, full) in enumerate(series):
        rows = full[start:start + hours]
        get = lambda k: np.array([r[k] for r in rows])  # noqa: E731
        h = get("hour")
        if i == 0:
            price_ax.plot(h, get("price"), color="0.6", lw=0.8)
            blob["hour"], blob["price"] = h.tolist(), get("price").tolist()
        flow_ax.step(h, get("F"), where="post", color=f"C{i}", lw=0.8, label=label)
        for ax, key in zip(axes[1:], BOUNDS):
            ax.plot(h, get(key), color=f"C{i}", lw=0.8)
        blob["series"][label] = {k: get(k).tolist() for k in ("F", "c", "T", "S")}
        blob["whole_trajectory"][label] = trajectory_stats(full)
    price_ax.set_ylabel("price [EUR/MWh]")
    flow_ax.set_ylabel("coolant flow F")
    flow_ax.legend(loc="upper right", fontsize=7)
    for ax, (key, (lo, hi)) in zip(axes[1:], BOUNDS.items()):
        ax.axhline(lo, color="k", ls="--", lw=0.6)
        ax.axhline(hi, color="k", ls="--", lw=0.6)
        ax.set_ylabel(key)
    axes[-1].set_xlabel(f"hour of the window ({start} .. {start + hours - 1})")
    fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return blob


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("folders", nargs="+", type=pathlib.Path)
    p.add_argument("--labels", nargs="+", default=None)
    p.add_argument("--start", type=int, default=0, help="first hour of the window to show")
    p.add_argument("--hours", type=int, default=168)
    p.add_argument("--title", default="")
    p.add_argument("--out", type=pathlib.Path, required=True)
    a = p.parse_intermixed_args(argv)
    if a.labels is not None and len(a.labels) != len(a.folders):
        sys.exit(f"plot_trajectories: {len(a.labels)} labels for {len(a.folders)} folders")
    if a.start < 0 or a.hours < 1:
        sys.exit("plot_trajectories: --start must be >= 0 and --hours >= 1")
    series, metrics = [], []
    try:
        for i, folder in enumerate(a.folders):
            rows, m = read_trajectory(folder)
            metrics.append(m)
            label = a.labels[i] if a.labels else (
                f"{m.get('label', folder.name)}: {m['economic_cost']:.3f}, {m['violation_pct']:.1f} %"
                if "economic_cost" in m else folder.name)
            if label in (name for name, _ in series):
                raise ValueError(f"two curves are named {label!r}; name them with --labels")
            series.append((label, rows))
        blob = plot_trajectories(a.out, series, a.title + synthetic_note(metrics), a.start, a.hours)
    except (FileNotFoundError, ValueError) as e:
        sys.exit(f"plot_trajectories: {e}")
    a.out.with_suffix(".json").write_text(json.dumps(blob))
    print(f"{'whole trajectory':<40} {'hours':>6} {'mean S':>7} {'p95 S':>6} {'final S':>8} {'F at 0 [%]':>11} "
          f"{'F at max [%]':>13} {'mean c~':>8} {'p5 c~':>6} {'F shift':>8} {'rho shift':>10}")
    for label, st in blob["whole_trajectory"].items():
        print(f"{label[:40]:<40} {st['hours']:>6} {st['S_mean']:>7.2f} {st['S_p95']:>6.2f} {st['S_final']:>8.2f} "
              f"{st['F_at_lower_pct']:>11.1f} {st['F_at_upper_pct']:>13.1f} {st['c_scaled_mean']:>8.3f} "
              f"{st['c_scaled_p5']:>6.3f} {st['F_cheap_minus_dear']:>8.1f} {st['rho_cheap_minus_dear']:>10.3f}")
    print(f"wrote {a.out} and {a.out.with_suffix('.json')}")


if __name__ == "__main__":
    main()
