# Tuning SHAC on training prices only (SPEC 3 and 7: alpha, w, the iterations and the actor learning rate are
# open); never the test window: each run is judged by its validation rollouts (held-out training weeks, every 50
# iterations: charts/validation_* and validated.json) and by rollout.json (64 training-distribution weeks).
# Why these points:
#   env.alpha: 2.5e-5 is the authors' default with w = 1; 1.25e-5 halves the weight of the savings against the
#              violations (the goal is no violations at the same cost);
#   actor_lr:  1e-5 is SPEC 7's; a run with it kept improving up to 2,000 iterations, so 3e-5 asks whether a
#              larger step gets there within the default 1,000;
#   the number of iterations is read off the validation curve of each run (validated.json: the best iteration).
#
#   python training/sweep.py configs/sweeps/tune_shac.yaml       # about 50 min on 2 cores
name: tune_shac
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
    grid:
      env.alpha: [1.25e-5, 2.5e-5]
      actor_lr: [1.0e-5, 3.0e-5]
    overrides: [mpc.backend=ipm]
