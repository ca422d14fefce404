"""The robustness grid's table and figure (training/studies/robustness.py, docs/robustness.md)."""
from __future__ import annotations

import json
import pathlib
import statistics

METRICS = (("economic_cost", "economic cost"), ("violation_pct", "violating hours [%]"),
           ("violation_pct_gt_1e-3", "hours above 1e-3 [%]"))


def summarise(case_names: list[str] | dict[str, list[str]], groups: list[str], records: list[dict]) -> dict:
    """{group: {case: {n, <metric>_mean, <metric>_sd, <metric>_max, clean (rows with no hour above 1e-3)}}}.

    `case_names` may map a case to the evaluated cases it stands for (a noisy case's one per noise seed, the grid's
    noise_seeds): they are pooled, n counting the controller's rows and `clean` the (row, seed) pairs with no hour
    above 1e-3 of the n x seeds; `seeds` says how many, and <metric>_seed_sd is the spread over the seeds of the
    group's mean (the part of the spread that is the noise's draw, not the controllers')."""
    groups_of = case_names if isinstance(case_names, dict) else {c: [c] for c in case_names}
    out: dict = {}
    for group in dict.fromkeys(groups):
        rows = [r for r in records if r["group"] == group]
        if not rows:
            continue
        out[group] = {}
        for case, evaluated in groups_of.items():
            per_seed = [[r["cases"][e] for r in rows if e in r["cases"]] for e in evaluated]
            ms = [m for seed in per_seed for m in seed]
            if not ms:
                continue
            s = {"n": max(len(seed) for seed in per_seed), "clean": sum(m["violation_pct_gt_1e-3"] == 0 for m in ms)}
            if len(evaluated) > 1:
                s["seeds"] = sum(bool(seed) for seed in per_seed)
            for key, _ in METRICS:
                values = [m[key] for m in ms]
                s[f"{key}_mean"] = statistics.fmean(values)
                s[f"{key}_sd"] = statistics.stdev(values) if len(values) > 1 else 0.0
                s[f"{key}_max"] = max(values)
                if len(evaluated) > 1:
                    means = [statistics.fmean(m[key] for m in seed) for seed in per_seed if seed]
                    s[f"{key}_seed_sd"] = statistics.stdev(means) if len(means) > 1 else 0.0
            out[group][case] = s
    return out


