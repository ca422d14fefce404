"""Table 1 of the paper from evaluated runs, with the mean and standard deviation over seeds, beside the paper's
numbers (SPEC section 8).

    python training/report.py results/SWEEP     # or runs/sweeps/SWEEP: a sweep's summary (training/sweep.py)
                              [--references results/reference ...] [--json PATH] [--out DIR | --in-place]
    python training/report.py [--runs runs/eval] [--window-start 2018-03-26T00] [--out runs/eval/table1.md]

A sweep's summary has one row per configuration and evaluation (the selected controller on the test window, with
its own and with the exact slack penalty) with the number of seeds, the training-distribution rollout beside it,
and a learning-curve figure over seeds per configuration; it writes table.md, summary.json (with every seed's
metrics), runs.md (a row per run: its selected iterations and every evaluation) and curves/<configuration>.png
into runs/report/<sweep>/ (--out DIR elsewhere; --in-place into the sweep's folder itself, as sweep.py does at
the end of a sweep: a summary read from the committed results never rewrites them unasked). Without a sweep,
every metrics.json under --runs that training/evaluate.py wrote is grouped by its label; only runs on the same
window are compared; the table goes to --out (default: table1.md in --runs when that is under runs/, else
runs/report/<folder>/table1.md, or beside the metrics with --in-place).
"""
from __future__ import annotations

import argparse
import json
import pathlib
import statistics
from collections.abc import Sequence

import numpy as np

from training.reporting.curves import plot_mean_std
from warp_cstr.config import value_text
from warp_cstr.prices import source_id

RUN_INFO = "sweep_run.json"  # (training/sweep.py)

# Rows are evaluate.py's labels: the known ones in this order, then any others (e.g. set with --label) by name.
# (docs/results.md's exact-penalty experiments: "+exact" = trained with M s^2, run with M (s + s^2); "trained_exact"
# = trained and run with M (s + s^2).)
ORDER = ("steady", "nmpc", "nmpc_exact", "si", "si_exact", "ppo", "ppo+exact", "ppo_exact", "ppo_trained_exact",
         "shac", "shac+exact", "shac_exact", "shac_trained_exact", "shac_trained_exact_w100", "ppo_mlp", "shac_mlp")
NAMES = {"steady": "steady state", "nmpc": "NMPC (true model)", "nmpc_exact": "NMPC (true model, exact penalty)",
         "si": "Koopman-SI", "si_exact": "Koopman-SI, exact penalty", "shac": "Koopman-SHAC",
         "shac_exact": "Koopman-SHAC, exact penalty", "ppo": "Koopman-PPO", "ppo_exact": "Koopman-PPO, exact penalty",
         "ppo+exact": "Koopman-PPO, run with the exact penalty",
         "shac+exact": "Koopman-SHAC, run with the exact penalty",
         "shac_trained_exact": "Koopman-SHAC, trained and run with the exact penalty",
         "ppo_trained_exact": "Koopman-PPO, trained and run with the exact penalty",
         "limit": "the limit (perfect foresight, true model, no violation)",
         "limit_quarters": "the limit, bounded at every quarter hour",
         "shac_trained_exact_w100": "Koopman-SHAC, exact penalty, linear violation weight 100",
         "ppo_mlp": "MLP-PPO (no MPC)", "shac_mlp": "MLP-SHAC (no MPC)"}
TEST_START, TEST_HOURS = "2018-03-26T00", 4536  # the test episode (SPEC 2)
PAPER = {"si": (0.88, 19.88, 5.1e-2), "ppo": (0.90, 17.57, 1.3e-2), "shac": (0.90, 0.0, None)}


def collect(root: pathlib.Path, window_start: str) -> dict[str, list[dict]]:
    groups: dict[str, list[dict]] = {}
    for path in sorted(root.rglob("metrics.json")):
        m = json.loads(path.read_text())
        if "controller" not in m or m.get("window_start") != window_start:
            continue
        m["run"] = str(path.parent)
        m["price_source"] = source_id(m.get("prices"), m.get("prices_sha256"))
        # Files written before evaluate.py's --label carry only the controller name; a process other than the
        # CSTR names its rows (and so they never mix with the CSTR's, nor take the paper's numbers)
        label, process = m.get("label", m["controller"]), m.get("process", "cstr")
        groups.setdefault(label if process == "cstr" else f"{label} ({process})", []).append(m)
    for label, runs in groups.items():
        one_source(runs, f"the runs labelled {label}")
    return groups


