"""training/grad_analysis.py: the similarity measure on constructed vectors, and a tiny end-to-end analysis."""
import json
import math

import pytest
import torch

from training.grad_analysis import pairwise_cosine, run


def test_pairwise_cosine_on_constructed_vectors():
    G = torch.tensor([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]], dtype=torch.float64)
    cos = pairwise_cosine(G)
    assert torch.allclose(cos, torch.tensor([0.0, 1 / math.sqrt(2), 1 / math.sqrt(2)], dtype=torch.float64))
    assert float(cos.mean()) == pytest.approx(math.sqrt(2) / 3)
    assert float(pairwise_cosine(torch.tensor([[2.0, 0.0], [-1.0, 0.0]])).mean()) == pytest.approx(-1.0)
    assert float(pairwise_cosine(torch.tensor([[1.0, 2.0, 3.0]] * 4)).mean()) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="zero"):
        pairwise_cosine(torch.tensor([[1.0, 0.0], [0.0, 0.0]]))
    with pytest.raises(ValueError, match="at least two"):
        pairwise_cosine(torch.ones(1, 3))


def test_tiny_analysis_gives_similarities_in_range(tiny_si_model, tmp_path):
    path = tmp_path / "si.pt"
    tiny_si_model.save(path)
    common = ["num_envs=4", "prices=null", "env.episode_length=6"]
    overrides = {"shac": common + ["horizon=4", "critic_iterations=2", "critic_minibatches=2"],
                 "ppo": common + ["rollout_steps=16", "batch_size=8"]}
    results = run(str(path), 3, 1, overrides, ["shac", "ppo"], tmp_path / "out", log=lambda *_: None)
    for algo in ("shac", "ppo"):
        r = results[algo]
        assert r["num_gradients"] == 3 and len(r["pairwise"]) == 3
        assert all(-1 <= c <= 1 for c in r["pairwise"]) and r["grad_norm_mean"] > 0
    saved = json.loads((tmp_path / "out" / "grad_analysis.json").read_text())
    assert set(saved["results"]) == {"shac", "ppo"} and (tmp_path / "out" / "grad_analysis.png").is_file()
    import numpy as np
    G = np.load(tmp_path / "out" / "gradients.npz")
    assert G["shac"].shape == G["ppo"].shape == (3, sum(p.numel() for p in tiny_si_model.parameters()))


def test_cli_passes_overrides_freezes_the_critic_and_keeps_n_h(tiny_si_model, tmp_path, monkeypatch):
    from training import grad_analysis

    path = tmp_path / "si.pt"
    tiny_si_model.save(path)
    seen = {}

    def fake_run(model_path, n, fit, overrides, algorithms, out, log=print, freeze_critic=False):
        seen.update(overrides=overrides, freeze=freeze_critic)
        return {a: {"mean_pairwise_cosine": 0.5, "std_pairwise_cosine": 0.1, "grad_norm_mean": 1.0, "seconds": 0.0}
                for a in algorithms}

    monkeypatch.setattr(grad_analysis, "run", fake_run)
    grad_analysis.main(["--model", str(path), "--num-envs", "4", "--horizon", "8", "--freeze-critic",
                        "--set", "env.alpha=2.5e-5", "--shac-set", "critic_iterations=2"])
    assert seen["freeze"] is True
    assert {"horizon=8", "num_envs=16", "env.alpha=2.5e-5", "critic_iterations=2"} <= set(seen["overrides"]["shac"])
    assert {"num_envs=4", "rollout_steps=128", "env.alpha=2.5e-5"} <= set(seen["overrides"]["ppo"])
    assert "critic_iterations=2" not in seen["overrides"]["ppo"]
    with pytest.raises(SystemExit, match="must divide"):
        grad_analysis.main(["--model", str(path), "--num-envs", "4", "--horizon", "5"])


def test_a_frozen_critic_is_not_refitted(tiny_si_model, tmp_path, monkeypatch):
    from training.shac import SHAC

    calls = []
    original = SHAC.update_critic
    monkeypatch.setattr(SHAC, "update_critic", lambda self, *a: calls.append(1) or original(self, *a))
    path = tmp_path / "si.pt"
    tiny_si_model.save(path)
    overrides = {"shac": ["num_envs=4", "prices=null", "env.episode_length=6", "horizon=4", "critic_iterations=2",
                          "critic_minibatches=2"]}
    run(str(path), 3, 2, overrides, ["shac"], tmp_path / "out", log=lambda *_: None, freeze_critic=True)
    assert len(calls) == 2  # the fit only
