# Issue 41, step 5: SHAC with a learned convex terminal cost of the plan's last latent state and storage
# (terminal_cost=true; training/models/terminal.py, docs/spec.md section 6), ten seeds, at Table 1's 9 h and with
# Table 1's settings otherwise: the same initial SI model, the same backend (ipm), the same seeds 0-9, so that the
# terminal cost is the only difference from Table 1's SHAC group.
#
# Why: with the true-model NMPC a linear value of the final storage in place of the target saved 0.0074 at 9 h and
# 0.0030 at 12 h (docs/results.md, "What the horizon costs"), above the issue's 0.002.
#
# Choices made before any run (nothing is tuned): the cost starts nearly zero (q~ = 0, L~ = 0.01 I: the SI
# controller's plan), the target S_35 >= 1 stays, terminal_lr = 1e-2 (its parameters are of order one; not tuned).
# Trained with the test evaluation off; the margins are then chosen on training prices by training/backoff.py's rule,
# as for Table 1's SHAC (c on 26 training weeks, then S on the two training seasons, over the ten validated.pt),
# written here (`margins:`) and committed before `evaluate.test` is turned on.
# Margins (2026-12-24, training prices only, before any test evaluation; results/terminal_cost_backoff/README.md):
# c 0.1 (no grid value clean on the 26 weeks; 0.1 leaves the fewest hours above 1e-3), S 0.05 (the smallest clean
# value on the two training seasons).
# Goals, judged once on the test episode (exact penalty, with the margins, both selections): no hour above 1e-3 of
# the range in any of the 20 controllers, and a mean economic cost at least 0.002 below Table 1's SHAC with its
# margins (0.885 selected.pt, 0.884 validated.pt). Whatever comes out is written in docs/results.md as it came out.
#
#   python training/sweep.py configs/sweeps/terminal_cost.yaml     # about 5 h on 2 cores
name: terminal_cost
threads: 1
order: seed
evaluate:
  test: true  # turned on 2026-12-24, after the margins below were committed (the runs are evaluated, not trained)
  window: test
  exact: true
  rollout: true
groups:
  - name: shac_terminal
    algorithm: shac
    seeds: 10
    overrides: [terminal_cost=true, mpc.backend=ipm,
                init_model=results/table1/init_models/6f6de124e4b912f65d6db6f77200997fe4f2eb7d5a5a82d0bd086ba26402249b.pt]
    margins: {c: 0.1, S: 0.05}  # results/terminal_cost_backoff/README.md (training prices, 2026-12-24)