def one_source(metrics: list[dict], what: str) -> str:
    """The one price source of these evaluations; refuses (SystemExit) to put runs on different prices in one
    row: real and synthetic prices are not comparable."""
    sources = sorted({m.get("price_source") or source_id(m.get("prices"), m.get("prices_sha256")) for m in metrics})
    if len(sources) > 1:
        raise SystemExit(f"report: {what} were evaluated on different prices ({', '.join(sources)}); they are not "
                         "averaged together: evaluate them on one price file, or report them apart")
    return sources[0] if sources else "-"


SYNTHETIC_NOTE = ("Rows on synthetic prices (prices column) are a check of the pipeline, not results: the paper's "
                  "numbers are shown beside real prices only.")


def _mean_std(values) -> dict | None:
    values = [v for v in values if v is not None]
    if not values:
        return None
    return {"mean": statistics.mean(values), "std": statistics.pstdev(values), "n": len(values)}


def _ms(stat, fmt: str, scale: float = 1.0) -> str:
    if stat is None:
        return "-"
    if stat["n"] == 1:
        return format(scale * stat["mean"], fmt)
    return f"{format(scale * stat['mean'], fmt)} +- {format(scale * stat['std'], fmt)}"


def table(groups: dict[str, list[dict]]) -> str:
    """Table 1 from plain evaluations (evaluate.py's metrics.json), one row per label, with the sweep table's
    columns (files written before the threshold shares show '-' there)."""
    lines = ["| controller | prices | runs | economic cost | viols. [%] | > 1e-4 [%] | > 1e-3 [%] | avg. size "
             "| time per step [ms] | paper: cost / viols. / size |", "|---|---|---|---|---|---|---|---|---|---|"]
    synthetic = False
    for kind in [k for k in ORDER if k in groups] + sorted(set(groups) - set(ORDER)):
        runs = groups[kind]
        source = one_source(runs, f"the runs labelled {kind}")
        synthetic |= source.startswith("synthetic")
        stat = lambda key: _mean_std([r.get(key) for r in runs])  # noqa: E731
        lines.append(f"| {NAMES.get(kind, kind)} | {source} | {len(runs)} | " + " | ".join(_evaluation_cells(stat))
                     + f" | {'' if source.startswith('synthetic') else _paper_cell(kind)} |")
    return "\n".join(lines) + "\n" + (f"\n{SYNTHETIC_NOTE}\n" if synthetic else "")


def _paper_cell(kind: str | None) -> str:
    """The paper's Table 1 numbers of a controller (cost / violations [%] / average size), or nothing."""
    paper = PAPER.get(kind)
    if not paper:
        return ""
    return f"{paper[0]:.2f} / {paper[1]:.2f} / {format(paper[2], '.1e') if paper[2] is not None else '-'}"


# --- a sweep's summary -------------------------------------------------------------------------------------------
# metrics.json and rollout.json keys summarised per configuration (mean, std over seeds)
TEST_KEYS = ("economic_cost", "violation_pct", "violation_pct_gt_1e-4", "violation_pct_gt_1e-3", "avg_violation_size",
             "time_per_step_median_s")
PAPER_ALGORITHMS = {"sysid": "si", "ppo": "ppo", "shac": "shac"}  # a sweep's algorithm -> PAPER's row
ROLLOUT_KEYS = ("avg_reward", "economic_cost", "violation_pct")
VALIDATION_KEYS = ("iteration", "avg_reward", "economic_cost", "violation_rate")  # validated.json (SPEC 7)


