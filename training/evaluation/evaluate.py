"""Replay a controller on a price window with the Warp plant and report the paper's metrics (SPEC section 8).

    python training/evaluate.py --controller {steady,si,shac,ppo,nmpc} [--checkpoint PATH] [--prices PATH]
                                [--window test] [--penalty quadratic|exact] [--mpc KEY=VALUE ...]
                                [--plant PARAM=FACTOR ...] [--noise SHARE] [--label NAME] [--out DIR]

Test episode: steady-state start, empty storage, the whole window as one episode, no exploration noise.
--penalty replaces the slack penalty of the controller's MPC (M s^2 or M (s + s^2)); --mpc sets other fields of a
Koopman controller's MPCConfig (e.g. backoff_c=0.05: the predicted c kept 5 % of its half-range inside the bounds;
backend=warp: the one-kernel IPM, the fastest at batch 1); --label names the row in training/report.py (default:
the controller, with "_exact" where its MPC uses the exact penalty and each --mpc setting that changes the
controller, e.g. shac_exact_backoff_c-0.05).
--plant and --noise evaluate on a perturbed plant (docs/robustness.md): e.g. --plant k=1.05 T_f=0.99 multiplies SPEC 1's
k and T_f in the simulated plant (the controller keeps its model), --noise 0.005 adds Gaussian noise of 0.5 % of the
range to the c and T the controller observes (cost and violations stay those of the true states); the label gets
_plant-k1.05-T_f0.99_noise-0.005.
Writes to --out (default runs/eval/<run>-<file>_<label>_<window>/, e.g. shac_seed0-selected_shac_exact_test; an
existing evaluation is replaced only with --overwrite):
  metrics.json    economic_cost (total electricity cost over that of steady-state production), violation_pct
                  (share of control steps whose end state violates a bound of c, T or S), avg_violation_size
                  (distance outside the bound over the variable's feasible range, averaged over the violations;
                  null if none), violation_pct_gt_1e-4, _gt_1e-3, _gt_1e-2 (the share of steps violating by more
                  than that share of the range; with _by_variable: per c, T, S), hours, controller time per step
                  (median and 95th percentile), checkpoint (relative to the working directory when below it), prices
                  (the file or synthetic(seed)) and prices_sha256 (the file's)
  trajectory.csv  one row per hour: hour, utc_timestamp, price, the inputs (applied during the hour), the states and
                  the storage (at its end); the CSTR's: rho, F, c, T, S
  trajectory.png  price against coolant flow, the states with their bounds, the storage (first two weeks)

Controllers: steady (steady-state controls), si (a Koopman-SI model, default runs/sysid/default/model.pt), shac and
ppo (a run's selected.pt), nmpc (economic NMPC with the mechanistic model, CasADi and IPOPT: training/evaluation/nmpc.py; it
also reports its IPOPT iterations and failures; --mpc hours=24 gives it 24 known prices, read from the window's
series, and terminal=value terminal_value=75 a linear value of the final storage in place of its target). The Koopman controllers report their QP solves, the instances the
IPM did not converge on and the fallback solves (mpc_solves, mpc_not_converged, mpc_fallbacks,
mpc_fallback_rejected).
"""
from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import pathlib
import sys
import time
from collections.abc import Sequence

import numpy as np
import torch
import yaml

from training.common.progress import Progress
from training.evaluation.nmpc import NMPC, NMPCConfig
from training.evaluation.rollout import VIOLATION_THRESHOLDS, known_prices, load_controller, policy_kind
from training.evaluation.trajectories import plot_trajectories, process_of, synthetic_note
from training.models.mlp import MLPPolicy
from training.mpc.policy import KoopmanMPC
from training.mpc.problem import MPCConfig
from warp_cstr import CSTREnv, EnvConfig
from warp_cstr import grid as G
from warp_cstr.config import value_text
from warp_cstr.env import check_noise, check_plant_factor
from warp_cstr.interrupt import exit_on_interrupt
from warp_cstr.prices import PriceDataError, PriceSeries, resolve_prices
from warp_cstr.process import Process
from warp_cstr.processes import get_process

