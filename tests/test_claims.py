"""training/claims.py: the confirmation's claims from its margin evaluations (PROTOCOL.md's wording)."""
import json

import pytest

from training.reporting.claims import SEEDS, main


def write(root, algorithm, seed, selection, cost, hours_above=0, hours=4536):
    path = root / "margins" / f"{algorithm}_seed{seed}_{selection}_exact" / "metrics.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"economic_cost": cost, "violation_pct_gt_1e-3": 100 * hours_above / hours,
                                "hours": hours}))


@pytest.fixture
def nmpc(tmp_path):
    path = tmp_path / "nmpc.json"
    path.write_text(json.dumps({"economic_cost": 0.887}))
    return path


def fill(root, shac=0.882, ppo=0.899, skip=()):
    for seed in SEEDS:
        for selection in ("selected", "validated"):
            for algorithm, cost in (("shac", shac), ("ppo", ppo)):
                if (algorithm, seed, selection) not in skip:
                    write(root, algorithm, seed, selection, cost)


def claims(root, nmpc, capsys):
    out = root / "claims.json"
    main([str(root), "--nmpc", str(nmpc), "--json", str(out)])
    capsys.readouterr()
    result = json.loads(out.read_text())
    return {k: v["state"] for k, v in result["claims"].items()}, result


def test_all_three_held_and_pending_until_every_evaluation_is_there(tmp_path, nmpc, capsys):
    fill(tmp_path, skip={("ppo", 19, "validated")})
    states, _ = claims(tmp_path, nmpc, capsys)
    assert states == {"1": "held", "2": "pending", "3": "held"}  # claim 2 needs PPO's last seed too
    write(tmp_path, "ppo", 19, "validated", 0.899)
    states, result = claims(tmp_path, nmpc, capsys)
    assert states == {"1": "held", "2": "held", "3": "held"}
    assert result["claims"]["3"]["below_nmpc"] == 20 and result["evaluations"]["ppo_validated"] == 10


def test_one_hour_above_1e3_or_one_dear_selection_is_not_held(tmp_path, nmpc, capsys):
    fill(tmp_path)
    for seed in SEEDS:  # SHAC's validated.pt dearer than PPO's and the NMPC, and one hour above 1e-3: none holds
        write(tmp_path, "shac", seed, "validated", 0.95, hours_above=1 if seed == 13 else 0)
    states, result = claims(tmp_path, nmpc, capsys)
    assert states == {"1": "not held", "2": "not held", "3": "not held"}
    assert result["claims"]["1"]["with_hours_above_1e-3"] == {"shac_seed13_validated": 1}
    assert result["claims"]["3"]["below_nmpc"] == 10  # the selected.pt ones


def test_bad_input_is_a_clear_error(tmp_path, nmpc):
    with pytest.raises(SystemExit, match="margins not found"):
        main([str(tmp_path), "--nmpc", str(nmpc)])
    fill(tmp_path)
    (tmp_path / "margins" / "shac_seed10_selected_exact" / "metrics.json").write_text('{"economic_cost": 0.88}')
    with pytest.raises(SystemExit, match="shac_seed10_selected_exact.*no number for violation_pct_gt_1e-3, hours"):
        main([str(tmp_path), "--nmpc", str(nmpc)])
    nmpc.write_text("{}")
    with pytest.raises(SystemExit, match="has no economic_cost"):
        main([str(tmp_path), "--nmpc", str(nmpc)])


def test_evaluations_of_another_episode_or_price_file_are_refused(tmp_path, nmpc, capsys):
    fill(tmp_path)
    record = {"prices": "/data/at_day_ahead_2015_2018.csv", "window_start": "2018-03-26T00"}
    nmpc.write_text(json.dumps({"economic_cost": 0.887, **record}))  # (no hash: the NMPC's record predates it)
    for path in (tmp_path / "margins").glob("*/metrics.json"):
        path.write_text(json.dumps({**json.loads(path.read_text()), **record, "prices_sha256": "ab" * 32}))
    path = tmp_path / "margins" / "ppo_seed12_validated_exact" / "metrics.json"
    same = {**json.loads(path.read_text()), "prices": "/elsewhere/at_day_ahead_2015_2018.csv"}
    path.write_text(json.dumps(same))
    claims(tmp_path, nmpc, capsys)  # the same file elsewhere: fine
    for key, value, what in (("window_start", "2018-01-01T00", "episode's start"),
                             ("prices", "/data/other.csv", "price source"), ("hours", 100, "episode's hours"),
                             ("prices_sha256", "cd" * 32, "price file's hash")):
        path.write_text(json.dumps({**same, key: value}))
        with pytest.raises(SystemExit, match=f"the {what} differs \\(ppo_seed12_validated_exact: "):
            main([str(tmp_path), "--nmpc", str(nmpc)])
