"""Sweeps: many seeds and configurations as one resumable command, each run a Ray task (docs/sweeps.md).

    python training/sweep.py configs/sweeps/NAME.yaml [--address ADDRESS] [--max-parallel N] [--dry-run]

A sweep file names groups of runs (an algorithm, seeds, fixed overrides and a grid of overrides whose every point
is a configuration of its own) and what to evaluate afterwards. Each run trains through the training script's
own `train` (`training/shac.py`, `training/ppo.py`, `training/sysid.py`), then evaluates its selected controller
on the test window (`training/evaluate.py`, optionally also with the exact slack penalty) and on the training
distribution (`training/rollout.py`). Everything lands under runs/sweeps/<sweep>/<run>/; a finished run's small
artifacts (its controller, config, metrics and learning curve) go to results/<sweep>/<run>/, which git keeps:
a run found there counts as finished, also on a fresh machine without runs/.

Without --address a local Ray instance is started (the command works on a laptop); with it the sweep joins a
running Ray cluster (`ray start --head` on one machine, `ray start --address HEAD:6379` on the others).
Started again, a sweep skips finished runs and resumes unfinished ones from their checkpoints; a run whose
configuration changed under the same name is refused. At the end it prints the summary of training/report.py.
"""
from __future__ import annotations

import argparse
import contextlib
import dataclasses
import functools
import hashlib
import io
import itertools
import json
import os
import pathlib
import re
import shutil
import sys
import time
import traceback
from typing import Any, Optional

import ray
import torch
import yaml

from training.agents import ppo, shac
from training.agents.ppo import PPOConfig
from training.agents.shac import SHACConfig
from training.common.checkpoint import has_checkpoint, intact
from training.common.run_config import RunConfig, default_init_model, load_run
from training.evaluation.evaluate import default_label, evaluate, write_outputs
from training.evaluation.rollout import evaluate_file
from training.identification import sysid
from training.identification.sysid import SysIdConfig, make_default_model
from training.reporting import report
from training.reporting.curves import read_scalar
from warp_cstr.config import ConfigError, from_dict, load_config, to_dict
from warp_cstr.interrupt import handlers_kept, sigterm_as_interrupt
from warp_cstr.prices import resolve_prices

ALGORITHMS = ("sysid", "shac", "ppo")
# In a run directory and in its results folder: what the run is (and, in the results folder, that it finished).
RUN_INFO = "sweep_run.json"
# A run's small artifacts, copied to the results folder once it finished (paths relative to the run directory).
ARTIFACTS = ("config.yaml", "selected.pt", "selected.json", "validated.pt", "validated.json", "model.pt", "seeds.json",
             "metrics.json", "curve.json", "rollout.json")
# The keys of SysIdConfig that say where and how fast it runs, not what it computes (SHAC and PPO keep theirs in
# RunConfig).
SYSID_EXECUTION_KEYS = ("name", "out_dir", "threads")


# --- the sweep file --------------------------------------------------------------------------------------------

@dataclasses.dataclass
class Evaluation:
    test: bool = True  # the selected controller on `window` (evaluate.py); off for tuning on training prices
    window: str = "test"  # evaluate.py's window for the selected controller
    exact: bool = False  # also run it with the exact slack penalty M (s + s^2) (evaluate.py --penalty exact)
    rollout: bool = True  # the training distribution (rollout.py)
    rollout_envs: int = 64
    rollout_seed: int = 12345
    prices: Optional[str] = "auto"  # price CSV; auto: $WARP_CSTR_PRICE_FILE or the fetched file, else synthetic


@dataclasses.dataclass
class Group:
    name: str  # the configuration's name (report rows); grid points add _KEY-VALUE
    algorithm: str
    seeds: Any = 1  # n (seeds 0 .. n-1) or a list of seeds
    overrides: list = dataclasses.field(default_factory=list)  # KEY=VALUE, as the training scripts take them
    grid: dict = dataclasses.field(default_factory=dict)  # KEY: [values]; every combination is a configuration
    # MPC margins for the test evaluation (mpc.backoff: {variable: margin}, chosen on training prices by
    # training/backoff.py's rule): each selection is also evaluated with the exact penalty and these margins
    # (eval_<window>[_validated]_exact_margins). An evaluation setting: it may be added after the runs have finished.
    margins: dict = dataclasses.field(default_factory=dict)


@dataclasses.dataclass
class Sweep:
    name: str
    groups: list
    evaluate: Evaluation = dataclasses.field(default_factory=Evaluation)
    threads: int = 1  # torch threads (and Ray CPUs) per run
    gpus: float = 0.0  # GPUs (or a fraction of one) per run; put the run there with env.device=cuda
    # the order runs start in: "file" (group by group), or "seed" (every configuration's first seed, then every
    # one's second, ...; a long sweep stopped part-way then has some seeds of every configuration)
    order: str = "file"


@dataclasses.dataclass
class Run:
    sweep: str
    name: str  # <config>_seed<k>
    config: str  # the configuration's name (the report's row)
    algorithm: str
    seed: int
    overrides: list
    margins: dict = dataclasses.field(default_factory=dict)  # the group's (evaluation only)


