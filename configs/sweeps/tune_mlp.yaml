# The learning rate of the MLP policies (issue 40), chosen on training prices only, before the ten-seed runs of
# configs/sweeps/table1.yaml's shac_mlp and ppo_mlp groups. The Koopman actors' rates (SHAC 3e-5, PPO 1e-5) were
# tuned for a model whose parameters start at a good SI fit; a freshly drawn network needs larger steps, so each
# algorithm gets three rates a factor of about 3 apart around its usual default (SHAC's original paper trains its
# MLP actors at 2e-3, SB3's PPO defaults to 3e-4). Everything else is the Koopman runs' setting: the reward,
# the exploration noise, the critic, the iterations (1,000 updates, 2.0M environment hours), the selection.
#
# The rule, committed before any of these runs: per algorithm, the rate whose best validation rollout (validated.json
# avg_reward: 8 held-out weeks of the training window, every 50 updates, the same rule that picks validated.pt)
# is the highest on seed 0; on a tie within 1e-4 the smaller rate. No test-window evaluation here (test: false).
# (Before the grid was set, two 200-update SHAC probes at 3e-4 and 3e-3 showed that both learn: validation
# economic cost 0.969 and 0.885 at update 200; the grid brackets them.)
#
# Extension (2026-12-19, committed after the first three rates of each had run and before the fourth): both winners
# lay on the grid's top edge (validation rewards SHAC 0.0314 / 0.0382 / 0.0403 at 3e-4 / 1e-3 / 3e-3, PPO 0.0237 /
# 0.0301 / 0.0333 at 1e-4 / 3e-4 / 1e-3), so the grid goes one step further up for each (SHAC 1e-2, PPO 3e-3) and
# the same rule picks among all four points; a fresh network's baseline must not be handicapped by an untried rate.
#
#   python training/sweep.py configs/sweeps/tune_mlp.yaml       # about 25 min on 2 cores
#   python training/report.py results/tune_mlp
name: tune_mlp
threads: 1
evaluate:
  test: false
  rollout: true
groups:
  - name: shac_mlp
    algorithm: shac
    seeds: [0]
    grid:
      actor_lr: [3.0e-4, 1.0e-3, 3.0e-3, 1.0e-2]
    overrides: [policy=mlp]
  - name: ppo_mlp
    algorithm: ppo
    seeds: [0]
    grid:
      learning_rate: [1.0e-4, 3.0e-4, 1.0e-3, 3.0e-3]
    overrides: [policy=mlp]
