"""Where and how a training run runs, apart from what it computes: its name and folder, CPU threads, the model
it starts from and the prices it trains on. The training configs (SHACConfig, PPOConfig) hold the algorithm.

A run's YAML (configs/shac.yaml, a run's config.yaml) and its KEY=VALUE overrides stay one flat namespace, as
users write them (`name=quick init_model=PATH horizon=16`): `load_run` sends the keys of RunConfig here and the
rest to the algorithm's config.
"""
from __future__ import annotations

import dataclasses
import pathlib
from typing import Any, Iterable, Optional, TypeVar

from warp_cstr.config import ConfigError, apply_overrides, from_dict, read_yaml, to_dict, unknown_keys
from warp_cstr.prices import PriceSeries, resolve_prices

T = TypeVar("T")


@dataclasses.dataclass
class RunConfig:
    name: Optional[str] = None  # run directory under out_dir; default seed<seed>_<date-time>
    out_dir: str = "runs"  # the training scripts' defaults: runs/shac, runs/ppo
    threads: int = 0  # torch CPU threads (0: torch's default)
    # the Koopman-SI model the actor starts from; None: the process's default, default_init_model(process)
    init_model: Optional[str] = None
    make_sysid_if_missing: bool = True  # run training/sysid.py's default config when init_model does not exist
    prices: Optional[str] = "auto"  # price CSV; "auto": the fetched (or $WARP_CSTR_PRICE_FILE's) file if present,
    # else synthetic prices; "synthetic" or null: synthetic
    prices_used: Optional[str] = None  # what `prices` gave when the run started ("sha256:<file hash>" or
    # "synthetic(seed=0)"; written by the trainer): a resume on other prices is refused

    def __post_init__(self):
        if self.threads < 0:
            raise ValueError(f"threads must be >= 0, got {self.threads}")


RUN_KEYS = tuple(f.name for f in dataclasses.fields(RunConfig))


def default_init_model(process: str = "cstr") -> str:
    """Where a process's default Koopman-SI model lives (and is made when missing): the CSTR's
    runs/sysid/default/model.pt, any other's runs/sysid/<process>/model.pt (`module:name` as module_name)."""
    return "runs/sysid/default/model.pt" if process == "cstr" else f"runs/sysid/{process.replace(':', '_')}/model.pt"


def with_init_model(run: RunConfig, cfg) -> RunConfig:
    """The run with its init_model resolved for the algorithm config's process (where it was left None)."""
    if run.init_model is not None:
        return run
    return dataclasses.replace(run, init_model=default_init_model(getattr(cfg, "process", "cstr")))


def load_run(cls: type[T], path: str | pathlib.Path | None = None, overrides: Iterable[str] = (),
             out_dir: str = "runs") -> tuple[RunConfig, T]:
    """(RunConfig, the algorithm's config `cls`) from the defaults, the flat YAML at `path` and the overrides."""
    data, where = read_yaml(path)
    data = apply_overrides(data, overrides)
    run = {k: data.pop(k) for k in RUN_KEYS if k in data}
    run.setdefault("out_dir", out_dir)
    known = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise ConfigError(unknown_keys(where, unknown, RUN_KEYS + tuple(known)))
    cfg = from_dict(cls, data, where)
    return with_init_model(from_dict(RunConfig, run, where), cfg), cfg


def run_dict(run: RunConfig, cfg) -> dict[str, Any]:
    """The flat mapping of a run's config.yaml: the run settings, then the algorithm's."""
    return {**to_dict(run), **to_dict(cfg)}


# What a resumed run may change: how long it goes on and how it checkpoints and runs, not what it computes.
# `prices` is among them: where the run's prices are found may change, what they are may not (prices_used guards it).
RESUMABLE = ("iterations", "total_timesteps", "checkpoint_every", "max_nonfinite", "threads", "validation.every",
             "prices", "mpc.cuda_graphs")  # the graphs replay the same steps: the same answer, fewer launches


def flat(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """{"a": {"b": 1}} -> {"a.b": 1}."""
    out: dict[str, Any] = {}
    for k, v in data.items():
        if isinstance(v, dict):
            out.update(flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def check_resume(saved: tuple[RunConfig, Any], wanted: tuple[RunConfig, Any]) -> None:
    """Refuse overrides of a resumed run that the checkpoint cannot follow (shapes, seeds, the model, the
    algorithm); raises ConfigError naming them. More iterations (or timesteps) and the like are allowed."""
    old, new = flat(run_dict(*saved)), flat(run_dict(*wanted))
    changed = [k for k in new if old.get(k) != new[k] and k not in RESUMABLE]
    if changed:
        what = ", ".join(f"{k} ({old.get(k)!r} -> {new[k]!r})" for k in changed)
        raise ConfigError(f"a resumed run cannot change {what}: its checkpoint was made with the old value(s). "
                          f"A resume may change only {', '.join(RESUMABLE)}; start a new run (--name) for the rest")


def training_prices(run: RunConfig, log=print, horizon: int = 9) -> tuple[RunConfig, PriceSeries]:
    """The run's training prices, and the run with their provenance recorded; refuses prices other than those
    the run started on (a resume on a machine without the price file would otherwise train on synthetic ones)."""
    prices = resolve_prices(run.prices, "train", log, horizon)
    if run.prices_used is not None and run.prices_used != prices.provenance:
        remedy = ("keep it on synthetic prices with the override prices=synthetic"
                  if run.prices_used.startswith("synthetic") else
                  "continue it where the same price file is found (prices=PATH or WARP_CSTR_PRICE_FILE)")
        raise ValueError(f"the run started on prices {run.prices_used}, but prices={run.prices} gives "
                         f"{prices.provenance} here: {remedy}")
    return dataclasses.replace(run, prices_used=prices.provenance), prices
