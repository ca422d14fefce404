"""Controllers under plant-model mismatch and measurement noise: a grid of plants on the test episode (issue 26).

    python training/robustness.py configs/robustness/grid.yaml [--results-dir results/robustness]
        [--runs-dir runs/robustness] [--only GROUP ...] [--report] [--dry-run]

The grid file names the cases (a plant's factors on SPEC 1's parameters and a measurement noise) and groups of
controllers (a kind, checkpoint globs, the slack penalty and MPC settings as evaluate.py's --mpc; `controllers_from`
takes another grid file's). `noise_seeds: [0, 1, ...]` evaluates every noisy case once per seed, each draw from a
generator of its own (independent of the batch), and the report pools the seeds (mean, spread over seeds and
controllers, and the spread over seeds of the group's mean). Each row, one
controller file, is evaluated on every case in one batch (``evaluation.evaluate.evaluate_cases``); its metrics go to
``<results-dir>/<group>/<run>.json`` (small, committed) as soon as the row is done, its trajectories (one CSV per
case) to ``<runs-dir>/<group>/<run>/``. Started again, the grid skips the rows it has, after checking that each
was made with the same cases and settings (a row of other settings is refused, naming the difference). The NMPC's
row (one IPOPT solve per case and hour, hours of work) goes case by case instead, each finished case kept in
``<results-dir>/<group>/<run>.cases/`` until the row is whole, so an interrupted row goes on from there. At the end,
and with --report alone, it writes the table (``table.md``, ``summary.json``) and the figure
(cost against hours above 1e-3, one panel per case) to the grid file's ``figure`` (grid.yaml: the docs' figure),
else ``<results-dir>/figure.png``; --figure overrides both.
"""
from __future__ import annotations

import argparse
import csv
import dataclasses
import glob
import hashlib
import json
import pathlib
import re
import shutil
import sys
import time

from training.common.checkpoint import atomic_write_json
from training.evaluation.evaluate import CONTROLLERS, PlantCase, evaluate_cases, with_settings
from training.mpc.problem import MPCConfig
from training.reporting.robustness import write_report
from warp_cstr.config import ConfigError, read_yaml
from warp_cstr.env import check_noise, check_plant_factor
from warp_cstr.interrupt import exit_on_interrupt
from warp_cstr.prices import PriceDataError, resolve_prices

GRID_KEYS = {"name", "window", "noise_seed", "noise_seeds", "figure", "cases", "controllers", "controllers_from"}
CASE_KEYS = {"name", "plant", "noise"}
GROUP_KEYS = {"group", "controller", "penalty", "checkpoints", "mpc"}


@dataclasses.dataclass(frozen=True)
class Row:
    """One controller file of a group, evaluated on every case."""

    group: str
    run: str  # the checkpoint's run folder (e.g. shac_seed3), or the controller for the NMPC
    controller: str
    checkpoint: str | None
    penalty: str | None
    mpc: dict

    @property
    def name(self) -> str:
        return f"{self.group}/{self.run}"


@dataclasses.dataclass
class Grid:
    name: str
    window: str
    noise_seed: int
    cases: list[PlantCase]
    rows: list[Row]
    figure: str | None = None  # where the report's figure goes (default: beside the table)
    # noise_seeds: every noisy case evaluated once per seed, each draw from a generator of its own (independent of
    # the batch), as cases named "<case> (seed s)"; the report pools them under the case's name
    noise_seeds: list[int] | None = None
    # {a case of the grid file: the evaluated cases it stands for} (itself, or one per noise seed)
    case_groups: dict[str, list[str]] = dataclasses.field(default_factory=dict)


def seeded_case(name: str, seed: int) -> str:
    return f"{name} (seed {seed})"


def _check_keys(where: str, data, known: set) -> dict:
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping, got {data!r}")
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(unknown)}; known keys: {', '.join(sorted(known))}")
    return data


def _seed_order(path: str):
    """Natural order, so that shac_seed10 follows shac_seed9."""
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", path)]


