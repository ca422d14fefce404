"""Cost against violations, one point per run: where each configuration of one or more sweeps lands on the test
episode (the picture of Table 1 and the ablations, docs/results.md).

    python training/plot_tradeoff.py results/table1 results/ablations [--evaluation test_exact]
        [--metric violation_pct_gt_1e-3] [--runs results/ablations/margins] [--reference 0.886]
        [--out docs/figures/ablations_tradeoff.png]

Positional folders are sweeps' results (training/sweep.py; each run's eval_<evaluation>/metrics.json); --runs
adds folders of evaluate.py outputs, grouped by their label like training/report.py --runs. Also writes the
plotted points as JSON beside the PNG.
"""
from __future__ import annotations

import argparse
import json
import pathlib

from training.reporting.report import TEST_START, collect, sweep_runs


def points(sweeps: list[pathlib.Path], runs: list[pathlib.Path], evaluation: str, metric: str) -> dict:
    """{configuration: [[economic cost, metric, run], ...]} for every run that has the evaluation."""
    out: dict[str, list] = {}
    for root in sweeps:
        found = sweep_runs(root)
        if not found:
            raise SystemExit(f"plot_tradeoff: no sweep runs under {root} (expected <run>/sweep_run.json)")
        for r in found:
            m = r["evaluations"].get(evaluation)
            if m is not None:
                out.setdefault(r["config"], []).append([m["economic_cost"], m[metric], r["run"]])
    for root in runs:
        for label, ms in collect(root, TEST_START).items():
            out.setdefault(label, []).extend([m["economic_cost"], m[metric], m["run"]] for m in ms)
    if not out:
        raise SystemExit(f"plot_tradeoff: no run has the evaluation {evaluation!r}")
    return out


def plot(pts: dict, out: pathlib.Path, metric: str, title: str, reference: float | None) -> None:
    import matplotlib  # (lazy: slow to import, and only the figures need it)
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2))
    markers = "osD^v<>PX*"
    for i, (name, ps) in enumerate(sorted(pts.items())):
        ax.scatter([p[0] for p in ps], [p[1] for p in ps], marker=markers[i % len(markers)], s=28, alpha=0.8,
                   label=f"{name} ({len(ps)})")
    if reference is not None:
        ax.axvline(reference, color="gray", ls="--", lw=1, label=f"true-model NMPC ({reference:g})")
    ax.set_yscale("symlog", linthresh=0.02)  # zero violations stay on the plot (one test hour is 0.022 %)
    ax.set_ylim(0, 2 * max(max(p[1] for p in ps) for ps in pts.values()) + 0.05)
    ax.set_xlabel("economic cost (test episode, relative to steady state)")
    ax.set_ylabel(f"{metric} [% of hours]")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=150)
    plt.close(fig)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("sweeps", nargs="*", type=pathlib.Path, help="sweeps' results folders")
    p.add_argument("--runs", nargs="*", type=pathlib.Path, default=[], help="folders of evaluate.py outputs")
    p.add_argument("--evaluation", default="test_exact", help="the sweeps' evaluation (eval_<name>/)")
    p.add_argument("--metric", default="violation_pct_gt_1e-3",
                   choices=["violation_pct", "violation_pct_gt_1e-4", "violation_pct_gt_1e-3"])
    p.add_argument("--reference", type=float, default=None, help="a cost to mark, e.g. the NMPC's 0.886")
    p.add_argument("--title", default=None)
    p.add_argument("--out", type=pathlib.Path, default=pathlib.Path("docs/figures/tradeoff.png"))
    args = p.parse_intermixed_args(argv)
    if not args.sweeps and not args.runs:
        p.error("give at least one sweep folder or --runs folder")
    pts = points(args.sweeps, args.runs, args.evaluation, args.metric)
    plot(pts, args.out, args.metric, args.title or f"test episode, {args.evaluation}", args.reference)
    args.out.with_suffix(".json").write_text(json.dumps(
        {"evaluation": args.evaluation, "metric": args.metric, "points": pts}, indent=1) + "\n")
    print(f"wrote {args.out} and {args.out.with_suffix('.json')} ({sum(map(len, pts.values()))} runs)")


if __name__ == "__main__":
    main()
