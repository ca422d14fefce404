# The robustness grid (docs/robustness.md): Table 1's committed controllers, the SI controller and the true-model
# NMPC (nominal model) on the test episode with a perturbed plant or noisy measurements.
#
#   python training/robustness.py configs/robustness/grid.yaml          # resumable: finished rows are kept
#   python training/robustness.py configs/robustness/grid.yaml --report # the table and the figure only
#
# A case's plant multiplies SPEC 1's parameters (V, k, N, T_f, T_c, alpha_c) in the simulated plant; noise is the
# standard deviation of the Gaussian noise on the observed c and T, as a share of each one's range. The controllers
# keep their models. Every row evaluates all cases in one batch (the NMPC one after the other).
name: robustness
figure: docs/figures/robustness.png  # the figure of docs/robustness.md (other grid files: beside their table)
window: test
noise_seed: 0
cases:
  - {name: nominal}
  - {name: k+5%, plant: {k: 1.05}}
  - {name: k-5%, plant: {k: 0.95}}
  - {name: k+10%, plant: {k: 1.10}}
  - {name: k-10%, plant: {k: 0.90}}
  - {name: T_f+1%, plant: {T_f: 1.01}}
  - {name: T_f-1%, plant: {T_f: 0.99}}
  - {name: noise 0.5%, noise: 0.005}
  - {name: noise 1%, noise: 0.01}
  - {name: combined, plant: {k: 1.05, T_f: 1.01}, noise: 0.005}
# groups of controllers: `checkpoints` are globs (one row per file); `mpc` as evaluate.py --mpc
controllers:
  - {group: nmpc_exact, controller: nmpc, penalty: exact}
  - {group: si_exact, controller: si, penalty: exact, checkpoints: [results/table1/si_seed0/model.pt]}
  - {group: shac_exact_margins, controller: shac, penalty: exact, checkpoints: [results/table1/shac_seed*/selected.pt],
     mpc: {backoff_c: 0.05, backoff_S: 0.05, backend: warp}}
  - {group: ppo_exact_margins, controller: ppo, penalty: exact, checkpoints: [results/table1/ppo_seed*/selected.pt],
     mpc: {backoff_c: 0.1, backoff_S: 0.05, backend: warp}}
  - {group: shac_exact, controller: shac, penalty: exact, checkpoints: [results/table1/shac_seed*/selected.pt],
     mpc: {backend: warp}}
  - {group: ppo_exact, controller: ppo, penalty: exact, checkpoints: [results/table1/ppo_seed*/selected.pt],
     mpc: {backend: warp}}
  - {group: shac_validated_exact_margins, controller: shac, penalty: exact,
     checkpoints: [results/table1/shac_seed*/validated.pt], mpc: {backoff_c: 0.05, backoff_S: 0.05, backend: warp}}
  - {group: ppo_validated_exact_margins, controller: ppo, penalty: exact,
     checkpoints: [results/table1/ppo_seed*/validated.pt], mpc: {backoff_c: 0.1, backoff_S: 0.05, backend: warp}}
  - {group: shac_validated_exact, controller: shac, penalty: exact,
     checkpoints: [results/table1/shac_seed*/validated.pt], mpc: {backend: warp}}
  - {group: ppo_validated_exact, controller: ppo, penalty: exact,
     checkpoints: [results/table1/ppo_seed*/validated.pt], mpc: {backend: warp}}
  # remedies: offset-free correction (gain chosen on training prices: configs/robustness/offset_gain.yaml)
  - {group: shac_exact_margins_offset_free, controller: shac, penalty: exact,
     checkpoints: [results/table1/shac_seed*/selected.pt],
     mpc: {backoff_c: 0.05, backoff_S: 0.05, backend: warp, offset_free: true, offset_free_gain: 0.02}}
  - {group: ppo_exact_margins_offset_free, controller: ppo, penalty: exact,
     checkpoints: [results/table1/ppo_seed*/selected.pt],
     mpc: {backoff_c: 0.1, backoff_S: 0.05, backend: warp, offset_free: true, offset_free_gain: 0.02}}
  - {group: si_exact_offset_free, controller: si, penalty: exact, checkpoints: [results/table1/si_seed0/model.pt],
     mpc: {offset_free: true, offset_free_gain: 0.02}}
  # and a further margin at c's lower bound (chosen on training prices: configs/robustness/lower_margin_train.yaml)
  - {group: shac_exact_margins_lower_offset_free, controller: shac, penalty: exact,
     checkpoints: [results/table1/shac_seed*/selected.pt],
     mpc: {backoff_c: 0.05, backoff_S: 0.05, backoff_c_lower_extra: 0.3, backend: warp, offset_free: true,
           offset_free_gain: 0.02}}