def sweep_runs(root: pathlib.Path) -> list[dict]:
    """Every run folder under `root` with its sweep_run.json, evaluations, rollout and learning curve."""
    runs = []
    for info_path in sorted(root.glob(f"*/{RUN_INFO}")):
        d = info_path.parent
        info = json.loads(info_path.read_text())
        evals = {p.parent.name[len("eval_"):]: json.loads(p.read_text()) for p in sorted(d.glob("eval_*/metrics.json"))}
        read = lambda name: json.loads((d / name).read_text()) if (d / name).is_file() else None  # noqa: E731
        runs.append({"run": info["run"], "config": info["config_name"], "algorithm": info["algorithm"],
                     "policy": info.get("config", {}).get("policy", "koopman_mpc"),
                     "seed": info["seed"], "finished": info.get("finished"), "evaluations": evals,
                     "rollout": read("rollout.json"), "curve": read("curve.json"),
                     "validated": read("validated.json"), "selected": read("selected.json")})
    return runs


def sweep_summary(root: pathlib.Path) -> dict:
    runs = sweep_runs(root)
    configs: dict[str, dict] = {}
    for r in runs:
        c = configs.setdefault(r["config"], {"algorithm": r["algorithm"], "seeds": [], "runs": []})
        if r["policy"] != "koopman_mpc":
            c["policy"] = r["policy"]  # (a Koopman group's summary keeps the keys it had before issue 40)
        c["seeds"].append(r["seed"])
        c["runs"].append(r["run"])
    for name, c in configs.items():
        members = [r for r in runs if r["config"] == name]
        variants = sorted({v for r in members for v in r["evaluations"]})
        c["evaluations"] = {v: {"n": sum(v in r["evaluations"] for r in members),
                                "prices": one_source([r["evaluations"][v] for r in members if v in r["evaluations"]],
                                                     f"the {v} evaluations of {name}"),
                                **{k: _mean_std([r["evaluations"][v].get(k) for r in members if v in r["evaluations"]])
                                   for k in TEST_KEYS}} for v in variants}
        rollouts = [r["rollout"] for r in members if r["rollout"]]
        c["rollout"] = {"n": len(rollouts), **{k: _mean_std([x.get(k) for x in rollouts]) for k in ROLLOUT_KEYS}}
        validated = [r["validated"] for r in members if r["validated"]]
        c["validation"] = {"n": len(validated),
                           **{k: _mean_std([x.get(k) for x in validated]) for k in VALIDATION_KEYS},
                           "selected_iteration": _mean_std([r["selected"]["iteration"] for r in members
                                                            if r["selected"]])}
    per_run = {r["run"]: {"config": r["config"], "seed": r["seed"], "finished": r["finished"],
                          "selected_iteration": r["selected"]["iteration"] if r["selected"] else None,
                          "validated": {k: r["validated"].get(k) for k in VALIDATION_KEYS} if r["validated"] else None,
                          "evaluations": {v: {k: m.get(k) for k in TEST_KEYS}
                                          for v, m in r["evaluations"].items()},
                          "rollout": {k: r["rollout"].get(k) for k in ROLLOUT_KEYS} if r["rollout"] else None}
               for r in runs}
    return {"root": str(root), "configs": configs, "runs": per_run}


def _evaluation_cells(stat) -> list[str]:
    """The table's cells of one evaluation, from stat(key): mean/std/n over seeds (or None) of a TEST_KEYS entry."""
    return [_ms(stat("economic_cost"), ".3f"), _ms(stat("violation_pct"), ".2f"),
            _ms(stat("violation_pct_gt_1e-4"), ".2f"), _ms(stat("violation_pct_gt_1e-3"), ".2f"),
            _ms(stat("avg_violation_size"), ".1e"), _ms(stat("time_per_step_median_s"), ".1f", 1e3)]


def references_found(roots: pathlib.Path | Sequence[pathlib.Path] | None) -> dict[str, dict]:
    """{label: metrics} of the single evaluations under `roots` (one folder or several: evaluate.py's and
    training/limit.py's metrics.json); a process other than the CSTR named after the label, "nmpc_exact (vdv)", as
    the sweep rows are. A label found twice is refused with both places (one row would hide the other)."""
    roots = [] if roots is None else [roots] if isinstance(roots, pathlib.Path) else list(roots)
    found, where = {}, {}
    for path in (p for root in roots for p in sorted(root.rglob("metrics.json"))):
        m = json.loads(path.read_text())
        if "controller" in m:
            label, process = m.get("label", m["controller"]), m.get("process", "cstr")
            label = label if process == "cstr" else f"{label} ({process})"
            if label in found:
                raise ValueError(f"two references are labelled {label}: {where[label]} and {path}")
            found[label], where[label] = m, path
    return found


