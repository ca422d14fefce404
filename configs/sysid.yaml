# System identification of the Koopman surrogate (SPEC sections 4 and 5); the defaults of training.sysid.SysIdConfig.
name: default
out_dir: runs/sysid
num_seeds: 10
first_seed: 0
threads: 0
data:
  num_trajectories: 84
  hours: 120          # 5 days, 480 transitions of 15 min
  num_train: 63       # the other 21 validate
  seed: 0
  substeps: null     # null: the process's RK4 substeps (the CSTR's 4)
  controls: around_ss # uniform | around_ss: steady-state input + per-trajectory amplitude, random 1-4 h holds
  restart: true       # restart at the steady state after an hour ending with x~^2 - 1 > 1 (docs/sysid.md)
  path: null          # null: runs/sysid/data/sysid_data_<config hash>.npz, reused while the config is unchanged
model:
  state_dim: 2
  control_dim: 2
  latent_dim: 8
  hidden: [4, 6]
  A_init_std: 0.01
  BC_init_std: 0.1
loss:
  rollout_steps: 36   # docs/sysid.md: chosen by the validation error at the 9-hour horizon
  w_reconstruction: 1.0
  w_latent: 1.0
  w_prediction: 1.0
train:
  lr: 1.0e-3
  batch_size: 64
  max_epochs: 60
  patience: 8
  batches_per_epoch: null