def load_sweep(path: str | pathlib.Path) -> Sweep:
    path = pathlib.Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"sweep file not found: {path}")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: not valid YAML: {e}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping with 'groups'")
    known = {f.name for f in dataclasses.fields(Sweep)}
    if set(data) - known:
        raise ConfigError(f"{path}: unknown key(s) {sorted(set(data) - known)} (known: {sorted(known)})")
    if not data.get("groups"):
        raise ConfigError(f"{path}: 'groups' must list at least one group of runs")
    groups = []
    for i, g in enumerate(data["groups"]):
        where = f"{path}: groups[{i}]"
        if not isinstance(g, dict) or set(g) - {f.name for f in dataclasses.fields(Group)}:
            raise ConfigError(f"{where}: expected keys name, algorithm, seeds, overrides, grid; got {g!r}")
        for key in ("name", "algorithm"):
            if key not in g:
                raise ConfigError(f"{where}: '{key}' is missing")
        group = Group(**g)
        if group.algorithm not in ALGORITHMS:
            raise ConfigError(f"{where}: algorithm must be one of {ALGORITHMS}, got {group.algorithm!r}")
        if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.+-]*", str(group.name)):
            raise ConfigError(f"{where}: name {group.name!r} must be letters, digits, '_', '.', '+', '-'")
        if isinstance(group.seeds, int) and not isinstance(group.seeds, bool):
            if group.seeds < 1:
                raise ConfigError(f"{where}: seeds must be >= 1 or a list")
        elif not (isinstance(group.seeds, list) and group.seeds and all(isinstance(s, int) for s in group.seeds)):
            raise ConfigError(f"{where}: seeds must be a count or a list of integers, got {group.seeds!r}")
        if not isinstance(group.overrides, list) or not all(isinstance(o, str) and "=" in o for o in group.overrides):
            raise ConfigError(f"{where}: overrides must be a list of KEY=VALUE strings")
        if not isinstance(group.grid, dict) or not all(isinstance(v, list) and v for v in group.grid.values()):
            raise ConfigError(f"{where}: grid must map keys to non-empty lists of values")
        if not isinstance(group.margins, dict) or not all(
                isinstance(k, str) and isinstance(v, (int, float)) and not isinstance(v, bool) and 0 <= v < 1
                for k, v in group.margins.items()):
            raise ConfigError(f"{where}: margins must map bounded variables to margins in [0, 1), e.g. "
                              f"{{c_B: 0.05, S: 0.05}}; got {group.margins!r}")
        if group.margins and "policy=mlp" in group.overrides:
            raise ConfigError(f"{where}: an MLP policy has no MPC, so no margins")
        groups.append(group)
    evaluation = data.get("evaluate") or {}
    if set(evaluation) - {f.name for f in dataclasses.fields(Evaluation)}:
        raise ConfigError(f"{path}: evaluate: unknown key(s) "
                          f"{sorted(set(evaluation) - {f.name for f in dataclasses.fields(Evaluation)})}")
    sweep = Sweep(name=str(data.get("name") or path.stem), groups=groups, evaluate=Evaluation(**evaluation),
                  threads=int(data.get("threads", 1)), gpus=float(data.get("gpus", 0.0)),
                  order=str(data.get("order", "file")))
    if sweep.threads < 1 or sweep.gpus < 0:
        raise ConfigError(f"{path}: threads must be >= 1 and gpus >= 0")
    if sweep.order not in ("file", "seed"):
        raise ConfigError(f"{path}: order must be 'file' or 'seed', got {sweep.order!r}")
    return sweep


def _value_name(value) -> str:
    return re.sub(r"[^A-Za-z0-9.+-]", "", str(value).replace("e-0", "e-").replace("e+0", "e"))


def expand(sweep: Sweep) -> list[Run]:
    """Every (configuration, seed) of the sweep as a run, in the sweep's order; names are unique."""
    runs, seen, rank = [], set(), []
    for g in sweep.groups:
        keys = list(g.grid)
        for point in itertools.product(*(g.grid[k] for k in keys)):
            config = g.name + "".join(f"_{k.split('.')[-1]}-{_value_name(v)}" for k, v in zip(keys, point))
            grid_overrides = [f"{k}={json.dumps(v) if isinstance(v, (list, dict)) else v}" for k, v in zip(keys, point)]
            seeds = range(g.seeds) if isinstance(g.seeds, int) else g.seeds
            for k, seed in enumerate(seeds):
                rank.append(k)
                name = f"{config}_seed{seed}"
                if name in seen:
                    raise ConfigError(f"sweep {sweep.name}: two runs are named {name} (rename a group)")
                seen.add(name)
                runs.append(Run(sweep.name, name, config, g.algorithm, int(seed), g.overrides + grid_overrides,
                                dict(g.margins)))
    if sweep.order == "seed":  # (a stable sort: configurations keep the file's order within a seed)
        runs = [run for _, run in sorted(zip(rank, runs), key=lambda pair: pair[0])]
    return runs


# --- one run ---------------------------------------------------------------------------------------------------

CONFIGS = {"shac": SHACConfig, "ppo": PPOConfig, "sysid": SysIdConfig}
TRAINERS = {"shac": shac.train, "ppo": ppo.train}


def config_class(algorithm: str):
    return CONFIGS[algorithm]


def resolve(run: Run, sweep: Sweep, runs_root: pathlib.Path) -> tuple[Optional[RunConfig], Any]:
    """(run settings, config) of the run, as its training script would resolve them (SI has no RunConfig: its
    SysIdConfig holds its name, folder and threads)."""
    seed_key = "first_seed" if run.algorithm == "sysid" else "seed"
    extra = [f"{seed_key}={run.seed}", f"threads={sweep.threads}", f"out_dir={runs_root / run.sweep}",
             f"name={run.name}"]
    if run.algorithm == "sysid" and not any(o.startswith("num_seeds=") for o in run.overrides):
        extra.append("num_seeds=1")  # one model per run, unless the group trains several (the best is kept)
    try:
        if run.algorithm == "sysid":
            return None, load_config(SysIdConfig, None, run.overrides + extra)
        return load_run(config_class(run.algorithm), None, run.overrides + extra)
    except (ConfigError, ValueError) as e:
        raise ConfigError(f"run {run.name}: {e}") from None


