# The pre-registered confirmation (results/confirmation/PROTOCOL.md): fresh seeds 10-19 of SHAC and PPO with the
# defaults of the protocol commit, each fine-tuning Table 1's Koopman-SI model, evaluated on the 2018 test episode
# with the paper's and the exact slack penalty (both selections) and on the training distribution. The margin
# evaluations follow PROTOCOL.md. Nothing here may change after the protocol commit.
#
#   python training/sweep.py configs/sweeps/confirmation.yaml     # about 7 h on 2 cores; resumes where it stopped
#   python training/report.py results/confirmation --references results/reference
name: confirmation
threads: 1
order: seed
evaluate:
  window: test
  exact: true
  rollout: true
groups:
  - name: shac
    algorithm: shac
    seeds: [10, 11, 12, 13, 14, 15, 16, 17, 18, 19]
    overrides: [init_model=results/table1/init_models/6f6de124e4b912f65d6db6f77200997fe4f2eb7d5a5a82d0bd086ba26402249b.pt]
  - name: ppo
    algorithm: ppo
    seeds: [10, 11, 12, 13, 14, 15, 16, 17, 18, 19]
    overrides: [init_model=results/table1/init_models/6f6de124e4b912f65d6db6f77200997fe4f2eb7d5a5a82d0bd086ba26402249b.pt]
