"""training/backoff.py: the back-off choice on training prices."""
import json

import pytest
import yaml

from training.studies.backoff import choose, main, replay, replay_windows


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
    written = json.loads(out.read_text())
    # the command's rows are the replay's, and its choice is the rule's on them (not merely one of the values)
    assert [(r["backoff"], r["economic_cost"], r["violation_pct_gt_1e-3"]) for r in written["rows"]] == \
        [(r["backoff"], r["economic_cost"], r["violation_pct_gt_1e-3"]) for r in rows]
    assert written["chosen"] == choose(rows)
    with pytest.raises(SystemExit, match="selected.pt"):
        main([str(run), "--controller", "selected"])
    with pytest.raises(SystemExit, match=r"\[0, 1\)"):
        main([str(run), "--values", "1.2"])
    with pytest.raises(SystemExit, match="--jobs must be at least 1, got 0"):
        main([str(run), "--jobs", "0"])


def test_training_windows_replay_as_test_style_episodes_and_the_test_window_is_refused(tiny_si_model, tmp_path):
    run = tmp_path / "shac_seed0"
    run.mkdir()
    tiny_si_model.save(run / "validated.pt")
    (run / "config.yaml").write_text(yaml.safe_dump({"prices": None}))
    window = "2017-03-27T00..2017-03-28T23"  # two days of (synthetic) training-window prices
    rows = replay_windows(run, [0.0, 0.2], [window], controller="validated", penalty="exact", variable="S",
                          log=lambda *_: None)
    assert [(r["backoff"], r["window"], r["hours"]) for r in rows] == [(0.0, window, 48), (0.2, window, 48)]
    assert rows[0]["mpc_overrides"] == {"backoff_S": 0.0} and rows[1]["mpc_overrides"] == {"backoff_S": 0.2}
    with pytest.raises(ValueError, match="not inside the training window"):
        replay_windows(run, [0.0], ["2018-03-26T00..2018-03-27T23"], "validated", "exact", "S", log=lambda *_: None)
    with pytest.raises(SystemExit, match="training prices only"):
        main([str(run), "--windows", "2018-04-01T00..2018-04-02T23"])
    # inside the training window, but the look-ahead of its last hours would read test prices
    with pytest.raises(ValueError, match="look-ahead of its last hours reaches the test window .* end it by "
                                         "2018-03-25T14"):
        replay_windows(run, [0.0], ["2018-03-20T00..2018-03-25T23"], "validated", "exact", "S", log=lambda *_: None)


def test_the_nmpc_gets_its_margins_by_the_same_rule(capsys):
    """`nmpc` in place of run directories (issue 38): the true-model NMPC replayed on training weeks with each
    margin, one controller per week; a wider margin costs more on its own model's plant."""
    main(["nmpc", "--weeks", "1", "--values", "0", "0.3"])
    out = capsys.readouterr().out
    rows = [line for line in out.splitlines() if line.startswith("| 0")]
    assert len(rows) == 2 and "chosen back-off of c: 0 " in out
    cost = [float(r.split("|")[3]) for r in rows]
    assert cost[1] > cost[0]


def test_an_si_run_of_another_process_gets_its_margins_by_the_same_rule(tmp_path, capsys):
    """An SI run's directory (model.pt, its config naming the process) is a controller for the rule too (issue 37:
    the SI controller's margins), with the process's own bounded variables."""
    import yaml

    from training.models.koopman import KoopmanConfig, KoopmanModel

    run = tmp_path / "si_vdv"
    run.mkdir()
    KoopmanModel(KoopmanConfig(state_dim=4, control_dim=2), seed=0).save(run / "model.pt")
    (run / "config.yaml").write_text(yaml.safe_dump({"process": "vdv"}))
    main([str(run), "--weeks", "1", "--values", "0", "0.2", "--variable", "states", "--mpc", "compile=false"])
    out = capsys.readouterr().out
    assert "chosen back-off of states:" in out and len([line for line in out.splitlines() if line.startswith("| 0")]) == 2
    with pytest.raises(SystemExit, match="not a bounded variable of process vdv"):
        main([str(run), "--weeks", "1", "--variable", "c"])


def test_a_killed_back_off_goes_on_from_the_runs_it_finished_and_jobs_give_the_same_rows(tiny_si_model, tmp_path,
                                                                                        monkeypatch):
    """With --json, each finished run's rows are kept in <json>.partial: after a kill, a second call replays only
    the runs left and writes what one uninterrupted call writes; a progress file of other settings is refused.
    --jobs 2 (a process per run) writes the same file as one process."""
    import training.studies.backoff as backoff

    runs = []
    for seed in (0, 1):
        run = tmp_path / f"shac_seed{seed}"
        run.mkdir()
        tiny_si_model.save(run / "validated.pt")
        (run / "config.yaml").write_text(yaml.safe_dump({"prices": None, "env": {"episode_length": 24}}))
        runs.append(str(run))
    args = ["--values", "0", "0.3", "--weeks", "2"]
    whole = tmp_path / "whole.json"
    main([*runs, *args, "--json", str(whole)])
    assert not (tmp_path / "whole.json.partial").exists()
    in_two = tmp_path / "jobs2.json"  # two worker processes, one run each: the same file
    main([*runs, *args, "--jobs", "2", "--json", str(in_two)])
    assert json.loads(in_two.read_text()) == json.loads(whole.read_text())

    replayed, real_replay = [], backoff.replay

    def killed_after_one(run_dir, *a, **k):
        if replayed:
            raise KeyboardInterrupt
        replayed.append(run_dir.name)
        return real_replay(run_dir, *a, **k)

    out = tmp_path / "b.json"
    monkeypatch.setattr(backoff, "replay", killed_after_one)
    with pytest.raises(SystemExit):
        main([*runs, *args, "--json", str(out)])
    assert not out.exists() and list(json.loads((tmp_path / "b.json.partial").read_text())["runs"]) == runs[:1]

    def counted(run_dir, *a, **k):
        replayed.append(run_dir.name)
        return real_replay(run_dir, *a, **k)

    replayed.clear()
    monkeypatch.setattr(backoff, "replay", counted)
    with pytest.raises(SystemExit, match=r"other settings \(values: \[0.0, 0.3\], now \[0.0, 0.2\]\)"):
        main([*runs, "--values", "0", "0.2", "--weeks", "2", "--json", str(out)])
    main([*runs, *args, "--json", str(out)])
    assert replayed == ["shac_seed1"]  # only the run left
    assert json.loads(out.read_text()) == json.loads(whole.read_text())
    assert not (tmp_path / "b.json.partial").exists()
