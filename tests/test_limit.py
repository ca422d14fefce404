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
