"""The validation-selected controller (SPEC 7): held-out weeks out of the training episodes, deterministic
validation rollouts, validated.pt from SHAC and PPO runs."""
import json

import pytest
import torch

from training.evaluation.validation import ValidationConfig, Validator, held_out_starts, training_starts
from training.models.koopman import KoopmanModel
from warp_cstr import CSTREnv, EnvConfig, synthetic_prices
from warp_cstr import constants as C

PRICES = synthetic_prices("train", seed=4)


def test_held_out_weeks_are_spread_and_never_seen_in_training():
    L, n = 168, PRICES.n_hours
    held = held_out_starts(n, L, 8)
    assert len(held) == 8 and held == sorted(held) and 0 <= held[0] and held[-1] <= n - L
    allowed = training_starts(n, L, held)
    reach = L + C.PRICE_HORIZON  # the prices an episode observes
    for s in held:
        assert not ((allowed < s + reach) & (allowed + reach > s)).any()
    assert len(allowed) > 0.85 * (n - L)  # 8 weeks of 156 held out; starts up to a week before each excluded too
    with pytest.raises(ValueError, match="do not fit"):
        held_out_starts(400, 168, 4)


def test_training_resets_draw_only_allowed_starts_and_validation_starts_are_fixed():
    allowed = torch.tensor([5, 100, 2000])
    env = CSTREnv(64, PRICES, EnvConfig(episode_length=6), mode="train", seed=0, starts=allowed)
    assert set(env.t.tolist()) <= set(allowed.tolist()) and len(set(env.t.tolist())) == 3
    val = CSTREnv(3, PRICES, EnvConfig(episode_length=6, storage_init=(1.0, 2.0)), mode="validate",
                  starts=[7, 70, 700])
    for _ in range(2):
        assert val.t.tolist() == [7, 70, 700] and torch.all(val.S == 1.5)
        val.reset()
    with pytest.raises(ValueError, match="one start hour per environment"):
        CSTREnv(2, PRICES, EnvConfig(), mode="validate", starts=[1])
    with pytest.raises(ValueError, match="needs the start hours"):
        CSTREnv(2, PRICES, EnvConfig(), mode="validate")
    with pytest.raises(ValueError, match=r"start hours must lie in \[0, "):
        CSTREnv(1, PRICES, EnvConfig(), mode="train", starts=[PRICES.n_hours])


def test_a_validation_is_deterministic(tiny_si_model):
    validator = Validator(PRICES, EnvConfig(episode_length=12), None, ValidationConfig(every=1, weeks=3))
    a, b = validator(tiny_si_model), validator(tiny_si_model)
    assert a == b and a["num_envs"] == 3 and a["hours"] == 12


@pytest.mark.parametrize("algorithm", ["shac", "ppo"])
def test_runs_keep_the_best_validated_controller(init_model, tmp_path, algorithm):
    if algorithm == "shac":
        from test_shac import tiny_config

        from training.agents.shac import train
        extra = ["iterations=4"]
    else:
        from test_ppo import tiny_config

        from training.agents.ppo import train
        extra = ["total_timesteps=64"]
    run, cfg = tiny_config(init_model, tmp_path, "validation.every=2", "validation.weeks=3", *extra)
    said = []
    train(cfg, tmp_path / "run", run=run, log=said.append)
    validations = [line for line in said if line.startswith("validation at")]
    assert [int(line.split()[2].rstrip(":")) for line in validations] == [0, 2, 4]
    info = json.loads((tmp_path / "run" / "validated.json").read_text())
    assert info["selection"] == "validated" and info["iteration"] in (0, 2, 4) and len(info["weeks"]) == 3
    model = KoopmanModel.load(tmp_path / "run" / "validated.pt")
    assert model.extra["mpc"]["penalty"] == cfg.mpc.penalty
    best = max(float(line.split("reward ")[1].split(",")[0]) for line in validations)
    assert info["avg_reward"] == pytest.approx(best, abs=1e-4)
