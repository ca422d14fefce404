"""Sweeps on Ray (training/sweep.py): the sweep file, run names and identities, a tiny sweep under a local Ray
with its summary, and a sweep killed after its first finished run and started again."""
import contextlib
import json
import os
import pathlib
import signal
import subprocess
import sys
import time

import pytest
from conftest import die_with_parent, interrupt_when, quiet

from training.models.koopman import KoopmanModel
from training.reporting import report
from training.reporting import tradeoff as plot_tradeoff
from training.studies.sweep import Paths, check_identity, dry_run, expand, identity, load_sweep, resolve
from warp_cstr import ConfigError

ROOT = pathlib.Path(__file__).resolve().parents[1]
TINY_SHAC = ["num_envs=4", "horizon=4", "iterations=3", "checkpoint_every=2", "critic_iterations=2",
             "critic_minibatches=2", "env.episode_length=6", "mpc.compile=false"]
TINY_PPO = ["num_envs=4", "rollout_steps=16", "batch_size=8", "total_timesteps=48", "checkpoint_every=1",
            "env.episode_length=6", "mpc.compile=false"]
WINDOW = "2018-04-02..2018-04-03"


def write_sweep(path, init_model, with_ppo=True):
    groups = [{"name": "shac", "algorithm": "shac", "seeds": 2, "overrides": TINY_SHAC + [f"init_model={init_model}"],
               "grid": {"actor_lr": [1.0e-5, 2.0e-5]}}]
    if with_ppo:
        groups.append({"name": "ppo", "algorithm": "ppo", "seeds": [0],
                       "overrides": TINY_PPO + [f"init_model={init_model}"]})
    path.write_text(json.dumps({"name": "tiny", "threads": 1, "groups": groups,
                                "evaluate": {"window": WINDOW, "exact": True, "rollout_envs": 4}}))
    return path


def sweep_cmd(sweep_file, base, *extra):
    return [sys.executable, str(ROOT / "training" / "sweep.py"), str(sweep_file), "--runs-dir", str(base / "runs"),
            "--results-dir", str(base / "results"), "--status-every", "5", *extra]


def comparable(summary):
    """A summary's per-run metrics without what differs between two runs of the same computation (when, how fast)."""
    runs = {}
    for name, r in summary["runs"].items():
        evals = {v: {k: x for k, x in m.items() if k != "time_per_step_median_s"} for v, m in r["evaluations"].items()}
        runs[name] = {"config": r["config"], "seed": r["seed"], "evaluations": evals, "rollout": r["rollout"]}
    return runs


# --- the sweep file and run identities --------------------------------------------------------------------------

def test_runs_are_named_by_configuration_and_seed(tmp_path, init_model):
    sweep = load_sweep(write_sweep(tmp_path / "tiny.yaml", init_model))
    runs = expand(sweep)
    assert [r.name for r in runs] == ["shac_actor_lr-1e-5_seed0", "shac_actor_lr-1e-5_seed1",
                                      "shac_actor_lr-2e-5_seed0", "shac_actor_lr-2e-5_seed1", "ppo_seed0"]
    assert runs[2].overrides[-1] == "actor_lr=2e-05" and runs[2].config == "shac_actor_lr-2e-5"
    rc, cfg = resolve(runs[2], sweep, tmp_path / "runs")
    assert cfg.actor_lr == 2e-5 and cfg.seed == 0 and rc.threads == 1 and rc.name == runs[2].name


def test_order_seed_starts_every_configurations_first_seed_first(tmp_path, init_model):
    sweep = load_sweep(write_sweep(tmp_path / "tiny.yaml", init_model))
    sweep.order = "seed"
    assert [r.name for r in expand(sweep)] == ["shac_actor_lr-1e-5_seed0", "shac_actor_lr-2e-5_seed0", "ppo_seed0",
                                               "shac_actor_lr-1e-5_seed1", "shac_actor_lr-2e-5_seed1"]


@pytest.mark.parametrize("text, message", [
    ("groups: []", "at least one group"),
    ("grups: [{name: a, algorithm: shac}]", "unknown key"),
    ("groups: [{name: a, algorithm: sac}]", "algorithm must be one of"),
    ("groups: [{name: a, algorithm: shac, seeds: 0}]", "seeds must be"),
    ("groups: [{name: a b, algorithm: shac}]", "must be letters"),
    ("groups: [{name: a, algorithm: shac, overrides: [lr]}]", "KEY=VALUE"),
    ("groups: [{name: a, algorithm: shac}, {name: a, algorithm: shac}]", "two runs are named a_seed0"),
    ("groups: [{name: a, algorithm: shac}]\nevaluate: {windw: test}", "evaluate: unknown key"),
    ("groups: [{name: a, algorithm: shac, overrides: [no_such_key=1]}]", "run a_seed0: .*unknown key"),
    ("groups: [", "not valid YAML"),
    ("order: random\ngroups: [{name: a, algorithm: shac}]", "order must be 'file' or 'seed'"),
])
def test_bad_sweep_files_are_refused_with_the_reason(tmp_path, text, message):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message):
        sweep = load_sweep(path)
        for run in expand(sweep):
            resolve(run, sweep, tmp_path)


