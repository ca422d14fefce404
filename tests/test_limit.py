"""The perfect-foresight limit (issue 41, training/studies/limit.py): the NLP's optimum, replayed on the Warp
plant, costs what the NLP says and violates nothing; tighter bounds cost more; no controller beats it."""
import pytest

from training.evaluation.evaluate import evaluate
from training.studies.limit import limit
from warp_cstr import synthetic_prices
from warp_cstr.processes import get_process

WINDOW = "2018-03-26T00..2018-03-27T23"  # 48 hours (synthetic prices)


@pytest.fixture(scope="module")
def cstr_limit():
    return limit(synthetic_prices(WINDOW), get_process("cstr"), "hours", log=lambda *_: None)


def test_the_limit_replays_on_the_plant_with_its_cost_and_no_violation(cstr_limit):
    metrics, rows = cstr_limit
    assert metrics["ipopt_status"] == "Solve_Succeeded" and len(rows) == 48
    assert abs(metrics["replay_minus_nlp"]) < 1e-9  # the NLP's RK4 is the plant's
    assert metrics["violation_pct"] == 0.0 and metrics["economic_cost"] < 0.95
    assert min(r["S"] for r in rows) >= 0.0 and rows[-1]["S"] >= 0.0  # the storage ends no lower than it starts


def test_tighter_bounds_cost_more_and_the_nmpc_does_not_beat_the_limit(cstr_limit):
    prices = synthetic_prices(WINDOW)
    hours = cstr_limit[0]["economic_cost"]
    quarters = limit(prices, get_process("cstr"), "quarters", log=lambda *_: None)[0]
    assert quarters["violation_pct"] == 0.0 and quarters["economic_cost"] >= hours - 1e-9
    nmpc = evaluate("nmpc", prices, penalty="exact")[0]
    assert nmpc["economic_cost"] >= hours


def test_the_limit_of_a_process_without_storage():
    import toy_process  # noqa: F401  (registers heated_tank)

    metrics, rows = limit(synthetic_prices(WINDOW), get_process("heated_tank"), log=lambda *_: None)
    assert metrics["violation_pct"] == 0.0 and abs(metrics["replay_minus_nlp"]) < 1e-9
    assert metrics["economic_cost"] < 1.0 and set(rows[0]) == {"hour", "utc_timestamp", "price", "Q", "T"}


def test_the_report_puts_the_limit_last_and_gives_every_controllers_share_of_its_saving(tmp_path, cstr_limit):
    import json

    from training.reporting.report import sweep_table

    metrics = cstr_limit[0]
    refs = tmp_path / "reference"
    quarters = {**metrics, "label": "limit_quarters", "limit_bounds": "quarters",
                "economic_cost": metrics["economic_cost"] + 0.01}  # (its folder sorts first: it is not Table 1's)
    for name, m in (("limit_test", metrics), ("steady_test", {**metrics, "controller": "steady", "label": "steady",
                                                              "economic_cost": 1.0}),
                    ("limit_quarters_test", quarters)):
        (refs / name).mkdir(parents=True)
        (refs / name / "metrics.json").write_text(json.dumps(m))
    source = metrics["prices"]
    stat = {"mean": 1 - 0.5 * (1 - metrics["economic_cost"]), "std": 0.0, "n": 2}
    summary = {"configs": {"shac": {"algorithm": "shac", "seeds": [0, 1], "rollout": {"avg_reward": None,
                                                                                    "violation_pct": None},
                                    "validation": {"n": 0},
                                    "evaluations": {"test": {"n": 2, "prices": source, "economic_cost": stat}}}}}
    text = sweep_table(summary, refs)
    rows = [line for line in text.splitlines() if line.startswith("| ")]
    names = [r.split(" | ")[0] for r in rows[1:]]  # (after the header)
    # steady, the quarter-hour limit (a reference like any other), shac, then Table 1's limit as the bottom row
    assert names[:4] == ["| steady state", "| the limit, bounded at every quarter hour", "| shac",
                         "| the limit (perfect foresight, true model, no violation)"]
    assert f"with the limit {metrics['economic_cost']:.4f} (hours bounds" in text
    assert "| shac | test | 50.0% |" in text and "| steady state | reference | 0.0% |" in text
    share = (1 - quarters["economic_cost"]) / (1 - metrics["economic_cost"])
    assert f"| the limit, bounded at every quarter hour | reference | {share:.1%} |" in text


@pytest.mark.skipif(__import__("shutil").which("gcc") is None, reason="needs a C compiler for CasADi's jit")
def test_the_compiled_model_gives_the_same_limit(cstr_limit, tmp_path, monkeypatch):
    work, temp = tmp_path / "cwd", tmp_path / "tmp"
    work.mkdir(), temp.mkdir()
    monkeypatch.chdir(work)
    monkeypatch.setattr(__import__("tempfile"), "tempdir", str(temp))
    compiled = limit(synthetic_prices(WINDOW), get_process("cstr"), "hours", jit=True, log=lambda *_: None)[0]
    assert abs(compiled["nlp_economic_cost"] - cstr_limit[0]["nlp_economic_cost"]) < 1e-12
    # CasADi's generated files go to a temporary folder, not the cwd, and it is gone once the library is loaded
    # (so that a run killed mid-solve leaves nothing behind either)
    assert list(work.iterdir()) == [] and list(temp.iterdir()) == []


def test_the_limit_of_a_stiff_process_uses_its_own_substeps():
    """The van de Vusse's RK4 needs its 32 substeps (with the CSTR's 4 the NLP's first Jacobian is NaN): the NLP
    integrates as the simulator does, so the replay on the Warp plant has the NLP's cost."""
    metrics, rows = limit(synthetic_prices(WINDOW), get_process("vdv"), log=lambda *_: None)
    assert metrics["ipopt_status"] == "Solve_Succeeded" and abs(metrics["replay_minus_nlp"]) < 1e-9
    assert metrics["violation_pct"] == 0.0 and metrics["economic_cost"] < 1.0
    assert max(r["T_R"] for r in rows) <= 135.0 + 1e-6 and min(r["c_B"] for r in rows) >= 0.8 - 1e-6


def test_the_command_compiles_where_a_compiler_is_found_unless_told_not_to(tmp_path, monkeypatch):
    import json
    import shutil

    from training.studies.limit import main

    monkeypatch.setenv("WARP_CSTR_PRICE_FILE", "none")
    for flags, expected in (([], shutil.which("gcc") is not None), (["--no-jit"], False)):
        out = tmp_path / ("default" if not flags else "off")
        main(["--window", "2018-03-26T00..2018-03-26T11", "--prices", "synthetic", "--out", str(out), *flags])
        assert json.loads((out / "metrics.json").read_text())["jit"] is expected
