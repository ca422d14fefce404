# Choosing the offset-free MPC's filter gain (MPCConfig.offset_free_gain) on training prices only (docs/robustness.md):
# Table 1's SHAC seeds 0-2 with their margins on four training weeks as one episode, on the nominal plant, k +-5 %,
# k +10 % and 0.5 % noise.
#
#   python training/robustness.py configs/robustness/offset_gain.yaml
#
# The choice: the gain with the fewest hours above 1e-3 over all cases and seeds that leaves the nominal plant's
# hours above 1e-3 at most those without the correction.
name: robustness_offset_gain
window: 2017-10-02..2017-10-29
noise_seed: 1
cases:
  - {name: nominal}
  - {name: k+5%, plant: {k: 1.05}}
  - {name: k-5%, plant: {k: 0.95}}
  - {name: k+10%, plant: {k: 1.10}}
  - {name: noise 0.5%, noise: 0.005}
controllers:
  - {group: margins, controller: shac, penalty: exact, checkpoints: ["results/table1/shac_seed[012]/selected.pt"],
     mpc: {backoff_c: 0.05, backoff_S: 0.05, backend: warp}}
  - {group: offset_gain_1, controller: shac, penalty: exact, checkpoints: ["results/table1/shac_seed[012]/selected.pt"],
     mpc: {backoff_c: 0.05, backoff_S: 0.05, backend: warp, offset_free: true, offset_free_gain: 1.0}}
  - {group: offset_gain_0.5, controller: shac, penalty: exact, checkpoints: ["results/table1/shac_seed[012]/selected.pt"],
     mpc: {backoff_c: 0.05, backoff_S: 0.05, backend: warp, offset_free: true, offset_free_gain: 0.5}}
  - {group: offset_gain_0.2, controller: shac, penalty: exact, checkpoints: ["results/table1/shac_seed[012]/selected.pt"],
     mpc: {backoff_c: 0.05, backoff_S: 0.05, backend: warp, offset_free: true, offset_free_gain: 0.2}}
  - {group: offset_gain_0.1, controller: shac, penalty: exact, checkpoints: ["results/table1/shac_seed[012]/selected.pt"],
     mpc: {backoff_c: 0.05, backoff_S: 0.05, backend: warp, offset_free: true, offset_free_gain: 0.1}}
  - {group: offset_gain_0.05, controller: shac, penalty: exact, checkpoints: ["results/table1/shac_seed[012]/selected.pt"],
     mpc: {backoff_c: 0.05, backoff_S: 0.05, backend: warp, offset_free: true, offset_free_gain: 0.05}}
  - {group: offset_gain_0.02, controller: shac, penalty: exact, checkpoints: ["results/table1/shac_seed[012]/selected.pt"],
     mpc: {backoff_c: 0.05, backoff_S: 0.05, backend: warp, offset_free: true, offset_free_gain: 0.02}}
