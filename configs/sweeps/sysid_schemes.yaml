# SPEC 4 revised: the system-identification data schemes side by side. Each run trains the ten-seed SI (the best
# seed by validation loss is kept) on one scheme's data; the choice is made by the SI controller's closed-loop
# reward on training-distribution episodes (rollout.json: 64 one-week episodes of the training window, the same
# for every scheme), never on the test window. metrics.json holds each scheme's share of states within 1.2 times
# the bounds and its 1/3/9-hour prediction errors from in-bounds starts (its own validation trajectories).
#
#   python training/sweep.py configs/sweeps/sysid_schemes.yaml     # about 20 min on 2 cores
name: sysid_schemes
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
      data.controls: [uniform, around_ss]
      data.restart: [false, true]
