# The paper's Table 1 (SPEC 7 and 8): the Koopman-SI controller and ten seeds each of SHAC and PPO with the defaults of configs/shac.yaml and
# configs/ppo.yaml, each fine-tuning the default Koopman-SI model (runs/sysid/default/model.pt, made first if
# missing), evaluated on the 2018 test episode with the paper's slack penalty and with the exact one, and on the
# training distribution.
#
# Runs start seed by seed (order: seed), so that a sweep stopped part-way has seeds of every controller; a SHAC run
# takes about 30 min and a PPO run about 45 (with its evaluations, one thread each, two runs at a time).
#
#   python training/sweep.py configs/sweeps/table1.yaml       # about 6.5 h on 2 cores; resumes where it stopped
#   python training/report.py results/table1 --json results/table1.json
name: table1
threads: 1
order: seed
evaluate:
  window: test
  exact: true
  rollout: true
# mpc.backend=ipm: the backend these runs were made with (the default until the Table 1 and ablation sweeps had
# finished; the default "auto" solves the same QP, but a rerun must be the same computation as the committed runs)
groups:
  - name: si  # the Koopman-SI controller itself: the default SI run (ten seeds, the best by validation loss)
    algorithm: sysid
    seeds: [0]
    overrides: [num_seeds=10]
  - name: shac
    algorithm: shac
    seeds: 10
    overrides: [mpc.backend=ipm]
  - name: ppo
    algorithm: ppo
    seeds: 10
    overrides: [mpc.backend=ipm]
# MLP policies (issue 40): the same algorithms with a plain network instead of the Koopman eNMPC (policy=mlp), the
# same training prices, reward, noise, critic and selection rules; learning rates chosen on training prices by the
# rule of configs/sweeps/tune_mlp.yaml (SHAC 3e-3, PPO 3e-3: the highest validation reward on seed 0). No MPC, so
# one test evaluation each (no exact penalty) and no initial model. About 5 min a run (two at a time).
  - name: shac_mlp
    algorithm: shac
    seeds: 10
    overrides: [policy=mlp, actor_lr=3.0e-3]
  - name: ppo_mlp
    algorithm: ppo
    seeds: 10
    overrides: [policy=mlp, learning_rate=3.0e-3]
