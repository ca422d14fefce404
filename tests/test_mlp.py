"""MLP policies (issue 40, policy=mlp): the network starts at the steady state and checks its input, its file
round-trips and evaluate.py reads its kind, SHAC's actor gradient through the Warp plant matches central finite
differences, a short SHAC run improves it, and PPO trains it through Stable-Baselines3."""
import copy

import pytest
import torch
from conftest import quiet, window_gradient_check

from training.agents.ppo import PPOConfig
from training.agents.ppo import train as ppo_train
from training.agents.shac import SHAC, SHACConfig
from training.common.run_config import load_run
from training.evaluation.evaluate import default_label, evaluate, make_controller
from training.evaluation.rollout import evaluate_policy, load_controller
from training.models.mlp import MLPConfig, MLPPolicy, initial_policy
from training.studies.sweep import needs_init_model
from warp_cstr import ConfigError, load_config
from warp_cstr.prices import get_prices, resolve_prices
from warp_cstr.processes import get_process


@pytest.fixture(scope="module")
def prices():
    return resolve_prices("auto", log=quiet)


def test_an_untrained_policy_holds_the_steady_state_and_checks_its_input(prices):
    process = get_process("cstr")
    policy = initial_policy(MLPConfig(hidden=(8,)), process, prices, seed=0)
    u_ss = process.scale_u(torch.tensor([process.u_ss], dtype=torch.float64))
    obs = torch.randn(5, process.obs_dim, dtype=torch.float64)
    u, info = policy(obs)
    assert u.shape == (5, process.n_u) and info == {}
    assert torch.allclose(u, u_ss.expand(5, -1), atol=1e-12)
    # the storage is normalised on its bounds, the prices on the training window's mean and spread
    s = process.storage
    assert policy.obs_shift[process.n_x] == pytest.approx(0.5 * (s.lb + s.ub))
    assert policy.obs_scale[-1] == pytest.approx(float(torch.as_tensor(prices.prices).std()))
    with pytest.raises(ValueError, match=r"shape \[B, 12\]"):
        policy(torch.zeros(5, 3, dtype=torch.float64))
    with pytest.raises(ValueError, match="NaN"):
        policy(torch.full((1, process.obs_dim), float("nan"), dtype=torch.float64))
    with pytest.raises(ValueError, match="mlp.hidden"):
        MLPConfig(hidden=())
    with pytest.raises(ValueError, match="mlp.activation must be one of"):
        MLPConfig(activation="gelu")
    with pytest.raises(ConfigError, match="policy must be one of koopman_mpc, mlp"):
        load_config(SHACConfig, None, ["policy=mpl"])
    # an MLP run left at the Koopman actor's rate is told the MLP's
    from training.agents.start import rate_note
    assert "the MLP policy's rate chosen on training prices is 0.003" in rate_note(
        load_config(SHACConfig, None, ["policy=mlp"]), "actor_lr")
    assert rate_note(load_config(SHACConfig, None, ["policy=mlp", "actor_lr=1e-3"]), "actor_lr") is None
    assert rate_note(load_config(PPOConfig, None, []), "learning_rate") is None


