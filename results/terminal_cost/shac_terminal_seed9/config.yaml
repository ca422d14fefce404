name: shac_terminal_seed9
out_dir: /work/wt_tc/runs/sweeps/terminal_cost
threads: 1
init_model: /work/wt_tc/runs/sweeps/terminal_cost/shac_terminal_seed9/init_model.pt
make_sysid_if_missing: false
prices: auto
prices_used: sha256:cf7336a8b177a1f88f7a88b0656dcbb847172847150197d5c694fe6e1d0107d0
seed: 9
process: cstr
horizon_hours: 9
num_envs: 64
horizon: 32
iterations: 1000
gamma: 0.99
lam: 0.95
noise_std: 0.05
actor_lr: 3.0e-05
betas:
- 0.7
- 0.95
grad_norm: 1.0
terminal_value: bootstrap
critic_lr: 0.001
critic_hidden:
- 64
- 64
critic_iterations: 16
critic_minibatches: 4
critic_grad_norm: 1.0
target_critic_alpha: 0.2
checkpoint_every: 10
max_nonfinite: 5
policy: koopman_mpc
terminal_cost: true
terminal_lr: 0.01
mlp:
  hidden:
  - 64
  - 64
  activation: elu
env:
  alpha: 2.5e-05
  constraint_weight: 1.0
  penalty: relu_sq
  constraint_linear_weight: 0.0
  episode_length: 168
  storage_init:
  - 1.0
  - 2.0
  substeps: 4
  plant: warp
  dtype: float64
  device: cpu
  plant_factor: {}
  plant_spread: {}
  measurement_noise: 0.0
  process: cstr
  horizon_hours: 9
mpc:
  M: 10000.0
  penalty: quadratic
  u_reg: 1.0e-06
  backend: ipm
  tol: 1.0e-10
  tol_feas: 1.0e-09
  max_iter: 40
  compile: true
  cuda_graphs: false
  fallback: qpth
  backoff: {}
  backoff_lower_extra: {}
  storage_weight: 1.0
  offset_free: false
  offset_free_gain: 1.0
  horizon_hours: 9
validation:
  every: 50
  weeks: 8
