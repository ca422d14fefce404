"""The plug-in acceptance check (issue 36): a process defined outside the package (tests/toy_process.py, a heated
tank with one state, one input and no storage) goes through every stage a user runs, by the same commands as the
CSTR, with nothing of the package changed: system identification, SHAC, PPO, a 48-hour evaluation (the Koopman
controllers and the NMPC) and the report, whose rows name the process.

Run from the command line, the process is named `toy_process:heated_tank` (module:name): the module is imported,
which registers it."""
import json

import pytest
import torch
import toy_process  # noqa: F401  (registers heated_tank, as importing their module does for a user)

from training.agents import ppo, shac
from training.evaluation import evaluate
from training.identification import sysid
from training.reporting import report

SPEC = "toy_process:heated_tank"
WINDOW = "2018-03-26T00..2018-03-27T23"  # 48 hours of the test window (synthetic prices: no data file needed)


@pytest.fixture(scope="module")
def toy_model(tmp_path_factory):
    """Koopman-SI of the tank: one seed, a few epochs on a little data."""
    root = tmp_path_factory.mktemp("toy")
    sysid.main([f"process={SPEC}", "name=si", f"out_dir={root}", "num_seeds=1", "threads=1", "data.num_trajectories=8",
                "data.num_train=6", "data.hours=24", "train.max_epochs=3", "model.latent_dim=4", "model.hidden=[4]"])
    return root, root / "si" / "model.pt"


def test_a_process_defined_outside_the_package_runs_through_every_stage(toy_model, capsys):
    root, model_path = toy_model
    model = torch.load(model_path, weights_only=False)
    assert model["extra"]["process"] == SPEC and model["config"]["state_dim"] == model["config"]["control_dim"] == 1
    assert json.loads((root / "si" / "metrics.json").read_text())["prediction_rmse_scaled"]["1h"].keys() == {"T"}

    common = [f"process={SPEC}", "prices=synthetic", f"init_model={model_path}", "threads=1", "env.episode_length=24",
              "validation.every=0", "mpc.backend=ipm", "mpc.compile=false"]
    shac.main(["--num-envs", "4", "--name", "shac", f"out_dir={root}", "horizon=6", "iterations=2", "checkpoint_every=1",
               "critic_iterations=2", "critic_minibatches=2", *common])
    ppo.main(["--num-envs", "4", "--name", "ppo", f"out_dir={root}", "rollout_steps=16", "batch_size=8",
              "total_timesteps=16", "checkpoint_every=1", *common])
    for run in ("shac", "ppo"):
        assert (root / run / "selected.pt").is_file() and (root / run / "checkpoint.pt").is_file()
        selected = torch.load(root / run / "selected.pt", weights_only=False)["extra"]
        assert selected["process"] == SPEC and selected["algorithm"] == run
    assert "process: toy_process:heated_tank" in (root / "shac" / "config.yaml").read_text()

    evals = root / "eval"
    for controller, extra in (("shac", ["--checkpoint", str(root / "shac" / "selected.pt")]),
                              ("ppo", ["--checkpoint", str(root / "ppo" / "selected.pt")]),
                              ("si", ["--checkpoint", str(model_path)]),
                              ("nmpc", ["--process", SPEC]), ("steady", ["--process", SPEC])):
        evaluate.main(["--controller", controller, *extra, "--prices", "synthetic", "--window", WINDOW,
                       "--out", str(evals / controller), "--mpc", "backend=ipm", "compile=false"]
                      if controller in ("shac", "ppo", "si") else
                      ["--controller", controller, *extra, "--prices", "synthetic", "--window", WINDOW,
                       "--out", str(evals / controller)])
        metrics = json.loads((evals / controller / "metrics.json").read_text())
        assert metrics["process"] == "heated_tank" and metrics["hours"] == 48
        assert set(metrics["violation_pct_gt_1e-3_by_variable"]) == {"T"}  # the tank's one bounded variable
        header = (evals / controller / "trajectory.csv").read_text().splitlines()[0]
        assert header == "hour,utc_timestamp,price,Q,T"
    steady = json.loads((evals / "steady" / "metrics.json").read_text())
    assert steady["economic_cost"] == pytest.approx(1.0) and steady["violation_pct"] == 0.0
    nmpc = json.loads((evals / "nmpc" / "metrics.json").read_text())
    assert nmpc["nmpc_failures"] == 0 and nmpc["economic_cost"] < 1.0  # it moves the heating to the cheap hours

    capsys.readouterr()
    report.main(["--runs", str(evals), "--window-start", "2018-03-26T00", "--out", str(root / "table.md")])
    table = (root / "table.md").read_text()
    for controller in ("shac", "ppo", "si", "nmpc", "steady"):
        assert f"| {controller} (heated_tank) |" in table
    assert table.count("(heated_tank)") == 5  # one row each, apart from any CSTR row


def test_a_process_named_by_module_is_imported_and_a_bad_one_is_refused():
    from warp_cstr.processes import get_process

    assert get_process(SPEC).name == "heated_tank"
    with pytest.raises(ValueError, match="cannot import module 'no_such_module'"):
        get_process("no_such_module:tank")
    with pytest.raises(ValueError, match="unknown process 'tank'"):
        get_process("toy_process:tank")


def test_a_process_brings_its_own_si_data_settings_and_a_run_overrides_them():
    import dataclasses

    from training.identification.sysid import SysIdConfig
    from warp_cstr.config import load_config
    from warp_cstr.processes import get_process, register

    short = dataclasses.replace(get_process(SPEC), name="heated_tank_short", sysid_data={"hours": 12, "seed": 3})
    register(short, replace=True)
    cfg = load_config(SysIdConfig, None, ["process=heated_tank_short", "data.seed=5"])
    assert (cfg.data.hours, cfg.data.seed, cfg.data.process) == (12, 5, "heated_tank_short")
    assert (cfg.model.state_dim, cfg.model.control_dim) == (1, 1)
    assert load_config(SysIdConfig, None, []).data.hours == 120  # the CSTR's defaults, untouched
