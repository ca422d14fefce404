# Issue 41, step 4: the Koopman-SI model for a plan of 12 known prices. The CSTR's default SI (SPEC 4, latent size 8,
# ten seeds, the best by validation loss), its loss rolled out over the 12-hour plan (horizon_hours=12: 48 quarter
# hours instead of 36). Its model.pt is the initial model of configs/sweeps/horizon12.yaml.
#
#   python training/sweep.py configs/sweeps/horizon12_sysid.yaml     # about 5 min on 2 cores
name: horizon12_sysid
threads: 2
evaluate:
  test: false
  rollout: false
groups:
  - name: si
    algorithm: sysid
    seeds: [0]
    overrides: [num_seeds=10, horizon_hours=12]