def load_grid(path: str | pathlib.Path) -> Grid:
    """The grid file, checked: known keys, valid cases (names unique, parameters and noise in range), known
    controllers and MPC settings, and checkpoint globs that match files."""
    data, where = read_yaml(path)
    _check_keys(where, data, GRID_KEYS)
    cases, names = [], set()
    for i, c in enumerate(data.get("cases") or []):
        c = _check_keys(f"{where}: cases[{i}]", c, CASE_KEYS)
        name = str(c.get("name", ""))
        if not name or name in names:
            raise ConfigError(f"{where}: cases[{i}] needs a name of its own, got {name!r}")
        names.add(name)
        try:
            plant = check_plant_factor(c.get("plant") or {})
            check_noise(c.get("noise", 0.0))
        except ValueError as e:
            raise ConfigError(f"{where}: case {name!r}: {e}") from None
        cases.append(PlantCase(name, plant, float(c.get("noise", 0.0))))
    if not cases:
        raise ConfigError(f"{where}: no cases")
    noise_seeds = data.get("noise_seeds")
    if noise_seeds is not None:
        if "noise_seed" in data:
            raise ConfigError(f"{where}: give noise_seed or noise_seeds, not both")
        if (not isinstance(noise_seeds, list) or not noise_seeds or len(set(noise_seeds)) != len(noise_seeds)
                or not all(isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in noise_seeds)):
            raise ConfigError(f"{where}: noise_seeds must be a list of distinct non-negative integers, got "
                              f"{noise_seeds!r}")
    # each noisy case once per noise seed; case_groups remembers which evaluated cases a grid file's case became
    expanded, case_groups = [], {}
    for c in cases:
        copies = ([dataclasses.replace(c, name=seeded_case(c.name, seed), noise_seed=seed) for seed in noise_seeds]
                  if noise_seeds and c.noise else [c])
        expanded += copies
        case_groups[c.name] = [copy.name for copy in copies]
    cases = expanded
    rows = []
    groups = list(data.get("controllers") or [])
    if data.get("controllers_from"):  # another grid file's controllers (before this file's own)
        source = pathlib.Path(str(data["controllers_from"]))
        other, _ = read_yaml(source)
        if not isinstance(other, dict) or other.get("controllers_from"):
            raise ConfigError(f"{where}: controllers_from {source}: a grid file with controllers of its own")
        groups = list(other.get("controllers") or []) + groups
    for i, g in enumerate(groups):
        g = _check_keys(f"{where}: controllers[{i}]", g, GROUP_KEYS)
        group, kind = g.get("group"), g.get("controller")
        if not group or kind not in CONTROLLERS:
            raise ConfigError(f"{where}: controllers[{i}] needs a group name and a controller of "
                              f"{', '.join(CONTROLLERS)}, got {group!r} / {kind!r}")
        mpc = dict(g.get("mpc") or {})
        try:
            with_settings(MPCConfig(), mpc)
        except (TypeError, ValueError) as e:
            raise ConfigError(f"{where}: group {group}: {e}") from None
        if kind in ("nmpc", "steady"):
            rows.append(Row(group, kind, kind, None, g.get("penalty"), mpc))
            continue
        patterns = g.get("checkpoints") or []
        files = sorted({f for p in patterns for f in glob.glob(str(p))}, key=_seed_order)
        if not files:
            raise ConfigError(f"{where}: group {group}: no checkpoint matches {patterns}")
        rows += [Row(group, pathlib.Path(f).parent.name, kind, f, g.get("penalty"), mpc) for f in files]
    return Grid(str(data.get("name", "robustness")), str(data.get("window", "test")), int(data.get("noise_seed", 0)),
                cases, rows, str(data["figure"]) if data.get("figure") else None, noise_seeds, case_groups)


def row_spec(grid: Grid, row: Row) -> dict:
    """What makes a row's results what they are: its controller file's content, settings, the cases, the window,
    the noise seed."""
    sha = hashlib.sha256(pathlib.Path(row.checkpoint).read_bytes()).hexdigest() if row.checkpoint else None
    return {"controller": row.controller, "checkpoint": row.checkpoint, "checkpoint_sha256": sha,
            "penalty": row.penalty, "mpc": row.mpc, "window": grid.window, "noise_seed": grid.noise_seed,
            "cases": [_case_spec(c) for c in grid.cases]}


