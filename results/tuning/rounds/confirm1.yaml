note: >
  Confirmation of round 1's winner (RULE.md applied by uarl.rl.tuning.winner: ddpg_v1, score 0.133,
  no configuration within 0.05 of it): 2 more seeds, 5 in all with round 1's; selects nothing.
seeds: [103, 104]
overrides:
  run.eval_episodes_per_map: 10
configs:
  - name: ddpg_v1
    overrides: {}
