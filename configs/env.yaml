# Environment of SPEC section 3 (the defaults of warp_cstr.EnvConfig).
alpha: 2.5e-5            # weight of the cost reward r_cost = (F_ss - F) * p * dt  [EUR/MWh * 1/h * h]
constraint_weight: 1.0   # w: r_con = w * penalty form
penalty: relu_sq         # relu_sq: mean over (c, T, S) of relu(x~^2 - 1) (SPEC 3); squared: sum of v^2 (first SPEC)
constraint_linear_weight: 0.0 # + this weight times the sum of the relative violations v (0: none)
episode_length: 168      # hours per training episode (one week)
storage_init: [1.0, 2.0] # training resets draw S uniformly from this interval [h]
substeps: 4              # RK4 substeps per 15 minutes (docs/plant.md: max rel. error 4.1e-7 after 1 h)
plant: warp              # warp | torch (plain-PyTorch reference RK4)
dtype: float64           # float64 | float32
device: cpu              # cpu | cuda
