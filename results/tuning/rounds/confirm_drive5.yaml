note: >
  Confirmation of round drive5's winner (RULE.md version 2, applied by uarl.procedures.tuning.winner:
  demo_bc1_frozen, score 0.73 on seeds 100-102, alone within 0.05: demo_bc25_qf 0.60, demo_share 0.57; success 0.73 / 0.87 / 0.87 on track / oval / large, short of the goal on track): 2 more seeds, 5 in all; selects nothing. Written 2026-12-24 after drive5's
  last run and before any run of this round; the same overrides as in drive5.
rule: 2
seeds: [103, 104]
overrides:
  run.eval_episodes_per_map: 10
  run.total_steps: 60000
  run.checkpoint_every: 10000
  algo.buffer_size: 60000
  algo.encoder: perception
  algo.history: 2
  algo.gamma: 0.99
  perception.affordances: lane
  perception.episodes_per_map: 120
  perception.heldout_episodes: 20
  perception.epochs: 30
configs:
  - name: demo_bc1_frozen
    overrides: {algo.demonstrations: {clone_epochs: 30, critic_warmup: 5000, share: 0.5, bc_weight: 1.0, q_filter: true}, algo.actor_warmup: 10000, algo.action_noise: 0.1}
