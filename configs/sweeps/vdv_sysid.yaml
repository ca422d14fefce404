# The van de Vusse process's Koopman-SI model (issue 37, SPEC 10): its latent size chosen on SI validation data.
#
# Rule (committed before the runs): each latent size trains the ten-seed SI on the process's default data (SPEC 4's
# scheme: controls around the steady state, restart), and its best seed's validation loss (the SI loss on the 21
# validation trajectories) decides: the lowest wins; a size within 2 % of the lowest and smaller wins over it
# (fewer latent states, a smaller QP condensation). The test window is not used. The CSTR's encoder ([4, 6] tanh)
# and loss stay; train.max_epochs is raised from 60 to 200 for every size, because at 60 the vdv's validation loss
# was still falling (the first default run: best epoch 58 of 60), so that early stopping (patience 8), not the cap,
# ends training. rollout.json (the SI controller's closed-loop reward on 64 training-window weeks) is recorded
# beside it, not used by the rule.
#
#   python training/sweep.py configs/sweeps/vdv_sysid.yaml     # about 40 min on 2 cores
name: vdv_sysid
threads: 1
evaluate:
  test: false
  rollout: true
groups:
  - name: si
    algorithm: sysid
    seeds: [0]
    overrides: [num_seeds=10, process=vdv, train.max_epochs=200]
    grid:
      model.latent_dim: [4, 8, 12, 16]