def identity(rc: Optional[RunConfig], cfg, sweep: Sweep, init_model: Optional[bytes]) -> dict:
    """What makes two runs the same computation: the config without where and how fast it runs (with the run's
    price setting, which the records keep beside the algorithm's keys), the prices that setting gives here, the
    evaluation, and the initial model's content."""
    config = to_dict(cfg) if rc is None else {**to_dict(cfg), "prices": rc.prices}
    prices = {} if rc is None else {"prices_used": price_provenance(rc.prices)}
    return {"config": {k: v for k, v in config.items() if rc is not None or k not in SYSID_EXECUTION_KEYS}, **prices,
            "evaluate": dataclasses.asdict(sweep.evaluate),
            "init_model_sha256": hashlib.sha256(init_model).hexdigest() if init_model is not None else None}


@functools.lru_cache(maxsize=8)
def price_provenance(spec: Optional[str]) -> str:
    """What a run's `prices` setting gives on this machine (sha256:<file hash> or synthetic(seed=0)); a file that
    cannot be read is left to fail its runs, each with the reason in its log."""
    try:
        return resolve_prices(spec, "train", log=lambda *_: None).provenance
    except (FileNotFoundError, ValueError) as e:  # (PriceDataError is a ValueError)
        return f"unreadable ({e})"


def differences(a: dict, b: dict, prefix: str = "", defaults: Optional[dict] = None) -> list[str]:
    """The keys where a (stored) and b (wanted) differ, as 'key: old -> new'. A key that a lacks and b holds at
    its value in `defaults` is no difference: a field added to a config after the run was made, at the default
    under which the run was in fact made (so adding a field does not invalidate every finished run)."""
    keys = sorted(set(a) | set(b))
    out = []
    for k in keys:
        va, vb = a.get(k), b.get(k)
        default = (defaults or {}).get(k, _NO_DEFAULT)
        if isinstance(va, dict) and isinstance(vb, dict):
            out += differences(va, vb, f"{prefix}{k}.", default if isinstance(default, dict) else None)
        elif k not in a and k in b and default == vb:
            continue
        elif va != vb:
            out.append(f"{prefix}{k}: {va!r} -> {vb!r}")
    return out


_NO_DEFAULT = object()


class _Tee(io.TextIOBase):
    """A run's log file, and progress reports to the sweep's board from the training scripts' lines."""

    PROGRESS = re.compile(r"^\[\s*(\d+)/(\d+)\]")

    def __init__(self, f, report):
        self.f, self.report = f, report

    def write(self, text: str) -> int:
        self.f.write(text)
        self.f.flush()
        for line in text.splitlines():
            m = self.PROGRESS.match(line)
            if m:
                self.report(iteration=int(m.group(1)), total=int(m.group(2)))
        return len(text)


def execute(run: Run, sweep: Sweep, runs_root: str, init_model: Optional[bytes] = None,
            board=None, parked: Optional[dict[str, bytes]] = None) -> dict[str, bytes]:
    """Train, evaluate and summarise one run in this process; returns its small artifacts {path: content}. The
    body of the sweep's Ray task (also callable without Ray). `init_model` is the content of the run's initial
    model, which travels with the task, so that a cluster's machines need no copy of it; `parked` the files of an
    unfinished run parked in the repository (`--park`), laid into a run folder that has no checkpoint of its own."""
    runs_root = pathlib.Path(runs_root)
    rc, cfg = resolve(run, sweep, runs_root)
    run_dir = runs_root / run.sweep / run.name
    run_dir.mkdir(parents=True, exist_ok=True)
    if parked and not has_checkpoint(run_dir / "checkpoint.pt"):
        for rel, data in parked.items():
            (run_dir / rel).write_bytes(data)
    if init_model is not None:
        init_path = run_dir / "init_model.pt"
        if not init_path.is_file() or init_path.read_bytes() != init_model:
            init_path.write_bytes(init_model)
        rc = dataclasses.replace(rc, init_model=str(init_path), make_sysid_if_missing=False)

    def report(**kw):
        if board is not None:
            board.report.remote(run.name, **kw)

    info = {"sweep": run.sweep, "run": run.name, "config_name": run.config, "algorithm": run.algorithm,
            "seed": run.seed, "overrides": run.overrides, **identity(rc, cfg, sweep, init_model)}
    (run_dir / RUN_INFO).write_text(json.dumps(info, indent=2))
    torch.set_num_threads(sweep.threads)
    with open(run_dir / "log.txt", "a") as f:
        out = _Tee(f, report)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
            print(f"=== {time.strftime('%Y-%m-%d %H:%M:%S')} run {run.name} ({run.algorithm}, seed {run.seed}) "
                  f"on {os.uname().nodename}")
            try:
                report(phase="train")
                controller = _train(run, rc, cfg, run_dir)
                report(phase="evaluate")
                _evaluate(run, sweep, controller, run_dir, getattr(cfg, "policy", "koopman_mpc"))
                _write_curve(run, cfg, run_dir)
            except BaseException:
                traceback.print_exc()  # into the run's log, where the failure report points
                print(f"=== {time.strftime('%Y-%m-%d %H:%M:%S')} run {run.name} failed")
                raise
            print(f"=== {time.strftime('%Y-%m-%d %H:%M:%S')} run {run.name} finished")
    report(phase="done")
    return collect_artifacts(run_dir)



