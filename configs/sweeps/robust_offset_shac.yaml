# Robust SHAC with offset-free MPC inside training (docs/robustness.md): as configs/sweeps/robust_shac.yaml (plants
# randomised per environment at every reset, k +-10 %, T_f +-1 %, 0.5 % measurement noise, Table 1's defaults from
# Table 1's Koopman-SI model), and the controller corrects its predictions with the output disturbance it estimates
# (mpc.offset_free, gain 0.02: the gain chosen on training weeks, configs/robustness/offset_gain.yaml). SHAC trains
# through the estimate: it is carried across each window's steps, detached between windows and reset with the
# episodes. The idea: a model that can lean on the correction need not be conservative for the whole range of plants.
# The controller files keep the setting, so every evaluation of them is offset-free.
#
#   python training/sweep.py configs/sweeps/robust_offset_shac.yaml     # about 1.5 h a run on one core; resumable
name: robust_offset_shac
threads: 1
order: seed
evaluate:
  window: test
  exact: true
  rollout: true
groups:
  - name: shac
    algorithm: shac
    seeds: [0, 1, 2]
    overrides: [init_model=results/table1/init_models/6f6de124e4b912f65d6db6f77200997fe4f2eb7d5a5a82d0bd086ba26402249b.pt,
                "env.plant_spread={k: 0.1, T_f: 0.01}", env.measurement_noise=0.005,
                mpc.offset_free=true, mpc.offset_free_gain=0.02]
