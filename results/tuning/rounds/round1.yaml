note: >
  Round 1 (written 2026-12-16 before any tuning run): the first study's configuration against one
  larger, more sample-hungry configuration under each algorithm (wider MLPs, 3x the learning rate,
  one gradient step per transition instead of 0.5, the previous action in the observation, less
  exploration noise for the noise-driven algorithms). Same training length as the first study.
seeds: [100, 101, 102]
overrides:
  run.eval_episodes_per_map: 10
configs:
  - name: ddpg_v1
    overrides: {}
  - name: ddpg_big
    overrides: {algo.net_arch: [256, 256], algo.learning_rate: 3.0e-4, algo.gradient_steps: 2,
                algo.previous_action: true, algo.action_noise: 0.1}
  - name: td3_big
    overrides: {algo.name: td3, algo.net_arch: [256, 256], algo.learning_rate: 3.0e-4, algo.gradient_steps: 2,
                algo.previous_action: true, algo.action_noise: 0.1}
  - name: sac_big
    overrides: {algo.name: sac, algo.net_arch: [256, 256], algo.learning_rate: 3.0e-4, algo.gradient_steps: 2,
                algo.previous_action: true}