def _train(run: Run, rc: Optional[RunConfig], cfg, run_dir: pathlib.Path) -> pathlib.Path:
    """Train (or resume, or find finished) the run; returns its controller file."""
    if run.algorithm == "sysid":
        if not (run_dir / "model.pt").is_file():  # (SI is not resumable; a lost run starts over)
            sysid.run(cfg, log=print)
        return run_dir / "model.pt"
    resume = has_checkpoint(run_dir / "checkpoint.pt")
    if resume:
        print(f"resuming from {run_dir}/checkpoint.pt")
    TRAINERS[run.algorithm](cfg, run_dir, run=rc, resume=resume, log=print)
    return run_dir / "selected.pt"


def test_evaluations(run: Run, sweep: Sweep, policy: str, selection: str) -> list[tuple[str, Optional[str], dict]]:
    """(folder, penalty, margins) of each test evaluation of one selection ("" or "_validated"): the paper's
    penalty, the exact one (evaluate.exact), the exact one with the group's margins. (An MLP policy has no MPC, so
    no slack penalty to make exact: its one evaluation stands for all.)"""
    base = f"eval_{_value_name(sweep.evaluate.window)}{selection}"
    if policy == "mlp":
        return [(base, None, {})]
    rows = [(base, None, {})] + ([(f"{base}_exact", "exact", {})] if sweep.evaluate.exact else [])
    return rows + ([(f"{base}_exact_margins", "exact", dict(run.margins))] if run.margins else [])


def missing_evaluations(run: Run, sweep: Sweep, results_dir: pathlib.Path) -> list[str]:
    """The test evaluations a finished run (its results folder) lacks under the sweep's present settings."""
    if not sweep.evaluate.test:
        return []
    policy = "mlp" if "policy=mlp" in run.overrides else "koopman_mpc"
    names = {"": "model.pt" if run.algorithm == "sysid" else "selected.pt", "_validated": "validated.pt"}
    return [name for selection, file in names.items() if (results_dir / file).is_file()
            for name, _, _ in test_evaluations(run, sweep, policy, selection)
            if not (results_dir / name / "metrics.json").is_file()]


def evaluate_finished(run: Run, sweep: Sweep, runs_root: str, results_dir: str) -> dict[str, bytes]:
    """The missing test evaluations of a finished run, from its committed controllers (a Ray task of its own; the
    training is not touched); returns their metrics {path: content} for the results folder."""
    results_dir, run_dir = pathlib.Path(results_dir), pathlib.Path(runs_root) / run.sweep / run.name
    run_dir.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(sweep.threads)
    controller = results_dir / ("model.pt" if run.algorithm == "sysid" else "selected.pt")
    policy = "mlp" if "policy=mlp" in run.overrides else "koopman_mpc"
    with open(run_dir / "log.txt", "a") as f, contextlib.redirect_stdout(f), contextlib.redirect_stderr(f):
        print(f"=== {time.strftime('%Y-%m-%d %H:%M:%S')} evaluating finished run {run.name}: "
              f"{', '.join(missing_evaluations(run, sweep, results_dir))}")
        for file in ("selected.pt", "validated.pt", "model.pt"):  # the controllers where evaluate.py reads them
            if (results_dir / file).is_file() and not (run_dir / file).is_file():
                shutil.copyfile(results_dir / file, run_dir / file)
        test_only = dataclasses.replace(sweep, evaluate=dataclasses.replace(sweep.evaluate, rollout=False))
        _evaluate(run, test_only, run_dir / controller.name, run_dir, policy)
    return {name + "/metrics.json": (run_dir / name / "metrics.json").read_bytes()
            for name in missing_evaluations(run, sweep, results_dir) if (run_dir / name / "metrics.json").is_file()}


def _evaluate(run: Run, sweep: Sweep, controller: pathlib.Path, run_dir: pathlib.Path,
              policy: str = "koopman_mpc") -> None:
    ev = sweep.evaluate
    kind = "si" if run.algorithm == "sysid" else run.algorithm
    prices = resolve_prices(ev.prices, ev.window) if ev.test else None
    # both selections (SPEC 7): the paper's (selected.pt) and the validation's (validated.pt), where there is one
    controllers = {"": controller, "_validated": controller.with_name("validated.pt")}
    for selection, path in controllers.items() if ev.test else ():
        for out_name, penalty, margins in test_evaluations(run, sweep, policy, selection):
            out = run_dir / out_name
            if not path.is_file() or (out / "metrics.json").is_file():
                continue
            flat = {f"backoff_{name}": float(value) for name, value in margins.items()}
            metrics, rows = evaluate(kind, prices, str(path), penalty=penalty, progress=True, mpc_overrides=flat or None,
                                     label=default_label(kind, penalty, flat) if flat else None)
            write_outputs(out, metrics, rows)
            print(f"evaluated {path.name} on {ev.window}" + (" with the exact penalty" if penalty else "") +
                  (f" and the margins {margins}" if margins else "") +
                  f": economic cost {metrics['economic_cost']:.4f}, violations {metrics['violation_pct']:.2f} %")
    if ev.rollout and not (run_dir / "rollout.json").is_file():
        r = evaluate_file(controller, resolve_prices(ev.prices, "train"), num_envs=ev.rollout_envs,
                          seed=ev.rollout_seed, progress="rollout")
        (run_dir / "rollout.json").write_text(json.dumps(r, indent=2))


def _write_curve(run: Run, cfg, run_dir: pathlib.Path) -> None:
    """The learning curve (charts/avg_reward per actor update) as JSON."""
    if run.algorithm == "sysid":
        return
    steps, values = read_scalar(run_dir, "charts/avg_reward")
    if run.algorithm == "ppo":  # SB3 logs against environment steps
        steps = steps // cfg.rollout_steps
    (run_dir / "curve.json").write_text(json.dumps({"tag": "charts/avg_reward", "x": "update",
                                                    "steps": steps.tolist(), "values": values.tolist()}))


