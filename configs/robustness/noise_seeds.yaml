# Issue 38, item 2: the robustness grid's noisy cases over five noise seeds (docs/robustness.md). The same
# controllers as configs/robustness/grid.yaml (controllers_from), the same noise levels; each noisy case is evaluated
# once per seed in noise_seeds, each draw from a generator of its own (independent of the batch it is in; grid.yaml's
# single draw, noise_seed 0, came from the batch's shared generator, so these five are five other draws). The report
# pools the seeds: the mean and spread over seeds and controllers, and the spread over seeds of each group's mean.
# The nominal case rides along as a check against grid.yaml's.
#
#   python training/robustness.py configs/robustness/noise_seeds.yaml     # resumable; about 4 h on one core
name: robustness_noise_seeds
window: test
noise_seeds: [0, 1, 2, 3, 4]
controllers_from: configs/robustness/grid.yaml
cases:
  - {name: nominal}
  - {name: noise 0.5%, noise: 0.005}
  - {name: noise 1%, noise: 0.01}
  - {name: combined, plant: {k: 1.05, T_f: 1.01}, noise: 0.005}
