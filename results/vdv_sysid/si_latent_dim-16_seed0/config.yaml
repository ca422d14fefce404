name: si_latent_dim-16_seed0
out_dir: /work/wt_vdv_si/runs/sweeps/vdv_sysid
num_seeds: 10
first_seed: 0
threads: 1
process: vdv
data:
  num_trajectories: 84
  hours: 120
  num_train: 63
  seed: 0
  substeps: 32
  controls: around_ss
  restart: true
  path: null
  process: vdv
model:
  state_dim: 4
  control_dim: 2
  latent_dim: 16
  hidden:
  - 4
  - 6
  A_init_std: 0.01
  BC_init_std: 0.1
loss:
  rollout_steps: 36
  w_reconstruction: 1.0
  w_latent: 1.0
  w_prediction: 1.0
train:
  lr: 0.001
  batch_size: 64
  max_epochs: 200
  patience: 8
  batches_per_epoch: null
