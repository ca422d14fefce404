"""Choose a back-off of the MPC's predicted c (and T) bounds for trained controllers, on training prices only.

    python training/backoff.py results/table1/shac_seed* [--values 0 0.01 0.02 0.05 0.1] [--weeks 26]
        [--controller validated|selected] [--penalty exact|quadratic] [--variable NAME|states|NAME_lower]
        [--windows START..END ...] [--mpc KEY=VALUE ...] [--jobs N] [--json results/backoff/validation.json]

What is left of the SHAC controllers' violations on the test episode are isolated hours of c outside its bounds
by more than 1e-3 of the range: the Koopman model's prediction error. A back-off keeps the predicted c a share
`backoff` of its half-range inside the bounds (`mpc.backoff_c`), trading a little cost for a margin. Each run's
controller is replayed deterministically on `weeks` weeks of the training window, evenly spaced (more than the
trainers' 8 validation weeks, since such hours are rare), with every back-off; the table gives the mean over the
runs of the economic cost and of the shares of hours violating at all and by more than 1e-3 of the range.
`--variable S` backs off the planned storage instead (`mpc.backoff_S`, a share of its 3-hour half-range): the
storage model is exact, so what it removes are the QP's planned dips below empty, not prediction errors.
`--windows` replays training-price windows as single long episodes like the test episode (steady-state start,
empty storage) instead of weeks: weekly episodes start with the storage at U[1, 2] h and rarely run it empty.
`--variable` names any bounded variable of the run's process (the CSTR's c, T, S), `states` (alias `both`) all its
bounded states at once, NAME_lower the extra margin at a state's lower bound only (`mpc.backoff_c_lower_extra`).
The choice: the smallest back-off with no hour above 1e-3 in any run; if none has that, the one with the fewest
such hours (the lower cost breaks ties). With --json, each run's rows are kept in <json>.partial as it finishes: a
killed call, made again with the same arguments, goes on from them. `--jobs N` replays N runs at once, each
in its own process (the rows are the same). The test window is never used: evaluate the
choice on it with `python training/evaluate.py --controller shac --checkpoint RUN/validated.pt --penalty exact --mpc backoff_c=X`.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing
import pathlib
import statistics
import sys

import numpy as np
import torch
import yaml

from training.common.checkpoint import atomic_write_json
from training.evaluation.evaluate import evaluate, parse_settings, with_settings
from training.evaluation.nmpc import NMPCBatch, NMPCConfig
from training.evaluation.rollout import controller_kind, load_controller, run_episode
from training.evaluation.validation import held_out_starts
from training.mpc import MPCConfig
from training.mpc.problem import layout_of
from warp_cstr import CSTREnv, EnvConfig
from warp_cstr.config import from_dict
from warp_cstr.interrupt import exit_on_interrupt
from warp_cstr.prices import PriceDataError, resolve_prices, resolve_window
from warp_cstr.processes import get_process


def bound_fields(variable: str, process: str = "cstr") -> tuple[str, ...]:
    """The MPC margins (flat keys) that `--variable` backs off, for a process: a bounded variable's name
    (backoff_<name>), "states" or "both" (every bounded state), or <state>_lower (backoff_<state>_lower_extra)."""
    layout = layout_of(get_process(process))
    if variable in ("states", "both"):
        return tuple(f"backoff_{n}" for n in layout.output_names)
    if variable in layout.bounded_names:
        return (f"backoff_{variable}",)
    if variable.endswith("_lower") and variable[:-len("_lower")] in layout.output_names:
        return (f"backoff_{variable[:-len('_lower')]}_lower_extra",)
    known = [*layout.bounded_names, "states", *(f"{n}_lower" for n in layout.output_names)]
    raise ValueError(f"--variable {variable}: not a bounded variable of process {layout.process}; choose from "
                     f"{', '.join(known)}")


NMPC_RUN = pathlib.Path("nmpc")  # the positional `nmpc`: the true-model NMPC (issue 38), with no run directory


def run_files(run_dir: pathlib.Path, controller: str, process: str = "cstr"
              ) -> tuple[pathlib.Path | None, dict, EnvConfig]:
    """The run's controller checkpoint, its resolved config and its environment's config (on the CPU); for the NMPC
    (`nmpc`) no checkpoint, the default config and prices of `process`; for an SI run (model.pt, no selection) its
    Koopman-SI model, the default config of its process."""
    if run_dir == NMPC_RUN:
        return None, {}, EnvConfig(process=process)
    path = run_dir / f"{controller}.pt"
    if not path.is_file() and (run_dir / "model.pt").is_file() and not (run_dir / "selected.pt").is_file():
        config_file = run_dir / "config.yaml"
        si_cfg = yaml.safe_load(config_file.read_text()) if config_file.is_file() else {}
        return run_dir / "model.pt", {}, EnvConfig(process=si_cfg.get("process", "cstr"))
    if not path.is_file():
        raise FileNotFoundError(f"{path} not found (a SHAC or PPO run directory holds selected.pt and validated.pt, "
                                "an SI run's model.pt)")
    if controller_kind(path) == "mlp_policy":
        raise ValueError(f"{path} is an MLP policy (policy=mlp): it has no MPC, so there are no bounds to narrow "
                         "and no margins to choose")
    config_file = run_dir / "config.yaml"
    run_cfg = yaml.safe_load(config_file.read_text()) if config_file.is_file() else {}
    return path, run_cfg, dataclasses.replace(from_dict(EnvConfig, run_cfg.get("env", {})), device="cpu")


def replay(run_dir: pathlib.Path, values: list[float], weeks: int, controller: str, penalty: str | None,
           variable: str, log=print, settings: dict | None = None, process: str = "cstr") -> list[dict]:
    """The run's controller on `weeks` training-price weeks with each back-off: one metrics dict per value
    (`process`: the NMPC's)."""
    path, run_cfg, env_cfg = run_files(run_dir, controller, process)
    prices = resolve_prices(run_cfg.get("prices", "auto"), "train", horizon=env_cfg.horizon_hours)
    if path is None:  # the NMPC: one controller per week, the margins and settings as its own
        model, mpc = None, None
    else:
        model, mpc = load_controller(path)
        mpc = mpc if mpc is not None else from_dict(MPCConfig, run_cfg.get("mpc", {}))
        if penalty is not None:
            mpc = dataclasses.replace(mpc, penalty=penalty)
        mpc = with_settings(mpc, settings)
    starts = held_out_starts(prices.n_hours, env_cfg.episode_length, weeks, env_cfg.horizon_hours)
    out = []
    for value in values:
        margins = {f: value for f in bound_fields(variable, env_cfg.process)}
        env = CSTREnv(weeks, prices, env_cfg, mode="validate", starts=starts)
        env.reset()
        with torch.no_grad():
            if model is None:
                nmpc = NMPCConfig(penalty=penalty or "quadratic",
                                  **MPCConfig.fold_keys({**(settings or {}), **margins}))
                stats = run_episode(env, NMPCBatch(weeks, nmpc, env_cfg.process))
            else:
                stats = run_episode(env, model, dataclasses.replace(mpc, **margins))
        stats.update({"run": run_dir.name, "backoff": value, "settings": dict(settings or {})})
        log(f"  {run_dir.name} backoff {value:g}: cost {stats['economic_cost']:.4f}, violations "
            f"{stats['violation_pct']:.2f} % (> 1e-3: {stats['violation_pct_gt_1e-3']:.2f} %)")
        out.append(stats)
    return out


def replay_windows(run_dir: pathlib.Path, values: list[float], windows: list[str], controller: str,
                   penalty: str | None, variable: str, log=print, settings: dict | None = None,
                   process: str = "cstr") -> list[dict]:
    """The run's controller on each training-price window as one test-style episode (steady-state start, empty
    storage, the whole window: what the test episode is, on other prices) with each back-off."""
    path, run_cfg, env_cfg = run_files(run_dir, controller, process)
    train_start, train_end = resolve_window("train")
    test_start = resolve_window("test")[0]
    algorithm = load_controller(path)[0].extra.get("algorithm") if path is not None else "nmpc"
    kind = algorithm if algorithm in ("shac", "ppo", "nmpc") else "si"  # evaluate's controller of that checkpoint
    out = []
    for window in windows:
        start, end = resolve_window(window)
        if start < train_start or end > train_end:
            raise ValueError(f"window {window} is not inside the training window ({train_start} .. {train_end}): "
                             "a back-off is chosen on training prices only")
        ahead = env_cfg.horizon_hours  # the run's known prices (SPEC 2's 9)
        if end + np.timedelta64(ahead, "h") >= test_start:
            raise ValueError(f"window {window}: the {ahead}-hour price look-ahead of its last hours reaches "
                             f"the test window ({test_start} on); a back-off is chosen on training prices only, so "
                             f"end it by {test_start - np.timedelta64(ahead + 1, 'h')}")
        prices = resolve_prices(run_cfg.get("prices", "auto"), window, horizon=ahead)
        for value in values:
            overrides = {**(settings or {}), **{f: value for f in bound_fields(variable, env_cfg.process)}}
            stats, _ = evaluate(kind, prices, str(path) if path is not None else None, env_cfg, penalty,
                                mpc_overrides=overrides)
            stats.update({"run": run_dir.name, "backoff": value, "window": window, "settings": dict(settings or {})})
            log(f"  {run_dir.name} {window} backoff {value:g}: cost {stats['economic_cost']:.4f}, violations "
                f"{stats['violation_pct']:.2f} % (> 1e-3: {stats['violation_pct_gt_1e-3']:.2f} %)")
            out.append(stats)
    return out


def choose(rows: list[dict]) -> float:
    """The smallest back-off without an hour above 1e-3 in any run, else the one with the fewest (cost breaks ties)."""
    by_value: dict[float, list[dict]] = {}
    for r in rows:
        by_value.setdefault(r["backoff"], []).append(r)
    clean = sorted(v for v, rs in by_value.items() if all(r["violation_pct_gt_1e-3"] == 0 for r in rs))
    if clean:
        return clean[0]
    return min(by_value, key=lambda v: (sum(r["violation_pct_gt_1e-3"] for r in by_value[v]),
                                        sum(r["economic_cost"] for r in by_value[v])))


def replay_run(task: tuple[pathlib.Path, dict, int]) -> tuple[pathlib.Path, list[dict]]:
    """One run's rows for a back-off's `spec` (main's settings), with `threads` torch threads: a task of
    replayed_runs, so a top-level function (a spawned worker process imports it)."""
    run_dir, spec, threads = task
    torch.set_num_threads(threads)
    common = dict(settings=spec["settings"], process=spec["process"])
    if spec["windows"]:
        return run_dir, replay_windows(run_dir, spec["values"], spec["windows"], spec["controller"], spec["penalty"],
                                       spec["variable"], **common)
    return run_dir, replay(run_dir, spec["values"], spec["weeks"], spec["controller"], spec["penalty"],
                           spec["variable"], **common)


def replayed_runs(tasks: list, jobs: int):
    """replay_run's results as the runs finish: in this process one after another (jobs 1), else in `jobs` spawned
    processes (the runs are independent; each one's rows are the same as in one process). The workers are
    stopped with this process's interrupt, so a kill leaves only the runs finished before it."""
    if jobs == 1 or len(tasks) <= 1:
        yield from map(replay_run, tasks)
        return
    # spawn, not fork: Warp and torch's thread pools do not survive a fork
    with multiprocessing.get_context("spawn").Pool(min(jobs, len(tasks))) as pool:  # exit: terminate()
        yield from pool.imap_unordered(replay_run, tasks)


def partial_file(out: pathlib.Path) -> pathlib.Path:
    """Where a run with --json keeps the runs it finished, so that a killed one goes on from them."""
    return out.with_name(out.name + ".partial")


def finished_runs(partial: pathlib.Path, spec: dict) -> dict[str, list[dict]]:
    """The rows of the runs finished before (by run directory) from `partial`, if it was written with the same
    settings; other settings are refused by name (their rows would not be comparable)."""
    if not partial.is_file():
        return {}
    try:
        saved = json.loads(partial.read_text())
        saved_spec, runs = saved["spec"], saved["runs"]
    except (ValueError, KeyError, TypeError) as e:
        raise ValueError(f"{partial} is not a back-off's progress file ({e}); remove it to start again") from None
    differ = [k for k in sorted(set(spec) | set(saved_spec)) if spec.get(k) != saved_spec.get(k)]
    if differ:
        what = ", ".join(f"{k}: {saved_spec.get(k)!r}, now {spec.get(k)!r}" for k in differ)
        raise ValueError(f"{partial} holds the runs of other settings ({what}); give another --json or remove it")
    return runs


def table(rows: list[dict]) -> str:
    values = sorted({r["backoff"] for r in rows})
    lines = ["| back-off | runs | economic cost | viols. [%] | > 1e-4 [%] | > 1e-3 [%] |", "|---|---|---|---|---|---|"]
    for v in values:
        rs = [r for r in rows if r["backoff"] == v]
        mean = lambda k: statistics.fmean(r[k] for r in rs)  # noqa: E731
        lines.append(f"| {v:g} | {len(rs)} | {mean('economic_cost'):.4f} | {mean('violation_pct'):.2f} | "
                     f"{mean('violation_pct_gt_1e-4'):.2f} | {mean('violation_pct_gt_1e-3'):.3f} |")
    return "\n".join(lines)


@exit_on_interrupt("backoff", "with --json, the runs it finished are kept in <json>.partial: run it again to go "
                              "on from them")
def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+", type=pathlib.Path, help="run directories (with selected.pt, validated.pt; an "
                   "SI run's with model.pt), or nmpc: the true-model NMPC")
    p.add_argument("--process", default="cstr", help="the NMPC's process (a run's own is read from its files)")
    p.add_argument("--values", type=float, nargs="+", default=[0.0, 0.01, 0.02, 0.05, 0.1])
    p.add_argument("--weeks", type=int, default=26, help="weeks of the training window, evenly spaced")
    p.add_argument("--windows", nargs="+", default=None, metavar="START..END",
                   help="instead of weeks: training-price windows, each replayed as one episode like the test "
                        "episode (e.g. 2017-03-27T00..2017-10-01T23, the test's season a year before)")
    p.add_argument("--controller", choices=("validated", "selected"), default="validated")
    p.add_argument("--penalty", choices=("quadratic", "exact"), default="exact")
    p.add_argument("--variable", default=None, help="which predicted bounds back off: a bounded variable of the "
                   "process (the CSTR's c, T, S), states (all bounded states; alias both) or STATE_lower (the extra "
                   "margin at its lower bound); default: the process's first bounded state (the CSTR's c)")
    p.add_argument("--mpc", nargs="+", default=[], metavar="KEY=VALUE",
                   help="further MPC settings for every value, e.g. storage_weight=10")
    p.add_argument("--threads", type=int, default=1, help="torch threads of each replay")
    p.add_argument("--jobs", type=int, default=1, help="runs replayed at once, each in its own process (on 2 cores: "
                   "--jobs 2 with --threads 1)")
    p.add_argument("--json", type=pathlib.Path, default=None)
    a = p.parse_intermixed_args(argv)
    torch.set_num_threads(a.threads)
    if any(not 0.0 <= v < 1.0 for v in a.values):
        sys.exit(f"backoff: --values must lie in [0, 1), got {a.values}")
    if a.jobs < 1:
        sys.exit(f"backoff: --jobs must be at least 1, got {a.jobs}")
    try:
        settings = parse_settings(a.mpc)
        if a.variable is None:  # the first run's process's first bounded state (the CSTR's c)
            a.variable = layout_of(get_process(run_files(a.runs[0], a.controller, a.process)[2].process)
                                   ).output_names[0]
        # what makes two runs' rows comparable: a progress file of other settings is refused
        spec = {"variable": a.variable, "values": a.values, "controller": a.controller, "penalty": a.penalty,
                "weeks": None if a.windows else a.weeks, "windows": a.windows, "settings": settings,
                "process": a.process}
        partial = partial_file(a.json) if a.json else None
        done = finished_runs(partial, spec) if partial else {}
        if done:
            print(f"backoff: going on from {partial}: {sum(str(r) in done for r in a.runs)} of {len(a.runs)} runs "
                  "finished before")
        todo = [run_dir for run_dir in a.runs if str(run_dir) not in done]
        tasks = [(run_dir, spec, a.threads) for run_dir in todo]
        for run_dir, run_rows in replayed_runs(tasks, a.jobs):
            done[str(run_dir)] = run_rows
            if partial:
                atomic_write_json({"spec": spec, "runs": done}, partial)
        rows = [r for run_dir in a.runs for r in done[str(run_dir)]]
    except (FileNotFoundError, ValueError, PriceDataError) as e:
        sys.exit(f"backoff: {e}")
    chosen = choose(rows)
    print(table(rows))
    where = f"{len(a.windows)} training-price episodes" if a.windows else f"{a.weeks} weeks of training prices"
    print(f"chosen back-off of {a.variable}: {chosen:g} (on {where}, {len(a.runs)} runs)")
    if a.json:
        atomic_write_json({"variable": a.variable, "controller": a.controller, "penalty": a.penalty,
                           "weeks": a.weeks, "windows": a.windows, "settings": settings, "chosen": chosen,
                           "rows": rows}, a.json)
        partial.unlink(missing_ok=True)
        print(f"wrote {a.json}")


if __name__ == "__main__":
    main()
