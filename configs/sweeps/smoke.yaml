# A quick look at the whole pipeline: two short SHAC runs and one short PPO run from the default Koopman-SI model,
# evaluated on the first week of the test episode (about 5 min on 2 cores once the SI model exists).
#
#   python training/sweep.py configs/sweeps/smoke.yaml
name: smoke
evaluate:
  window: 2018-03-26..2018-04-01
  exact: true
  rollout_envs: 16
groups:
  - name: shac
    algorithm: shac
    seeds: 2
    overrides: [iterations=50, num_envs=32]
  - name: ppo
    algorithm: ppo
    seeds: [0]
    overrides: [total_timesteps=20480, num_envs=32, rollout_steps=1024]
