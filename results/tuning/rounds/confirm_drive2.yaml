note: >
  Confirmation of round drive2's winner (RULE.md version 2, applied by uarl.procedures.tuning.winner:
  perception_ddpg_h2_g99, score 0.50 on seeds 100-102, ahead of drive1's perception_ddpg at 0.47 within 0.05
  on the worst training map's off-road rate, 0.13 against 0.17): 2 more seeds, 5 in all; selects nothing.
  Written 2026-12-21 while round drive3 trained (its 256x256 configurations at 0.50 on seeds 100-102 and 0.30 on 100-101
  respectively), before any run of this round; if drive3 picks another winner, that one has a confirmation of
  its own.
rule: 2
seeds: [103, 104]
overrides:
  run.eval_episodes_per_map: 10
configs:
  - name: perception_ddpg_h2_g99
    overrides: {algo.encoder: perception, algo.history: 2, algo.gamma: 0.99, run.total_steps: 100000, run.checkpoint_every: 10000, algo.buffer_size: 100000}