def limit_of(found: dict[str, dict]) -> dict | None:
    """The limit among the references (training/limit.py's, of whichever process), or None: the one with the states
    bounded at the hour ends, where SPEC 8 counts violations (Table 1's), before one bounded at every quarter hour."""
    limits = [m for m in found.values() if m.get("controller") == "limit"]
    return min(limits, key=lambda m: m.get("limit_bounds", "hours") != "hours", default=None)


def display_name(label: str, metrics: dict | None = None) -> str:
    """A reference's row name: NAMES' for the label, with its process after it where it is not the CSTR. A label
    that evaluate.py made from MPC settings (si_exact_backoff_c_B-0.2_...) reads as its controller's name and the
    settings of its metrics (Koopman-SI, exact penalty, margins c_B 0.2, ...)."""
    base, _, process = label.partition(" (")
    settings = (metrics or {}).get("mpc_overrides") or {}
    known = max((k for k in NAMES if base.startswith(k + "_")), key=len, default=None) if settings else None
    if known is None:
        return NAMES.get(base, base) + (f" ({process}" if process else "")
    margins = [f"{k[len('backoff_'):]} {value_text(v)}" for k, v in settings.items() if k.startswith("backoff_")]
    others = [f"{k} {value_text(v)}" for k, v in settings.items() if not k.startswith("backoff_")]
    return ", ".join([NAMES[known], *(["margins " + ", ".join(margins)] if margins else []), *others]) + (
        f" ({process}" if process else "")


def in_order(found: dict[str, dict], leave_out: dict | None = None) -> dict[str, dict]:
    """The references in ORDER, then the others by label; without `leave_out` (Table 1's limit, its bottom row:
    another limit, e.g. the one bounded at every quarter hour, stays a row of its own)."""
    return {k: found[k] for k in [k for k in ORDER if k in found] + sorted(set(found) - set(ORDER))
            if found[k] is not leave_out}


def reference_rows_of(found: dict[str, dict]) -> list[str]:
    """The table rows of single evaluations already read, in the order given."""
    rows = []
    for label, m in found.items():
        one = lambda key: {"mean": m[key], "std": 0.0, "n": 1} if m.get(key) is not None else None  # noqa: E731
        window = ("test" if m.get("window_start") == TEST_START and m.get("hours") == TEST_HOURS
                  else str(m.get("window_start", "-")))
        window += "_exact" if m.get("mpc_penalty") == "exact" else ""
        source = source_id(m.get("prices"), m.get("prices_sha256"))
        rows.append(f"| {display_name(label, m)} | {window} | {source} | 1 | " + " | ".join(_evaluation_cells(one))
                    + " | - | - |  |")
    return rows


def in_table_order(summary: dict) -> list[tuple[str, dict]]:
    """The sweep's configurations as the table lists them: by algorithm (SI, PPO, SHAC), then by name."""
    return sorted(summary["configs"].items(),
                  key=lambda item: (list(PAPER_ALGORITHMS).index(item[1]["algorithm"]), item[0]))


def limit_share_table(summary: dict, references: dict[str, dict], limit: dict) -> str:
    """Every controller's share of the limit's saving, (1 - cost) / (1 - limit), on the limit's window and prices
    (issue 41): the steady state has 0, the limit 1."""
    saving = 1.0 - limit["economic_cost"]
    source = source_id(limit.get("prices"), limit.get("prices_sha256"))
    # the same prices: by the file's hash, or by its name where a record was written before the hash was kept
    same = {source, source_id(limit.get("prices"))}
    lines = [f"Share of the limit's saving, (1 - cost) / (1 - limit), with the limit {limit['economic_cost']:.4f} "
             f"({limit.get('limit_bounds', 'hours')} bounds, {source}):", "",
             "| configuration | evaluation | share of the limit's saving |", "|---|---|---|"]
    for label, m in in_order(references).items():
        if m is not limit and m.get("window_start") == limit.get("window_start") and m.get(
                "hours") == limit.get("hours") and source_id(m.get("prices"), m.get("prices_sha256")) in same:
            lines.append(f"| {display_name(label, m)} | reference | {(1 - m['economic_cost']) / saving:.1%} |")
    for name, c in in_table_order(summary):
        for v, e in c["evaluations"].items():
            if v.startswith("test") and e and e.get("prices") in same and e.get("economic_cost"):
                mean = e["economic_cost"]["mean"]
                lines.append(f"| {name} | {v} | {(1 - mean) / saving:.1%} |")
    return "\n".join(lines)


