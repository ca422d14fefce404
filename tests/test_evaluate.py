"""training/evaluate.py on a short window: each controller runs, metrics.json is what trajectory.csv gives, the
steady-state controller costs exactly steady-state production, and the trajectory replays through the plant."""
import csv
import gzip
import json

import numpy as np
import pytest
import torch

from training.evaluation.evaluate import evaluate, main, metrics_from_rows, write_outputs
from warp_cstr import constants as C
from warp_cstr import integrate
from warp_cstr.prices import get_prices

WINDOW = "2018-04-02..2018-04-04"  # three days of the test half-year


@pytest.fixture(scope="module")
def prices():
    return get_prices(None, WINDOW)  # synthetic: the same on every machine


def read_csv(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def test_steady_state_controller_costs_exactly_one(prices, tmp_path):
    metrics, rows = evaluate("steady", prices)
    assert metrics["hours"] == 72
    assert metrics["economic_cost"] == pytest.approx(1.0, abs=1e-12)
    assert metrics["violation_pct"] == 0 and metrics["avg_violation_size"] is None


@pytest.mark.parametrize("kind", ["si", "shac", "ppo", "nmpc"])
def test_controllers_write_consistent_outputs(prices, tiny_si_model, tmp_path, kind):
    path = None
    if kind != "nmpc":
        path = str(tmp_path / "model.pt")
        tiny_si_model.save(path, **({"algorithm": kind} if kind in ("shac", "ppo") else {}))
    metrics, rows = evaluate(kind, prices, path)
    if kind == "nmpc":  # the true-model reference saves money and solves every step
        assert metrics["nmpc_failures"] == 0 and metrics["nmpc_solves"] == 72
        assert metrics["economic_cost"] < 0.95
    else:
        assert metrics["mpc_solves"] == 72 and metrics["mpc_fallbacks"] == metrics["mpc_not_converged"]
    write_outputs(tmp_path / "out", metrics, rows)
    saved = json.loads((tmp_path / "out" / "metrics.json").read_text())
    recomputed = metrics_from_rows(read_csv(tmp_path / "out" / "trajectory.csv"))
    for key, value in recomputed.items():
        assert saved[key] == pytest.approx(value, rel=1e-12) if value is not None else saved[key] is None
    assert (tmp_path / "out" / "trajectory.png").is_file()
    assert saved["time_per_step_median_s"] > 0
    # the states are a replay of the applied controls through the plant, from the steady state
    table = read_csv(tmp_path / "out" / "trajectory.csv")
    x = torch.tensor([C.X_SS], dtype=torch.float64)
    for r in table:
        u = torch.tensor([[float(r["rho"]), float(r["F"])]], dtype=torch.float64)
        x = integrate(x, u)[:, -1]
        assert np.allclose(x[0].numpy(), [float(r["c"]), float(r["T"])], rtol=1e-12, atol=1e-12)


def test_bad_inputs_are_refused(prices, tiny_si_model, tmp_path):
    with pytest.raises(FileNotFoundError, match="Koopman model not found"):
        evaluate("si", prices, str(tmp_path / "missing.pt"))
    torch.save({"kind": "shac_checkpoint"}, tmp_path / "ckpt.pt")
    with pytest.raises(ValueError, match="not a Koopman model file"):
        evaluate("si", prices, str(tmp_path / "ckpt.pt"))
    tiny_si_model.save(tmp_path / "si.pt")
    with pytest.raises(ValueError, match="not a SHAC controller"):
        evaluate("shac", prices, str(tmp_path / "si.pt"))
    with pytest.raises(ValueError, match="not a PPO controller"):
        evaluate("ppo", prices, str(tmp_path / "si.pt"))
    with pytest.raises(ValueError, match="takes no --checkpoint"):
        evaluate("nmpc", prices, str(tmp_path / "si.pt"))
    with pytest.raises(ValueError, match="not to steady"):
        evaluate("steady", prices, penalty="exact")
    (tmp_path / "run").mkdir()
    tiny_si_model.save(tmp_path / "run" / "selected.pt")
    with pytest.raises(FileNotFoundError, match=r"run is a folder, not a Koopman model file; did you mean .*run/sel"):
        evaluate("si", prices, str(tmp_path / "run"))  # issue 42, 9


def test_a_window_outside_the_price_file_is_refused(price_file, tmp_path):
    with pytest.raises(SystemExit, match="evaluate: .*2030"):
        main(["--controller", "steady", "--window", "2030-01-01..2030-01-02", "--prices", str(price_file),
              "--out", str(tmp_path / "x")])


def test_penalty_override_changes_the_mpc_and_the_label(prices, tiny_si_model, tmp_path):
    path = str(tmp_path / "si.pt")
    tiny_si_model.save(path)
    own, _ = evaluate("si", prices, path)
    exact, _ = evaluate("si", prices, path, penalty="exact")
    named, _ = evaluate("si", prices, path, penalty="exact", label="si_w1")
    assert (own["label"], own["mpc_penalty"]) == ("si", "quadratic")
    assert (exact["label"], exact["mpc_penalty"], named["label"]) == ("si_exact", "exact", "si_w1")
    assert exact["economic_cost"] != own["economic_cost"]  # the exact penalty moves the plan off the bounds
    assert exact["economic_cost"] == named["economic_cost"]


def test_report_groups_runs_by_controller(tmp_path):
    from training.reporting.report import main as report_main

    for name, kind, cost, viol in (("a", "shac", 0.90, 1.0), ("b", "shac", 0.92, 3.0), ("c", "steady", 1.0, 0.0),
                                   ("d", "si", 0.5, 9.0), ("e", "shac", 0.8, 0.0)):
        (tmp_path / name).mkdir()
        (tmp_path / name / "metrics.json").write_text(json.dumps(
            {"controller": kind, "economic_cost": cost, "violation_pct": viol, "avg_violation_size": None,
             "time_per_step_median_s": 0.001, "window_start": "2018-03-26T00" if name != "d" else "2018-04-02T00",
             "prices": "prices.csv", "prices_sha256": "ab" * 32,
             **({"label": "shac_w1"} if name == "e" else {})}))  # a labelled run gets its own row
    report_main(["--runs", str(tmp_path), "--in-place"])
    text = (tmp_path / "table1.md").read_text()
    file = "file sha256:abababababab"
    assert f"| Koopman-SHAC | {file} | 2 | 0.910 +- 0.010 | 2.00 +- 1.00 | - | - | - |" in text  # no threshold shares
    assert "| 0.90 / 0.00 / - |" in text  # the paper's SHAC row, formatted as in a sweep's table
    assert f"steady state | {file} | 1 | 1.000" in text and "Koopman-SI" not in text  # another window
    assert f"| shac_w1 | {file} | 1 | 0.800 |" in text and "synthetic" not in text


def test_report_shows_the_price_source_and_never_averages_across_sources(tmp_path):
    """Synthetic rows carry no paper numbers and a note; real and synthetic runs of one label are refused."""
    from training.reporting.report import main as report_main

    def write(name, label, source, sha=None):
        (tmp_path / name).mkdir()
        (tmp_path / name / "metrics.json").write_text(json.dumps(
            {"controller": "shac", "label": label, "economic_cost": 0.9, "violation_pct": 1.0,
             "avg_violation_size": None, "time_per_step_median_s": 0.001, "window_start": "2018-03-26T00",
             "prices": source, "prices_sha256": sha}))

    write("a", "shac", "synthetic(seed=0)")
    report_main(["--runs", str(tmp_path), "--in-place"])
    text = (tmp_path / "table1.md").read_text()
    assert "| Koopman-SHAC | synthetic(seed=0) | 1 |" in text and "0.90 / 0.00" not in text
    assert "synthetic prices" in text and "not results" in text
    write("b", "shac", "/data/prices.csv", "cd" * 32)
    with pytest.raises(SystemExit, match=r"different prices \(file sha256:cdcdcdcdcdcd, synthetic\(seed=0\)\)"):
        report_main(["--runs", str(tmp_path), "--in-place"])


def reference_rows(root, limit_last=False):
    """The rows that single evaluations under `root` give a sweep's table, as sweep_table makes them."""
    from training.reporting.report import in_order, limit_of, reference_rows_of, references_found

    found = references_found(root)
    return reference_rows_of(in_order(found, leave_out=limit_of(found) if limit_last else None))


def test_reference_rows_head_a_sweeps_table(tmp_path):

    for name, label, penalty in (("n", "nmpc_exact", "exact"), ("s", "steady", "quadratic")):
        (tmp_path / name).mkdir()
        (tmp_path / name / "metrics.json").write_text(json.dumps(
            {"controller": label.split("_")[0], "label": label, "mpc_penalty": penalty, "economic_cost": 0.8866,
             "violation_pct": 0.5, "violation_pct_gt_1e-4": 0.0, "violation_pct_gt_1e-3": 0.0,
             "avg_violation_size": 1.6e-9, "time_per_step_median_s": 0.04, "window_start": "2018-03-26T00",
             "hours": 4536}))
    rows = reference_rows(tmp_path)
    from training.reporting.report import sweep_table

    assert sweep_table({"configs": {}}, tmp_path).splitlines()[2:] == rows  # under the header, as the helper says
    assert rows[0].startswith("| steady state | test | unknown | 1 | 0.887 | 0.50 | 0.00 | 0.00 | 1.6e-09 | 40.0 |")
    assert rows[1].startswith("| NMPC (true model, exact penalty) | test_exact | unknown | 1 |") and len(rows) == 2
    assert reference_rows(None) == []
    # another process's references are named with it, beside the CSTR's, and its limit is found as a limit
    from training.reporting.report import limit_of, references_found

    for name, label in (("v", "nmpc_exact"), ("l", "limit")):
        (tmp_path / name).mkdir()
        (tmp_path / name / "metrics.json").write_text(json.dumps(
            {"controller": label.split("_")[0], "label": label, "mpc_penalty": "exact", "economic_cost": 0.83,
             "process": "vdv", "window_start": "2018-03-26T00", "hours": 4536}))
    rows = reference_rows(tmp_path, limit_last=True)
    assert len(rows) == 3 and rows[-1].startswith("| NMPC (true model, exact penalty) (vdv) | test_exact |")
    assert limit_of(references_found(tmp_path))["process"] == "vdv"
    # a label evaluate.py made from MPC settings reads as its controller and the settings
    (tmp_path / "m").mkdir()
    (tmp_path / "m" / "metrics.json").write_text(json.dumps(
        {"controller": "si", "label": "si_exact_backoff_S-0.02_backoff_c_B-0.2_offset_free-True", "process": "vdv",
         "mpc_penalty": "exact", "economic_cost": 0.95, "window_start": "2018-03-26T00", "hours": 4536,
         "mpc_overrides": {"backoff_c_B": 0.2, "backoff_S": 0.02, "offset_free": True}}))
    assert any(r.startswith("| Koopman-SI, exact penalty, margins c_B 0.2, S 0.02, offset_free True (vdv) | "
                            "test_exact |") for r in reference_rows(tmp_path))


def test_references_of_several_folders_head_one_table_and_a_label_twice_is_refused(tmp_path):
    """`report.py --references results/reference results/horizon/test`: the rows of both folders; one label in
    two folders would be one row hiding the other, so it is refused with both places."""
    from training.reporting.report import main as report_main
    from training.reporting.report import references_found

    def write(folder, label, cost):
        (tmp_path / folder / label).mkdir(parents=True)
        (tmp_path / folder / label / "metrics.json").write_text(json.dumps(
            {"controller": label.split("_")[0], "label": label, "mpc_penalty": "exact", "economic_cost": cost,
             "window_start": "2018-03-26T00", "hours": 4536}))

    write("a", "nmpc_exact", 0.887)
    write("b", "nmpc_exact_hours-12", 0.874)
    assert list(references_found([tmp_path / "a", tmp_path / "b"])) == ["nmpc_exact", "nmpc_exact_hours-12"]
    assert list(references_found(tmp_path / "a")) == ["nmpc_exact"]
    write("c", "nmpc_exact", 0.9)
    with pytest.raises(ValueError, match="two references are labelled nmpc_exact: .*a/nmpc_exact.* and .*c/nmpc_exact"):
        references_found([tmp_path / "a", tmp_path / "c"])
    with pytest.raises(SystemExit, match="--references .*nowhere is not a folder"):
        report_main(["results/smoke", "--references", str(tmp_path / "a"), str(tmp_path / "nowhere")])


def test_violation_shares_above_thresholds_by_hand():
    """SPEC 8 beyond the paper: shares of hours violating by more than 1e-4, 1e-3 and 1e-2 of the range."""
    c_span, T_span = C.X_UB[0] - C.X_LB[0], C.X_UB[1] - C.X_LB[1]
    inside = {"price": 50.0, "F": C.F_ss, "c": C.X_SS[0], "T": C.X_SS[1], "S": 3.0}
    rows = [dict(inside) for _ in range(10)]
    rows[0]["c"] = C.X_UB[0] + 5e-5 * c_span  # a graze: counts at 0 only
    rows[1]["c"] = C.X_UB[0] + 5e-4 * c_span  # > 1e-4
    rows[2]["T"] = C.X_LB[1] - 5e-3 * T_span  # > 1e-3
    rows[3]["S"] = 6.0 + 0.1 * 6              # > 1e-2
    rows[3]["c"] = C.X_UB[0] + 2e-3 * c_span  # same hour: counted once in the total
    m = metrics_from_rows(rows)
    assert m["violation_pct"] == 40.0
    assert (m["violation_pct_gt_1e-4"], m["violation_pct_gt_1e-3"], m["violation_pct_gt_1e-2"]) == (30.0, 20.0, 10.0)
    assert m["violation_pct_gt_1e-3_by_variable"] == {"c": 10.0, "T": 10.0, "S": 10.0}
    assert m["violation_pct_gt_1e-4_by_variable"] == {"c": 20.0, "T": 10.0, "S": 10.0}


def test_trajectories_kept_without_prices_take_them_from_the_price_file(tmp_path, monkeypatch):
    """results/ keeps trajectories without the prices (no open licence): --strip-prices drops the column, the
    figure reads the same prices back from the price file (checked against the metrics' sha256), and its JSON
    carries none."""
    from training.evaluation.trajectories import main as plot_main
    from training.evaluation.trajectories import read_trajectory, strip_prices
    from warp_cstr.prices import file_sha256

    price_file = tmp_path / "prices.csv"  # an OPSD-format file of made-up prices, 2018-03-25 .. 2018-03-28
    stamps = np.arange(np.datetime64("2018-03-25T00", "h"), np.datetime64("2018-03-29T00", "h"))
    price_file.write_text("utc_timestamp,price_eur_mwh\n" + "".join(
        f"{t}:00Z,{30.0 + (i % 24) + 0.25 * i}\n" for i, t in enumerate(stamps)))
    rows = [{"hour": h, "utc_timestamp": f"2018-03-26T{h:02d}:00Z", "price": 30.0 + h + 0.25 * (h + 24), "rho": 1.0,
             "F": C.F_ss * (1 + (h < 12)), "c": C.X_SS[0], "T": C.X_SS[1], "S": 0.1 * h} for h in range(24)]
    write_outputs(tmp_path / "run", {**metrics_from_rows(rows), "label": "run", "prices": str(price_file),
                                     "prices_sha256": file_sha256(price_file)}, rows)
    plot_main([str(tmp_path / "run"), "--strip-prices", str(tmp_path / "kept")])
    kept = tmp_path / "kept" / "run"
    with gzip.open(kept / "trajectory.csv.gz", "rt") as f:
        assert "price" not in f.readline()
    monkeypatch.setenv("WARP_CSTR_PRICE_FILE", "none")
    with pytest.raises(ValueError, match="no price column"):
        read_trajectory(kept)
    again = strip_prices(kept, tmp_path / "again")  # a stripped copy strips again without the prices, text as it was
    assert gzip.open(again, "rt").read() == gzip.open(kept / "trajectory.csv.gz", "rt").read()
    with gzip.open(again, "rt") as f:
        assert f.readlines()[1].startswith("0,")  # the hour as written (an int), not re-formatted as "0.0"
    back, _ = read_trajectory(kept, price_file)
    assert [r["price"] for r in back] == [r["price"] for r in rows]
    assert [r["F"] for r in back] == [r["F"] for r in rows]
    out = tmp_path / "fig.png"
    plot_main([str(kept), str(tmp_path / "run"), "--labels", "kept", "full", "--prices", str(price_file),
               "--out", str(out)])
    blob = json.loads(out.with_suffix(".json").read_text())
    assert "price" not in blob and blob["whole_trajectory"]["kept"] == blob["whole_trajectory"]["full"]
    other = tmp_path / "other.csv"
    other.write_text(price_file.read_text().replace(",30.0\n", ",31.0\n", 1))
    with pytest.raises(SystemExit, match="evaluated on prices of sha256"):
        plot_main([str(kept), "--prices", str(other), "--out", str(out)])
    with pytest.raises(SystemExit, match="--out is required"):
        plot_main([str(kept)])


def test_plot_trajectories_draws_several_controllers_and_refuses_bad_input(tmp_path):
    from training.evaluation.trajectories import main as plot_main

    for name, flow in (("a", C.F_ss), ("b", 2 * C.F_ss)):  # b: full flow in the 12 cheaper hours, then half
        rows = [{"hour": h, "utc_timestamp": f"2018-03-26T{h:02d}", "price": 40.0 + h, "rho": 1.0,
                 "F": flow if name == "a" or h < 12 else C.F_ss, "c": C.X_SS[0], "T": C.X_SS[1], "S": 0.1 * h}
                for h in range(24)]
        write_outputs(tmp_path / name, {**metrics_from_rows(rows), "label": name}, rows)
    out = tmp_path / "fig" / "both.png"
    plot_main([str(tmp_path / "a"), str(tmp_path / "b"), "--start", "6", "--hours", "12", "--out", str(out)])
    blob = json.loads(out.with_suffix(".json").read_text())
    assert out.is_file() and blob["hour"] == list(range(6, 18))
    assert [s["F"][0] for s in blob["series"].values()] == [C.F_ss, 2 * C.F_ss]
    assert list(blob["series"])[0].startswith("a: 1.000, 0.0 %")  # named by its metrics.json
    assert "synthetic" not in blob["title"]
    write_outputs(tmp_path / "s", {**metrics_from_rows(rows), "label": "s", "prices": "synthetic(seed=0)"}, rows)
    plot_main([str(tmp_path / "a"), str(tmp_path / "s"), "--title", "T", "--out", str(out)])
    assert json.loads(out.with_suffix(".json").read_text())["title"] == "T (synthetic prices: not results)"
    whole = blob["whole_trajectory"][list(blob["series"])[0]]  # over all 24 hours, not only the 12 shown
    assert whole["hours"] == 24 and whole["S_final"] == pytest.approx(2.3) and whole["S_mean"] == pytest.approx(1.15)
    assert whole["c_scaled_mean"] == pytest.approx(0.0, abs=1e-12) and whole["F_cheap_minus_dear"] == 0.0
    plot_main([str(tmp_path / "b" / "trajectory.csv"), "--out", str(out)])  # a CSV file instead of its folder
    blob = json.loads(out.with_suffix(".json").read_text())
    (label, whole), = blob["whole_trajectory"].items()
    assert label.startswith("b: ") and whole["F_cheap_minus_dear"] == pytest.approx(C.F_ss)
    import gzip
    import shutil

    zipped = tmp_path / "z"  # results/ keeps long trajectories gzipped: the folder or the file itself
    zipped.mkdir()
    with open(tmp_path / "b" / "trajectory.csv", "rb") as f, gzip.open(zipped / "trajectory.csv.gz", "wb") as g:
        shutil.copyfileobj(f, g)
    shutil.copy(tmp_path / "b" / "metrics.json", zipped)
    for source in (zipped, zipped / "trajectory.csv.gz"):
        plot_main([str(source), "--out", str(out)])
        assert json.loads(out.with_suffix(".json").read_text())["whole_trajectory"] == {label: whole}
    with pytest.raises(SystemExit, match="no such file"):
        plot_main([str(tmp_path / "b" / "missing.csv"), "--out", str(out)])
    with pytest.raises(SystemExit, match="two curves are named 'same'"):
        plot_main([str(tmp_path / "a"), str(tmp_path / "b"), "--labels", "same", "same", "--out", str(out)])
    with pytest.raises(SystemExit, match="no trajectory.csv"):
        plot_main([str(tmp_path / "fig"), "--out", str(out)])
    with pytest.raises(SystemExit, match="no hours in"):
        plot_main([str(tmp_path / "a"), "--start", "30", "--out", str(out)])


def test_mpc_settings_reach_the_controller_and_bad_ones_are_refused(prices, tiny_si_model, tmp_path):
    path = str(tmp_path / "si.pt")
    tiny_si_model.save(path)
    own, _ = evaluate("si", prices, path)
    warp, _ = evaluate("si", prices, path, mpc_overrides={"backend": "warp"})
    backed_off, _ = evaluate("si", prices, path, mpc_overrides={"backoff_c": 0.2})
    assert abs(warp["economic_cost"] - own["economic_cost"]) < 1e-9  # the same IPM as one Warp kernel
    assert warp["mpc_overrides"] == {"backend": "warp"} and "mpc_overrides" not in own
    assert backed_off["economic_cost"] != own["economic_cost"]
    with pytest.raises(ValueError, match="unknown MPC setting.*backof_c"):
        evaluate("si", prices, path, mpc_overrides={"backof_c": 0.2})
    with pytest.raises(ValueError, match="backoff_c must be in"):
        evaluate("si", prices, path, mpc_overrides={"backoff_c": 1.5})
    with pytest.raises(ValueError, match="apply to the Koopman controllers .* the NMPC takes hours, terminal"):
        evaluate("nmpc", prices, mpc_overrides={"backend": "warp"})
    with pytest.raises(SystemExit, match="KEY=VALUE"):
        main(["--controller", "si", "--checkpoint", path, "--mpc", "backoff_c", "--out", str(tmp_path / "x")])


def test_default_outputs_are_unique_labels_name_the_settings_and_nothing_is_replaced(tiny_si_model, tmp_path,
                                                                                    monkeypatch):
    """Two runs' selected.pt, and one of them with margins, land in three folders; a second evaluation into an
    existing one is refused unless --overwrite; --controller si refuses a SHAC file."""
    for run in ("a", "b"):
        (tmp_path / run).mkdir()
        tiny_si_model.save(tmp_path / run / "selected.pt", algorithm="shac", mpc={"penalty": "exact"})
    monkeypatch.chdir(tmp_path)
    base = ["--controller", "shac", "--window", WINDOW, "--prices", "null"]
    monkeypatch.setattr("training.evaluation.evaluate.resolve_prices", lambda spec, window: get_prices(None, window))
    main(base + ["--checkpoint", "a/selected.pt"])
    main(base + ["--checkpoint", "b/selected.pt"])
    main(base + ["--checkpoint", "a/selected.pt", "--mpc", "backoff_c=0.05", "backend=warp"])
    window = WINDOW.replace("..", "_")
    folders = sorted(p.name for p in (tmp_path / "runs" / "eval").iterdir())
    assert folders == [f"a-selected_shac_exact_{window}", f"a-selected_shac_exact_backoff_c-0.05_{window}",
                       f"b-selected_shac_exact_{window}"]
    margins = json.loads((tmp_path / "runs" / "eval" / folders[1] / "metrics.json").read_text())
    assert margins["label"] == "shac_exact_backoff_c-0.05"
    main(base + ["--checkpoint", str(tmp_path / "b" / "selected.pt"), "--out", "absolute"])
    named = json.loads((tmp_path / "absolute" / "metrics.json").read_text())["checkpoint"]
    assert named == "b/selected.pt", named  # an absolute path below the working directory is written relative
    with pytest.raises(SystemExit, match="already holds an evaluation; pass --overwrite"):
        main(base + ["--checkpoint", "a/selected.pt"])
    main(base + ["--checkpoint", "a/selected.pt", "--overwrite"])
    with pytest.raises(SystemExit, match="is a SHAC controller, not a Koopman-SI model"):
        main(["--controller", "si", "--checkpoint", "a/selected.pt", "--window", WINDOW])


# --- perturbed plants (issue 26) ---------------------------------------------------------------------------------
def test_cases_in_one_batch_match_their_own_evaluations(prices, init_model):
    from training.evaluation.evaluate import PlantCase, evaluate_cases

    cases = [PlantCase(), PlantCase("k+5%", {"k": 1.05}), PlantCase("noise", {}, 0.01)]
    batch = evaluate_cases("si", prices, cases, str(init_model), mpc_overrides={"backend": "ipm", "compile": False})
    for case, (metrics, rows) in zip(cases[:2], batch):  # (the noise of a case depends on its batch)
        alone, alone_rows = evaluate("si", prices, str(init_model), case=case,
                                     mpc_overrides={"backend": "ipm", "compile": False})
        assert metrics["economic_cost"] == pytest.approx(alone["economic_cost"], abs=1e-9)
        assert metrics["label"] == alone["label"] and metrics["violation_pct"] == alone["violation_pct"]
        # each plant reports its own row's solver counts, not the batch's (issue 38)
        assert metrics["mpc_solves"] == alone["mpc_solves"] == len(rows)
        assert metrics["mpc_not_converged"] == alone["mpc_not_converged"]
    assert batch[2][0]["economic_cost"] != batch[0][0]["economic_cost"]  # the noise reaches the controller
    assert batch[1][0]["label"] == "si_plant-k1.05" and batch[1][0]["plant_factor"] == {"k": 1.05}
    assert batch[2][0]["label"] == "si_noise-0.01" and batch[2][0]["noise_seed"] == 0
    assert "plant_factor" not in batch[0][0]  # the nominal case's metrics are those of a plain evaluation
    with pytest.raises(ValueError, match="only must name cases by index in 0..2"):
        evaluate_cases("si", prices, cases, str(init_model), only=[3])
    # the faster reaction moves the states: the recorded trajectory is the true one, replayed through that plant
    rows = batch[1][1]
    params = torch.tensor([[C.V, 1.05 * C.k, C.N, C.T_f, C.T_c, C.alpha_c]], dtype=torch.float64)
    x = torch.tensor([[C.c_ss, C.T_ss]], dtype=torch.float64)
    for r in rows[:5]:
        u = torch.tensor([[r["rho"], r["F"]]], dtype=torch.float64)
        x = integrate(x, u, params=params)[:, -1]
        assert torch.allclose(x, torch.tensor([[r["c"], r["T"]]], dtype=torch.float64), rtol=1e-12, atol=0)


def test_plant_and_noise_options_on_the_command_line(tmp_path):
    out = tmp_path / "k"
    main(["--controller", "steady", "--prices", "auto", "--window", "2018-03-26..2018-03-26",
          "--plant", "k=1.05", "T_f=0.99", "--noise", "0.005", "--out", str(out)])
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["label"] == "steady_plant-T_f0.99-k1.05_noise-0.005"
    assert metrics["plant_factor"] == {"k": 1.05, "T_f": 0.99} and metrics["measurement_noise"] == 0.005
    assert metrics["economic_cost"] == pytest.approx(1.0, abs=1e-12)  # steady flow: the cost does not move
    for args, match in ((["--plant", "k=-1"], "plant_factor.k must be a factor > 0"),
                        (["--plant", "kk=1.1"], "unknown plant parameter.*kk"),
                        (["--plant", "k"], "--plant takes PARAM=FACTOR"),
                        (["--noise", "-0.1"], "measurement_noise must be a share")):
        with pytest.raises(SystemExit, match=match):
            main(["--controller", "steady", "--window", "2018-03-26..2018-03-26", "--out", str(tmp_path / "bad"),
                  *args])


def test_violations_and_cost_are_scored_on_the_true_state_not_the_measurement():
    """The steady-state controller ignores its observation, so the true plant stays at the steady state, inside
    its bounds, however noisy the measurement: with noise of half the range (the measured c and T far outside
    their bounds in most hours) nothing may count as violated, and the cost is the steady state's. Scoring on the
    noisy measurement (info["terminal_obs"]) would fail this (issue 38)."""
    from training.evaluation.evaluate import PlantCase
    prices = get_prices(None, "2018-04-02..2018-04-03")
    metrics, rows = evaluate("steady", prices, case=PlantCase("noisy", {}, 0.5), noise_seed=1)
    assert metrics["violation_pct"] == 0.0 and metrics["violation_pct_gt_1e-4"] == 0.0
    assert abs(metrics["economic_cost"] - 1.0) < 1e-12
    for r in rows:  # the trajectory holds the true states too (the RK4 step drifts from the ODE's fixed point by 2e-4)
        assert abs(r["c"] - rows[0]["c"]) < 1e-3 * abs(rows[0]["c"]) and abs(r["T"] - rows[0]["T"]) < 1e-3 * rows[0]["T"]
