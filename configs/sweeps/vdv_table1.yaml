# Table 1 for the second process (issue 37, docs/vdv.md): ten seeds each of SHAC and PPO with the CSTR's defaults
# (configs/shac.yaml, configs/ppo.yaml), each fine-tuning the van de Vusse's Koopman-SI model chosen by the rule of
# configs/sweeps/vdv_sysid.yaml (latent size 8: results/vdv_sysid/README.md).
#
# Step 2 of docs/vdv.md's plan: trained with the test evaluation off. Step 3 chooses each algorithm's margins on
# training prices (training/backoff.py's rule) and writes them here (`margins:`), step 4 then turns `evaluate.test`
# on: the finished runs are evaluated (both selections; the paper's penalty, the exact one, the exact one with the
# margins), not trained again. A SHAC run takes about 30 min and a PPO run about 45 (one thread each, two at a time).
#
# Step 3 done (2026-12-20): both algorithms' margins by backoff.py's rule on training prices, written below before
# any test evaluation (results/vdv_backoff/README.md): c_B 0.1, T_R 0.1, S 0 for each.
# Step 4 (then): evaluate.test on; the finished runs are evaluated, not trained again.
#
#   python training/sweep.py configs/sweeps/vdv_table1.yaml     # about 7 h on 2 cores; resumes where it stopped
#   python training/report.py results/vdv_table1
name: vdv_table1
threads: 1
order: seed
evaluate:
  test: true
  window: test
  exact: true
  rollout: true
groups:
  - name: shac
    algorithm: shac
    seeds: 10
    overrides: [process=vdv, init_model=results/vdv_sysid/si_latent_dim-8_seed0/model.pt]
    margins: {c_B: 0.1, T_R: 0.1, S: 0.0}  # results/vdv_backoff/README.md (training prices, 2026-12-20)
  - name: ppo
    algorithm: ppo
    seeds: 10
    overrides: [process=vdv, init_model=results/vdv_sysid/si_latent_dim-8_seed0/model.pt]
    margins: {c_B: 0.1, T_R: 0.1, S: 0.0}  # results/vdv_backoff/README.md (training prices, 2026-12-20)
