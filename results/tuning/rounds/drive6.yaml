note: >
  Round drive6 (written 2026-12-24, before any of its runs and before round clone3's; scored by RULE.md version 2,
  unchanged). Round drive5's two cloning recipes, unchanged, on the perception network of the lane-frame
  affordances within the camera's view (perception.affordances lane_view, as round clone3's: the in-lane gap
  and closing speed from objects the frame shows; drive5's network read the in-lane closing speed at held-out
  R^2 -0.09 because set lane looked 40 m ahead, past the frame). At most 60,000 transitions, baseline reward
  only; demonstrations (20,000 transitions, half DART) seen through the run's own observation (history 2).
  demo_bc1_frozen (drive5's winner): the actor cloned (30 epochs), the critic warmed on the demonstrations
  (5,000 steps), half of every batch from them, TD3+BC's actor loss at lambda 1 with the Q-filter, the actor
  frozen for the first 10,000 updates, exploration noise 0.1; demo_bc25_qf: the same at lambda 2.5, no freeze,
  the drive rounds' noise. The winner is confirmed on seeds 103-104 in round confirm_drive6, written after this
  round's last run.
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
  perception.affordances: lane_view
  perception.episodes_per_map: 120
  perception.heldout_episodes: 20
  perception.epochs: 30
configs:
  - name: demo_bc1_frozen
    overrides: {algo.demonstrations: {clone_epochs: 30, critic_warmup: 5000, share: 0.5, bc_weight: 1.0, q_filter: true}, algo.actor_warmup: 10000, algo.action_noise: 0.1}
  - name: demo_bc25_qf
    overrides: {algo.demonstrations: {clone_epochs: 30, critic_warmup: 5000, share: 0.5, bc_weight: 2.5, q_filter: true}}
