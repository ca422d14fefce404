# The paper's Table 1 (SPEC 7 and 8): ten seeds each of SHAC and PPO with the defaults of configs/shac.yaml and
# configs/ppo.yaml, each fine-tuning the default Koopman-SI model (runs/sysid/default/model.pt, made first if
# missing), evaluated on the 2018 test episode with the paper's slack penalty and with the exact one, and on the
# training distribution.
#
#   python training/sweep.py configs/sweeps/table1.yaml       # about 10 h on 2 cores (two runs at a time)
#   python training/report.py docs/results/table1
name: table1
threads: 1
evaluate:
  window: test
  exact: true
  rollout: true
groups:
  - name: shac
    algorithm: shac
    seeds: 10
  - name: ppo
    algorithm: ppo
    seeds: 10
