# Issue 41, step 4: SHAC with the 12 prices a plant really knows (day-ahead prices), ten seeds, and PPO on three,
# with Table 1's defaults otherwise, from configs/sweeps/horizon12_sysid.yaml's SI model (the same latent size, 8).
# Trained with the test evaluation off; each algorithm's margins are then chosen on training prices by
# training/backoff.py's rule (as for Table 1: c and T on 26 training weeks, then S on the two training seasons) and
# written here (`margins:`) before `evaluate.test` is turned on (the finished runs are then evaluated, not trained
# again). Beside them on the test episode: the true-model NMPC at 12 h (results/horizon/, 0.8742, exact penalty).
# Margins chosen (2026-12-24, training prices only, before any test evaluation): SHAC c, T 0.1 (no grid value clean
# on the weeks; the fewest hours above 1e-3) and S 0.1; PPO c, T 0.05 and S 0.02.
# Goals (the issue's): SHAC with its margins has no hour above 1e-3 of the range in any of its 20 controllers, and
# its mean cost (exact penalty) is below the 12-hour NMPC's and at most 0.872.
#
#   python training/sweep.py configs/sweeps/horizon12.yaml     # about 8 h on 2 cores
name: horizon12
threads: 1
order: seed
evaluate:
  test: true  # turned on 2026-12-24, after the margins below were committed (the runs are evaluated, not trained)
  window: test
  exact: true
  rollout: true
groups:
  - name: shac
    algorithm: shac
    seeds: 10
    overrides: [horizon_hours=12, init_model=results/horizon12_sysid/si_seed0/model.pt]
    margins: {c: 0.1, T: 0.1, S: 0.1}  # results/horizon12_backoff/README.md (training prices, 2026-12-24)
  - name: ppo
    algorithm: ppo
    seeds: 3
    overrides: [horizon_hours=12, init_model=results/horizon12_sysid/si_seed0/model.pt]
    margins: {c: 0.05, T: 0.05, S: 0.02}  # results/horizon12_backoff/README.md (training prices, 2026-12-24)
