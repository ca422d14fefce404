"""Table 1 of the paper from every evaluated run: one row per controller type, with the mean and standard
deviation over runs (seeds) where there are several, beside the paper's numbers (SPEC section 8).

    python training/report.py [--runs runs/eval] [--window-start 2018-03-26T00] [--out runs/eval/table1.md]

Reads every metrics.json under --runs that training/evaluate.py wrote; only runs on the same window are
compared (the test window by default).
"""
from __future__ import annotations

import argparse
import json
import pathlib
import statistics

# Rows are evaluate.py's labels: the known ones in this order, then any others (e.g. set with --label) by name.
# (docs/results.md's exact-penalty experiments: "+exact" = trained with M s^2, run with M (s + s^2); "trained_exact"
# = trained and run with M (s + s^2).)
ORDER = ("steady", "nmpc", "nmpc_exact", "si", "si_exact", "ppo", "ppo+exact", "ppo_exact", "ppo_trained_exact",
         "shac", "shac+exact", "shac_exact", "shac_trained_exact", "shac_trained_exact_w100")
NAMES = {"steady": "steady state", "nmpc": "NMPC (true model)", "nmpc_exact": "NMPC (true model, exact penalty)",
         "si": "Koopman-SI", "si_exact": "Koopman-SI, exact penalty", "shac": "Koopman-SHAC",
         "shac_exact": "Koopman-SHAC, exact penalty", "ppo": "Koopman-PPO", "ppo_exact": "Koopman-PPO, exact penalty",
         "ppo+exact": "Koopman-PPO, run with the exact penalty",
         "shac+exact": "Koopman-SHAC, run with the exact penalty",
         "shac_trained_exact": "Koopman-SHAC, trained and run with the exact penalty",
         "ppo_trained_exact": "Koopman-PPO, trained and run with the exact penalty",
         "shac_trained_exact_w100": "Koopman-SHAC, exact penalty, linear violation weight 100"}
PAPER = {"si": (0.88, 19.88, 5.1e-2), "ppo": (0.90, 17.57, 1.3e-2), "shac": (0.90, 0.0, None)}


def collect(root: pathlib.Path, window_start: str) -> dict[str, list[dict]]:
    groups: dict[str, list[dict]] = {}
    for path in sorted(root.rglob("metrics.json")):
        m = json.loads(path.read_text())
        if "controller" not in m or m.get("window_start") != window_start:
            continue
        m["run"] = str(path.parent)
        # Files written before evaluate.py's --label carry only the controller name.
        groups.setdefault(m.get("label", m["controller"]), []).append(m)
    return groups


def _fmt(values, fmt, missing="-"):
    values = [v for v in values if v is not None]
    if not values:
        return missing
    if len(values) == 1:
        return format(values[0], fmt)
    return f"{format(statistics.mean(values), fmt)} +- {format(statistics.pstdev(values), fmt)}"


def table(groups: dict[str, list[dict]]) -> str:
    lines = ["| controller | runs | economic cost | constr. viols. [%] | avg. size | time per step [ms] "
             "| paper: cost / viols. / size |", "|---|---|---|---|---|---|---|"]
    for kind in [k for k in ORDER if k in groups] + sorted(set(groups) - set(ORDER)):
        runs = groups[kind]
        paper = PAPER.get(kind)
        paper_s = (f"{paper[0]} / {paper[1]} / {paper[2] if paper[2] is not None else '-'}" if paper else "")
        lines.append(
            f"| {NAMES.get(kind, kind)} | {len(runs)} | {_fmt([r['economic_cost'] for r in runs], '.3f')} "
            f"| {_fmt([r['violation_pct'] for r in runs], '.2f')} | {_fmt([r['avg_violation_size'] for r in runs], '.1e')} "
            f"| {_fmt([1e3 * r['time_per_step_median_s'] for r in runs], '.2f')} | {paper_s} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--runs", type=pathlib.Path, default=pathlib.Path("runs/eval"))
    p.add_argument("--window-start", default="2018-03-26T00", help="the first hour of the window to compare")
    p.add_argument("--out", type=pathlib.Path, default=None)
    a = p.parse_args(argv)
    groups = collect(a.runs, a.window_start)
    if not groups:
        raise SystemExit(f"report: no metrics.json of the window starting {a.window_start} under {a.runs}")
    text = table(groups)
    out = a.out or a.runs / "table1.md"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    print(text + f"wrote {out}")


if __name__ == "__main__":
    main()
