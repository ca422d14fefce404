"""training/grad_analysis.py: the similarity measure on constructed vectors, and a tiny end-to-end analysis."""
import json
import math

import pytest
import torch

from training.studies.grad_analysis import main, pairwise_cosine, run, tail_statistics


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


def test_tail_statistics_on_constructed_gradients():
    """90 gradients along e0 (norm 1) and 10 ten times larger along e1: the tail carries 10 * 100 / (90 + 1000) of
    the squared norm, agrees perfectly without it and not at all with the rest."""
    G = torch.zeros(100, 3, dtype=torch.float64)
    G[:90, 0] = 1.0
    G[90:, 1] = 10.0
    t = tail_statistics(G)
    assert t["tail_share_of_squared_norm"] == pytest.approx(1000 / 1090)
    assert t["mean_pairwise_cosine_without_tail"] == pytest.approx(1.0)
    assert t["mean_cosine_tail_to_rest"] == pytest.approx(0.0)
    assert t["grad_norm_median"] == 1.0 and t["grad_norm_max_over_median"] == 10.0
    tied = tail_statistics(torch.eye(2, dtype=torch.float64))  # equal norms: still one in the tail; one left
    assert tied["tail_share_of_squared_norm"] == 0.5 and tied["mean_pairwise_cosine_without_tail"] is None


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
    # --resummarise recomputes the statistics from gradients.npz, the same as the run's
    main(["--resummarise", str(tmp_path / "out")])
    again = json.loads((tmp_path / "out" / "grad_analysis.json").read_text())
    assert again["results"]["shac"]["mean_pairwise_cosine"] == pytest.approx(results["shac"]["mean_pairwise_cosine"])
    assert "tail_share_of_squared_norm" in again["results"]["ppo"]
    with pytest.raises(SystemExit, match="needs grad_analysis.json"):
        main(["--resummarise", str(tmp_path)])


def test_cli_passes_overrides_freezes_the_critic_and_keeps_n_h(tiny_si_model, tmp_path, monkeypatch):
    from training.studies import grad_analysis

    path = tmp_path / "si.pt"
    tiny_si_model.save(path)
    seen = {}

    def fake_run(model_path, n, fit, overrides, algorithms, out, log=print, freeze_critic=False):
        seen.update(overrides=overrides, freeze=freeze_critic)
        return {a: {**grad_analysis.summarise(torch.eye(3, dtype=torch.float64)), "seconds": 0.0} for a in algorithms}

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
    from training.agents.shac import SHAC

    calls = []
    original = SHAC.update_critic
    monkeypatch.setattr(SHAC, "update_critic", lambda self, *a: calls.append(1) or original(self, *a))
    path = tmp_path / "si.pt"
    tiny_si_model.save(path)
    overrides = {"shac": ["num_envs=4", "prices=null", "env.episode_length=6", "horizon=4", "critic_iterations=2",
                          "critic_minibatches=2"]}
    run(str(path), 3, 2, overrides, ["shac"], tmp_path / "out", log=lambda *_: None, freeze_critic=True)
    assert len(calls) == 2  # the fit only