def sweep_table(summary: dict, references: pathlib.Path | Sequence[pathlib.Path] | None = None) -> str:
    found = references_found(references)
    limit = limit_of(found)
    lines = ["| configuration | evaluation | prices | seeds | economic cost | viols. [%] | > 1e-4 [%] | > 1e-3 [%] "
             "| avg. size | time per step [ms] | train-dist. reward | train-dist. viols. [%] "
             "| paper: cost / viols. / size |", "|---|---|---|---|---|---|---|---|---|---|---|---|---|"] \
        + reference_rows_of(in_order(found, leave_out=limit))
    synthetic = False
    for name, c in in_table_order(summary):
        ro = c["rollout"]
        for v, e in c["evaluations"].items() or {"-": None}.items():
            cells = ([e.get("prices", "-"), str(e["n"])] + _evaluation_cells(e.get) if e
                     else ["-", str(len(c["seeds"]))] + ["-"] * 6)
            on_synthetic = bool(e) and str(e.get("prices")).startswith("synthetic")
            synthetic |= on_synthetic
            # the paper's numbers beside its own setting: the test episode, its selection rule and penalty, real prices
            # (an MLP policy is none of the paper's rows)
            paper_s = (_paper_cell(PAPER_ALGORITHMS.get(c["algorithm"]))
                       if v == "test" and not on_synthetic and "policy" not in c else "")
            lines.append(f"| {name} | {v} | " + " | ".join(cells) +
                         f" | {_ms(ro['avg_reward'], '.4f')} | {_ms(ro['violation_pct'], '.2f')} | {paper_s} |")
    if limit is not None:
        lines += reference_rows_of({k: m for k, m in found.items() if m is limit})
        lines += ["", limit_share_table(summary, found, limit)]
    validated = [(n, c["validation"]) for n, c in summary["configs"].items() if c["validation"]["n"]]
    if validated:
        lines += ["", "| configuration | seeds | validated at iteration | validation reward (own reward) "
                  "| validation economic cost | validation viols. [%] | selected at iteration |",
                  "|---|---|---|---|---|---|---|"]
        for name, v in validated:
            lines.append(f"| {name} | {v['n']} | {_ms(v['iteration'], '.0f')} | {_ms(v['avg_reward'], '.4f')} "
                         f"| {_ms(v['economic_cost'], '.4f')} | {_ms(v['violation_rate'], '.2f', 100)} "
                         f"| {_ms(v['selected_iteration'], '.0f')} |")
    if synthetic:
        lines += ["", SYNTHETIC_NOTE]
    return "\n".join(lines) + "\n"


