note: >
  Confirmation of the last round's winner (round 3; RULE.md applied by uarl.rl.tuning.winner:
  ddpg_v1_60k, round 2's configuration kept as a reference in round 3, score 0.233, no other
  configuration within 0.05): 2 more seeds, 5 in all; selects nothing. Round 3's gamma and noise
  changes scored 0.03-0.10 at 20,000 transitions.
seeds: [103, 104]
overrides:
  run.eval_episodes_per_map: 10
  run.total_steps: 60000
  run.checkpoint_every: 10000
  algo.buffer_size: 60000
configs:
  - name: ddpg_v1_60k
    overrides: {}
