"""training/robustness.py: the grid file is checked, rows are evaluated on every case, written as they finish,
skipped when found again with the same settings and refused with others; the report's numbers are the rows'."""
import json

import pytest

from training.studies.robustness import load_grid, main
from warp_cstr.config import ConfigError

GRID = """
name: tiny
window: 2018-04-02..2018-04-02
cases:
  - {{name: nominal}}
  - {{name: k+10%, plant: {{k: 1.1}}}}
controllers:
  - {{group: steady, controller: steady}}
  - {{group: si, controller: si, checkpoints: ["{model}"], mpc: {{backend: ipm, compile: false}}}}
"""


@pytest.fixture
def grid_file(tmp_path, init_model):
    path = tmp_path / "grid.yaml"
    path.write_text(GRID.format(model=init_model))
    return path


def run(grid_file, tmp_path, *extra):
    main([str(grid_file), "--results-dir", str(tmp_path / "res"), "--runs-dir", str(tmp_path / "runs"),
          "--figure", str(tmp_path / "fig.png"), *extra])


def test_rows_are_evaluated_on_every_case_kept_and_reported(grid_file, tmp_path, capsys):
    run(grid_file, tmp_path)
    (row,) = (tmp_path / "res" / "si").glob("*.json")  # named after the checkpoint's folder
    si = json.loads(row.read_text())
    assert set(si["cases"]) == {"nominal", "k+10%"} and si["spec"]["cases"][1]["plant"] == {"k": 1.1}
    nominal, faster = si["cases"]["nominal"], si["cases"]["k+10%"]
    assert faster["plant_factor"] == {"k": 1.1} and faster["economic_cost"] != nominal["economic_cost"]
    assert (tmp_path / "runs" / "si" / row.stem / "k+10_.csv").is_file() and (tmp_path / "fig.png").is_file()
    summary = json.loads((tmp_path / "res" / "summary.json").read_text())
    assert summary["si"]["k+10%"]["economic_cost_mean"] == faster["economic_cost"]
    assert summary["steady"]["nominal"]["economic_cost_mean"] == pytest.approx(1.0, abs=1e-12)
    assert "| si | 1 |" in (tmp_path / "res" / "table.md").read_text()
    # the figure goes beside the table unless the grid file or --figure names a place (only grid.yaml names the docs')
    dirs = ["--results-dir", str(tmp_path / "res"), "--runs-dir", str(tmp_path / "runs"), "--report"]
    main([str(grid_file), *dirs])
    assert (tmp_path / "res" / "figure.png").is_file()
    named = tmp_path / "named.yaml"
    named.write_text(f"figure: {tmp_path / 'docs_fig.png'}\n" + grid_file.read_text())
    main([str(named), *dirs])
    assert (tmp_path / "docs_fig.png").is_file()
    capsys.readouterr()
    run(grid_file, tmp_path)  # again: nothing to evaluate
    assert "2 done, 0 to evaluate" in capsys.readouterr().out
    # the same rows with another case are refused, naming what changed
    grid_file.write_text(grid_file.read_text().replace("k: 1.1", "k: 1.2"))
    with pytest.raises(SystemExit, match="made with other cases"):
        run(grid_file, tmp_path)


@pytest.mark.parametrize("change, match", [
    (("window:", "windw:"), "unknown key.*windw"),
    (("{name: k+10%", "{name: nominal"), "needs a name of its own"),
    (("k: 1.1", "k: -1.1"), "plant_factor.k must be a factor > 0"),
    (("controller: steady", "controller: mpc"), "a controller of"),
    (("backend: ipm", "backend: fast"), "backend must be one of"),
    (("backend: ipm", "bakend: ipm"), "unknown MPC setting"),
])
def test_bad_grid_files_are_refused_by_name(grid_file, change, match):
    grid_file.write_text(grid_file.read_text().replace(*change))
    with pytest.raises(ConfigError, match=match):
        load_grid(grid_file)


def test_a_glob_without_files_is_refused(tmp_path):
    path = tmp_path / "g.yaml"
    path.write_text(GRID.format(model=tmp_path / "nowhere*.pt"))
    with pytest.raises(ConfigError, match="no checkpoint matches"):
        load_grid(path)


def test_the_committed_grids_load():
    """Every committed grid file loads, and its checkpoints are there (issue 38: two of the four were checked)."""
    import glob
    files = sorted(glob.glob("configs/robustness/*.yaml"))
    assert len(files) >= 4, files
    for path in files:
        grid = load_grid(path)
        assert grid.cases[0].nominal and len(grid.rows) >= 10, path
    main_grid = load_grid("configs/robustness/grid.yaml")
    assert len(main_grid.rows) == 174  # 133, the MLP policies' 40, the NMPC with offset-free
    seeds = load_grid("configs/robustness/noise_seeds.yaml")  # grid.yaml's controllers, its noisy cases x 5 seeds
    assert seeds.rows == main_grid.rows and len(seeds.cases) == 16
    noisy = {c.name: c.noise for c in main_grid.cases if c.noise}
    assert {k: len(v) for k, v in seeds.case_groups.items() if k in noisy} == dict.fromkeys(noisy, 5)


