# Wider margins on c as a remedy for plant mismatch, on training prices only (docs/robustness.md): Table 1's SHAC
# seeds 0-2 with backoff_c 0.1 / 0.2 / 0.3 (backoff_S 0.05 as chosen) on the four October 2017 weeks and the cases of
# configs/robustness/offset_gain.yaml (whose "margins" group is backoff_c 0.05).
#
#   python training/robustness.py configs/robustness/margins_train.yaml
name: robustness_margins_train
window: 2017-10-02..2017-10-29
noise_seed: 1
cases:
  - {name: nominal}
  - {name: k+5%, plant: {k: 1.05}}
  - {name: k-5%, plant: {k: 0.95}}
  - {name: k+10%, plant: {k: 1.10}}
  - {name: noise 0.5%, noise: 0.005}
controllers:
  - {group: backoff_c_0.1, controller: shac, penalty: exact, checkpoints: ["results/table1/shac_seed[012]/selected.pt"],
     mpc: {backoff_c: 0.1, backoff_S: 0.05, backend: warp}}
  - {group: backoff_c_0.2, controller: shac, penalty: exact, checkpoints: ["results/table1/shac_seed[012]/selected.pt"],
     mpc: {backoff_c: 0.2, backoff_S: 0.05, backend: warp}}
  - {group: backoff_c_0.3, controller: shac, penalty: exact, checkpoints: ["results/table1/shac_seed[012]/selected.pt"],
     mpc: {backoff_c: 0.3, backoff_S: 0.05, backend: warp}}
  - {group: backoff_c_0.2_offset_free, controller: shac, penalty: exact,
     checkpoints: ["results/table1/shac_seed[012]/selected.pt"],
     mpc: {backoff_c: 0.2, backoff_S: 0.05, backend: warp, offset_free: true, offset_free_gain: 0.02}}
