"""Test-episode trajectories of several controllers in one figure: the price and the priced inputs, every state and
the storage with their bounds (the CSTR's: price and coolant flow F, c, T and S), over a chosen stretch of hours
(evaluate.py's trajectory.csv files; the process is the one their metrics.json names, else the CSTR).

    python training/plot_trajectories.py EVAL_DIR [EVAL_DIR ...] [--labels SI SHAC ...] [--start 0] [--hours 168]
                                         --out docs/figures/NAME.png

Each EVAL_DIR holds a trajectory.csv (and a metrics.json, whose label, economic cost and violation share name the
curve unless --labels is given); a CSV file may be given instead of its folder (the robustness grid's
runs/robustness/<group>/<run>/<case>.csv). Writes the figure and, beside it, a .json with the plotted numbers (the
prices left out: the price data have no open licence, so nothing committed carries them), and
prints per controller, over its whole trajectory, the storage it keeps, how often each input sits at a bound, where it
keeps each state (scaled: -1 and 1 at the bounds) and how far it shifts each input between the cheaper and the dearer
half of the hours (split at the median price).

A trajectory without a price column (those kept under results/, written by --strip-prices) takes its hours' prices
from the price file (--prices, default $WARP_CSTR_PRICE_FILE or the fetched file), checked against the file's
sha256 in its metrics.json:

    python training/plot_trajectories.py EVAL_DIR [EVAL_DIR ...] --strip-prices results/NAME/   # copies to commit
"""
from __future__ import annotations

import argparse
import csv
import gzip
import json
import pathlib
import sys

import numpy as np

from warp_cstr.grid import to_scaled
from warp_cstr.prices import default_price_file, file_sha256, load_prices
from warp_cstr.process import Process
from warp_cstr.processes import get_process


def bounded_variables(process: Process) -> dict[str, tuple[float, float]]:
    """{name: (lb, ub)} of what the figure plots with its bounds: every state, then the storage."""
    out = {v.name: (v.lb, v.ub) for v in process.states}
    if process.storage is not None:
        out[process.storage.name] = (process.storage.lb, process.storage.ub)
    return out


def priced_inputs(process: Process) -> list[str]:
    """The inputs the price applies to (the CSTR's coolant flow F): drawn beside the price."""
    return [v.name for v, w in zip(process.inputs, process.price_weights) if w != 0]


def process_of(metrics: dict) -> Process:
    """The process an evaluation ran on (its metrics say; before issue 36, every one was the CSTR)."""
    return get_process(metrics.get("process", "cstr"))


def synthetic_note(metrics: list[dict]) -> str:
    """' (synthetic prices: not results)' where a figure's evaluations ran on the generator's prices."""
    return (" (synthetic prices: not results)" if any(str(m.get("prices", "")).startswith("synthetic")
                                                      for m in metrics) else "")


def trajectory_file(folder: pathlib.Path) -> pathlib.Path:
    """The trajectory CSV of an evaluation folder (trajectory.csv, or trajectory.csv.gz as results/ keeps long
    ones), or `folder` itself where it names a CSV file, gzipped or not."""
    if folder.name.endswith((".csv", ".csv.gz")):
        path = folder
    else:  # (results/ keeps long trajectories compressed)
        path = next((folder / name for name in ("trajectory.csv", "trajectory.csv.gz") if (folder / name).is_file()),
                    folder / "trajectory.csv")
    if not path.is_file():
        raise FileNotFoundError(f"no trajectory.csv in {folder} (written by training/evaluate.py)"
                                if path != folder else f"no such file: {folder}")
    return path


def _open_text(path: pathlib.Path):
    return (gzip.open if path.suffix == ".gz" else open)(path, "rt", newline="")


def _metrics_beside(path: pathlib.Path) -> dict:
    metrics_path = path.parent / "metrics.json"
    return json.loads(metrics_path.read_text()) if metrics_path.is_file() else {}


def read_trajectory(folder: pathlib.Path, price_file: pathlib.Path | None = None) -> tuple[list[dict], dict]:
    """trajectory.csv or trajectory.csv.gz (or `folder` itself, a CSV file, gzipped or not) as rows of floats
    (utc_timestamp kept as text; a missing price column read from `price_file`: with_prices) and metrics.json
    ({} if missing)."""
    path = trajectory_file(folder)
    with _open_text(path) as f:
        rows = [{k: (v if k == "utc_timestamp" else float(v)) for k, v in r.items()} for r in csv.DictReader(f)]
    if not rows:
        raise ValueError(f"{path} has no rows")
    metrics = _metrics_beside(path)
    return (rows if "price" in rows[0] else with_prices(rows, metrics, price_file, path)), metrics


