"""SHAC on a small batch: a tiny run's outputs, resume after a kill, learning on a small problem, and the actor
gradient of one window against central finite differences."""
import json
import pathlib

import pytest
import torch
from conftest import quiet, window_gradient_check

from training.agents.shac import SHAC, SHACConfig, main, train
from training.common.run_config import RunConfig, load_run
from training.models.critic import td_lambda_targets
from training.models.koopman import KoopmanModel
from warp_cstr import ConfigError, load_config
from warp_cstr.prices import resolve_prices

# the tests' SHAC: a few environments, short windows, the quick critic
TINY = ["num_envs=4", "horizon=4", "iterations=3", "checkpoint_every=2", "critic_iterations=2",
        "critic_minibatches=2", "env.episode_length=6"]


def tiny_config(init_model, tmp_path, *extra):
    return load_run(SHACConfig, None, TINY + [f"init_model={init_model}", f"out_dir={tmp_path}", "name=run",
                                                 *extra])


def tiny_train(init_model, tmp_path, *extra, run_dir, **kw):
    run, cfg = tiny_config(init_model, tmp_path, *extra)
    return train(cfg, run_dir, run=run, **kw)


def test_td_lambda_targets_match_the_definition():
    g = torch.Generator().manual_seed(0)
    h, n, gamma, lam = 6, 3, 0.9, 0.7
    r, v = torch.randn(h, n, generator=g), torch.randn(h, n, generator=g)
    dones = torch.zeros(h, n, dtype=torch.bool)
    dones[2, :] = True  # an episode ends after step 2
    got = td_lambda_targets(r, v, dones, gamma, lam)
    # the lambda-weighted n-step returns, written out, within each episode segment
    for i in range(h):
        end = 2 if i <= 2 else h - 1  # last step of i's segment
        returns = []
        for k in range(i, end + 1):  # n-step return bootstrapping after step k
            returns.append(sum(gamma ** (j - i) * r[j] for j in range(i, k + 1)) + gamma ** (k - i + 1) * v[k])
        weights = [(1 - lam) * lam ** m for m in range(len(returns) - 1)] + [lam ** (len(returns) - 1)]
        expected = sum(w * G for w, G in zip(weights, returns))
        assert torch.allclose(got[i], expected, atol=1e-6), i


def test_tiny_run_writes_events_checkpoint_and_controller(init_model, tmp_path):
    run, cfg = tiny_config(init_model, tmp_path)
    trainer = train(cfg, tmp_path / "run", run=run, log=quiet)
    run = tmp_path / "run"
    assert trainer.iteration == 3
    assert list(run.glob("events.out.tfevents.*"))
    blob = torch.load(run / "checkpoint.pt", weights_only=False)
    assert blob["kind"] == "shac_checkpoint" and blob["iteration"] == 3
    selected = KoopmanModel.load(run / "selected.pt")
    info = json.loads((run / "selected.json").read_text())
    assert selected.extra["algorithm"] == "shac" and 0 <= info["iteration"] < 3
    assert load_run(SHACConfig, run / "config.yaml")[1].num_envs == 4
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    tags = EventAccumulator(str(run)).Reload().Tags()["scalars"]
    for tag in ("charts/avg_reward", "charts/violation_rate", "charts/sps", "losses/actor_loss",
                "losses/critic_loss", "losses/actor_grad_norm", "losses/critic_grad_norm", "time/qp_forward",
                "time/simulation",
                "time/backward", "time/critic", "charts/solver_not_converged", "charts/reward_constraint"):
        assert tag in tags, tag


class Killed(Exception):
    pass


# offset-free MPC in training (issue 26): the estimate lives across windows, so the checkpoint must carry it
OFFSET_FREE = ("mpc.offset_free=true", "mpc.offset_free_gain=0.5")


@pytest.mark.parametrize("extra", [(), OFFSET_FREE, ("policy=mlp", "mlp.hidden=[8]", "actor_lr=1e-3")],
                         ids=["plain", "offset_free", "mlp"])
def test_resume_after_a_kill_reproduces_the_uninterrupted_run(init_model, tmp_path, extra):
    full = tiny_train(init_model, tmp_path / "a", "iterations=4", *extra, run_dir=tmp_path / "a" / "run", log=quiet)

    def kill_after_iteration_3(line):
        if line.startswith("[    3/"):
            raise Killed  # after iteration 3; the last checkpoint is that of iteration 2

    run, cfg_b = tiny_config(init_model, tmp_path / "b", "iterations=4", *extra)
    with pytest.raises(Killed):
        train(cfg_b, tmp_path / "b" / "run", run=run, log=kill_after_iteration_3)
    assert torch.load(tmp_path / "b" / "run" / "checkpoint.pt", weights_only=False)["iteration"] == 2
    resumed = train(cfg_b, tmp_path / "b" / "run", run=run, resume=True, log=quiet)
    assert resumed.iteration == 4
    for (k, a), b in zip(full.model.state_dict().items(), resumed.model.state_dict().values()):
        assert torch.equal(a, b), k
    for a, b in zip(full.critic.state_dict().values(), resumed.critic.state_dict().values()):
        assert torch.equal(a, b)
    if extra == OFFSET_FREE:
        assert torch.equal(full.policy.offset.d, resumed.policy.offset.d)


