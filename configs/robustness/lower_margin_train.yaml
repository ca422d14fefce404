# A margin on c's lower bound only (MPCConfig.backoff_c_lower_extra) beside the offset-free correction, on training
# prices only (docs/robustness.md): the correction all but cures a slower plant (c through its upper bound), a faster
# one pushes c through its lower bound in the high-production hours, which a margin there keeps away. Table 1's SHAC
# seeds 0-2 with their margins (backoff_c 0.05, backoff_S 0.05), the correction (gain 0.02, as chosen by
# offset_gain.yaml) and c's lower bound 0.1 / 0.2 / 0.3 of its half-range further in, on the four October 2017 weeks
# of offset_gain.yaml and its cases plus k -10 %.
#
#   python training/robustness.py configs/robustness/lower_margin_train.yaml
#
# The choice, fixed before any result: the smallest extra margin whose mean hours above 1e-3 at k +5 % are at most
# 0.1 % and on the nominal plant zero; if none, the one with the fewest at k +5 %.
name: robustness_lower_margin_train
window: 2017-10-02..2017-10-29
noise_seed: 1
cases:
  - {name: nominal}
  - {name: k+5%, plant: {k: 1.05}}
  - {name: k-5%, plant: {k: 0.95}}
  - {name: k+10%, plant: {k: 1.10}}
  - {name: k-10%, plant: {k: 0.90}}
  - {name: noise 0.5%, noise: 0.005}
controllers:
  - {group: offset_free, controller: shac, penalty: exact, checkpoints: ["results/table1/shac_seed[012]/selected.pt"],
     mpc: {backoff_c: 0.05, backoff_S: 0.05, backend: warp, offset_free: true, offset_free_gain: 0.02}}
  - {group: lower_0.1_offset_free, controller: shac, penalty: exact,
     checkpoints: ["results/table1/shac_seed[012]/selected.pt"],
     mpc: {backoff_c: 0.05, backoff_S: 0.05, backoff_c_lower_extra: 0.1, backend: warp, offset_free: true,
           offset_free_gain: 0.02}}
  - {group: lower_0.2_offset_free, controller: shac, penalty: exact,
     checkpoints: ["results/table1/shac_seed[012]/selected.pt"],
     mpc: {backoff_c: 0.05, backoff_S: 0.05, backoff_c_lower_extra: 0.2, backend: warp, offset_free: true,
           offset_free_gain: 0.02}}
  - {group: lower_0.3_offset_free, controller: shac, penalty: exact,
     checkpoints: ["results/table1/shac_seed[012]/selected.pt"],
     mpc: {backoff_c: 0.05, backoff_S: 0.05, backoff_c_lower_extra: 0.3, backend: warp, offset_free: true,
           offset_free_gain: 0.02}}
