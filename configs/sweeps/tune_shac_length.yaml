# Tuning SHAC, second round (training prices only, as configs/sweeps/tune_shac.yaml): how long, and how short a
# window. Judged by the validation rollouts (validated.json) and rollout.json (64 training-distribution weeks).
# Why these points (the defaults are tune_shac's winner: alpha 2.5e-5, w 1, actor_lr 3e-5, h 32, 1,000 iterations):
#   iterations 2000:         tune_shac's best validation came at iterations 950-1,000, still rising;
#   horizon 16, 2,000 its.:  the same environment steps in windows of half the length; the gradient analysis
#                            (docs/results.md) finds shorter windows agree far more (cosine 0.49 at h 32, 0.77 at
#                            h 8): does the trained controller gain too?
# The 2,000-iteration run may start from tune_shac's 1,000-iteration checkpoint of the same config (no schedule
# depends on the number of iterations and the checkpoint carries the RNG states, so this is the same computation):
#   mkdir -p runs/sweeps/tune_shac_length/shac_seed0
#   cd runs/sweeps/tune_shac/shac_alpha-2.5e-5_actor_lr-3e-5_seed0 &&
#     cp checkpoint*.pt selected.* validated.* events.* ../../tune_shac_length/shac_seed0/ && cd -
#
#   python training/sweep.py configs/sweeps/tune_shac_length.yaml       # about 50 min on 2 cores (25 with the copy)
name: tune_shac_length
threads: 1
evaluate:
  test: false
  rollout: true
# mpc.backend=ipm: the backend these runs were made with (the default until the Table 1 and ablation sweeps had
# finished; the default "auto" solves the same QP, but a rerun must be the same computation as the committed runs)
groups:
  - name: shac
    algorithm: shac
    seeds: [0]
    overrides: [iterations=2000, mpc.backend=ipm]
  - name: shac_h16
    algorithm: shac
    seeds: [0]
    overrides: [horizon=16, iterations=2000, mpc.backend=ipm]