def test_a_corrupt_checkpoint_falls_back_to_the_previous_one(init_model, tmp_path, capsys):
    from test_checkpoint import damage

    from training.evaluation.evaluate import main as evaluate_main

    args = ["--num-envs", "4", "--name", "cli", *TINY[1:], f"init_model={init_model}", f"out_dir={tmp_path}"]
    main(args)  # 3 iterations, checkpoints after 2 (now checkpoint.prev.pt) and 3
    run = tmp_path / "cli"
    assert torch.load(run / "checkpoint.prev.pt", weights_only=False)["iteration"] == 2
    damage(run / "checkpoint.pt", "truncated")
    capsys.readouterr()
    main(["--resume", str(run), "iterations=4"])
    assert "resuming from the previous checkpoint checkpoint.prev.pt" in capsys.readouterr().out
    assert torch.load(run / "checkpoint.pt", weights_only=False)["iteration"] == 4
    damage(run / "checkpoint.pt", "truncated")
    damage(run / "checkpoint.prev.pt", "garbage")
    with pytest.raises(SystemExit, match=r"shac: .*checkpoint\.pt cannot be read .* start the run again"):
        main(["--resume", str(run), "iterations=5"])
    damage(run / "selected.pt", "truncated")
    with pytest.raises(SystemExit, match=r"evaluate: .*selected\.pt \(Koopman model, \d+ bytes\) cannot be read"):
        evaluate_main(["--controller", "shac", "--checkpoint", str(run / "selected.pt"),
                       "--out", str(tmp_path / "eval")])


def test_same_seed_same_run(init_model, tmp_path):
    a = tiny_train(init_model, tmp_path / "a", "iterations=2", run_dir=tmp_path / "a" / "run", log=quiet)
    b = tiny_train(init_model, tmp_path / "b", "iterations=2", run_dir=tmp_path / "b" / "run", log=quiet)
    for x, y in zip(a.model.parameters(), b.model.parameters()):
        assert torch.equal(x, y)


def test_cli_refuses_unknown_keys_and_existing_runs(init_model, tmp_path, capsys):
    with pytest.raises(SystemExit, match="unknown key"):
        main(["--num-envs", "4", "no_such_key=1"])
    with pytest.raises(SystemExit, match="num_envs must be >= 1"):
        main(["--num-envs", "0"])
    args = ["--num-envs", "4", "--name", "cli", *TINY[1:], "iterations=1", f"init_model={init_model}",
            f"out_dir={tmp_path}"]
    main(args)
    assert (tmp_path / "cli" / "selected.pt").is_file()
    with pytest.raises(SystemExit, match="already holds a run"):
        main(args)


def test_missing_si_model_gives_a_clear_message(tmp_path):
    run, cfg = load_run(SHACConfig, None, TINY + [f"init_model={tmp_path}/none.pt", "make_sysid_if_missing=false"])
    with pytest.raises(FileNotFoundError, match="python training/sysid.py"):
        train(cfg, tmp_path / "run", run=run, log=quiet)


def test_nonfinite_updates_are_skipped_then_stop_the_run(init_model, tmp_path):
    run, cfg = tiny_config(init_model, tmp_path, "max_nonfinite=2", "iterations=5")
    trainer = SHAC(cfg, KoopmanModel.load(init_model), resolve_prices(run.prices, log=quiet), log=quiet)
    before = [p.detach().clone() for p in trainer.model.parameters()]
    timers = dict.fromkeys(("backward",), 0.0)
    trainer.update_actor(torch.tensor(float("nan"), dtype=torch.float64, requires_grad=True), timers)
    assert trainer.counters["nonfinite_skips"] == 1
    assert all(torch.equal(a, b) for a, b in zip(before, trainer.model.parameters()))
    from training.agents.shac import NonFiniteError
    with pytest.raises(NonFiniteError, match="2 consecutive"):
        trainer.update_actor(torch.tensor(float("inf"), dtype=torch.float64, requires_grad=True), timers)


def test_configs_shac_yaml_holds_the_defaults():
    root = pathlib.Path(__file__).resolve().parents[1]
    assert load_run(SHACConfig, root / "configs" / "shac.yaml", out_dir="runs/shac") == (
        RunConfig(out_dir="runs/shac", init_model="runs/sysid/default/model.pt"), SHACConfig())
    with pytest.raises(ConfigError, match="unknown key"):
        load_config(SHACConfig, None, ["mpc.no_such_key=1"])