CONTROLLERS = ("steady", "si", "shac", "ppo", "nmpc")
DEFAULT_CHECKPOINTS = {"si": "runs/sysid/default/model.pt"}
def columns(process: Process) -> tuple[str, ...]:
    """trajectory.csv's columns: the hour, its time and price, the inputs applied during it and the states and the
    storage at its end (the CSTR's: hour, utc_timestamp, price, rho, F, c, T, S)."""
    storage = (process.storage.name,) if process.storage is not None else ()
    return ("hour", "utc_timestamp", "price", *(v.name for v in process.inputs), *(v.name for v in process.states),
            *storage)


def controller_process(kind: str, checkpoint: str | None, process: str | None = None) -> str:
    """The process a controller runs on: a Koopman controller's own (its file says; before issue 36 every one was
    the CSTR's), else `process` (default the CSTR); a `process` that contradicts the file's is refused."""
    own = None
    if kind in ("si", "shac", "ppo"):
        path = checkpoint or DEFAULT_CHECKPOINTS.get(kind)
        if path is not None and pathlib.Path(path).is_file():
            own = load_controller(path)[0].extra.get("process", "cstr")
    if own is not None and process is not None and get_process(process) is not get_process(own):
        raise ValueError(f"{checkpoint} is a controller of process {own}, not {process}")
    name = own or process or "cstr"
    get_process(name)  # an unknown name is refused here, with the known ones
    return name


def controller_horizon(kind: str, checkpoint: str | None, mpc_overrides: dict | None = None) -> int:
    """The known prices a controller's observation carries (issue 41): a Koopman controller's MPC horizon (its
    file's, or --mpc horizon_hours=H), an MLP policy's from its input size, 9 for the NMPC (whose longer plan reads
    the series itself) and the steady state."""
    given = (mpc_overrides or {}).get("horizon_hours")
    if kind in ("nmpc", "steady"):
        return G.PRICE_HORIZON
    path = checkpoint or DEFAULT_CHECKPOINTS.get(kind)
    if path is None or not pathlib.Path(path).is_file():
        return int(given or G.PRICE_HORIZON)  # (make_controller names the missing file)
    model, mpc = load_controller(path)
    return int(given or known_prices(model, mpc)) if not isinstance(model, MLPPolicy) else known_prices(model)


def make_controller(kind: str, checkpoint: str | None, dtype=torch.float64, penalty: str | None = None,
                    mpc_overrides: dict | None = None, process: str | None = None):
    """(controller: obs [1, obs_dim] -> scaled action [1, n_u], the slack penalty its MPC uses or None). penalty
    overrides the MPC's slack penalty (None: the controller's own; quadratic for the NMPC); mpc_overrides other
    fields of a Koopman controller's MPCConfig (e.g. {"backoff_c": 0.05, "backend": "warp"}); process: see
    controller_process."""
    if mpc_overrides and kind == "steady":
        raise ValueError(f"MPC settings ({', '.join(mpc_overrides)}) apply to the MPC controllers (si, shac, ppo, "
                         "nmpc), not to steady")
    if kind == "nmpc":
        mpc_overrides = MPCConfig.fold_keys(dict(mpc_overrides or {}))  # (backoff_c=0.05 -> backoff: {c: 0.05})
        if set(mpc_overrides) - set(NMPC_SETTINGS):
            raise ValueError(f"MPC settings ({', '.join(sorted(set(mpc_overrides) - set(NMPC_SETTINGS)))}) apply to "
                             f"the Koopman controllers (si, shac, ppo); the NMPC takes {', '.join(NMPC_SETTINGS)}")
    plant = get_process(controller_process(kind, checkpoint, process))
    if kind == "steady":
        if penalty is not None:
            raise ValueError("a penalty applies to the MPC controllers (si, shac, ppo, nmpc), not to steady")
        u_ss = plant.scale_u(torch.tensor([plant.u_ss], dtype=dtype))
        return (lambda obs: u_ss.expand(obs.shape[0], plant.n_u)), None
    if kind == "nmpc":
        if checkpoint is not None:
            raise ValueError("--controller nmpc uses the mechanistic model and takes no --checkpoint")
        config = NMPCConfig(penalty=penalty or "quadratic", **(mpc_overrides or {}))
        return NMPC(config, plant), config.penalty
    path = checkpoint or DEFAULT_CHECKPOINTS.get(kind)
    if path is None:
        raise ValueError(f"--controller {kind} needs --checkpoint (e.g. runs/shac/<run>/selected.pt)")
    model, mpc = load_controller(path)  # refuses a missing file or a file of another kind, naming it
    algorithm = model.extra.get("algorithm")
    if kind in ("shac", "ppo") and algorithm != kind:
        raise ValueError(f"{path} is not a {kind.upper()} controller (algorithm {algorithm!r}); use a "
                         f"runs/{kind}/<run>/selected.pt")
    if kind == "si" and algorithm in ("shac", "ppo"):
        raise ValueError(f"{path} is a {algorithm.upper()} controller, not a Koopman-SI model: evaluate it with "
                         f"--controller {algorithm}")
    if isinstance(model, MLPPolicy):
        if kind == "si":
            raise ValueError(f"{path} is an MLP policy, not a Koopman-SI model")
        if penalty is not None or mpc_overrides:
            given = ", ".join(([f"--penalty {penalty}"] if penalty is not None else [])
                              + [f"--mpc {k}={v}" for k, v in (mpc_overrides or {}).items()])
            raise ValueError(f"{path} is an MLP policy (policy=mlp): it has no MPC, so {given} does not apply (no "
                             "slack penalty, no margins to narrow)")
        return KoopmanController(model.to(dtype=dtype)), None
    mpc = mpc or MPCConfig()
    if penalty is not None:
        mpc = dataclasses.replace(mpc, penalty=penalty)
    mpc = with_settings(mpc, mpc_overrides)
    return KoopmanController(KoopmanMPC(model.to(dtype=dtype), mpc, plant)), mpc.penalty


