# Environment of SPEC section 3 (the defaults of warp_cstr.EnvConfig).
alpha: 2.5e-5            # weight of the cost reward r_cost = (F_ss - F) * p * dt  [EUR/MWh * 1/h * h]
constraint_weight: 1.0   # w: r_con = w * penalty form
penalty: relu_sq         # relu_sq: mean over (c, T, S) of relu(x~^2 - 1) (SPEC 3); squared: sum of v^2 (first SPEC)
constraint_linear_weight: 0.0 # + this weight times the sum of the relative violations v (0: none)
episode_length: 168      # hours per training episode (one week)
storage_init: [1.0, 2.0] # training resets draw S uniformly from this interval [h]
substeps: null           # RK4 substeps per 15 minutes; null: the process's (the CSTR's 4, docs/plant.md: max rel.
                         # error 4.1e-7 after 1 h; the van de Vusse's 32, SPEC 10)
horizon_hours: 9         # known prices in the observation, p_t .. p_t+8 (SPEC 2; issue 41)
plant: warp              # warp | torch (plain-PyTorch reference RK4)
dtype: float64           # float64 | float32
device: cpu              # cpu | cuda
# Plant-model mismatch and measurement noise (docs/robustness.md; default: the nominal plant, exact measurements).
# Keys of the two maps: V, k, N, T_f, T_c, alpha_c (SPEC 1).
plant_factor: {}         # fixed factors on the nominal parameters, e.g. {k: 1.05}
plant_spread: {}         # relative half-widths drawn per environment at each reset, e.g. {k: 0.1, T_f: 0.01}
measurement_noise: 0.0   # std of the noise on the observed c and T, as a share of each one's range (e.g. 0.005)