def test_the_summary_and_the_difference_to_the_reference_are_the_rows_numbers():
    """Two rows of a group with different numbers, and a reference group: the means, spreads, maxima, clean counts
    and the differences to the reference on the same case are what the rows give (issue 38: a group of one row and
    the reference's difference to itself could not fail)."""
    from training.reporting.robustness import summarise, table
    m = lambda cost, viol, above: {"economic_cost": cost, "violation_pct": viol,  # noqa: E731
                                   "violation_pct_gt_1e-3": above}
    records = [{"group": "ref", "cases": {"a": m(0.90, 1.0, 0.5), "b": m(0.95, 2.0, 1.0)}},
               {"group": "g", "cases": {"a": m(0.88, 0.0, 0.0), "b": m(0.92, 3.0, 2.0)}},
               {"group": "g", "cases": {"a": m(0.86, 1.0, 0.2), "b": m(0.96, 5.0, 4.0)}}]
    summary = summarise(["a", "b"], ["ref", "g"], records)
    a, b = summary["g"]["a"], summary["g"]["b"]
    assert a["n"] == 2 and a["economic_cost_mean"] == pytest.approx(0.87) and a["clean"] == 1
    assert a["economic_cost_sd"] == pytest.approx(0.0141421356, rel=1e-6) and a["violation_pct_gt_1e-3_max"] == 0.2
    assert b["violation_pct_gt_1e-3_mean"] == pytest.approx(3.0) and b["clean"] == 0
    text = table(summary, ["a", "b"], "t", reference="ref")
    assert "| g | -0.0300 | -0.0100 |" in text and "| ref | +0.0000 | +0.0000 |" in text


def test_like_for_like_names_the_groups_that_beat_the_nmpc_on_both_axes():
    """Issue 38: per case, a group beats an NMPC group only if it is cheaper with no more hours above 1e-3; a
    cheaper group that violates more is a trade, not a win, and the NMPC's own wins are counted."""
    from training.reporting.robustness import summarise, table
    m = lambda cost, above: {"economic_cost": cost, "violation_pct": above,  # noqa: E731
                             "violation_pct_gt_1e-3": above}
    records = [{"group": "nmpc", "cases": {"a": m(0.90, 1.0), "b": m(0.90, 1.0)}},
               {"group": "cheap_safe", "cases": {"a": m(0.88, 1.0), "b": m(0.89, 0.5)}},
               {"group": "cheaper_unsafe", "cases": {"a": m(0.85, 2.0), "b": m(0.87, 0.0)}},
               {"group": "dear_unsafe", "cases": {"a": m(0.95, 3.0), "b": m(0.90, 1.0)}}]
    summary = summarise(["a", "b"], ["nmpc", "cheap_safe", "cheaper_unsafe", "dear_unsafe"], records)
    text = table(summary, ["a", "b"], "t", reference="nmpc", nmpc=["nmpc"])
    # a: only cheap_safe beats it (equal hours count as no more); it beats dear_unsafe; b: both cheaper ones, the
    # cheapest first; an equal cost is no win either way
    assert "| a | 0.9000 / 1.00 [1] | cheap_safe |" in text
    assert "| b | 0.9000 / 1.00 [0] | cheaper_unsafe, cheap_safe |" in text


NMPC_GRID = """
name: tiny_nmpc
window: 2018-04-02..2018-04-02
cases:
  - {name: nominal}
  - {name: noisy, plant: {k: 1.05}, noise: 0.01}
controllers:
  - {group: nmpc, controller: nmpc, penalty: exact}
"""


