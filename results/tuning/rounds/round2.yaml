note: >
  Round 2 (written 2026-12-16 after 9 of round 1's 12 runs were recorded, before any round-2 run).
  Round 1 at 20,000 transitions: no configuration near the goal (scores 0.00-0.13; the track map ends
  off the road in 50-90% of evaluation episodes; distance per episode still rising at the end, as in
  the first study's pilot). Round 2 asks whether training length is what is missing: three times the
  transitions (the replay buffer keeps all of them) for the first study's DDPG, for it with the
  previous action observed, and for SAC at the first study's network size (its CPU cost at 256-wide
  networks was 2x DDPG's). Same scenario, reward and evaluation.
seeds: [100, 101, 102]
overrides:
  run.eval_episodes_per_map: 10
  run.total_steps: 60000
  run.checkpoint_every: 10000
  algo.buffer_size: 60000
configs:
  - name: ddpg_v1_60k
    overrides: {}
  - name: ddpg_prev_60k
    overrides: {algo.previous_action: true}
  - name: sac_60k
    overrides: {algo.name: sac, algo.learning_rate: 3.0e-4, algo.previous_action: true}
