"""training/backoff.py: the back-off choice on training prices."""
import json

import pytest
import yaml

from training.backoff import choose, main, replay


def test_the_rule_takes_the_smallest_clean_back_off_else_the_fewest_violations():
    row = lambda v, run, above, cost=0.9: {"backoff": v, "run": run, "violation_pct_gt_1e-3": above,  # noqa: E731
                                           "economic_cost": cost}
    rows = [row(0, "a", 0.2), row(0, "b", 0.0), row(0.02, "a", 0.0), row(0.02, "b", 0.0), row(0.05, "a", 0.0),
            row(0.05, "b", 0.0)]
    assert choose(rows) == 0.02  # 0 is clean in one run only
    rows = [row(0, "a", 0.3), row(0.02, "a", 0.1, 0.91), row(0.05, "a", 0.1, 0.90)]
    assert choose(rows) == 0.05  # none clean: the fewest, then the cheaper


def test_a_back_off_moves_the_predicted_c_away_from_its_bounds(tiny_si_model, tmp_path):
    run = tmp_path / "shac_seed0"
    run.mkdir()
    tiny_si_model.save(run / "validated.pt")
    (run / "config.yaml").write_text(yaml.safe_dump({"prices": None, "env": {"episode_length": 24}}))
    rows = replay(run, [0.0, 0.3], weeks=4, controller="validated", penalty="exact", variable="c",
                  log=lambda *_: None)
    assert [r["backoff"] for r in rows] == [0.0, 0.3] and all(r["num_envs"] == 4 for r in rows)
    assert rows[0]["economic_cost"] != rows[1]["economic_cost"]
    out = tmp_path / "b.json"
    main([str(run), "--values", "0", "0.3", "--weeks", "4", "--json", str(out)])
    assert json.loads(out.read_text())["chosen"] in (0.0, 0.3)
    with pytest.raises(SystemExit, match="selected.pt"):
        main([str(run), "--controller", "selected"])
    with pytest.raises(SystemExit, match=r"\[0, 1\)"):
        main([str(run), "--values", "1.2"])
