# PPO (Stable-Baselines3) for the Koopman-eNMPC policy (SPEC section 7); the defaults of RunConfig and PPOConfig.
# Any key can be overridden on the command line: python training/ppo.py total_timesteps=204800
# --- where the run runs (training.common.run_config.RunConfig) ---
name: null               # run directory under out_dir; null: seed<seed>_<date-time>
out_dir: runs/ppo
threads: 0               # torch CPU threads (0: torch's default)
init_model: null         # the Koopman-SI model; null: the process's, runs/sysid/default/model.pt for the CSTR
                         # (runs/sysid/<process>/model.pt otherwise), made by training/sysid.py if missing
make_sysid_if_missing: true
prices: auto             # price CSV; auto: $WARP_CSTR_PRICE_FILE or ../shared/data/, else synthetic prices
prices_used: null        # what prices gave at the start (sha256:<file hash> or synthetic(seed=0)), written by the run
# --- the algorithm (training.agents.ppo.PPOConfig) ---
seed: 0
policy: koopman_mpc      # the actor: koopman_mpc (the Koopman model inside the eNMPC, started from SI) or
                         # mlp (a plain network obs -> tanh moves, no MPC; issue 40, docs/shac.md)
mlp:                     # the MLP policy's layers (policy=mlp only; training.models.mlp.MLPConfig)
  hidden: [64, 64]
  activation: elu
num_envs: 64             # parallel environments (the vectorised Warp plant behind SB3's VecEnv)
rollout_steps: 2048      # transitions per update, all environments together (SPEC n_steps 2048; 32 per env)
batch_size: 256
n_epochs: 1
gamma: 0.95
gae_lambda: 0.95
clip_range: 0.2
ent_coef: 0.001
vf_coef: 0.5             # SB3's default
max_grad_norm: 0.5       # SB3's default (actor and critic together)
learning_rate: 1.0e-05   # the actor's (the Koopman model's parameters)
critic_lr: 0.001         # (choice) SHAC's critic rate; null: learning_rate for both, as plain SB3
noise_std: 0.05          # fixed standard deviation of the Gaussian actions (log std not trained)
critic_hidden: [64, 64]
total_timesteps: 2048000 # 1000 updates, as many environment hours as SHAC's default run
checkpoint_every: 10     # updates between checkpoints (and one at the end)
horizon_hours: 9         # known prices p_t .. p_t+8 (SPEC 2); sets env.horizon_hours and mpc.horizon_hours
env:                     # warp_cstr.EnvConfig (configs/env.yaml)
  alpha: 2.5e-05
  constraint_weight: 1.0
  penalty: relu_sq
  constraint_linear_weight: 0.0
  episode_length: 168
  storage_init: [1.0, 2.0]
  substeps: null         # RK4 substeps per 15 minutes; null: the process's (the CSTR's 4, the vdv's 32)
  plant: warp
  dtype: float64
  device: cpu
mpc:                     # training.mpc.MPCConfig (docs/mpc.md)
  M: 10000.0
  penalty: quadratic
  u_reg: 1.0e-06
  backend: auto
  tol: 1.0e-10
  tol_feas: 1.0e-09
  max_iter: 40
  compile: true
  cuda_graphs: false
  fallback: qpth
validation:              # validated.pt: the best deterministic rollout on held-out training weeks (SPEC 7)
  every: 50              # updates between validations (and one at the start and the end); 0: none
  weeks: 8               # held-out weeks of the training window, out of the training episodes