def test_run_settings_are_apart_from_the_algorithm_and_unknown_keys_name_both():
    run, cfg = load_run(SHACConfig, None, ["name=x", "threads=1", "prices=null", "horizon=8"], out_dir="runs/shac")
    assert (run.name, run.threads, run.prices, run.out_dir, cfg.horizon) == ("x", 1, None, "runs/shac", 8)
    assert not hasattr(cfg, "init_model") and not hasattr(run, "horizon")
    with pytest.raises(ConfigError, match=r"unknown key\(s\) horizn \(did you mean horizon\?\); known keys: name, out_dir, .*, horizon"):
        load_run(SHACConfig, None, ["horizn=8"])


LEARN = ["num_envs=8", "horizon=8", "actor_lr=1e-3", "betas=[0.9,0.999]", "critic_iterations=4",
         "critic_minibatches=2", "env.episode_length=24"]


def test_short_training_raises_the_average_reward(tiny_si_model):
    """The tiny SI model violates its bounds often; sixteen SHAC updates at a larger learning rate must improve
    its deterministic average reward on the same 16 day-long episodes. (Measured on synthetic prices: after 8
    updates -7 %, after 12 +20 %, after 16 +67 %; the first updates' windows decide when it starts to gain.)"""
    from training.evaluation.rollout import evaluate_policy
    cfg = load_config(SHACConfig, None, LEARN)
    prices = resolve_prices("auto", log=quiet)
    model = _trainable_copy(tiny_si_model)
    before = evaluate_policy(model, prices, cfg.env, cfg.mpc, num_envs=16, hours=24)
    trainer = SHAC(cfg, model, prices, log=quiet)
    for _ in range(16):
        trainer.iterate()
    after = evaluate_policy(trainer.model, prices, cfg.env, cfg.mpc, num_envs=16, hours=24)
    assert after["avg_reward"] > before["avg_reward"] + 0.25 * abs(before["avg_reward"]), (before, after)
    assert 0 < before["avg_violation_size"] and 0 <= before["violation_pct"] <= 100


def _trainable_copy(model):
    import copy
    m = copy.deepcopy(model)
    for p in m.parameters():
        p.requires_grad_(True)
    return m


@pytest.mark.parametrize("extra", [("noise_std=0", "horizon=4", "env.episode_length=3"),
                                   ("noise_std=0.02", "horizon=3", "env.episode_length=4") + OFFSET_FREE],
                         ids=["plain", "offset_free"])
def test_actor_gradient_matches_finite_differences(tiny_si_model, tmp_path, extra):
    """d(actor loss of one window)/d(parameters) along a random direction, against central differences of the
    same window (same start states and exploration noise); the window crosses an episode end. With offset-free
    MPC the window starts from the estimate of the window before, and the estimate's chain is differentiated."""
    cfg = load_config(SHACConfig, None, ["num_envs=2", *extra])
    trainer = SHAC(cfg, _trainable_copy(tiny_si_model), resolve_prices("auto", log=quiet), log=quiet)
    if cfg.mpc.offset_free:
        with torch.no_grad():
            trainer.rollout(dict.fromkeys(("qp_forward", "simulation"), 0.0))  # 3 of 4 steps: an estimate to carry
        assert trainer.policy.offset.d is not None and trainer.policy.offset.d.abs().max() > 0
    analytic, numeric = window_gradient_check(trainer, eps=1e-5)
    print("actor-gradient check:", numeric, analytic)
    assert abs(analytic) > 1e-6
    assert abs(numeric - analytic) <= 1e-3 * abs(analytic) + 1e-7, (numeric, analytic)


def test_missing_si_model_is_made_with_the_default_sysid_config(tiny_si_model, tmp_path, monkeypatch):
    """On a fresh install, the run first makes the SI model where init_model points (the 8-minute default SI
    run is replaced by saving the tiny model; what is checked is the wiring)."""
    from training.identification import sysid

    calls = []

    def fake_run(cfg, log=print):
        calls.append(cfg)
        tiny_si_model.save(pathlib.Path(cfg.out_dir) / cfg.name / "model.pt")

    monkeypatch.setattr(sysid, "run", fake_run)
    target = tmp_path / "sysid" / "mine" / "model.pt"
    run, cfg = tiny_config(target, tmp_path, "iterations=1")
    trainer = train(cfg, tmp_path / "run", run=run, log=quiet)
    assert len(calls) == 1 and calls[0].name == "mine" and calls[0].num_seeds == sysid.SysIdConfig().num_seeds
    assert target.is_file() and trainer.iteration == 1
