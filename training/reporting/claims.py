"""The three claims of the pre-registered confirmation (results/confirmation/PROTOCOL.md), checked from its margin
evaluations, exactly as the protocol words them.

    python training/claims.py [results/confirmation] [--nmpc results/reference/nmpc_exact_test/metrics.json]
        [--json results/confirmation/claims.json]

The numbers are those of PROTOCOL.md's margin loop: `margins/<algorithm>_seed<N>_<selection>_exact/metrics.json`
(each algorithm's margins, the exact penalty), seeds 10-19, both selections.

1. SHAC: no hour above 1e-3. Held iff none of the 20 SHAC controllers (ten seeds, both selections) has an hour of
   the test episode whose violation exceeds 1e-3 of the range.
2. SHAC is cheaper than PPO. Held iff SHAC's mean economic cost over the ten seeds is below PPO's, for selected.pt
   and for validated.pt alike.
3. SHAC is cheaper than the true-model NMPC with the exact penalty (results/reference/nmpc_exact_test: 0.8870).
   Held iff SHAC's mean cost is below the NMPC's for both selections; the number of the 20 SHAC controllers below
   it is reported too.

Every evaluation must be of one episode on one price file (window, hours, the file's hash, and the NMPC's file
name: its record predates the hash); a mix is refused, naming the evaluation that differs.

A claim is marked held or not held only when every evaluation it needs is there; until then it is "pending", with
the numbers so far (the protocol marks the claims once all 20 runs are evaluated, not before).
"""
from __future__ import annotations

import argparse
import json
import pathlib
import statistics

from warp_cstr.prices import source_id

SEEDS = tuple(range(10, 20))  # PROTOCOL.md: fresh seeds 10-19
SELECTIONS = ("selected", "validated")
ALGORITHMS = ("shac", "ppo")
METRIC_KEYS = ("economic_cost", "violation_pct_gt_1e-3", "hours")


def read_margins(root: pathlib.Path) -> dict[tuple[str, str], dict[int, dict]]:
    """{(algorithm, selection): {seed: metrics}} of the margin evaluations found under root/margins."""
    found: dict[tuple[str, str], dict[int, dict]] = {(a, s): {} for a in ALGORITHMS for s in SELECTIONS}
    for (algorithm, selection), runs in found.items():
        for seed in SEEDS:
            path = root / "margins" / f"{algorithm}_seed{seed}_{selection}_exact" / "metrics.json"
            if not path.is_file():
                continue
            try:
                metrics = json.loads(path.read_text())
            except json.JSONDecodeError as e:
                raise ValueError(f"{path}: not valid JSON ({e})") from None
            missing = [k for k in METRIC_KEYS if not isinstance(metrics.get(k), (int, float))]
            if missing:
                raise ValueError(f"{path}: no number for {', '.join(missing)} (an evaluate.py metrics.json has them)")
            runs[seed] = metrics
    return found


def one_episode(found: dict[tuple[str, str], dict[int, dict]], nmpc: dict) -> None:
    """Refuse (ValueError) to compare evaluations of different test episodes or price files. Keys a record lacks
    (older records, hand-made ones) are not compared."""
    records = [(f"{a}_seed{seed}_{s}_exact", m) for (a, s), runs in found.items() for seed, m in sorted(runs.items())]
    records.append(("the NMPC (--nmpc)", nmpc))

    def agree(what: str, value) -> None:
        groups: dict[object, list[str]] = {}
        for name, m in records:
            if (v := value(m)) is not None:
                groups.setdefault(v, []).append(name)
        if len(groups) > 1:  # name the odd ones out against the most common value
            common = max(groups, key=lambda v: len(groups[v]))
            odd = "; ".join(f"{', '.join(names)}: {v}" for v, names in groups.items() if v != common)
            raise ValueError(f"{what} differs ({odd}; the other {len(groups[common])}: {common}): the claims compare "
                             "evaluations of one test episode on one price file")

    agree("the episode's start", lambda m: m.get("window_start"))
    agree("the episode's hours", lambda m: m.get("hours"))
    agree("the price file's hash", lambda m: m.get("prices_sha256"))
    agree("the price source", lambda m: None if m.get("prices") is None else source_id(m["prices"]))


def hours_above(metrics: dict) -> int:
    """The hours whose violation exceeds 1e-3 of the range (the metrics keep it as a share of the hours)."""
    return round(metrics["violation_pct_gt_1e-3"] * metrics["hours"] / 100)