def _case_spec(case: PlantCase) -> dict:
    """A case as its row's spec records it (without a noise_seed of its own, as before noise_seeds existed)."""
    spec = dataclasses.asdict(case)
    if spec["noise_seed"] is None:
        del spec["noise_seed"]
    return spec


def _read_matching(path: pathlib.Path, wanted: dict, row: Row) -> dict:
    """A stored row or case file; one made with other settings than `wanted` is refused, naming what differs."""
    stored = json.loads(path.read_text())
    spec = stored.get("spec", {})
    diff = [k for k in wanted if spec.get(k) != wanted[k]] + sorted(set(spec) - set(wanted))
    if diff:
        raise SystemExit(f"robustness: {path} was made with other {', '.join(diff)}; remove it (or give another "
                         f"--results-dir) to evaluate {row.name} anew")
    return stored


def done_rows(grid: Grid, results: pathlib.Path) -> dict[str, dict]:
    """The rows already evaluated with these settings; a row made with others is refused by name."""
    done = {}
    for row in grid.rows:
        path = results / row.group / f"{row.run}.json"
        if path.is_file():
            done[row.name] = _read_matching(path, row_spec(grid, row), row)
    return done


# controllers slow enough (one IPOPT solve per case and hour) to be evaluated, and kept, one case at a time
CASE_BY_CASE = ("nmpc",)


def cases_dir(results: pathlib.Path, row: Row) -> pathlib.Path:
    """Where a row evaluated case by case keeps its finished cases until the row is whole."""
    return results / row.group / f"{row.run}.cases"


def done_cases(grid: Grid, row: Row, results: pathlib.Path) -> dict[str, dict]:
    """The finished cases of a row evaluated case by case; one made with other settings is refused by name."""
    done, wanted = {}, row_spec(grid, row)
    for case in grid.cases:
        path = cases_dir(results, row) / f"{case_file(case.name)}.json"
        if path.is_file():
            done[case.name] = _read_matching(path, wanted, row)["metrics"]
    return done


def _write_trajectory(path: pathlib.Path, trajectory: list[dict]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(trajectory[0]))  # (evaluate.columns of the controller's process)
        w.writeheader()
        w.writerows(trajectory)


def evaluate_row(grid: Grid, row: Row, prices, runs: pathlib.Path, results: pathlib.Path) -> dict:
    """{case: metrics} of a row: all cases in one batch, or (CASE_BY_CASE) one case after the other, each kept as
    it finishes, so that an interrupted row goes on from its last finished case."""
    out = runs / row.group / row.run
    settings = dict(penalty=row.penalty, mpc_overrides=row.mpc or None, noise_seed=grid.noise_seed, progress=True)
    if row.controller not in CASE_BY_CASE:
        batch = evaluate_cases(row.controller, prices, grid.cases, row.checkpoint, **settings)
        for case, (_, trajectory) in zip(grid.cases, batch):
            _write_trajectory(out / f"{case_file(case.name)}.csv", trajectory)
        return {case.name: metrics for case, (metrics, _) in zip(grid.cases, batch)}
    done, spec = done_cases(grid, row, results), row_spec(grid, row)
    for i, case in enumerate(grid.cases):
        if case.name in done:
            continue
        t0 = time.perf_counter()
        ((metrics, trajectory),) = evaluate_cases(row.controller, prices, grid.cases, row.checkpoint, only=[i],
                                                  **settings)
        _write_trajectory(out / f"{case_file(case.name)}.csv", trajectory)
        atomic_write_json({"spec": spec, "case": case.name, "metrics": metrics},
                          cases_dir(results, row) / f"{case_file(case.name)}.json", indent=1)
        done[case.name] = metrics
        print(f"  {row.name}, case {case.name}: {len(done)} of {len(grid.cases)} cases in "
              f"{time.perf_counter() - t0:.0f} s; cost {metrics['economic_cost']:.4f}, hours above 1e-3 "
              f"{metrics['violation_pct_gt_1e-3']:.2f} %", flush=True)
    return {case.name: done[case.name] for case in grid.cases}


