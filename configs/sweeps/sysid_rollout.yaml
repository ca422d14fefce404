# The SI loss's rollout length, re-chosen on the chosen data (SPEC 4): the ten-seed SI with rollouts of 1, 3, 6
# and 9 hours (4 to 36 steps of 15 minutes), each judged by its open-loop errors from in-bounds starts
# (metrics.json) and by the SI controller's closed-loop reward on training-distribution episodes (rollout.json).
#
#   python training/sweep.py configs/sweeps/sysid_rollout.yaml      # about 10 min on 2 cores
name: sysid_rollout
threads: 1
evaluate:
  test: false
  rollout: true
groups:
  - name: si
    algorithm: sysid
    seeds: [0]
    overrides: [num_seeds=10]
    grid:
      loss.rollout_steps: [4, 12, 24, 36]
