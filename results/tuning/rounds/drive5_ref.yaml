note: >
  The privileged reference of round drive5's winner (issue 51 item 5): demo_bc1_frozen's recipe on the
  simulator's own lane-frame affordances (algo.encoder: privileged, perception.affordances: lane; the
  demonstrations seen through that observation), seeds 100-102 as in drive5; a reference, never a study's
  agent (RULE.md version 2). Written 2026-12-24 after drive5's last run, before any run of this round.
rule: 2
seeds: [100, 101, 102]
overrides:
  run.eval_episodes_per_map: 10
  run.total_steps: 60000
  run.checkpoint_every: 10000
  algo.buffer_size: 60000
  algo.encoder: privileged
  algo.history: 2
  algo.gamma: 0.99
  perception.affordances: lane
configs:
  - name: privileged_demo_bc1_frozen
    overrides: {algo.demonstrations: {clone_epochs: 30, critic_warmup: 5000, share: 0.5, bc_weight: 1.0, q_filter: true}, algo.actor_warmup: 10000, algo.action_noise: 0.1}