def per_run_table(summary: dict) -> str:
    """One row per run: where its controllers were selected and, per evaluation, cost / violations / > 1e-3."""
    variants = sorted({v for r in summary["runs"].values() for v in r["evaluations"]})
    lines = ["| run | selected at | validated at | " + " | ".join(f"{v}: cost / viols. / > 1e-3 [%]" for v in variants)
             + " |", "|---|---|---|" + "---|" * len(variants)]
    for name, r in sorted(summary["runs"].items(), key=lambda item: (item[1]["config"], item[1]["seed"])):
        cells = []
        for v in variants:
            m = r["evaluations"].get(v)
            cells.append(" / ".join("-" if m.get(k) is None else format(m[k], f) for k, f in
                                    (("economic_cost", ".4f"), ("violation_pct", ".2f"), ("violation_pct_gt_1e-3", ".2f")))
                         if m else "-")
        validated = r["validated"]["iteration"] if r["validated"] else "-"
        lines.append(f"| {name} | {r['selected_iteration'] if r['selected_iteration'] is not None else '-'} "
                     f"| {validated} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def sweep_curves(root: pathlib.Path, out_dir: pathlib.Path) -> list[pathlib.Path]:
    """One learning-curve figure (mean +- std over seeds) per configuration with curves."""
    written = []
    by_config: dict[str, list] = {}
    for r in sweep_runs(root):
        if r["curve"]:
            curve = (np.array(r["curve"]["steps"]), np.array(r["curve"]["values"]))
            by_config.setdefault(r["config"], []).append(curve)
    for name, curves in by_config.items():
        path = out_dir / "curves" / f"{name}.png"
        smooth_window = max(1, min(10, min(len(s) for s, _ in curves) // 5))
        blob = plot_mean_std(path, curves, name, "charts/avg_reward", smooth_window, xlabel="actor update")
        path.with_suffix(".json").write_text(json.dumps(blob))
        written.append(path)
    return written


def report_sweep(root: pathlib.Path, out_dir: pathlib.Path | None = None, json_copy: pathlib.Path | None = None,
                 references: pathlib.Path | Sequence[pathlib.Path] | None = None) -> str:
    out_dir = out_dir or root
    summary = sweep_summary(root)
    text = sweep_table(summary, references)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "table.md").write_text(text)
    (out_dir / "runs.md").write_text(per_run_table(summary))
    for path in (out_dir / "summary.json", json_copy):
        if path is not None:
            path.write_text(json.dumps(summary, indent=2))
    figures = sweep_curves(root, out_dir)
    return text + f"wrote {out_dir}/table.md, runs.md (per run), summary.json and {len(figures)} learning-curve figure(s) in curves/"


REPORTS = pathlib.Path("runs/report")  # where summaries go unless told otherwise (git ignores runs/)


def default_out(root: pathlib.Path) -> pathlib.Path:
    """runs/report/<the summarised folder's name>, or the folder itself where it already lies under runs/."""
    return root if _under_runs(root) else REPORTS / root.resolve().name


def _under_runs(path: pathlib.Path) -> bool:
    try:
        path.resolve().relative_to(pathlib.Path("runs").resolve())
        return True
    except ValueError:
        return False


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("root", nargs="?", type=pathlib.Path, default=None,
                   help="a sweep's results or runs folder (else: --runs)")
    p.add_argument("--runs", type=pathlib.Path, default=pathlib.Path("runs/eval"))
    p.add_argument("--window-start", default=TEST_START, help="the first hour of the window to compare")
    p.add_argument("--out", type=pathlib.Path, default=None,
                   help="where the table goes (a sweep: a folder; default runs/report/<sweep>)")
    p.add_argument("--in-place", action="store_true",
                   help="write beside what is summarised (a sweep's folder, e.g. results/table1, or --runs)")
    p.add_argument("--json", type=pathlib.Path, default=None,
                   help="a sweep's summary (with every seed's metrics) also to this file, e.g. results/table1.json")
    p.add_argument("--references", type=pathlib.Path, nargs="+", default=None,
                   help="folders of single evaluations (evaluate.py's and limit.py's metrics.json) whose rows head a "
                        "sweep's table, e.g. results/reference (the steady state, the true-model NMPC, the limit) "
                        "results/horizon/test (the NMPC at 12 and 24 h)")
    a = p.parse_intermixed_args(argv)
    for folder in a.references or []:
        if not folder.is_dir():
            raise SystemExit(f"report: --references {folder} is not a folder")
    if a.in_place and a.out is not None:
        raise SystemExit("report: give --out DIR or --in-place, not both")
    if a.root is not None and any(a.root.glob(f"*/{RUN_INFO}")):
        out_dir = a.root if a.in_place else a.out or default_out(a.root)
        try:
            text = report_sweep(a.root, out_dir, a.json, a.references)
        except ValueError as e:  # (two references of one label)
            raise SystemExit(f"report: {e}") from None
        print(text + (f"; the summary also to {a.json}" if a.json else ""))
        return
    if a.root is not None:
        a.runs = a.root
    groups = collect(a.runs, a.window_start)
    if not groups:
        raise SystemExit(f"report: no metrics.json of the window starting {a.window_start} under {a.runs}")
    text = table(groups)
    beside = a.in_place or _under_runs(a.runs)
    out = a.out or (a.runs / "table1.md" if beside else default_out(a.runs) / "table1.md")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    print(text + f"wrote {out}")


if __name__ == "__main__":
    main()