def test_the_nmpc_row_goes_case_by_case_and_resumes_from_its_last_case(tmp_path, monkeypatch, capsys):
    """An interrupted NMPC row keeps its finished cases and evaluates only the rest; the row is the one of the
    whole batch at once (each case sees the noise of the batch it belongs to)."""
    import training.studies.robustness as robustness
    from training.evaluation.evaluate import evaluate_cases

    grid_file = tmp_path / "nmpc.yaml"
    grid_file.write_text(NMPC_GRID)
    calls, real = [], robustness.evaluate_cases

    def interrupted(*args, **kwargs):
        calls.append(kwargs.get("only"))
        if len(calls) == 2:
            raise KeyboardInterrupt  # a session's end in the middle of the second case
        return real(*args, **kwargs)

    monkeypatch.setattr(robustness, "evaluate_cases", interrupted)
    with pytest.raises(SystemExit, match="130"):  # (one line: "robustness: interrupted; ...")
        run(grid_file, tmp_path)
    kept = tmp_path / "res" / "nmpc" / "nmpc.cases"
    assert [p.name for p in kept.iterdir()] == ["nominal.json"] and not (tmp_path / "res" / "nmpc" / "nmpc.json").exists()
    run(grid_file, tmp_path, "--dry-run")
    assert "1 of 2 cases done" in capsys.readouterr().out
    calls.clear()
    monkeypatch.setattr(robustness, "evaluate_cases", lambda *a, **k: (calls.append(k.get("only")), real(*a, **k))[1])
    run(grid_file, tmp_path)
    assert calls == [[1]] and not kept.exists()  # only the missing case; the row holds both now
    row = json.loads((tmp_path / "res" / "nmpc" / "nmpc.json").read_text())["cases"]
    grid = load_grid(grid_file)
    from warp_cstr.prices import resolve_prices
    whole = evaluate_cases("nmpc", resolve_prices("auto", grid.window), grid.cases, penalty="exact")
    for case, (metrics, _) in zip(grid.cases, whole):
        for key in ("economic_cost", "violation_pct", "violation_pct_gt_1e-3", "avg_violation_size"):
            assert row[case.name][key] == metrics[key], (case.name, key)
    assert row["noisy"]["economic_cost"] != row["nominal"]["economic_cost"]
    report = (tmp_path / "res" / "table.md").read_text()  # the NMPC is the yardstick of the cost differences
    assert "## economic cost minus nmpc's on the same plant" in report and "| nmpc | +0.0000 | +0.0000 |" in report


SEEDED_GRID = """
name: tiny_seeds
window: 2018-04-02..2018-04-02
noise_seeds: [3, 4]
cases:
  - {{name: nominal}}
  - {{name: noise 1%, noise: 0.01}}
controllers:
  - {{group: si, controller: si, checkpoints: ["{model}"], mpc: {{backend: ipm, compile: false}}}}
"""


def test_noise_seeds_evaluate_each_noisy_case_per_seed_independently_of_the_batch(tmp_path, init_model):
    """A grid with noise_seeds: the noisy case once per seed, each draw its own (the same metrics alone as in the
    grid's batch), the seeds' draws different, pooled in the report with the spread over seeds."""
    from training.evaluation.evaluate import PlantCase, evaluate_cases
    from warp_cstr.prices import resolve_prices

    grid_file = tmp_path / "seeds.yaml"
    grid_file.write_text(SEEDED_GRID.format(model=init_model))
    grid = load_grid(grid_file)
    assert [c.name for c in grid.cases] == ["nominal", "noise 1% (seed 3)", "noise 1% (seed 4)"]
    assert grid.case_groups == {"nominal": ["nominal"], "noise 1%": ["noise 1% (seed 3)", "noise 1% (seed 4)"]}
    run(grid_file, tmp_path)
    (row,) = (tmp_path / "res" / "si").glob("*.json")
    cases = json.loads(row.read_text())["cases"]
    s3, s4 = cases["noise 1% (seed 3)"], cases["noise 1% (seed 4)"]
    assert s3["noise_seed"] == 3 and s3["noise_draws"] == "own" and s3["economic_cost"] != s4["economic_cost"]
    prices = resolve_prices("auto", grid.window)
    settings = dict(checkpoint=str(init_model), mpc_overrides={"backend": "ipm", "compile": False})
    ((alone, _),) = evaluate_cases("si", prices, [PlantCase("x", {}, 0.01, noise_seed=4)], **settings)
    ((first, _),) = evaluate_cases("si", prices, [PlantCase("x", {}, 0.01, noise_seed=4), PlantCase("k", {"k": 1.1})],
                                   only=[0], **settings)  # (the other case is left out: the draws are its own)
    for key in ("economic_cost", "violation_pct", "violation_pct_gt_1e-3"):  # (the QP batch's round-off apart)
        assert alone[key] == pytest.approx(s4[key], rel=1e-9, abs=1e-12) and first[key] == alone[key], key
    summary = json.loads((tmp_path / "res" / "summary.json").read_text())["si"]["noise 1%"]
    assert summary["seeds"] == 2 and summary["n"] == 1
    assert summary["economic_cost_mean"] == pytest.approx((s3["economic_cost"] + s4["economic_cost"]) / 2)
    assert summary["economic_cost_seed_sd"] == pytest.approx(abs(s3["economic_cost"] - s4["economic_cost"]) / 2 ** 0.5)
    assert "## over the noise seeds" in (tmp_path / "res" / "table.md").read_text()


@pytest.mark.parametrize("bad, match", [(["noise_seeds: [1, 1]"], "distinct"), (["noise_seeds: []"], "distinct"),
                                        (["noise_seeds: [0]", "noise_seed: 0"], "not both")])
def test_noise_seeds_are_checked(tmp_path, bad, match):
    path = tmp_path / "g.yaml"
    path.write_text("\n".join(bad) + "\ncases:\n  - {name: nominal}\ncontrollers:\n"
                    "  - {group: steady, controller: steady}\n")
    with pytest.raises(ConfigError, match=match):
        load_grid(path)
