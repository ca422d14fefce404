# Robust SHAC (docs/robustness.md): SHAC trained with the plant randomised per environment at every reset (k +-10 %,
# T_f +-1 %) and 0.5 % measurement noise, otherwise Table 1's defaults, from Table 1's Koopman-SI model. The ranges
# are the issue's a-priori choice (no test-episode result was looked at to choose them). Evaluated on the nominal
# test episode here, and on the robustness grid by adding its controllers to configs/robustness/grid.yaml.
#
#   python training/sweep.py configs/sweeps/robust_shac.yaml     # about 1 h a run on one core; resumable
name: robust_shac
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
                "env.plant_spread={k: 0.1, T_f: 0.01}", env.measurement_noise=0.005]