# MPC settings that change how the same QP is solved, not the controller: left out of the default label
SOLVER_SETTINGS = ("backend", "compile", "cuda_graphs", "fallback")
# what --mpc may set for the NMPC (issue 41): the known prices and the plan's end
NMPC_SETTINGS = ("hours", "terminal", "terminal_value", "backoff", "backoff_lower_extra", "offset_free",
                 "offset_free_gain")


def default_label(kind: str, penalty: str | None, settings: dict | None = None, policy: str | None = None) -> str:
    """The report's row of an evaluation: the controller ("_mlp" after it for an MLP policy), "_exact" for the
    exact penalty, and each MPC setting given with --mpc that changes the controller (e.g.
    shac_exact_backoff_c-0.05_backoff_S-0.05)."""
    kind = f"{kind}_mlp" if policy == "mlp" else kind
    label = f"{kind}_exact" if penalty == "exact" else kind
    defaults = NMPCConfig() if kind == "nmpc" else MPCConfig()
    for key, value in sorted((settings or {}).items()):
        if key not in SOLVER_SETTINGS and getattr(defaults, key, object()) != value:
            label += f"_{key}-{value_text(value)}"
    return label


def default_out(metrics: dict, window: str) -> pathlib.Path:
    """runs/eval/<the checkpoint's run>-<file>_<label>_<window>: one folder per controller file and settings."""
    checkpoint = metrics.get("checkpoint")
    source = f"{pathlib.Path(checkpoint).parent.name}-{pathlib.Path(checkpoint).stem}_" if checkpoint else ""
    return pathlib.Path("runs/eval") / f"{source}{metrics['label']}_{window.replace('..', '_')}"


def path_from_here(path) -> str | None:
    """`path` relative to the working directory where it lies below it (a sweep's absolute run folder becomes
    runs/sweeps/...), else as given: committed metrics then name no machine's folders."""
    if path is None:
        return None
    try:
        return str(pathlib.Path(path).resolve().relative_to(pathlib.Path.cwd().resolve()))
    except ValueError:
        return str(path)


def with_settings(mpc: MPCConfig, settings: dict | None) -> MPCConfig:
    """`mpc` with the fields in `settings` replaced; an unknown field is refused by name, and MPCConfig checks the
    values."""
    return mpc.with_settings(settings)