def with_prices(rows: list[dict], metrics: dict, price_file: pathlib.Path | None, path: pathlib.Path) -> list[dict]:
    """`rows` with each hour's price read from the price file (a trajectory kept without its prices)."""
    if str(metrics.get("prices", "")).startswith("synthetic"):
        raise ValueError(f"{path} has no price column and ran on synthetic prices; plot it from its runs/ copy")
    price_file = price_file or default_price_file()
    if price_file is None:
        raise ValueError(f"{path} has no price column (results/ keeps trajectories without the prices): give "
                         "--prices FILE or set WARP_CSTR_PRICE_FILE")
    expected = metrics.get("prices_sha256")
    if expected and file_sha256(price_file) != expected:
        raise ValueError(f"{path} was evaluated on prices of sha256 {expected[:12]}, not {price_file}'s")
    stamps = [np.datetime64(r["utc_timestamp"].rstrip("Z"), "h") for r in rows]
    if any(b - a != np.timedelta64(1, "h") for a, b in zip(stamps, stamps[1:])):
        raise ValueError(f"{path}: its hours are not consecutive")
    series = load_prices(price_file, (str(stamps[0]), str(stamps[-1])))
    return [{**r, "price": float(p)} for r, p in zip(rows, series.prices[:len(rows)])]