def case_file(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.+-]+", "_", name)


@exit_on_interrupt("robustness", "the rows finished before it are kept; run it again to go on")
def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("grid_file")
    p.add_argument("--prices", default="auto")
    p.add_argument("--results-dir", type=pathlib.Path, default=None, help="default results/<grid name>")
    p.add_argument("--runs-dir", type=pathlib.Path, default=None, help="default runs/<grid name> (trajectories)")
    p.add_argument("--only", nargs="+", default=None, metavar="GROUP", help="evaluate only these groups")
    p.add_argument("--report", action="store_true", help="write the table and the figure only")
    p.add_argument("--figure", type=pathlib.Path, default=None,
                   help="default: the grid file's figure, else <results-dir>/figure.png")
    p.add_argument("--dry-run", action="store_true", help="list the rows and their state, evaluate nothing")
    a = p.parse_intermixed_args(argv)
    try:
        grid = load_grid(a.grid_file)
    except (ConfigError, FileNotFoundError) as e:
        sys.exit(f"robustness: {e}")
    results = a.results_dir or pathlib.Path("results") / grid.name
    runs = a.runs_dir or pathlib.Path("runs") / grid.name
    if a.only:
        unknown = sorted(set(a.only) - {r.group for r in grid.rows})
        if unknown:
            sys.exit(f"robustness: unknown group(s) {', '.join(unknown)}")
    todo_rows = [r for r in grid.rows if not a.only or r.group in a.only]
    done = done_rows(grid, results)
    todo = [r for r in todo_rows if r.name not in done]
    print(f"robustness: {len(grid.rows)} rows x {len(grid.cases)} cases; {len(done)} done, {len(todo)} to evaluate"
          + (f" (groups {', '.join(a.only)})" if a.only else ""))
    if a.dry_run:
        for r in grid.rows:
            partial = len(done_cases(grid, r, results)) if r.controller in CASE_BY_CASE and r.name not in done else 0
            state = "done" if r.name in done else "to evaluate" + (
                f" ({partial} of {len(grid.cases)} cases done)" if partial else "")
            print(f"  {r.name:45s} {state}")
        return
    if not a.report:
        try:
            prices = resolve_prices(a.prices, grid.window)
        except (FileNotFoundError, ValueError, PriceDataError) as e:
            sys.exit(f"robustness: {e}")
        for i, row in enumerate(todo, 1):
            t0 = time.perf_counter()
            try:
                cases = evaluate_row(grid, row, prices, runs, results)
            except (FileNotFoundError, ValueError, TypeError) as e:
                sys.exit(f"robustness: {row.name}: {e}")
            record = {"group": row.group, "run": row.run, "spec": row_spec(grid, row), "prices": prices.source,
                      "prices_sha256": prices.sha256, "cases": cases}
            atomic_write_json(record, results / row.group / f"{row.run}.json", indent=1)
            shutil.rmtree(cases_dir(results, row), ignore_errors=True)  # the row holds its cases now
            done[row.name] = record
            worst = max(cases.values(), key=lambda m: m["violation_pct_gt_1e-3"])
            print(f"[{i}/{len(todo)}] {row.name}: {len(cases)} plants in {time.perf_counter() - t0:.0f} s; nominal "
                  f"cost {cases[grid.cases[0].name]['economic_cost']:.4f}; most hours above 1e-3: "
                  f"{worst['violation_pct_gt_1e-3']:.2f} % ({worst.get('case', grid.cases[0].name)})", flush=True)
    write_report(grid.name, grid.case_groups, [r.group for r in grid.rows],
                 [done[r.name] for r in grid.rows if r.name in done], results,
                 a.figure or (pathlib.Path(grid.figure) if grid.figure else results / "figure.png"), grid.window,
                 a.grid_file)
