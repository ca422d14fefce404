name: si_seed0
out_dir: /work/wt_h12/runs/sweeps/horizon12_sysid
num_seeds: 10
first_seed: 0
threads: 2
process: cstr
horizon_hours: 12
data:
  num_trajectories: 84
  hours: 120
  num_train: 63
  seed: 0
  substeps: 4
  controls: around_ss
  restart: true
  path: null
  process: cstr
model:
  state_dim: 2
  control_dim: 2
  latent_dim: 8
  hidden:
  - 4
  - 6
  A_init_std: 0.01
  BC_init_std: 0.1
  terminal_cost: false
loss:
  rollout_steps: 48
  w_reconstruction: 1.0
  w_latent: 1.0
  w_prediction: 1.0
train:
  lr: 0.001
  batch_size: 64
  max_epochs: 60
  patience: 8
  batches_per_epoch: null