def finished_run(tmp_path, init_model, edit=lambda recorded: None):
    """The tiny sweep's first run recorded as finished (its identity passed through `edit` first)."""
    sweep = load_sweep(write_sweep(tmp_path / "tiny.yaml", init_model))
    run = expand(sweep)[0]
    paths = Paths(tmp_path / "runs", tmp_path / "results")
    cfg = resolve(run, sweep, paths.runs)
    blob = pathlib.Path(init_model).read_bytes()
    recorded = identity(*cfg, sweep, blob)
    edit(recorded)
    stored = paths.results / "tiny" / run.name / "sweep_run.json"
    stored.parent.mkdir(parents=True)
    stored.write_text(json.dumps({**recorded, "finished": "2026-12-15T00:00:00"}))
    return sweep, run, paths, cfg, blob


def test_a_changed_configuration_under_the_same_name_is_refused(tmp_path, init_model):
    sweep, run, paths, cfg, blob = finished_run(tmp_path, init_model)
    assert check_identity(run, identity(*cfg, sweep, blob), paths) == "finished"
    changed = resolve(type(run)(**{**run.__dict__, "overrides": run.overrides + ["gamma=0.9"]}), sweep, paths.runs)
    with pytest.raises(ConfigError, match=r"another configuration .*gamma: 0.99 -> 0.9"):
        check_identity(run, identity(*changed, sweep, blob), paths)
    with pytest.raises(ConfigError, match="init_model_sha256"):
        check_identity(run, identity(*cfg, sweep, blob + b"x"), paths)


def test_dry_run_checks_identities_as_the_sweep_would(tmp_path, init_model):
    sweep, run, paths, cfg, blob = finished_run(tmp_path, init_model)
    states = dict((r.name, state) for r, state in dry_run(sweep, paths))
    assert states[run.name] == "finished" and set(states.values()) == {"finished", "to run"}
    sweep.groups[0].overrides = sweep.groups[0].overrides + ["gamma=0.9"]  # the same name, another configuration
    states = dict((r.name, state) for r, state in dry_run(sweep, paths))  # every run listed, none raises
    assert states[run.name].startswith("refused: ") and "gamma: 0.99 -> 0.9" in states[run.name]
    assert "delete" not in states[run.name]  # committed results are never to be deleted
    assert list(states.values()).count("to run") == 4


def committed_smoke_sweep(tmp_path, model_bytes=None):
    """The committed smoke sweep (its file and results) in a folder of its own, as a fresh clone has it; with
    `model_bytes`, runs/sysid/default/model.pt holds them (as after the README's `python training/sysid.py`)."""
    import shutil

    shutil.copytree(ROOT / "results" / "smoke", tmp_path / "results" / "smoke")
    shutil.copy(ROOT / "configs" / "sweeps" / "smoke.yaml", tmp_path / "smoke.yaml")
    if model_bytes is not None:
        (tmp_path / "runs" / "sysid" / "default").mkdir(parents=True)
        (tmp_path / "runs" / "sysid" / "default" / "model.pt").write_bytes(model_bytes)
    return [sys.executable, str(ROOT / "training" / "sweep.py"), "smoke.yaml", "--dry-run"]


def remade_model_bytes(tmp_path):
    """The smoke sweep's recorded initial model made again, equal up to round-off but not byte for byte (as
    `python training/sysid.py` gives it on another machine)."""
    import torch

    store = ROOT / "results" / "smoke" / "init_models"
    model = KoopmanModel.load(store / f"{json.loads((store / 'index.json').read_text())['runs/sysid/default/model.pt']}.pt")
    with torch.no_grad():
        next(model.parameters()).mul_(1 + 3e-15)
    model.save(tmp_path / "remade.pt")
    return (tmp_path / "remade.pt").read_bytes()


def test_the_committed_sweeps_stay_finished_after_the_readmes_sysid(tmp_path, price_file):
    """Issue 42, 3: a remade SI model (other bytes) must not turn committed runs into refusals."""
    cmd = committed_smoke_sweep(tmp_path, remade_model_bytes(tmp_path))
    env = {**os.environ, "WARP_CSTR_PRICE_FILE": str(price_file)}
    done = subprocess.run(cmd, preexec_fn=die_with_parent, cwd=tmp_path, capture_output=True, text=True, timeout=300, env=env)
    assert done.returncode == 0, done.stdout + done.stderr
    states = [line.split()[2] for line in done.stdout.splitlines()]
    assert states == ["finished"] * 3, done.stdout
    index = tmp_path / "results" / "smoke" / "init_models" / "index.json"
    assert index.read_bytes() == (ROOT / "results" / "smoke" / "init_models" / "index.json").read_bytes()


