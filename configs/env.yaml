# Environment of SPEC section 3 (the defaults of warp_cstr.EnvConfig).
alpha: 1.0e-4            # weight of the cost reward r_cost = (F_ss - F) * p * dt  [EUR/MWh * 1/h * h]
constraint_weight: 1000.0 # r_con = constraint_weight * sum over (c, T, S) of (violation / feasible range)^2
constraint_linear_weight: 0.0 # + this weight times the sum of the relative violations (0: SPEC's quadratic only)
episode_length: 168      # hours per training episode (one week)
storage_init: [1.0, 2.0] # training resets draw S uniformly from this interval [h]
substeps: 4              # RK4 substeps per 15 minutes (docs/plant.md: max rel. error 4.1e-7 after 1 h)
plant: warp              # warp | torch (plain-PyTorch reference RK4)
dtype: float64           # float64 | float32
device: cpu              # cpu | cuda
