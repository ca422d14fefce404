# Ablations (issue 15, point 6): what made the difference between the first SPEC and the revised one. Three seeds
# of SHAC each, everything else at the defaults, evaluated like Table 1:
#   new_reward_old_data: the revised reward (relu_sq, alpha 2.5e-5, w 1) from the first version's SI model
#                        (uniform controls, no restarts; committed by the sysid_schemes sweep);
#   old_reward_new_data: the first SPEC's reward (1e3 sum v^2, alpha 1e-4) from the new default SI model;
#   old_reward_old_data: both of the first SPEC, with today's other defaults (actor_lr 3e-5,
#                        validation): separates the two SPEC changes from the tuning since the first version;
#   h8:                  windows of 8 hours, 4,000 iterations (the default's environment steps): the gradient
#                        analysis finds SHAC's gradients agree far more with short windows (0.77 at h 8 against
#                        0.49 at h 32, docs/results.md); does the controller gain from it?
# (Both revised: table1.yaml. Both first: docs/results.md, "first SPEC".)
#
#   python training/sweep.py configs/sweeps/ablations.yaml       # about 2 h 30 min on 2 cores
name: ablations
order: seed
threads: 1
evaluate:
  window: test
  exact: true
  rollout: true
# mpc.backend=ipm: the backend these runs were made with (the default until the Table 1 and ablation sweeps had
# finished; the default "auto" solves the same QP, but a rerun must be the same computation as the committed runs)
groups:
  - name: shac_new_reward_old_data
    algorithm: shac
    seeds: 3
    overrides: [init_model=results/sysid_schemes/si_controls-uniform_restart-False_seed0/model.pt,
                mpc.backend=ipm]
  - name: shac_old_reward_new_data
    algorithm: shac
    seeds: 3
    overrides: [env.penalty=squared, env.alpha=1.0e-4, env.constraint_weight=1000.0, mpc.backend=ipm]
  - name: shac_old_reward_old_data
    algorithm: shac
    seeds: 3
    overrides: [init_model=results/sysid_schemes/si_controls-uniform_restart-False_seed0/model.pt,
                env.penalty=squared, env.alpha=1.0e-4, env.constraint_weight=1000.0, mpc.backend=ipm]
  - name: shac_h8
    algorithm: shac
    seeds: 3
    overrides: [horizon=8, iterations=4000, mpc.backend=ipm]
