# SHAC fine-tuning of the Koopman-SI model inside the eNMPC policy (SPEC section 7); the defaults of RunConfig and
# SHACConfig. Any key can be overridden on the command line: python training/shac.py horizon=16
# --- where the run runs (training.common.run_config.RunConfig) ---
name: null               # run directory under out_dir; null: seed<seed>_<date-time>
out_dir: runs/shac
threads: 0               # torch CPU threads (0: torch's default)
init_model: null         # the Koopman-SI model; null: the process's, runs/sysid/default/model.pt for the CSTR
                         # (runs/sysid/<process>/model.pt otherwise), made by training/sysid.py if missing
make_sysid_if_missing: true
prices: auto             # price CSV; auto: $WARP_CSTR_PRICE_FILE or ../shared/data/, else synthetic prices
prices_used: null        # what prices gave at the start (sha256:<file hash> or synthetic(seed=0)), written by the run
# --- the algorithm (training.agents.shac.SHACConfig) ---
seed: 0
policy: koopman_mpc      # the actor: koopman_mpc (the Koopman model inside the eNMPC, started from SI) or
                         # mlp (a plain network obs -> tanh moves, no MPC; issue 40, docs/shac.md)
mlp:                     # the MLP policy's layers (policy=mlp only; training.models.mlp.MLPConfig)
  hidden: [64, 64]
  activation: elu
terminal_cost: false     # a learned convex terminal cost of the plan's last latent state and storage, trained
                         # with the model (koopman_mpc only; issue 41, training/models/terminal.py)
terminal_lr: 1.0e-02     # its learning rate (its parameters are of order one)
num_envs: 64             # N parallel environments
horizon: 32              # h, steps per window (one actor update per window)
iterations: 1000         # windows in all (64 x 32 x 1000 = 2.0M environment hours; about 20 min on 2 cores)
gamma: 0.99
lam: 0.95                # TD(lambda) targets of the critic
noise_std: 0.05          # Gaussian exploration noise on the scaled first move, clipped to the bounds by the env
actor_lr: 3.0e-05        # SPEC 7: 1e-5; 3e-5 measured better on training prices (docs/shac.md, tune_shac sweep)
betas: [0.7, 0.95]       # Adam, actor and critic
grad_norm: 1.0           # actor gradient-norm clipping
terminal_value: bootstrap # episode ends are time limits: bootstrap from V' of the last observation ("zero": none)
critic_lr: 1.0e-03       # (choice; SPEC 7 gives none)
critic_hidden: [64, 64]
critic_iterations: 16
critic_minibatches: 4
critic_grad_norm: 1.0
target_critic_alpha: 0.2 # target <- 0.2 target + 0.8 critic after each critic update
checkpoint_every: 10     # iterations between checkpoints (and one at the end)
max_nonfinite: 5         # consecutive skipped updates (NaN/inf loss or gradient) before the run stops
horizon_hours: 9         # known prices p_t .. p_t+8 (SPEC 2); sets env.horizon_hours and mpc.horizon_hours
env:                     # warp_cstr.EnvConfig (configs/env.yaml); env.device places the whole run (cpu | cuda)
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
  every: 50              # iterations between validations (and one at the start and the end); 0: none
  weeks: 8               # held-out weeks of the training window, out of the training episodes