def table(summary: dict, case_names: list[str], name: str, window: str = "test", source: str = "",
          reference: str | None = None, no_mpc: list[str] | None = None, nmpc: list[str] | None = None) -> str:
    """The grid's tables; `no_mpc`: the groups of MLP policies (policy=mlp), named in a note: they run without
    margins or a slack penalty, since they have no MPC and no bounds to narrow; `nmpc`: the NMPC's groups, each
    compared like for like with every other group (like_for_like)."""
    where = "the test episode" if window == "test" else f"the window {window} (one episode)"
    lines = [f"# {name}: {where} on perturbed plants", "",
             "Mean over each group's controllers (n rows; `clean`: rows with no hour above 1e-3 of the range)."
             + (f" Made by `python training/robustness.py {source}`." if source else ""), ""]
    if no_mpc:
        lines += [f"MLP policies (policy=mlp): {', '.join(no_mpc)}. They have no MPC, so no margins (no bounds to "
                  "narrow) and no slack penalty: each is evaluated as it was trained.", ""]
    lines += ["## economic cost / hours above 1e-3 [%] (means)", "", compact_table(summary, case_names), ""]
    if reference in summary:  # the yardstick: cheaper than the true-model NMPC on the same plant?
        ref = summary[reference]
        lines += [f"## economic cost minus {reference}'s on the same plant (means; negative: cheaper)", "",
                  "| group | " + " | ".join(case_names) + " |", "|---|" + "---|" * len(case_names)]
        for group, cases in summary.items():
            cells = [f"{cases[c]['economic_cost_mean'] - ref[c]['economic_cost_mean']:+.4f}"
                     if c in cases and c in ref else "-" for c in case_names]
            lines.append(f"| {group} | " + " | ".join(cells) + " |")
        lines.append("")
    if nmpc:
        lines += like_for_like(summary, case_names, nmpc)
    for key, title in METRICS:
        lines += [f"## {title}", "", "| group | n | " + " | ".join(case_names) + " |",
                  "|---|---|" + "---|" * len(case_names)]
        for group, cases in summary.items():
            n = max(c["n"] for c in cases.values())
            cells = []
            for case in case_names:
                c = cases.get(case)
                if c is None:
                    cells.append("-")
                elif key == "economic_cost":
                    cells.append(f"{c[key + '_mean']:.4f}" + (f" +- {c[key + '_sd']:.4f}" if c["n"] > 1 else ""))
                else:
                    cells.append(f"{c[key + '_mean']:.2f} (max {c[key + '_max']:.2f})" if c["n"] > 1
                                 else f"{c[key + '_mean']:.2f}")
            lines.append(f"| {group} | {n} | " + " | ".join(cells) + " |")
        lines.append("")
    lines += ["## rows with no hour above 1e-3", "", "| group | " + " | ".join(case_names) + " |",
              "|---|" + "---|" * len(case_names)]
    for group, cases in summary.items():
        lines.append(f"| {group} | " + " | ".join(f"{cases[c]['clean']}/{cases[c]['n'] * cases[c].get('seeds', 1)}"
                                                  if c in cases else "-" for c in case_names) + " |")
    seeded = [c for c in case_names if any("seeds" in cases.get(c, {}) for cases in summary.values())]
    if seeded:
        lines += ["", "## over the noise seeds: hours above 1e-3 [%], mean +- the spread over seeds of the group's "
                  "mean (seeds)", "", "| group | " + " | ".join(seeded) + " |", "|---|" + "---|" * len(seeded)]
        for group, cases in summary.items():
            cells = [f"{cases[c]['violation_pct_gt_1e-3_mean']:.2f} +- {cases[c]['violation_pct_gt_1e-3_seed_sd']:.2f} "
                     f"({cases[c]['seeds']})" if "seeds" in cases.get(c, {}) else "-" for c in seeded]
            lines.append(f"| {group} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def beats(a: dict, b: dict) -> bool:
    """a beats b on both axes: cheaper on the mean, and no more hours above 1e-3 (a case's summary cells)."""
    return (a["economic_cost_mean"] < b["economic_cost_mean"]
            and a["violation_pct_gt_1e-3_mean"] <= b["violation_pct_gt_1e-3_mean"])


def like_for_like(summary: dict, case_names: list[str], nmpc: list[str]) -> list[str]:
    """Per case and NMPC group (issue 38), the groups that beat it on both axes (beats: cheaper, no more hours above
    1e-3), the cheapest first, and the number it beats on both; a group in neither list trades cost for hours."""
    others = [g for g in summary if g not in nmpc]
    lines = ["## like for like with the NMPC: the groups that beat an NMPC group on both axes (cheaper on the mean, "
             "no more hours above 1e-3), cheapest first; [n]: how many of the other groups it beats on both", "",
             "| case | " + " | ".join(f"{g}: cost / > 1e-3 | beaten by" for g in nmpc) + " |",
             "|---|" + "---|---|" * len(nmpc)]
    for case in case_names:
        cells = []
        for g in nmpc:
            ref = summary.get(g, {}).get(case)
            if ref is None:
                cells += ["-", "-"]
                continue
            present = [o for o in others if case in summary[o]]
            by = sorted((o for o in present if beats(summary[o][case], ref)),
                        key=lambda o: summary[o][case]["economic_cost_mean"])
            wins = sum(beats(ref, summary[o][case]) for o in present)
            cells += [f"{ref['economic_cost_mean']:.4f} / {ref['violation_pct_gt_1e-3_mean']:.2f} [{wins}]",
                      ", ".join(by) or "none"]
        lines.append(f"| {case} | " + " | ".join(cells) + " |")
    return lines + [""]


def compact_table(summary: dict, case_names: list[str]) -> str:
    """One cell per group and case: mean economic cost / mean share of hours above 1e-3 (docs/robustness.md)."""
    lines = ["| group (n) | " + " | ".join(case_names) + " |", "|---|" + "---|" * len(case_names)]
    for group, cases in summary.items():
        n = max(c["n"] for c in cases.values())
        cells = [f"{cases[c]['economic_cost_mean']:.3f} / {cases[c]['violation_pct_gt_1e-3_mean']:.2f}"
                 if c in cases else "-" for c in case_names]
        lines.append(f"| {group} ({n}) | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot(records: list[dict], case_names: list[str], groups: list[str], path: pathlib.Path) -> None:
    import matplotlib  # deferred: plotting is optional for the rest of the package

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = min(5, len(case_names))
    nrows = -(-len(case_names) // cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(3.6 * cols, 3.2 * nrows), squeeze=False, sharey=True)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    markers = "os^DvPX<>"  # a group is its colour and marker: ten colours, then the next marker
    order = list(dict.fromkeys(groups))
    for ax, case in zip(axes.flat, case_names):
        for j, group in enumerate(order):
            ms = [r["cases"][case] for r in records if r["group"] == group and case in r["cases"]]
            if not ms:
                continue
            nmpc = ms[0].get("controller") == "nmpc"
            ax.scatter([m["violation_pct_gt_1e-3"] for m in ms], [m["economic_cost"] for m in ms],
                       s=80 if nmpc else 18, marker="*" if nmpc else markers[(j // 10) % len(markers)],
                       color="k" if nmpc else colours[j % 10],
                       label=group, alpha=0.8)
        ax.set_xscale("symlog", linthresh=0.1)
        ax.set_xlim(-0.02, 100)  # one scale for every panel: 0, 0.1 .. 100 % of hours
        ax.set_title(case, fontsize=10)
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("hours above 1e-3 [%]")
    for ax in axes[:, 0]:
        ax.set_ylabel("economic cost")
    for ax in list(axes.flat)[len(case_names):]:
        ax.axis("off")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    ncol = min(5, len(labels))
    legend_rows = -(-len(labels) // ncol)
    fig.set_figheight(fig.get_figheight() + 0.16 * legend_rows)  # room for the legend below the panels
    fig.legend(handles, labels, loc="lower center", ncol=ncol, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.16 * legend_rows / fig.get_figheight() + 0.02, 1, 1))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_report(name: str, case_names: list[str] | dict[str, list[str]], groups: list[str], records: list[dict],
                 results: pathlib.Path, figure: pathlib.Path | None, window: str = "test", source: str = "") -> None:
    """table.md and summary.json in `results`, and the figure (if `figure`: one panel per evaluated case); prints
    the table. `case_names` as summarise's."""
    if not records:
        print("robustness: no rows evaluated yet; nothing to report")
        return
    summary = summarise(case_names, groups, records)
    evaluated = [e for es in case_names.values() for e in es] if isinstance(case_names, dict) else case_names
    case_names = list(case_names)
    results.mkdir(parents=True, exist_ok=True)
    (results / "summary.json").write_text(json.dumps(summary, indent=1))
    nmpc = list(dict.fromkeys(r["group"] for r in records if r.get("spec", {}).get("controller") == "nmpc"))
    mlp = list(dict.fromkeys(r["group"] for r in records
                             if any(m.get("policy") == "mlp" for m in r.get("cases", {}).values())))
    text = table(summary, case_names, name, window, source, reference=nmpc[0] if nmpc else None, no_mpc=mlp,
                 nmpc=nmpc)
    (results / "table.md").write_text(text)
    print(text)
    if figure is not None:
        plot(records, evaluated, groups, figure)
        print(f"wrote {results / 'table.md'}, {results / 'summary.json'} and {figure}")