def check(found: dict[tuple[str, str], dict[int, dict]], nmpc_cost: float) -> dict:
    """The three claims: each {"state": "held" | "not held" | "pending", ...the numbers it rests on}."""
    complete = {key: len(runs) == len(SEEDS) for key, runs in found.items()}
    mean = {key: statistics.fmean(m["economic_cost"] for m in runs.values()) if runs else None
            for key, runs in found.items()}
    shac = [(s, seed, m) for s in SELECTIONS for seed, m in sorted(found["shac", s].items())]

    def state(held: bool, needs) -> str:
        return ("held" if held else "not held") if all(complete[k] for k in needs) else "pending"

    shac_keys = [("shac", s) for s in SELECTIONS]
    above = {f"shac_seed{seed}_{s}": hours_above(m) for s, seed, m in shac}
    c1 = {"state": state(not any(above.values()), shac_keys), "controllers": len(shac),
          "with_hours_above_1e-3": {k: v for k, v in above.items() if v}}
    c2 = {"state": state(all(mean["shac", s] is not None and mean["ppo", s] is not None
                             and mean["shac", s] < mean["ppo", s] for s in SELECTIONS),
                         shac_keys + [("ppo", s) for s in SELECTIONS]),
          "mean_cost": {f"{a}_{s}": mean[a, s] for a in ALGORITHMS for s in SELECTIONS}}
    c3 = {"state": state(all(mean["shac", s] is not None and mean["shac", s] < nmpc_cost for s in SELECTIONS),
                         shac_keys),
          "nmpc_cost": nmpc_cost, "mean_cost": {s: mean["shac", s] for s in SELECTIONS},
          "below_nmpc": sum(m["economic_cost"] < nmpc_cost for _, _, m in shac), "controllers": len(shac)}
    counts = {f"{a}_{s}": len(found[a, s]) for a in ALGORITHMS for s in SELECTIONS}
    return {"evaluations": counts, "of": len(SEEDS), "claims": {"1": c1, "2": c2, "3": c3}}


def text(result: dict) -> str:
    c1, c2, c3 = (result["claims"][k] for k in "123")
    cost = lambda x: "-" if x is None else f"{x:.4f}"  # noqa: E731
    n = ", ".join(f"{k} {v}/{result['of']}" for k, v in result["evaluations"].items())
    bad = ", ".join(f"{k} ({v} h)" for k, v in c1["with_hours_above_1e-3"].items()) or "none"
    means = c2["mean_cost"]
    return (f"margin evaluations found: {n}\n"
            f"1. SHAC: no hour above 1e-3: {c1['state']} ({c1['controllers']} controllers; with hours above 1e-3: "
            f"{bad})\n"
            f"2. SHAC cheaper than PPO: {c2['state']} (selected {cost(means['shac_selected'])} vs "
            f"{cost(means['ppo_selected'])}; validated {cost(means['shac_validated'])} vs "
            f"{cost(means['ppo_validated'])})\n"
            f"3. SHAC cheaper than the true-model NMPC ({c3['nmpc_cost']:.4f}): {c3['state']} (selected "
            f"{cost(c3['mean_cost']['selected'])}, validated {cost(c3['mean_cost']['validated'])}; "
            f"{c3['below_nmpc']} of {c3['controllers']} controllers below it)\n")


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("root", nargs="?", type=pathlib.Path, default=pathlib.Path("results/confirmation"))
    p.add_argument("--nmpc", type=pathlib.Path, default=pathlib.Path("results/reference/nmpc_exact_test/metrics.json"),
                   help="the true-model NMPC's evaluation with the exact penalty")
    p.add_argument("--json", type=pathlib.Path, default=None, help="also write the result here")
    a = p.parse_intermixed_args(argv)
    if not (a.root / "margins").is_dir():
        raise SystemExit(f"claims: {a.root}/margins not found (PROTOCOL.md's margin loop writes it)")
    if not a.nmpc.is_file():
        raise SystemExit(f"claims: --nmpc {a.nmpc} not found")
    try:
        nmpc = json.loads(a.nmpc.read_text())
    except json.JSONDecodeError:
        nmpc = None
    if not isinstance(nmpc, dict) or not isinstance(nmpc.get("economic_cost"), (int, float)):
        raise SystemExit(f"claims: --nmpc {a.nmpc} has no economic_cost (an evaluate.py metrics.json has it)")
    try:
        found = read_margins(a.root)
        one_episode(found, nmpc)
        result = check(found, float(nmpc["economic_cost"]))
    except ValueError as e:
        raise SystemExit(f"claims: {e}") from None
    print(text(result), end="")
    if a.json is not None:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(result, indent=1))
        print(f"wrote {a.json}")


if __name__ == "__main__":
    main()