# robust SHAC (configs/sweeps/robust_shac.yaml: trained with k +-10 %, T_f +-1 %, noise 0.5 %): selected.pt with SHAC's
# margins, without them, and with the offset-free correction beside them; validated.pt with the margins
  - {group: robust_shac_exact_margins, controller: shac, penalty: exact,
     checkpoints: [results/robust_shac/shac_seed*/selected.pt], mpc: {backoff_c: 0.05, backoff_S: 0.05, backend: warp}}
  - {group: robust_shac_exact, controller: shac, penalty: exact,
     checkpoints: [results/robust_shac/shac_seed*/selected.pt], mpc: {backend: warp}}
  - {group: robust_shac_validated_exact_margins, controller: shac, penalty: exact,
     checkpoints: [results/robust_shac/shac_seed*/validated.pt], mpc: {backoff_c: 0.05, backoff_S: 0.05, backend: warp}}
  - {group: robust_shac_exact_margins_offset_free, controller: shac, penalty: exact,
     checkpoints: [results/robust_shac/shac_seed*/selected.pt],
     mpc: {backoff_c: 0.05, backoff_S: 0.05, backend: warp, offset_free: true, offset_free_gain: 0.02}}
# robust SHAC with the margin training/backoff.py chose for it on its own training distribution (backoff_c 0.2 for
# each seed: results/robust_shac/backoff_c_seedN.json), alone and with offset-free correction
  - {group: robust_shac_exact_own_margins, controller: shac, penalty: exact,
     checkpoints: [results/robust_shac/shac_seed*/selected.pt], mpc: {backoff_c: 0.2, backoff_S: 0.05, backend: warp}}
  - {group: robust_shac_exact_own_margins_offset_free, controller: shac, penalty: exact,
     checkpoints: [results/robust_shac/shac_seed*/selected.pt],
     mpc: {backoff_c: 0.2, backoff_S: 0.05, backend: warp, offset_free: true, offset_free_gain: 0.02}}
# robust SHAC trained with the offset-free correction inside (configs/sweeps/robust_offset_shac.yaml): evaluated with
# it, as trained, with SHAC's margins and without them
  - {group: robust_offset_shac_exact_margins, controller: shac, penalty: exact,
     checkpoints: [results/robust_offset_shac/shac_seed*/selected.pt],
     mpc: {backoff_c: 0.05, backoff_S: 0.05, backend: warp, offset_free: true, offset_free_gain: 0.02}}
  - {group: robust_offset_shac_exact, controller: shac, penalty: exact,
     checkpoints: [results/robust_offset_shac/shac_seed*/selected.pt],
     mpc: {backend: warp, offset_free: true, offset_free_gain: 0.02}}
# MLP policies (issue 40: configs/sweeps/table1.yaml's shac_mlp and ppo_mlp, policy=mlp): as they were trained, with
# no penalty or margins to set (they have no MPC, so no bounds to narrow); both selections
  - {group: shac_mlp, controller: shac, checkpoints: [results/table1/shac_mlp_seed*/selected.pt]}
  - {group: ppo_mlp, controller: ppo, checkpoints: [results/table1/ppo_mlp_seed*/selected.pt]}
  - {group: shac_mlp_validated, controller: shac, checkpoints: [results/table1/shac_mlp_seed*/validated.pt]}
  - {group: ppo_mlp_validated, controller: ppo, checkpoints: [results/table1/ppo_mlp_seed*/validated.pt]}
# the true-model NMPC with the remedies (issue 38): margins chosen by backoff.py's rule on training prices (none:
# with no margin it has no hour above 1e-3 on the 26 training weeks nor on the two training seasons, so
# nmpc_exact is also its row with margins; results/backoff/README.md) and the offset-free correction of its own
# model, the Koopman controllers' gain 0.02
  - {group: nmpc_exact_offset_free, controller: nmpc, penalty: exact, mpc: {offset_free: true, offset_free_gain: 0.02}}