class KoopmanController:
    """A trained policy as a controller: the Koopman eNMPC (statistics() reports its QP solves and fallbacks) or an
    MLP policy (policy=mlp; nothing to report)."""

    def __init__(self, policy: KoopmanMPC | MLPPolicy):
        self.policy = policy
        self.policy_kind = policy_kind(policy)

    def __call__(self, obs: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return self.policy(obs)[0]

    def statistics(self, instance: int | None = None) -> dict:
        """The MPC's counts over the whole batch, or (instance) those of one row of it: one plant of a batch of
        cases."""
        if self.policy_kind == "mlp":
            return {}
        if instance is not None and self.policy.instance_stats is not None:
            return {f"mpc_{k}": int(v[instance]) for k, v in self.policy.instance_stats.items()}
        return {f"mpc_{k}": v for k, v in self.policy.stats.items()}


def policy_kind_of(controller) -> str | None:
    """koopman_mpc or mlp for a trained controller, None for the steady state and the NMPC."""
    return getattr(controller, "policy_kind", None)


@dataclasses.dataclass(frozen=True)
class PlantCase:
    """A plant to evaluate on: factors on SPEC 1's parameters (EnvConfig.plant_factor) and measurement noise (a
    share of the range of c and T); the default is the nominal plant with exact measurements. `noise_seed`: the
    case's noise from a generator of its own with this seed, whatever batch it is in (None: the batch's draws, from
    evaluate_cases' noise_seed)."""

    name: str = "nominal"
    plant: dict = dataclasses.field(default_factory=dict)
    noise: float = 0.0
    noise_seed: int | None = None

    @property
    def nominal(self) -> bool:
        return all(v == 1.0 for v in self.plant.values()) and self.noise == 0.0

    def label(self) -> str:
        """The label's suffix of a perturbed case, e.g. _plant-k1.05-T_f0.99_noise-0.01 ('' when nominal)."""
        plant = "-".join(f"{k}{v:g}" for k, v in sorted(self.plant.items()) if v != 1.0)
        return (f"_plant-{plant}" if plant else "") + (f"_noise-{self.noise:g}" if self.noise else "")


def evaluate(kind: str, prices: PriceSeries, checkpoint: str | None = None, env_config: EnvConfig | None = None,
             penalty: str | None = None, label: str | None = None, progress: bool = False,
             mpc_overrides: dict | None = None, case: PlantCase | None = None, noise_seed: int = 0,
             process: str | None = None):
    """Run the controller over the whole window; returns (metrics, trajectory rows). label names the row
    in training/report.py (default: the controller, with "_exact" where its MPC uses the exact penalty);
    `progress` shows the hours done on stderr; mpc_overrides: see make_controller; `case` the plant (default the
    nominal one) and `noise_seed` the seed of its measurement noise; `process` see controller_process."""
    return evaluate_cases(kind, prices, [case or PlantCase()], checkpoint, env_config, penalty, [label], progress,
                          mpc_overrides, noise_seed, process=process)[0]


def evaluate_cases(kind: str, prices: PriceSeries, cases: list[PlantCase], checkpoint: str | None = None,
                   env_config: EnvConfig | None = None, penalty: str | None = None, labels=None,
                   progress: bool = False, mpc_overrides: dict | None = None, noise_seed: int = 0,
                   only: Sequence[int] | None = None, process: str | None = None):
    """:func:`evaluate` on several plants: [(metrics, rows)], one per case, all of them one batch of environments
    (the measurement noise of a case depends on the batch it is in: the same cases in the same order see the same
    noise; a case with a noise_seed of its own draws its noise alone, and where every noisy case has one the
    results do not depend on the batch). The Koopman controllers and the steady one solve the batch at once (the per-step times and MPC counts
    are then those of the batch); the NMPC, which solves one instance at a time, has one controller per case.
    `only` (indices of `cases`) returns those cases alone; the others still ride in the batch, so that each case
    sees the noise it sees in the whole batch (the noise is drawn for all environments, whatever their states), and
    the NMPC controls only those cases (the others run at the steady-state action): one case of an NMPC row at a
    time, with the same results as the whole row (where the draws do not depend on the batch, the other cases are
    left out)."""
    labels = list(labels or [None] * len(cases))
    chosen = list(range(len(cases))) if only is None else sorted(set(only))
    if not chosen or not all(isinstance(i, int) and 0 <= i < len(cases) for i in chosen):
        raise ValueError(f"only must name cases by index in 0..{len(cases) - 1}, got {only!r}")
    process = controller_process(kind, checkpoint, process or (env_config.process if env_config else None))
    hours = controller_horizon(kind, checkpoint, mpc_overrides)
    env_config = env_config or EnvConfig(process=process, horizon_hours=hours)
    if env_config.process != process:
        raise ValueError(f"env.process {env_config.process} is not the controller's process {process}")
    if env_config.horizon_hours != hours:
        raise ValueError(f"env.horizon_hours {env_config.horizon_hours} is not the controller's {hours} known prices")
    if prices.horizon < hours:  # the same window with the controller's look-ahead
        prices = prices.with_horizon(hours)
    own_noise = any(c.noise_seed is not None for c in cases)
    if own_noise and only is not None:  # the draws do not depend on the batch: the chosen cases alone
        cases, labels, chosen = [cases[i] for i in chosen], [labels[i] for i in chosen], list(range(len(chosen)))
    noise_seeds = [(noise_seed if c.noise_seed is None else c.noise_seed) if c.noise else None
                   for c in cases] if own_noise else None
    env = CSTREnv(len(cases), prices, env_config, mode="test", seed=noise_seed,
                  plant_factors=[c.plant for c in cases], measurement_noises=[c.noise for c in cases],
                  noise_seeds=noise_seeds)
    plant = env.process
    if kind == "nmpc":
        steady = make_controller("steady", None, env.dtype, process=process)[0]
        per_case = [make_controller(kind, checkpoint, env.dtype, penalty, mpc_overrides, process)[0] if i in chosen
                    else steady for i in range(len(cases))]
        for i in chosen:
            per_case[i].set_prices(prices)  # (a plan longer than the observation's prices reads the rest here)
        controller = lambda obs: torch.cat([c(obs[i:i + 1]) for i, c in enumerate(per_case)])  # noqa: E731
        mpc_penalty = per_case[chosen[0]].config.penalty
    else:
        controller, mpc_penalty = make_controller(kind, checkpoint, env.dtype, penalty, mpc_overrides, process)
        per_case = [controller] * len(cases)
    obs = env.observation()
    rows, seconds = [[] for _ in cases], []
    cost = ss_cost = 0.0
    name = (labels[0] or kind if len(cases) == 1 else f"{kind} on {len(cases)} plants" if only is None
            else f"{kind} on {', '.join(cases[i].name for i in chosen)} (of {len(cases)} plants)")
    bar = Progress(env.episode_length, f"evaluate {name}", "h", enabled=progress)
    for hour in range(env.episode_length):
        t0 = time.perf_counter()
        with torch.no_grad():
            action = controller(obs)
        seconds.append(time.perf_counter() - t0)
        obs, _, _, info = env.step(action)
        end = info["true_obs"]  # the true state reached (the controller saw it with its measurement noise)
        x = plant.unscale_x(end[:, :plant.n_x])
        for i, r in enumerate(rows):
            row = {"hour": hour, "utc_timestamp": str(prices.timestamps[hour]) + ":00Z",
                   "price": float(info["price"][i])}
            row.update({v.name: float(info["u"][i, j]) for j, v in enumerate(plant.inputs)})
            row.update({v.name: float(x[i, j]) for j, v in enumerate(plant.states)})
            if plant.storage is not None:
                row[plant.storage.name] = float(end[i, plant.n_x])
            r.append(row)
        cost += float(info["cost"][chosen[0]])
        ss_cost += float(info["steady_state_cost"][chosen[0]])
        bar.update(note=f"economic cost so far {cost / ss_cost:.4f}" + (" (the first plant)" if len(chosen) > 1
                                                                          else ""))
    bar.close()
    out = []
    for i in chosen:
        case, label, case_rows, case_controller = cases[i], labels[i], rows[i], per_case[i]
        metrics = metrics_from_rows(case_rows, plant)
        metrics.update({"process": plant.name, "controller": kind, "mpc_penalty": mpc_penalty,
                        "label": label or default_label(kind, mpc_penalty, mpc_overrides,
                                                        policy_kind_of(case_controller)) + case.label(),
                        "checkpoint": path_from_here(checkpoint), "prices": prices.source,
                        "prices_sha256": prices.sha256,
                        "window_start": str(prices.start), "time_per_step_median_s": float(np.median(seconds)),
                        "time_per_step_p95_s": float(np.percentile(seconds, 95))})
        if not case.nominal:
            metrics.update({"case": case.name, "plant_factor": dict(case.plant), "measurement_noise": case.noise,
                            "noise_seed": (noise_seed if case.noise else None) if noise_seeds is None
                            else noise_seeds[i]})  # (the seed its env drew from)
            if case.noise and noise_seeds is not None:
                metrics["noise_draws"] = "own"  # (its own generator: independent of the batch)
        if len(cases) > 1:
            metrics["batch_of_cases"] = len(cases)
        if isinstance(case_controller, KoopmanController):
            metrics.update(case_controller.statistics(i))  # (this plant's row of the batch)
        elif hasattr(case_controller, "statistics"):
            metrics.update(case_controller.statistics())
        if policy_kind_of(case_controller) == "mlp":
            metrics["policy"] = "mlp"  # (a Koopman controller's files keep the keys they had before issue 40)
        if mpc_overrides:
            metrics["mpc_overrides"] = dict(mpc_overrides)
        out.append((metrics, case_rows))
    return out


def metrics_from_rows(rows: list[dict], process: Process | None = None) -> dict:
    """The SPEC 8 metrics from a trajectory (so that metrics.json can be recomputed from trajectory.csv) of
    `process` (default the CSTR): the economic cost of its priced inputs over that of its steady state, and the
    violations of its bounded variables (the CSTR's c, T and S)."""
    process = process or get_process("cstr")
    names = [v.name for v in process.bounded]
    priced = [v.name for v, w in zip(process.inputs, process.price_weights) if w != 0]  # (only these are read)
    a = {k: np.array([float(r[k]) for r in rows]) for k in ("price", *priced, *names)}
    u = np.stack([a.get(v.name, np.zeros(len(rows))) for v in process.inputs], 1)
    cost = (a["price"] * process.priced(u) * G.DT_CTRL).sum()
    ss_cost = (a["price"] * process.steady_state_priced * G.DT_CTRL).sum()
    distance = process.violation(np.stack([a[n] for n in names], 1))
    violated = distance > 0
    metrics = {"economic_cost": float(cost / ss_cost), "violation_pct": float(100 * violated.any(1).mean()),
               "avg_violation_size": float(distance[violated].mean()) if violated.any() else None,
               "hours": len(rows)}
    # Beyond the paper (SPEC 8): the share of hours violating by more than a threshold, which separates grazes of
    # a bound from real violations, in all and per variable.
    for name, threshold in VIOLATION_THRESHOLDS.items():
        above = distance > threshold
        metrics[f"violation_pct_gt_{name}"] = float(100 * above.any(1).mean())
        metrics[f"violation_pct_gt_{name}_by_variable"] = dict(zip(names, (100 * above.mean(0)).tolist()))
    return metrics


def write_outputs(out: pathlib.Path, metrics: dict, rows: list[dict]) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    with open(out / "trajectory.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]) if rows else columns(get_process(metrics.get("process",
                                                                                                     "cstr"))))
        w.writeheader()
        w.writerows(rows)
    plot(out / "trajectory.png", rows, metrics)


