# A quick look at the whole pipeline: two short SHAC runs and one short PPO run from the default Koopman-SI model,
# evaluated on the first week of the test episode (about 5 min on 2 cores once the SI model exists).
#
#   python training/sweep.py configs/sweeps/smoke.yaml
name: smoke
evaluate:
  window: 2018-03-26..2018-04-01
  exact: true
  rollout_envs: 16
# mpc.backend=ipm: the backend these runs were made with (the default until the Table 1 and ablation sweeps had
# finished; the default "auto" solves the same QP, but a rerun must be the same computation as the committed runs)
groups:
  - name: shac
    algorithm: shac
    seeds: 2
    overrides: [iterations=50, num_envs=32, mpc.backend=ipm]
  - name: ppo
    algorithm: ppo
    seeds: [0]
    overrides: [total_timesteps=20480, num_envs=32, rollout_steps=1024, mpc.backend=ipm]
