note: >
  Round drive5 (written 2026-12-24, before any of its runs; scored by RULE.md version 2, unchanged). Agents that
  learn from the expert's demonstrations (issue 51; uarl.rl.demos, algo.demonstrations) on the perception
  network of the lane-frame affordance set (perception-9d5104abaea6: 120 noisy expert episodes per training map, 20 on large, 30 epochs), at most 60,000 transitions, baseline reward only.
  The demonstrations: 20,000 transitions of the IDM/MOBIL expert on track and oval (half of the episodes with
  DART noise, AR(1) sd 0.3, correlation 0.8; labels the expert's own commands), seen through the run's own
  observation (the network's predictions, history 2). Three recipes of issue 51's table and RLPD:
  demo_bc25_qf: the actor cloned (30 epochs), the critic warmed on the demonstrations alone (5,000 steps),
  half of every batch from the demonstrations, TD3+BC's actor loss with lambda 2.5 and the Q-filter;
  demo_bc1_frozen: the same at lambda 1, the actor frozen for the first 10,000 updates (algo.actor_warmup),
  exploration noise 0.1; demo_share: half of every batch from the demonstrations and nothing else (RLPD's
  symmetric sampling, without its LayerNorm critic), from an untrained actor. Every other setting is the
  drive rounds' winner's (perception_ddpg_h2_g99: history 2, gamma 0.99). The clone alone on this network is
  round clone2's reference; the privileged version of the winner and the winner's seeds 103-104 are round
  confirm_drive5's, written after this round.
rule: 2
seeds: [100, 101, 102]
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
  - name: demo_bc25_qf
    overrides: {algo.demonstrations: {clone_epochs: 30, critic_warmup: 5000, share: 0.5, bc_weight: 2.5, q_filter: true}}
  - name: demo_bc1_frozen
    overrides: {algo.demonstrations: {clone_epochs: 30, critic_warmup: 5000, share: 0.5, bc_weight: 1.0, q_filter: true}, algo.actor_warmup: 10000, algo.action_noise: 0.1}
  - name: demo_share
    overrides: {algo.demonstrations: {share: 0.5}}