PLOT_HOURS = 336  # the figure shows the first two weeks (the whole half-year is unreadable at this size)


def plot(path: pathlib.Path, rows: list[dict], metrics: dict) -> None:
    plot_trajectories(path, [(metrics["label"], rows)], f"{metrics['label']}: economic cost "
                      f"{metrics['economic_cost']:.3f}, violations {metrics['violation_pct']:.1f} %"
                      + synthetic_note([metrics]), 0, PLOT_HOURS, process_of(metrics))



def parse_settings(items: list[str], flag: str = "--mpc", example: str = "KEY=VALUE") -> dict:
    """["key=value", ...] -> {key: value}, the values read as YAML scalars (numbers, booleans, strings)."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"{flag} takes {example}, got {item!r}")
        out[key] = yaml.safe_load(value)
    return out


def plant_case(items: list[str], noise: float, name: str = "cli", process: str = "cstr") -> PlantCase:
    """--plant k=1.05 T_f=0.99 and --noise as a PlantCase, checked as EnvConfig checks them (the process's parameter
    names, ranges)."""
    plant = parse_settings(items, "--plant", "PARAM=FACTOR (e.g. k=1.05)")
    plant = check_plant_factor(plant, get_process(process))
    check_noise(noise)
    return PlantCase(name, plant, noise)


@exit_on_interrupt("evaluate", "nothing was written")
def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--controller", choices=CONTROLLERS, required=True)
    p.add_argument("--checkpoint", default=None)
    p.add_argument("--process", default=None,
                   help="the process (default: a Koopman controller's own, from its file; else cstr)")
    p.add_argument("--prices", default="auto", help="price CSV (default: the shared data file, else synthetic)")
    p.add_argument("--window", default="test", help='"test", "train" or "START..END"')
    p.add_argument("--penalty", choices=("quadratic", "exact"), default=None,
                   help="slack penalty of the controller's MPC: M s^2 or M (s + s^2) (no tiny violations); default: "
                        "the controller's own (stored with a shac/ppo checkpoint; quadratic for si and nmpc)")
    p.add_argument("--label", default=None, help="row name in training/report.py (default: the controller, with "
                                                 "_exact for the exact penalty and the --mpc settings that change it)")
    p.add_argument("--mpc", nargs="+", default=[], metavar="KEY=VALUE",
                   help="other MPC settings of a Koopman controller, e.g. backoff_c=0.05 backend=warp; of the NMPC: "
                        "hours=24 (known prices), terminal=value terminal_value=75 (the plan's end)")
    p.add_argument("--plant", nargs="+", default=[], metavar="PARAM=FACTOR",
                   help="evaluate on a mismatched plant: factors on SPEC 1's parameters (V, k, N, T_f, T_c, "
                        "alpha_c), e.g. k=1.05 T_f=0.99; the controller keeps its own model")
    p.add_argument("--noise", type=float, default=0.0,
                   help="measurement noise on the observed c and T: standard deviation as a share of each one's "
                        "range (e.g. 0.005)")
    p.add_argument("--noise-seed", type=int, default=0, help="seed of the measurement noise (default 0)")
    p.add_argument("--out", type=pathlib.Path, default=None,
                   help="output folder (default: runs/eval/<run>-<file>_<label>_<window>)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing evaluation in the output folder")
    a = p.parse_intermixed_args(argv)
    try:
        settings = parse_settings(a.mpc)
        process = controller_process(a.controller, a.checkpoint, a.process)
        case = plant_case(a.plant, a.noise, process=process)
        # the controller (cheap to build) first: its penalty names the default label and output folder, which are
        # checked before the evaluation runs
        controller, penalty = make_controller(a.controller, a.checkpoint, penalty=a.penalty, mpc_overrides=settings,
                                              process=process)
        label = a.label or default_label(a.controller, penalty, settings, policy_kind_of(controller)) + case.label()
        out = a.out or default_out({"checkpoint": a.checkpoint, "label": label}, a.window)
        if (out / "metrics.json").is_file() and not a.overwrite:
            sys.exit(f"evaluate: {out} already holds an evaluation; pass --overwrite to replace it, or --out DIR")
        prices = resolve_prices(a.prices, a.window)
        metrics, rows = evaluate(a.controller, prices, a.checkpoint, penalty=a.penalty, label=label,
                                 progress=True, mpc_overrides=settings, case=case, noise_seed=a.noise_seed,
                                 process=process)
    except (FileNotFoundError, ValueError, TypeError, PriceDataError) as e:
        sys.exit(f"evaluate: {e}")
    write_outputs(out, metrics, rows)
    size = f"{metrics['avg_violation_size']:.2e}" if metrics["avg_violation_size"] is not None else "-"
    print(f"{metrics['label']}: {metrics['hours']} h, economic cost {metrics['economic_cost']:.4f}, violations "
          f"{metrics['violation_pct']:.2f} % (> 1e-4: {metrics['violation_pct_gt_1e-4']:.2f} %, > 1e-3: "
          f"{metrics['violation_pct_gt_1e-3']:.2f} %; avg size {size}), "
          f"{1e3 * metrics['time_per_step_median_s']:.1f} ms "
          f"per step (p95 {1e3 * metrics['time_per_step_p95_s']:.1f}); wrote {out}")


if __name__ == "__main__":
    main()