def strip_prices(folder: pathlib.Path, out: pathlib.Path) -> pathlib.Path:
    """Copy an evaluation's trajectory (gzipped, without its price column) and metrics.json into `out`, to
    commit: the price data have no open licence."""
    path = trajectory_file(folder)  # copied as text: no price file needed, the numbers written as they were
    with _open_text(path) as f:
        reader = csv.DictReader(f)
        keys = [k for k in reader.fieldnames or [] if k != "price"]
        rows = list(reader)
    out.mkdir(parents=True, exist_ok=True)
    with gzip.open(out / "trajectory.csv.gz", "wt", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=keys, extrasaction="ignore", lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
    (out / "metrics.json").write_text(json.dumps(_metrics_beside(path), indent=2) + "\n")
    return out / "trajectory.csv.gz"


def trajectory_stats(rows: list[dict], process: Process | None = None) -> dict:
    """How a controller runs the plant over a whole trajectory: the storage it keeps (mean, 95th percentile,
    final), how often each input sits at a bound, where it keeps each scaled state (mean, 5th percentile) and how
    far each input differs between the hours above and at or below the median price (the CSTR's: S_mean,
    F_at_lower_pct, c_scaled_p5, F_cheap_minus_dear, ...)."""
    process = process or get_process("cstr")
    get = lambda k: np.array([r[k] for r in rows])  # noqa: E731
    dear = get("price") > np.median(get("price"))
    out = {"hours": len(rows)}
    if process.storage is not None:
        S = get(process.storage.name)
        out.update({f"{process.storage.name}_mean": float(S.mean()),
                    f"{process.storage.name}_p95": float(np.percentile(S, 95)),
                    f"{process.storage.name}_final": float(S[-1])})
    for v in process.inputs:
        u, span = get(v.name), v.ub - v.lb
        out[f"{v.name}_at_lower_pct"] = float(100 * np.mean(u <= v.lb + 1e-3 * span))
        out[f"{v.name}_at_upper_pct"] = float(100 * np.mean(u >= v.ub - 1e-3 * span))
        out[f"{v.name}_cheap_minus_dear"] = float(u[~dear].mean() - u[dear].mean())
    for v in process.states:
        scaled = to_scaled(get(v.name), v.lb, v.ub)
        out[f"{v.name}_scaled_mean"] = float(scaled.mean())
        out[f"{v.name}_scaled_p5"] = float(np.percentile(scaled, 5))
    return out


def plot_trajectories(path: pathlib.Path, series: list[tuple[str, list[dict]]], title: str = "", start: int = 0,
                      hours: int = 336, process: Process | None = None) -> dict:
    """One figure: the first series' price, every series' priced inputs, the inputs that fill the storage (its
    production: the CSTR's rho, the van de Vusse's F), the states and the storage (the CSTR's F; rho; c, T, S) over
    hours [start, start + hours)."""
    process = process or get_process("cstr")
    bounds, priced = bounded_variables(process), priced_inputs(process)
    production = ({v.name: (v.lb, v.ub) for v, r in zip(process.inputs, process.storage.rates)
                   if r and v.name not in priced} if process.storage is not None else {})
    produced, panels = list(production), {**production, **bounds}  # one panel each, with its bounds
    for label, full in series:
        if not full[start:start + hours]:
            raise ValueError(f"{label}: no hours in [{start}, {start + hours})")
    import matplotlib  # (lazy: slow to import, and only the figures need it)
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1 + len(panels), 1, figsize=(9, 2 * (1 + len(panels))), sharex=True)
    price_ax, flow_ax = axes[0], axes[0].twinx()
    blob = {"title": title, "start": start, "hours": hours, "series": {}, "whole_trajectory": {}}
    for i, (label, full) in enumerate(series):
        rows = full[start:start + hours]
        get = lambda k: np.array([r[k] for r in rows])  # noqa: E731
        h = get("hour")
        if i == 0:
            price_ax.plot(h, get("price"), color="0.6", lw=0.8)
            blob["hour"] = h.tolist()  # (not the prices: no open licence)
        for j, name in enumerate(priced):
            flow_ax.step(h, get(name), where="post", color=f"C{i}", lw=0.8, ls=("-", "--", ":")[j % 3],
                         label=label if j == 0 else None)
        for ax, key in zip(axes[1:], panels):
            (ax.step if key in produced else ax.plot)(h, get(key), color=f"C{i}", lw=0.8,
                                                      **({"where": "post"} if key in produced else {}))
        blob["series"][label] = {k: get(k).tolist() for k in (*priced, *panels)}
        blob["whole_trajectory"][label] = trajectory_stats(full, process)
    price_ax.set_ylabel("price [EUR/MWh]")
    units = {v.name: v.unit for v in (*process.states, *process.inputs)}
    units.update({process.storage.name: process.storage.unit} if process.storage is not None else {})
    flow_ax.set_ylabel(", ".join(f"{name} [{units[name]}]" for name in priced) + " (priced)")
    for ax, (key, (lo, hi)) in zip(axes[1:], panels.items()):
        ax.axhline(lo, color="k", ls="--", lw=0.6)
        ax.axhline(hi, color="k", ls="--", lw=0.6)
        ax.set_ylabel(f"{key} [{units[key]}]")
    axes[-1].set_xlabel(f"hour of the window ({start} .. {start + hours - 1})")
    # the legend above the panels, not over the priced inputs (one row per three controllers), under the title
    height, ncol = fig.get_figheight(), min(len(series), 3)
    title_in, legend_in = (0.35 if title else 0.05), 0.2 * -(-len(series) // ncol)
    fig.suptitle(title, y=1 - 0.08 / height)
    fig.legend(*flow_ax.get_legend_handles_labels(), loc="upper center", ncol=ncol, fontsize=7, frameon=False,
               bbox_to_anchor=(0.5, 1 - title_in / height))
    fig.tight_layout(rect=(0, 0, 1, 1 - (title_in + legend_in) / height))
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
    p.add_argument("--out", type=pathlib.Path, default=None)
    p.add_argument("--prices", type=pathlib.Path, default=None,
                   help="price CSV for trajectories kept without prices (default: $WARP_CSTR_PRICE_FILE)")
    p.add_argument("--strip-prices", type=pathlib.Path, default=None, metavar="DIR",
                   help="copy each folder's trajectory without its prices (gzipped) and metrics.json to "
                        "DIR/<folder name>/, to commit; draws nothing")
    a = p.parse_intermixed_args(argv)
    if a.strip_prices is not None:
        try:
            for folder in a.folders:
                print(f"wrote {strip_prices(folder, a.strip_prices / folder.name)}")
        except (FileNotFoundError, ValueError) as e:
            sys.exit(f"plot_trajectories: {e}")
        return
    if a.out is None:
        sys.exit("plot_trajectories: --out is required (or --strip-prices DIR)")
    if a.labels is not None and len(a.labels) != len(a.folders):
        sys.exit(f"plot_trajectories: {len(a.labels)} labels for {len(a.folders)} folders")
    if a.start < 0 or a.hours < 1:
        sys.exit("plot_trajectories: --start must be >= 0 and --hours >= 1")
    series, metrics = [], []
    try:
        for i, folder in enumerate(a.folders):
            rows, m = read_trajectory(folder, a.prices)
            metrics.append(m)
            label = a.labels[i] if a.labels else (
                f"{m.get('label', folder.name)}: {m['economic_cost']:.3f}, {m['violation_pct']:.1f} %"
                if "economic_cost" in m else folder.name)
            if label in (name for name, _ in series):
                raise ValueError(f"two curves are named {label!r}; name them with --labels")
            series.append((label, rows))
        processes = {process_of(m).name for m in metrics}
        if len(processes) > 1:
            raise ValueError(f"the trajectories are of different processes ({', '.join(sorted(processes))})")
        blob = plot_trajectories(a.out, series, a.title + synthetic_note(metrics), a.start, a.hours,
                                 process_of(metrics[0]))
    except (FileNotFoundError, ValueError) as e:
        sys.exit(f"plot_trajectories: {e}")
    a.out.with_suffix(".json").write_text(json.dumps(blob))
    for label, st in blob["whole_trajectory"].items():  # (what each key means: trajectory_stats)
        print(f"{label}: " + ", ".join(f"{k} {v:.3g}" if isinstance(v, float) else f"{k} {v}" for k, v in st.items()))
    print(f"wrote {a.out} and {a.out.with_suffix('.json')}")


if __name__ == "__main__":
    main()
