"""The command line shared by the training scripts (shac.py, ppo.py): a config with overrides, a new run
directory or --resume of an existing one, and clear exits instead of tracebacks."""
from __future__ import annotations

import argparse
import dataclasses
import datetime
import pathlib
import sys

from training.common.checkpoint import CorruptFileError, has_checkpoint
from training.common.run_config import RunConfig, check_resume, load_run
from warp_cstr.config import ConfigError


def parse_args(doc: str, config_file: str, example: str, argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", default=None, help=f"YAML config (default: the built-in defaults = {config_file})")
    p.add_argument("--num-envs", type=int, default=None, help="parallel environments (num_envs)")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--name", default=None, help="run name (directory under out_dir)")
    p.add_argument("--resume", default=None, metavar="RUN_DIR",
                   help="continue the run in RUN_DIR (or out_dir/RUN_DIR) from its checkpoint.pt")
    p.add_argument("overrides", nargs="*", help=f"dotted KEY=VALUE overrides, e.g. {example}")
    return p.parse_intermixed_args(argv)


def resolve_run(prog: str, config_cls, a: argparse.Namespace, out_dir: str):
    """(run settings, algorithm config, run directory) from the parsed arguments; exits with a message naming the
    problem. `out_dir` is the script's default folder of runs (runs/shac, runs/ppo)."""
    overrides = list(a.overrides)
    for flag, key in ((a.num_envs, "num_envs"), (a.seed, "seed"), (a.name, "name")):
        if flag is not None:
            same = [o for o in overrides if o.split("=", 1)[0].strip() == key]
            if same:
                sys.exit(f"{prog}: --{key.replace('_', '-')} {flag} and the override {same[0]} both set {key}; "
                         "give one of them")
            overrides.append(f"{key}={flag}")
    try:
        if a.resume:
            run_dir = pathlib.Path(a.resume)
            if not run_dir.is_dir() and (pathlib.Path(out_dir) / a.resume).is_dir():
                run_dir = pathlib.Path(out_dir) / a.resume  # a bare run name
            if not has_checkpoint(run_dir / "checkpoint.pt"):
                bare = pathlib.Path(a.resume).name == a.resume  # a run name, looked up under out_dir too
                sys.exit(f"{prog}: no checkpoint to resume in {a.resume}" +
                         (f" (nor in {pathlib.Path(out_dir) / a.resume})" if bare else ""))
            saved = load_run(config_cls, run_dir / "config.yaml", (), out_dir)
            run, cfg = load_run(config_cls, run_dir / "config.yaml", overrides, out_dir)
            check_resume(saved, (run, cfg))  # before anything is written
            return run, cfg, run_dir
        run, cfg = load_run(config_cls, a.config, overrides, out_dir)
        if run.name is None:
            run = dataclasses.replace(run, name=f"seed{cfg.seed}_{datetime.datetime.now():%Y%m%d-%H%M%S}")
        run_dir = pathlib.Path(run.out_dir) / run.name
        if has_checkpoint(run_dir / "checkpoint.pt"):
            sys.exit(f"{prog}: {run_dir} already holds a run; continue it with --resume {run_dir} or pick --name")
        return run, cfg, run_dir
    except (ConfigError, ValueError) as e:
        sys.exit(f"{prog}: {e}")


def run_training(prog: str, train, run: RunConfig, cfg, run_dir: pathlib.Path, resume: bool, errors: tuple) -> None:
    """train(cfg, run_dir, run=run, resume=...) with the expected failures turned into exits that say what is left."""
    try:
        train(cfg, run_dir, run=run, resume=resume)
    except errors as e:
        _remove_if_empty(run_dir)
        kept = (f"; the last checkpoint in {run_dir} is intact"
                if (run_dir / "checkpoint.pt").is_file() and not isinstance(e, CorruptFileError) else "")
        sys.exit(f"{prog}: {e}{kept}")
    except KeyboardInterrupt:
        _remove_if_empty(run_dir)
        sys.exit(f"{prog}: interrupted; continue with --resume {run_dir}")


def _remove_if_empty(run_dir: pathlib.Path) -> None:
    """A start that failed before writing anything leaves no empty run folder behind."""
    if run_dir.is_dir() and not any(run_dir.iterdir()):
        run_dir.rmdir()