def test_a_dry_run_without_the_price_file_lists_every_run(tmp_path):
    """Issue 42, 3: the dry run names each run's state (refused: other prices) instead of stopping at the first."""
    cmd = committed_smoke_sweep(tmp_path)  # the tests hide the price file: synthetic prices here
    done = subprocess.run(cmd, preexec_fn=die_with_parent, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert done.returncode == 1
    assert [line.split()[2] for line in done.stdout.splitlines()] == ["refused"] * 3, done.stdout
    assert "3 of 3 run(s) would be refused" in done.stderr and "warp_cstr.fetch" in done.stderr
    assert "delete" not in done.stderr


def _one_shac_group(tmp_path, target, seeds=1):
    """A sweep "s" of one SHAC group starting from `target`: (its resolved runs, the sweep, its paths)."""
    body = {"name": "s", "groups": [{"name": "a", "algorithm": "shac", "seeds": seeds,
                                     "overrides": [f"init_model={target}"]}]}
    (tmp_path / "s.yaml").write_text(json.dumps(body))
    sweep = load_sweep(tmp_path / "s.yaml")
    paths = Paths(tmp_path / "runs" / "sweeps", tmp_path / "results")
    return [(r, *resolve(r, sweep, paths.runs)) for r in expand(sweep)], sweep, paths


def test_the_status_table_gives_a_running_runs_time_left_at_its_pace():
    """After a minute of training seen, a running run's line says how long it has left at the pace since."""
    from training.studies.sweep import Run, note_progress, status_table

    runs = [Run(sweep="s", name=n, config="shac", algorithm="shac", seed=0, overrides=()) for n in ("a", "b")]
    states = {"a": {"state": "running", "phase": "train", "iteration": 850, "total": 1000}, "b": {"state": "queued"}}
    note_progress(states["a"], now=0.0)
    assert "850/1000\n" in status_table(states, runs, now=30.0) + "\n"  # too soon for a pace
    states["a"]["iteration"] = 880  # 30 iterations in 2 minutes: 120 left take 8
    note_progress(states["a"], now=120.0)  # (the first sighting stays)
    table = status_table(states, runs, now=120.0)
    assert "train 880/1000, ~8 min left" in table and "queued" in table.splitlines()[2], table
    states["a"].update(iteration=881, total=100000)
    assert "~106.6 h left" in status_table(states, runs, now=120.0)


def test_a_sweep_runs_from_the_initial_model_it_recorded(tmp_path, tiny_si_model):
    from training.studies.sweep import ensure_init_models

    target = tmp_path / "runs" / "sysid" / "default" / "model.pt"
    runs, sweep, paths = _one_shac_group(tmp_path, target)
    first = ensure_init_models(runs, sweep, paths, lambda p, process: tiny_si_model.save(p), quiet)
    index = (paths.results / "s" / "init_models" / "index.json").read_text()
    other = tmp_path / "other.pt"
    KoopmanModel(seed=5).save(other)
    target.write_bytes(other.read_bytes())  # the file at the path remade (or replaced)
    said = []
    again = ensure_init_models(runs, sweep, paths, lambda p, process: pytest.fail("made again"), said.append)
    assert again == first  # the recorded model, not the file at the path
    assert target.read_bytes() == other.read_bytes()  # which is left as it is
    assert (paths.results / "s" / "init_models" / "index.json").read_text() == index
    assert any("is not the initial model this sweep recorded" in line for line in said)


def test_a_sweep_refuses_to_continue_on_other_prices(tmp_path, init_model):
    def made_on_the_file(recorded):
        assert recorded["prices_used"] == "synthetic(seed=0)"  # what "auto" gives here (the file is hidden)
        recorded["prices_used"] = "sha256:" + "ab" * 32

    sweep, run, paths, cfg, blob = finished_run(tmp_path, init_model, made_on_the_file)
    with pytest.raises(ConfigError, match="was made on other prices .*continue the sweep where the same price file"):
        check_identity(run, identity(*cfg, sweep, blob), paths)


def test_a_field_added_after_a_run_counts_as_unchanged_only_at_its_default(tmp_path, init_model):
    def added_later(recorded):  # as if these fields were added after the run
        del recorded["config"]["mpc"]["u_reg"], recorded["config"]["gamma"]

    sweep, run, paths, cfg, blob = finished_run(tmp_path, init_model, added_later)
    assert check_identity(run, identity(*cfg, sweep, blob), paths) == "finished"  # both at their defaults
    changed = resolve(type(run)(**{**run.__dict__, "overrides": run.overrides + ["mpc.u_reg=1e-5"]}), sweep,
                      paths.runs)
    # (the record is read as today's config class reads it: the missing field at the default it was made under)
    with pytest.raises(ConfigError, match=r"mpc.u_reg: 1e-06 -> 1e-05"):
        check_identity(run, identity(*changed, sweep, blob), paths)


def test_a_record_of_a_renamed_setting_compares_by_its_meaning(tmp_path, init_model):
    """Issue 36: the margins were flat fields (backoff_c: 0.05) and are now a mapping (backoff: {c: 0.05}); a record
    of either spelling is the same run, and a changed margin is still a change."""
    def old_spelling(recorded):
        mpc = recorded["config"]["mpc"]
        del mpc["backoff"], mpc["backoff_lower_extra"]
        mpc.update(backoff_c=0.05, backoff_T=0.0, backoff_S=0.0, backoff_c_lower_extra=0.0)

    sweep, run, paths, cfg, blob = finished_run(tmp_path, init_model, old_spelling)
    with_margin = resolve(type(run)(**{**run.__dict__, "overrides": run.overrides + ["mpc.backoff_c=0.05"]}), sweep,
                          paths.runs)
    assert check_identity(run, identity(*with_margin, sweep, blob), paths) == "finished"
    changed = resolve(type(run)(**{**run.__dict__, "overrides": run.overrides + ["mpc.backoff_c=0.1"]}), sweep,
                      paths.runs)
    with pytest.raises(ConfigError, match=r"mpc.backoff.c: 0.05 -> 0.1"):
        check_identity(run, identity(*changed, sweep, blob), paths)


# --- sweeps under a local Ray -------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def tiny_sweep(init_model, tmp_path_factory):
    """The tiny sweep (2 configurations x 2 seeds of tiny SHAC runs, one tiny PPO run), uninterrupted."""
    base = tmp_path_factory.mktemp("sweep")
    sweep_file = write_sweep(base / "tiny.yaml", init_model)
    done = subprocess.run(sweep_cmd(sweep_file, base), preexec_fn=die_with_parent, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    return base, done.stdout


def test_a_tiny_sweep_runs_everything_and_summarises_it(tiny_sweep):
    base, out = tiny_sweep
    assert "5 finished" in out and "| shac_actor_lr-2e-5 | " in out  # the status lines and the summary
    summary = json.loads((base / "results" / "tiny" / "summary.json").read_text())
    configs = summary["configs"]
    assert {k: len(c["seeds"]) for k, c in configs.items()} == {"ppo": 1, "shac_actor_lr-1e-5": 2,
                                                                "shac_actor_lr-2e-5": 2}
    for c in configs.values():
        assert set(c["evaluations"]) == {WINDOW, f"{WINDOW}_exact", f"{WINDOW}_validated", f"{WINDOW}_validated_exact"}
        assert all(e["n"] == len(c["seeds"]) and 0 < e["economic_cost"]["mean"] < 2 for e in c["evaluations"].values())
        assert c["rollout"]["n"] == len(c["seeds"])
    run = base / "results" / "tiny" / "shac_actor_lr-1e-5_seed1"
    for f in ("selected.pt", "validated.pt", "config.yaml", "curve.json", "rollout.json", f"eval_{WINDOW}/metrics.json",
              f"eval_{WINDOW}_validated_exact/metrics.json"):
        assert (run / f).is_file(), f
    assert (base / "results" / "tiny" / "curves" / "shac_actor_lr-1e-5.png").is_file()
    table = (base / "results" / "tiny" / "table.md").read_text()
    evaluations, selection = table.split("\n\n")[:2]
    assert ("synthetic(seed=0)" in evaluations) == ("not results" in table)  # synthetic prices: a note at the end
    assert evaluations.count("\n") == 1 + 3 * 4  # header + 3 configurations x 2 selections x 2 penalties
    assert len(selection.strip().splitlines()) == 2 + 3 and "| validated at iteration |" in selection
    per_run = (base / "results" / "tiny" / "runs.md").read_text()
    assert per_run.count("\n") == 2 + 5 and "| shac_actor_lr-2e-5_seed1 | " in per_run
    # the report reads the run directories too (same layout), and says the same
    assert report.sweep_summary(base / "runs" / "tiny")["configs"].keys() == configs.keys()


def test_the_tradeoff_figure_has_a_point_per_run_with_the_evaluation(tiny_sweep, tmp_path):
    base, _ = tiny_sweep
    out = tmp_path / "tradeoff.png"
    plot_tradeoff.main([str(base / "results" / "tiny"), "--evaluation", f"{WINDOW}_exact", "--out", str(out)])
    points = json.loads(out.with_suffix(".json").read_text())["points"]
    assert {k: len(v) for k, v in points.items()} == {"ppo": 1, "shac_actor_lr-1e-5": 2, "shac_actor_lr-2e-5": 2}
    summary = json.loads((base / "results" / "tiny" / "summary.json").read_text())
    cost, _, run = points["ppo"][0]
    assert cost == summary["runs"][run]["evaluations"][f"{WINDOW}_exact"]["economic_cost"] and out.is_file()
    with pytest.raises(SystemExit, match="no run has the evaluation 'test'"):
        plot_tradeoff.main([str(base / "results" / "tiny"), "--evaluation", "test", "--out", str(out)])


def test_a_sweep_started_again_runs_nothing_twice(tiny_sweep):
    base, _ = tiny_sweep
    again = subprocess.run(sweep_cmd(base / "tiny.yaml", base), preexec_fn=die_with_parent, cwd=ROOT, capture_output=True, text=True,
                           timeout=300)
    assert again.returncode == 0 and "5 finished before, 0 to run" in again.stdout


def test_a_killed_sweep_resumes_and_ends_as_an_uninterrupted_one(tiny_sweep, init_model, tmp_path):
    sweep_file = write_sweep(tmp_path / "tiny.yaml", init_model)
    results = tmp_path / "results" / "tiny"
    proc = subprocess.Popen(sweep_cmd(sweep_file, tmp_path, "--max-parallel", "1"), preexec_fn=die_with_parent, cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 300
        while not list(results.glob("*/sweep_run.json")) and time.monotonic() < deadline:
            time.sleep(0.5)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the driver, its local Ray and its workers, at once
        proc.wait()
    first = [p.parent.name for p in results.glob("*/sweep_run.json")]
    assert len(first) == 1 and len(list(results.glob("*_seed*/sweep_run.json"))) == 1
    again = subprocess.run(sweep_cmd(sweep_file, tmp_path), preexec_fn=die_with_parent, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stdout[-3000:] + again.stderr[-3000:]
    assert "1 finished before, 4 to run" in again.stdout
    log = (tmp_path / "runs" / "tiny" / first[0] / "log.txt").read_text()
    assert log.count(f"run {first[0]} (") == 1  # the finished run was not repeated
    resumed = json.loads((results / "summary.json").read_text())
    uninterrupted = json.loads((tiny_sweep[0] / "results" / "tiny" / "summary.json").read_text())
    assert comparable(resumed) == comparable(uninterrupted)


def test_a_failing_run_is_reported_with_its_log_and_does_not_stop_the_others(init_model, tmp_path):
    groups = [{"name": "good", "algorithm": "shac", "seeds": [0],
               "overrides": TINY_SHAC + [f"init_model={init_model}"]},
              {"name": "bad", "algorithm": "shac", "seeds": [0],
               "overrides": TINY_SHAC + [f"init_model={init_model}", f"prices={tmp_path}/missing.csv"]}]
    sweep_file = tmp_path / "fails.yaml"
    sweep_file.write_text(json.dumps({"name": "fails", "groups": groups,
                                      "evaluate": {"window": WINDOW, "rollout": False}}))
    done = subprocess.run(sweep_cmd(sweep_file, tmp_path), preexec_fn=die_with_parent, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert done.returncode != 0
    log = tmp_path / "runs" / "fails" / "bad_seed0" / "log.txt"
    assert "run bad_seed0 failed:" in done.stdout and f"log: {log}" in done.stdout
    assert "missing.csv" in log.read_text()
    assert "1 run(s) failed: bad_seed0" in done.stderr
    assert (tmp_path / "results" / "fails" / "good_seed0" / "sweep_run.json").is_file()
    assert not (tmp_path / "results" / "fails" / "bad_seed0").exists()


def test_initial_models_are_made_once_stored_and_restored_on_a_fresh_machine(tmp_path, tiny_si_model):
    from training.studies.sweep import ensure_init_models

    target = tmp_path / "runs" / "sysid" / "default" / "model.pt"
    body = {"name": "s",
            "groups": [{"name": "a", "algorithm": "shac", "seeds": 2, "overrides": [f"init_model={target}"]}]}
    (tmp_path / "s.yaml").write_text(json.dumps(body))
    sweep = load_sweep(tmp_path / "s.yaml")
    paths = Paths(tmp_path / "runs" / "sweeps", tmp_path / "results")
    runs = [(r, *resolve(r, sweep, paths.runs)) for r in expand(sweep)]
    made = []
    blobs = ensure_init_models(runs, sweep, paths, lambda p, process: made.append(p) or tiny_si_model.save(p), quiet)
    assert made == [str(target)] and set(blobs) == {"a_seed0", "a_seed1"}
    assert blobs["a_seed0"] == target.read_bytes()
    target.unlink()  # a fresh machine: runs/ is gone, the results folder is committed
    again = ensure_init_models(runs, sweep, paths, lambda p, process: pytest.fail("made again"), quiet)
    assert again == blobs and target.read_bytes() == blobs["a_seed0"]


def test_a_parked_run_resumes_on_a_fresh_clone_and_ends_bit_identical(init_model, tmp_path):
    """Issue 42, 8: kill a sweep mid-run, park it, take only results/ to a fresh machine, start it there: it resumes
    from the parked checkpoint, deletes the parked folder, and its results equal an uninterrupted run's."""
    import shutil

    import torch

    from training.studies.sweep import execute

    overrides = [o for o in TINY_SHAC if not o.startswith("iterations=")] + ["iterations=24", "validation.every=0"]
    body = {"name": "park", "threads": 1, "evaluate": {"window": WINDOW, "rollout": False},
            "groups": [{"name": "p", "algorithm": "shac", "seeds": [0], "overrides": overrides +
                        [f"init_model={init_model}"]}]}
    sweep_file = tmp_path / "park.yaml"
    sweep_file.write_text(json.dumps(body))
    first, fresh = tmp_path / "first", tmp_path / "fresh"
    ckpt = first / "runs" / "park" / "p_seed0" / "checkpoint.pt"
    before = _ray_processes(workers=True)
    proc = subprocess.Popen(sweep_cmd(sweep_file, first), preexec_fn=die_with_parent, cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 300
        while not ckpt.is_file() and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        # the machine goes away mid-run: the driver and every Ray process it started (a worker can outlive its
        # driver by seconds, long enough to finish this tiny run)
        os.killpg(proc.pid, signal.SIGKILL)
        for pid in _ray_processes(workers=True) - before:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        proc.wait()
    killed_at = torch.load(ckpt, weights_only=False)["iteration"]
    assert 0 < killed_at < 24 and not (first / "results" / "park" / "p_seed0").exists()
    parked = subprocess.run(sweep_cmd(sweep_file, first, "--park"), preexec_fn=die_with_parent, cwd=ROOT, capture_output=True, text=True,
                            timeout=120)
    assert parked.returncode == 0 and f"parked p_seed0 (iteration {killed_at}" in parked.stdout, parked.stdout
    inflight = first / "results" / "park" / "inflight" / "p_seed0"
    assert {"checkpoint.pt", "config.yaml", "sweep_run.json"} <= {p.name for p in inflight.iterdir()}
    shutil.copytree(first / "results", fresh / "results")  # a fresh clone: the committed results, no runs/
    listed = subprocess.run(sweep_cmd(sweep_file, fresh, "--dry-run"), preexec_fn=die_with_parent, cwd=ROOT, capture_output=True, text=True,
                            timeout=120)
    assert listed.stdout.split()[2] == "parked", listed.stdout
    again = subprocess.run(sweep_cmd(sweep_file, fresh), preexec_fn=die_with_parent, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stdout[-3000:] + again.stderr[-3000:]
    log = (fresh / "runs" / "park" / "p_seed0" / "log.txt").read_text()
    assert f"resumed {fresh / 'runs' / 'park' / 'p_seed0'} at iteration {killed_at}" in log, log[-2000:]
    assert not (fresh / "results" / "park" / "inflight" / "p_seed0").exists()
    # the same run uninterrupted, in this process
    sweep = load_sweep(sweep_file)
    threads = torch.get_num_threads()
    try:
        reference = execute(expand(sweep)[0], sweep, str(tmp_path / "ref"), pathlib.Path(init_model).read_bytes())
    finally:
        torch.set_num_threads(threads)
    done = fresh / "results" / "park" / "p_seed0"
    for name in ("selected.pt", "validated.pt"):
        if name not in reference:
            continue
        a, b = (torch.load(path, weights_only=False) for path in (done / name, tmp_path / "ref" / "park" / "p_seed0" / name))
        assert a["state_dict"].keys() == b["state_dict"].keys()
        assert all(torch.equal(a["state_dict"][k], b["state_dict"][k]) for k in a["state_dict"])
    for rel, data in reference.items():
        if rel.endswith("metrics.json"):
            m1, m2 = json.loads((done / rel).read_text()), json.loads(data)
            drop = ("time_per_step_median_s", "time_per_step_p95_s", "checkpoint")
            assert {k: v for k, v in m1.items() if k not in drop} == {k: v for k, v in m2.items() if k not in drop}
    assert json.loads((done / "curve.json").read_text()) == json.loads(reference["curve.json"])


COMMITTED_SWEEPS = sorted(p.parent.name for p in (ROOT / "results").glob("*/summary.json")
                          if any(p.parent.glob("*/sweep_run.json")))


@pytest.mark.parametrize("name", COMMITTED_SWEEPS)
def test_the_committed_summaries_are_what_report_makes_of_them(name, monkeypatch):
    """Issue 42, 6: a committed summary.json is never stale (the README's report command would rewrite it)."""
    from training.reporting.report import sweep_summary

    monkeypatch.chdir(ROOT)
    made = json.loads(json.dumps(sweep_summary(pathlib.Path("results") / name)))
    assert made == json.loads((ROOT / "results" / name / "summary.json").read_text())


def test_the_readmes_report_command_writes_under_runs(tmp_path, monkeypatch):
    """Issue 42, 6: summarising committed results writes runs/report/<sweep>/, never into results/ unasked."""
    import shutil

    shutil.copytree(ROOT / "results" / "smoke", tmp_path / "results" / "smoke")
    before = {p: p.read_bytes() for p in (tmp_path / "results").rglob("*") if p.is_file()}
    monkeypatch.chdir(tmp_path)
    report.main(["results/smoke", "--references", str(ROOT / "results" / "reference")])
    assert {p: p.read_bytes() for p in (tmp_path / "results").rglob("*") if p.is_file()} == before
    assert (tmp_path / "runs" / "report" / "smoke" / "table.md").is_file()
    assert "steady state" in (tmp_path / "runs" / "report" / "smoke" / "table.md").read_text()
    report.main(["results/smoke", "--in-place"])
    assert (tmp_path / "results" / "smoke" / "runs.md").is_file()


def _ray_processes(workers: bool = False) -> set[int]:
    """pids of local Ray daemons (raylet, GCS server) on this machine, and with `workers` its worker processes."""
    found = set()
    for proc in pathlib.Path("/proc").glob("[0-9]*"):
        try:
            cmd = (proc / "cmdline").read_bytes().replace(b"\0", b" ")
        except OSError:
            continue
        if b"/raylet/raylet" in cmd or b"/gcs/gcs_server" in cmd or (workers and (
                cmd.startswith(b"ray::") or b"default_worker.py" in cmd)):
            found.add(int(proc.name))
    return found


def ray_left(before: set, pid: int | None = None, timeout: float = 60) -> set:
    """The Ray processes started since `before` that are still there after waiting up to `timeout` s for them, and
    for the process `pid` where given (a zombie counts as gone), to go."""
    def pid_alive():
        stat = pathlib.Path(f"/proc/{pid}/stat")
        return pid is not None and stat.exists() and b"Z" not in stat.read_bytes().split()[2:3]
    deadline = time.monotonic() + timeout
    while (pid_alive() or _ray_processes() - before) and time.monotonic() < deadline:
        time.sleep(0.5)
    assert not pid_alive(), f"process {pid} still runs"
    return _ray_processes() - before


def endless_sweep(tmp_path, init_model) -> pathlib.Path:
    """A sweep file of one tiny SHAC run that never ends here (a million iterations)."""
    long_run = [o for o in TINY_SHAC if not o.startswith("iterations=")] + ["iterations=1000000"]
    sweep_file = tmp_path / "long.yaml"
    sweep_file.write_text(json.dumps({"name": "long", "groups": [{"name": "l", "algorithm": "shac", "seeds": [0],
                                                                  "overrides": long_run + [f"init_model={init_model}"]}]}))
    return sweep_file


@pytest.mark.skipif(not pathlib.Path("/proc/self/cmdline").exists(), reason="needs Linux /proc")
def test_killing_the_test_process_leaves_no_sweep_running(init_model, tmp_path):
    """Issue 42, 9: a test run killed mid-sweep (SIGKILL to pytest) leaves no sweep.py and no Ray behind."""
    before = _ray_processes()
    sweep_file = endless_sweep(tmp_path, init_model)
    parent = f"""
import subprocess, sys, time
sys.path.insert(0, {str(ROOT / "tests")!r})
from conftest import die_with_parent
p = subprocess.Popen({sweep_cmd(sweep_file, tmp_path)!r}, cwd={str(ROOT)!r}, preexec_fn=die_with_parent,
                     stdout=open({str(tmp_path / "out.txt")!r}, "w"), stderr=subprocess.STDOUT)
open({str(tmp_path / "pid")!r}, "w").write(str(p.pid))
time.sleep(600)
"""
    runner = subprocess.Popen([sys.executable, "-c", parent], preexec_fn=die_with_parent)
    deadline = time.monotonic() + 120
    while "running" not in ((tmp_path / "out.txt").read_text() if (tmp_path / "out.txt").exists() else ""):
        assert time.monotonic() < deadline and runner.poll() is None, "the sweep did not start"
        time.sleep(0.2)
    sweep_pid = int((tmp_path / "pid").read_text())
    assert _ray_processes() - before  # its local Ray is up
    runner.kill()  # as if pytest were killed
    runner.wait()
    assert not ray_left(before, pid=sweep_pid)


@pytest.mark.skipif(not pathlib.Path("/proc/self/cmdline").exists(), reason="needs Linux /proc")
def test_kill_stops_a_sweep_with_its_own_line_not_rays(init_model, tmp_path):
    """`kill PID` of a running sweep takes the same clean way out as Ctrl-C (one line, its Ray gone), although
    ray.init installs a SIGTERM handler of its own (a C stack dump, then an abort) after the sweep's."""
    before = _ray_processes()
    code, rest = interrupt_when(sweep_cmd(endless_sweep(tmp_path, init_model), tmp_path), "running",
                                sig=signal.SIGTERM)
    assert code == 1 and rest.strip().splitlines()[-1].startswith("sweep: interrupted; start it again"), rest
    assert "SIGTERM received" not in rest and "Traceback" not in rest, rest
    assert not ray_left(before)


def test_a_sweep_trained_first_is_tested_later_with_its_margins_without_training_again(init_model, tmp_path):
    """issue 37's order: train with the test evaluation off, choose margins on training prices, then write them and
    the test evaluation into the sweep file: the finished runs are evaluated, not trained again."""
    group = {"name": "shac", "algorithm": "shac", "seeds": [0], "overrides": TINY_SHAC + [f"init_model={init_model}"]}
    sweep_file = tmp_path / "later.yaml"
    sweep_file.write_text(json.dumps({"name": "later", "threads": 1, "groups": [group],
                                      "evaluate": {"test": False, "window": WINDOW, "exact": True, "rollout_envs": 4}}))
    first = subprocess.run(sweep_cmd(sweep_file, tmp_path), preexec_fn=die_with_parent, cwd=ROOT, capture_output=True,
                           text=True, timeout=600)
    assert first.returncode == 0, first.stdout[-3000:] + first.stderr[-3000:]
    results = tmp_path / "results" / "later" / "shac_seed0"
    trained = {f: (results / f).read_bytes() for f in ("selected.pt", "validated.pt", "rollout.json")}
    assert not list(results.glob("eval_*"))
    group["margins"] = {"c": 0.05, "S": 0.05}
    sweep_file.write_text(json.dumps({"name": "later", "threads": 1, "groups": [group],
                                      "evaluate": {"test": True, "window": WINDOW, "exact": True, "rollout_envs": 4}}))
    assert [state for _, state in dry_run(load_sweep(sweep_file), Paths(tmp_path / "runs", tmp_path / "results"))] == [
        "to evaluate"]
    second = subprocess.run(sweep_cmd(sweep_file, tmp_path), preexec_fn=die_with_parent, cwd=ROOT, capture_output=True,
                            text=True, timeout=600)
    assert second.returncode == 0, second.stdout[-3000:] + second.stderr[-3000:]
    assert "0 finished before, 1 to run" in second.stdout
    assert {f: (results / f).read_bytes() for f in trained} == trained  # not trained again
    evals = {p.parent.name: json.loads(p.read_text()) for p in results.glob("eval_*/metrics.json")}
    assert set(evals) == {f"eval_{WINDOW}{s}{e}" for s in ("", "_validated") for e in ("", "_exact", "_exact_margins")}
    plain, margins = evals[f"eval_{WINDOW}_exact"], evals[f"eval_{WINDOW}_exact_margins"]
    assert margins["label"] == "shac_exact_backoff_S-0.05_backoff_c-0.05" and plain["label"] == "shac_exact"
    assert margins["economic_cost"] != plain["economic_cost"]  # the margins changed the controller's moves
    assert json.loads((results / "sweep_run.json").read_text())["evaluate"]["test"] is True
    third = subprocess.run(sweep_cmd(sweep_file, tmp_path), preexec_fn=die_with_parent, cwd=ROOT, capture_output=True,
                           text=True, timeout=300)
    assert third.returncode == 0 and "1 finished before, 0 to run" in third.stdout


def test_an_initial_model_other_than_the_processs_default_is_not_made_by_the_default_si(tmp_path):
    """A sweep whose init_model names another sweep's model (configs/sweeps/horizon12.yaml's, from its SI sweep) is
    refused while that file is missing, instead of making it with the default SI under that name."""
    from training.studies.sweep import ensure_init_models

    target = tmp_path / "results" / "other_sysid" / "si_seed0" / "model.pt"
    runs, sweep, paths = _one_shac_group(tmp_path, target)
    with pytest.raises(ConfigError, match="not process cstr's default SI model .* make it first"):
        ensure_init_models(runs, sweep, paths, lambda p, process: pytest.fail("made"), quiet)