def _perturbed(policy: MLPPolicy, seed: int = 1) -> MLPPolicy:
    """The policy with every weight moved a little (a trained-looking network, not the steady state)."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in policy.parameters():
            p.add_(0.3 * torch.randn(p.shape, generator=g, dtype=p.dtype))
    return policy


def test_the_file_round_trips_and_evaluate_reads_its_kind(prices, tmp_path):
    process = get_process("cstr")
    policy = _perturbed(initial_policy(MLPConfig(hidden=(16, 8), activation="tanh"), process, prices, seed=2))
    path = tmp_path / "selected.pt"
    policy.save(path, algorithm="shac", iteration=7)
    loaded, mpc = load_controller(path)
    assert isinstance(loaded, MLPPolicy) and mpc is None and loaded.extra["iteration"] == 7
    obs = torch.randn(4, process.obs_dim, dtype=torch.float64)
    assert torch.equal(loaded(obs)[0], policy(obs)[0])
    controller, penalty = make_controller("shac", str(path))
    assert penalty is None and controller.policy_kind == "mlp" and controller.statistics() == {}
    assert default_label("shac", None, None, "mlp") == "shac_mlp"
    with pytest.raises(ValueError, match="MLP policy .* no MPC, so --penalty exact does not apply"):
        make_controller("shac", str(path), penalty="exact")
    with pytest.raises(ValueError, match="MLP policy .* --mpc backoff=0.05 does not apply"):
        make_controller("shac", str(path), mpc_overrides={"backoff": 0.05})
    with pytest.raises(ValueError, match="is a SHAC controller, not a Koopman-SI model"):
        make_controller("si", str(path))
    metrics, rows = evaluate("shac", get_prices(None, "2018-04-02..2018-04-03"), str(path))
    assert metrics["label"] == "shac_mlp" and metrics["policy"] == "mlp" and len(rows) == 48


def test_shac_actor_gradient_matches_finite_differences(prices):
    """d(actor loss of one window)/d(network weights) along a random direction, through the Warp plant's tape,
    against central differences of the same window (same start states and exploration noise; it crosses an
    episode end)."""
    cfg = load_config(SHACConfig, None, ["num_envs=2", "policy=mlp", "mlp.hidden=[8]", "noise_std=0.02",
                                         "horizon=4", "env.episode_length=3"])
    trainer = SHAC(cfg, None, prices, log=quiet)
    _perturbed(trainer.model)
    analytic, numeric = window_gradient_check(trainer, eps=1e-6)
    print("MLP actor-gradient check:", numeric, analytic)
    assert abs(analytic) > 1e-6
    assert abs(numeric - analytic) <= 1e-4 * abs(analytic) + 1e-8, (numeric, analytic)


def test_short_shac_training_raises_the_average_reward(prices):
    """From the steady state (reward 0 by construction: cost 1, no violation) sixteen SHAC updates must find a
    policy that saves money on the same day-long episodes (the deterministic average reward rises above 0)."""
    cfg = load_config(SHACConfig, None, ["num_envs=8", "horizon=8", "policy=mlp", "actor_lr=3e-3",
                                         "critic_iterations=4", "critic_minibatches=2", "env.episode_length=24",
                                         "validation.every=0"])
    trainer = SHAC(cfg, None, prices, log=quiet)
    before = evaluate_policy(trainer.model, prices, cfg.env, None, num_envs=16, hours=24)
    for _ in range(16):
        trainer.iterate()
    after = evaluate_policy(trainer.model, prices, cfg.env, None, num_envs=16, hours=24)
    print("MLP-SHAC average reward:", before["avg_reward"], "->", after["avg_reward"])
    assert abs(before["avg_reward"]) < 1e-9 and before["violation_pct"] == 0
    assert after["avg_reward"] > 1e-3, after


def test_ppo_trains_the_network_and_needs_no_si_model(tmp_path):
    run, cfg = load_run(PPOConfig, None, ["num_envs=4", "rollout_steps=16", "batch_size=8", "total_timesteps=48",
                                          "env.episode_length=6", "prices=null", "policy=mlp", "mlp.hidden=[8]",
                                          "learning_rate=1e-3", "init_model=no/such/model.pt",
                                          "make_sysid_if_missing=false", f"out_dir={tmp_path}", "name=run"])
    start = copy.deepcopy(initial_policy(cfg.mlp, get_process("cstr"), get_prices(None, "train"), seed=cfg.seed))
    trainer = ppo_train(cfg, tmp_path / "run", run=run, log=quiet)
    assert trainer.updates == 3 and not hasattr(trainer.policy, "koopman")
    trained, _ = load_controller(tmp_path / "run" / "selected.pt")
    assert isinstance(trained, MLPPolicy)
    moved = [not torch.equal(a, b) for a, b in zip(start.parameters(), trainer.policy.actor.parameters())]
    assert any(moved)
    assert not needs_init_model(run, cfg) and needs_init_model(run, load_config(PPOConfig, None, []))


def test_margins_are_refused_and_the_robustness_table_says_why(prices, tmp_path):
    from training.reporting.robustness import write_report
    from training.studies.backoff import main as backoff_main
    run_dir = tmp_path / "shac_mlp_seed0"
    run_dir.mkdir()
    initial_policy(MLPConfig(hidden=(4,)), get_process("cstr"), prices, seed=0).save(run_dir / "selected.pt")
    with pytest.raises(SystemExit, match="is an MLP policy .* no bounds to narrow"):
        backoff_main([str(run_dir), "--controller", "selected", "--weeks", "1"])
    metrics = {"economic_cost": 0.9, "violation_pct": 1.0, "violation_pct_gt_1e-3": 0.5}
    records = [{"group": "shac_mlp", "cases": {"nominal": {**metrics, "policy": "mlp"}}},
               {"group": "shac_exact", "cases": {"nominal": metrics}}]
    write_report("grid", ["nominal"], ["shac_mlp", "shac_exact"], records, tmp_path / "grid", None)
    text = (tmp_path / "grid" / "table.md").read_text()
    assert "MLP policies (policy=mlp): shac_mlp. They have no MPC, so no margins" in text