def collect_artifacts(run_dir: pathlib.Path) -> dict[str, bytes]:
    files = [run_dir / a for a in ARTIFACTS] + sorted(run_dir.glob("eval_*/metrics.json"))
    blobs = {str(p.relative_to(run_dir)): p.read_bytes() for p in files if p.is_file()}
    blobs[RUN_INFO] = (run_dir / RUN_INFO).read_bytes()
    return blobs


def add_results(results_dir: pathlib.Path, blobs: dict[str, bytes], sweep: Sweep) -> None:
    """A finished run's new test evaluations into its results folder (each file atomically), and its record's
    evaluation settings brought up to the sweep's (the training part is unchanged: check_identity)."""
    for rel, data in blobs.items():
        target = results_dir / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp = target.with_name(target.name + ".tmp")
        tmp.write_bytes(data)
        os.replace(tmp, target)
    info = json.loads((results_dir / RUN_INFO).read_text())
    info["evaluate"] = dataclasses.asdict(sweep.evaluate)
    info["evaluated"] = time.strftime("%Y-%m-%dT%H:%M:%S")
    tmp = results_dir / (RUN_INFO + ".tmp")
    tmp.write_text(json.dumps(info, indent=2))
    os.replace(tmp, results_dir / RUN_INFO)


def store_results(results_dir: pathlib.Path, blobs: dict[str, bytes]) -> None:
    """Write a finished run's artifacts; its RUN_INFO, marked finished, goes last, so that a run is counted as
    finished only once everything else is there."""
    tmp = results_dir.with_name(results_dir.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    for rel, data in blobs.items():
        if rel == RUN_INFO:
            continue
        (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp / rel).write_bytes(data)
    info = json.loads(blobs[RUN_INFO])
    info["finished"] = time.strftime("%Y-%m-%dT%H:%M:%S")
    tmp.mkdir(parents=True, exist_ok=True)
    (tmp / RUN_INFO).write_text(json.dumps(info, indent=2))
    shutil.rmtree(results_dir, ignore_errors=True)
    os.replace(tmp, results_dir)


# --- the driver ------------------------------------------------------------------------------------------------

@dataclasses.dataclass
class Paths:
    runs: pathlib.Path = pathlib.Path("runs/sweeps")  # run directories (git ignores runs/)
    results: pathlib.Path = pathlib.Path("results")  # finished runs' artifacts (committed)


def canonical_config(algorithm: str, config: dict) -> dict:
    """A run record's config as today's config class writes it (a setting whose spelling changed, such as the MPC
    margins of issue 36, backoff_c -> backoff: {c: ...}, compares by its meaning); as it is where it does not load."""
    run_keys = {k: config[k] for k in ("prices",) if k in config}
    try:
        loaded = from_dict(config_class(algorithm), {k: v for k, v in config.items() if k not in run_keys})
    except (ConfigError, ValueError):
        return config
    return {**to_dict(loaded), **run_keys}


# The evaluation settings that only add test evaluations (missing_evaluations): changing them changes no run.
TEST_EVALUATION_KEYS = ("test", "window", "exact")


def _training_part(key: str, value):
    """A record's entry without the test evaluation's settings (for comparing what a run computed)."""
    if key != "evaluate" or not isinstance(value, dict):
        return value
    return {k: v for k, v in value.items() if k not in TEST_EVALUATION_KEYS}


def check_identity(run: Run, want: dict, paths: Paths) -> Optional[str]:
    """'finished' if the run's results are there, None if not; raises if a run of that name was made with
    another configuration (in the results folder or the run directory)."""
    status = None
    defaults = {"config": to_dict(config_class(run.algorithm)())}  # of fields a run's record may lack
    for where in (paths.results / run.sweep / run.name / RUN_INFO, paths.runs / run.sweep / run.name / RUN_INFO,
                  parked_dir(paths, run.sweep, run.name) / RUN_INFO):
        if not where.is_file():
            continue
        have = json.loads(where.read_text())
        if "config" in have and run.algorithm != "sysid":
            have["config"] = canonical_config(run.algorithm, have["config"])
        committed = where.parent.parent.parent == paths.results
        # (records made before the prices' provenance was kept lack prices_used: nothing to compare there; the test
        # evaluation's settings are not the run's: a run trained first and tested later is the same run)
        diff = differences({k: _training_part(k, have[k]) for k in want if k in have},
                           {k: _training_part(k, v) for k, v in want.items() if k in have or k != "prices_used"},
                           defaults=defaults)
        if diff and all(d.startswith("prices_used:") for d in diff):
            raise ConfigError(f"run {run.name} of sweep {run.sweep} was made on other prices ({where}: "
                              f"{diff[0]}): continue the sweep where the same price file is found (`python -m "
                              "warp_cstr.fetch` gets the real prices; or set WARP_CSTR_PRICE_FILE), so that its "
                              "runs are not mixed across price sources")
        if diff:
            # a finished run's results are committed: they are never to be deleted to make way for another run
            remedy = ("Give the changed configuration a new group name (or sweep name); the finished run's results "
                      "stay as they are" if committed else
                      f"Give the changed configuration a new group name (or sweep name), or delete the unfinished "
                      f"run's folder {where.parent}")
            raise ConfigError(f"run {run.name} of sweep {run.sweep} was made with another configuration "
                              f"({where}): {'; '.join(diff[:5])}{' ...' if len(diff) > 5 else ''}. {remedy}")
        if committed and have.get("finished"):
            status = "finished"
    return status


def ensure_init_models(runs: list[tuple[Run, Optional[RunConfig], Any]], sweep: Sweep, paths: Paths, submit,
                       log=print) -> dict[str, bytes]:
    """Every SHAC/PPO run's initial (Koopman-SI) model. Once a sweep has recorded the model of an init_model path
    (its committed copy, results/<sweep>/init_models/<sha256>.pt), its runs always start from that copy, whatever
    the file at the path holds now: a model made again on another machine differs in its bytes (round-off), and the
    sweep's runs must stay one computation. Without a record the file at the path is taken, or made by system
    identification (a Ray task), and recorded before the runs start. Returns {run: the model file's content}."""
    store = paths.results / sweep.name / "init_models"
    index_path = store / "index.json"
    index = json.loads(index_path.read_text()) if index_path.is_file() else {}
    contents: dict[str, bytes] = {}
    process_of = {rc.init_model: cfg.process for run, rc, cfg in runs if needs_init_model(rc, cfg)}
    for path in sorted(process_of):
        target, recorded = pathlib.Path(path), store / f"{index.get(path)}.pt"
        if path in index and recorded.is_file():
            contents[path] = recorded.read_bytes()
            if not target.is_file():  # a fresh machine: the training scripts find it where the config says
                target.parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(recorded, target)
                log(f"restored the initial model {path} from {store}")
            elif target.read_bytes() != contents[path]:
                log(f"note: {path} is not the initial model this sweep recorded; its runs start from the recorded "
                    f"one, {recorded} (the file at {path} is left as it is; a sweep of another name records anew)")
            continue
        if not target.is_file():
            if not target.as_posix().endswith(default_init_model(process_of[path])):
                # (only a process's default model is made here: another file, e.g. one a previous sweep makes, would
                # otherwise be made by the default SI and silently differ from what the sweep file names)
                raise ConfigError(f"sweep {sweep.name}: no initial model at {path}; it is not process "
                                  f"{process_of[path]}'s default SI model ({default_init_model(process_of[path])}), "
                                  "so it is not made here: make it first (the SI sweep or training/sysid.py run "
                                  "that writes it)")
            log(f"no initial model at {path}: running system identification with its default config first "
                "(python training/sysid.py; about 1 min on 2 cores)")
            submit(path, process_of[path])
        contents[path] = target.read_bytes()
        sha = hashlib.sha256(contents[path]).hexdigest()
        store.mkdir(parents=True, exist_ok=True)
        (store / f"{sha}.pt").write_bytes(contents[path])
        index[path] = sha
        index_path.write_text(json.dumps(index, indent=2))
    return {run.name: contents[rc.init_model] for run, rc, cfg in runs if needs_init_model(rc, cfg)}


def needs_init_model(rc: Optional[RunConfig], cfg) -> bool:
    """Whether a run starts from a Koopman-SI model: SHAC and PPO with the Koopman eNMPC, not an MLP policy (issue
    40), nor SI itself."""
    return rc is not None and getattr(cfg, "policy", "koopman_mpc") == "koopman_mpc"


# --- parking unfinished runs in the repository -------------------------------------------------------------------
# An unfinished run lives under the ignored runs/ folder, which a fresh machine does not have. `--park` copies
# what its resume needs into results/<sweep>/inflight/<run>/ (committed like the results); a sweep started on a
# fresh machine lays those files into the run's folder and resumes from them; the finished run's parked folder is
# deleted.
INFLIGHT = "inflight"
PARKED = re.compile(r"^(checkpoint(\.prev)?\.pt|config\.yaml|selected\.(pt|json)|validated\.(pt|json)|"
                    r"events\.out\.tfevents\..*|" + re.escape(RUN_INFO) + ")$")


def parked_dir(paths: Paths, sweep: str, run: str) -> pathlib.Path:
    return paths.results / sweep / INFLIGHT / run


def park(sweep: Sweep, paths: Paths, log=print) -> list[str]:
    """Copy every unfinished run's resumable state (its latest intact checkpoint and its predecessor, config,
    selections, TensorBoard events, identity) from runs/ to results/<sweep>/inflight/<run>/; returns the runs
    parked. Safe while the sweep runs: checkpoints are written atomically, and a torn one is not parked."""
    parked = []
    for run in expand(sweep):
        run_dir = paths.runs / sweep.name / run.name
        finished = (paths.results / sweep.name / run.name / RUN_INFO).is_file()
        if finished or not (run_dir / RUN_INFO).is_file() or not has_checkpoint(run_dir / "checkpoint.pt"):
            continue
        files = {f.name: f.read_bytes() for f in sorted(run_dir.iterdir()) if f.is_file() and PARKED.match(f.name)}
        for name in ("checkpoint.pt", "checkpoint.prev.pt"):  # a damaged checkpoint is left behind
            if name in files and not intact(files[name]):
                del files[name]
        if "checkpoint.pt" not in files and "checkpoint.prev.pt" not in files:
            log(f"{run.name}: no intact checkpoint to park")
            continue
        target = parked_dir(paths, sweep.name, run.name)
        tmp = target.with_name(target.name + ".tmp")
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        for name, data in files.items():
            (tmp / name).write_bytes(data)
        shutil.rmtree(target, ignore_errors=True)
        os.replace(tmp, target)
        step = torch.load(io.BytesIO(files.get("checkpoint.pt") or files["checkpoint.prev.pt"]), map_location="cpu",
                          weights_only=False)
        where = next((f"{k} {step[k]}" for k in ("iteration", "updates") if k in step), "")
        size = sum(len(d) for d in files.values())
        log(f"parked {run.name} ({where}, {size / 1e3:.0f} KB) in {target}")
        parked.append(run.name)
    if not parked:
        log(f"sweep {sweep.name}: no unfinished run with a checkpoint under {paths.runs / sweep.name}")
    return parked


def parked_files(paths: Paths, run: Run) -> Optional[dict[str, bytes]]:
    d = parked_dir(paths, run.sweep, run.name)
    return {f.name: f.read_bytes() for f in sorted(d.iterdir()) if f.is_file()} if d.is_dir() else None


def dry_run(sweep: Sweep, paths: Paths) -> list[tuple[Run, str]]:
    """Each run's state without running anything: 'finished' where the results folder holds it with the same
    identity (the initial model counted by its content: the sweep's recorded copy, else the file at init_model),
    'to run', or 'refused: <why>' where the sweep would refuse it (another configuration, other prices)."""
    store = paths.results / sweep.name / "init_models"
    index = json.loads((store / "index.json").read_text()) if (store / "index.json").is_file() else {}
    states = []
    for run in expand(sweep):
        rc, cfg = resolve(run, sweep, paths.runs)  # (refuses bad overrides)
        init_model = None
        if needs_init_model(rc, cfg):
            target, kept = pathlib.Path(rc.init_model), store / f"{index.get(rc.init_model)}.pt"
            source = kept if rc.init_model in index and kept.is_file() else target if target.is_file() else None
            if source is None:  # no initial model yet: the sweep would make it first
                states.append((run, "to run"))
                continue
            init_model = source.read_bytes()
        try:
            state = check_identity(run, identity(rc, cfg, sweep, init_model), paths) or "to run"
            if state == "to run" and parked_dir(paths, run.sweep, run.name).is_dir():
                state = "parked"  # it resumes from its parked checkpoint
            if state == "finished" and missing_evaluations(run, sweep, paths.results / run.sweep / run.name):
                state = "to evaluate"  # its test evaluations were added to the sweep file after it finished
            states.append((run, state))
        except ConfigError as e:
            states.append((run, f"refused: {e}"))
    return states


def note_progress(s: dict, now: float) -> None:
    """Remember when a running run's training was first seen here and at which iteration, for time_left."""
    if s.get("phase") == "train" and s.get("iteration") is not None and "first_seen" not in s:
        s["first_seen"] = (now, s["iteration"])


def time_left(s: dict, now: float) -> str:
    """`, ~N min left` at the pace since the run was first seen training (after a minute and an iteration)."""
    if "first_seen" not in s or s.get("iteration") is None or s.get("total") is None:
        return ""
    t0, it0 = s["first_seen"]
    done = s["iteration"] - it0
    if now - t0 < 60 or done < 1:
        return ""
    minutes = (s["total"] - s["iteration"]) * (now - t0) / done / 60
    return f", ~{minutes:.0f} min left" if minutes < 120 else f", ~{minutes / 60:.1f} h left"


def status_table(states: dict[str, dict], runs: list[Run], now: Optional[float] = None) -> str:
    now = time.monotonic() if now is None else now
    counts: dict[str, int] = {}
    lines = []
    for run in runs:
        s = states[run.name]
        counts[s["state"]] = counts.get(s["state"], 0) + 1
        detail = ""
        if s["state"] == "running":
            it = s.get("iteration")
            detail = s.get("phase", "") + (f" {it}/{s['total']}{time_left(s, now)}"
                                           if it is not None and s.get("phase") == "train" else "")
        elif s["state"] == "failed":
            detail = f"log: {s['log']}"
        lines.append(f"  {run.name:<40} {s['state']:<9} {detail}")
    head = ", ".join(f"{n} {k}" for k, n in counts.items())
    return f"[sweep {time.strftime('%H:%M:%S')}] {head}\n" + "\n".join(lines)


def run_sweep(sweep: Sweep, paths: Paths = Paths(), address: Optional[str] = None,
              max_parallel: Optional[int] = None, status_every: float = 30.0, log=print) -> dict[str, str]:
    """Run every unfinished run of the sweep on Ray; returns {run: 'finished' | 'failed'}."""
    runs = expand(sweep)
    resolved = [(run, *resolve(run, sweep, paths.runs)) for run in runs]
    log(f"sweep {sweep.name}: {len(runs)} runs ({sum(r.algorithm == 'sysid' for r in runs)} sysid, "
        f"{sum(r.algorithm == 'shac' for r in runs)} shac, {sum(r.algorithm == 'ppo' for r in runs)} ppo); "
        f"runs in {paths.runs / sweep.name}, results in {paths.results / sweep.name}")
    started_here = not ray.is_initialized()
    if started_here:
        kw = dict(address=address) if address else dict(num_cpus=os.cpu_count(), include_dashboard=False)
        with handlers_kept():  # Ray's own SIGTERM handler would bypass the clean stop of `kill PID`
            ray.init(**kw, log_to_driver=False)
    try:
        # one fresh worker process per run (max_calls=1): a run imports the code as it is when the run starts
        remote_opts = dict(num_cpus=sweep.threads, num_gpus=sweep.gpus, max_retries=1, max_calls=1)
        task = ray.remote(**remote_opts)(execute)
        evaluation_task = ray.remote(**remote_opts)(evaluate_finished)

        def make(path, process):  # what a training script does when its init_model is missing, as a Ray task
            ray.get(ray.remote(num_cpus=sweep.threads, max_retries=1)(make_default_model).remote(path, print,
                                                                                                  process))

        init_models = ensure_init_models(resolved, sweep, paths, make, log)
        states: dict[str, dict] = {}
        pending = []
        to_evaluate = set()  # finished runs whose test evaluations are missing (added to the sweep file later)
        for run, rc, cfg in resolved:
            if check_identity(run, identity(rc, cfg, sweep, init_models.get(run.name)), paths) == "finished":
                if missing_evaluations(run, sweep, paths.results / run.sweep / run.name):
                    states[run.name] = {"state": "queued", "phase": "evaluate"}
                    pending.append(run)
                    to_evaluate.add(run.name)
                else:
                    states[run.name] = {"state": "finished"}
            else:
                states[run.name] = {"state": "queued"}
                pending.append(run)
        if max_parallel is None:
            max_parallel = max(1, int(ray.cluster_resources().get("CPU", 1) // sweep.threads))
        log(f"{len(runs) - len(pending)} finished before, {len(pending)} to run, at most {max_parallel} at once")
        board = Board.remote() if pending else None
        in_flight: dict[Any, Run] = {}
        last_print = 0.0
        while pending or in_flight:
            while pending and len(in_flight) < max_parallel:
                run = pending.pop(0)
                if run.name in to_evaluate:
                    in_flight[evaluation_task.remote(run, sweep, str(paths.runs.resolve()),
                                                     str((paths.results / run.sweep / run.name).resolve()))] = run
                else:
                    in_flight[task.remote(run, sweep, str(paths.runs.resolve()), init_models.get(run.name), board,
                                          parked_files(paths, run))] = run
                states[run.name] = {"state": "running", "phase": "starting"}
            ready, _ = ray.wait(list(in_flight), num_returns=1, timeout=min(status_every, 5.0))
            for ref in ready:
                run = in_flight.pop(ref)
                try:
                    blobs = ray.get(ref)
                except ray.exceptions.RayError as e:
                    states[run.name] = {"state": "failed", "log": str(paths.runs / run.sweep / run.name / "log.txt")}
                    log(f"run {run.name} failed: {str(e).strip().splitlines()[-1][:300]}\n  log: "
                        f"{states[run.name]['log']}")
                    continue
                if run.name in to_evaluate:
                    add_results(paths.results / run.sweep / run.name, blobs, sweep)
                else:
                    store_results(paths.results / run.sweep / run.name, blobs)
                shutil.rmtree(parked_dir(paths, run.sweep, run.name), ignore_errors=True)  # (no longer needed)
                states[run.name] = {"state": "finished"}
                log(f"run {run.name} finished; results in {paths.results / run.sweep / run.name}")
            if board is not None:
                for name, s in ray.get(board.snapshot.remote()).items():
                    if states[name]["state"] == "running":
                        states[name].update(s)
                        note_progress(states[name], time.monotonic())
            if ready or time.monotonic() - last_print >= status_every or not (pending or in_flight):
                log(status_table(states, runs))
                last_print = time.monotonic()
    finally:
        if started_here:
            ray.shutdown()
    return {name: s["state"] for name, s in states.items()}


@ray.remote(num_cpus=0)
class Board:
    """Where running tasks report their phase and iteration, for the driver's status lines."""

    def __init__(self):
        self.state: dict[str, dict] = {}

    def report(self, run: str, **kw) -> None:
        self.state.setdefault(run, {}).update(kw)

    def snapshot(self) -> dict[str, dict]:
        return self.state


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("sweep_file", type=pathlib.Path)
    p.add_argument("--address", default=None, help="join this Ray cluster (e.g. HEAD:6379 or 'auto') instead of "
                                                   "starting a local instance")
    p.add_argument("--max-parallel", type=int, default=None, help="runs at once (default: CPUs / threads per run)")
    p.add_argument("--runs-dir", type=pathlib.Path, default=Paths.runs)
    p.add_argument("--results-dir", type=pathlib.Path, default=Paths.results)
    p.add_argument("--status-every", type=float, default=60.0, help="seconds between status tables")
    p.add_argument("--dry-run", action="store_true", help="list the runs and their state, run nothing")
    p.add_argument("--park", action="store_true",
                   help="copy each unfinished run's latest checkpoint (and what its resume needs) to "
                        "results/<sweep>/inflight/ to commit, run nothing; a sweep started on a fresh machine "
                        "resumes from there")
    a = p.parse_intermixed_args(argv)
    if a.max_parallel is not None and a.max_parallel < 1:
        sys.exit("sweep: --max-parallel must be >= 1")
    paths = Paths(a.runs_dir, a.results_dir)
    try:
        sweep = load_sweep(a.sweep_file)
        if a.park:
            park(sweep, paths)
            return
        if a.dry_run:
            states = dry_run(sweep, paths)
            for run, state in states:
                short = "refused" if state.startswith("refused") else state
                print(f"{run.name:<40} {run.algorithm:<6} {short:<9} {' '.join(run.overrides)}")
            refused = [(run, state) for run, state in states if state.startswith("refused")]
            if refused:
                sys.exit(f"sweep: {len(refused)} of {len(states)} run(s) would be refused; the first: "
                         f"{refused[0][1][len('refused: '):]}")
            return
        # flushed: a sweep's output usually goes to a log file, which must show where it is; `kill PID` stops it
        # as Ctrl-C does (a sweep started in the background from a script has SIGINT ignored)
        with sigterm_as_interrupt():
            states = run_sweep(sweep, paths, a.address, a.max_parallel, a.status_every,
                               log=lambda line: print(line, flush=True))
    except (ConfigError, FileNotFoundError, ValueError) as e:
        sys.exit(f"sweep: {e}")
    except KeyboardInterrupt:
        sys.exit(f"sweep: interrupted; start it again to continue (finished runs are kept in {paths.results})")
    report.main([str(paths.results / sweep.name), "--in-place"])  # the sweep's own summary, beside its results
    failed = [n for n, s in states.items() if s == "failed"]
    if failed:
        sys.exit(f"sweep: {len(failed)} run(s) failed: {', '.join(failed)} (their logs are in "
                 f"{paths.runs / sweep.name}/<run>/log.txt)")


if __name__ == "__main__":
    main()
