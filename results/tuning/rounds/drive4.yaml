note: >
  Round drive4 (written 2026-12-21, third sitting, after drive3 and confirm_drive2 and before any drive4 run;
  scored by RULE.md version 2). The winner so far, perception_ddpg_h2_g99 (5 seeds pooled: success 0.40 /
  0.70 / 0.70 on track / oval / large), and drive3's 256x256 variant (0.50, seed 101 at 0.9 / 0.9 / 1.0)
  both end most failed episodes in a standing object ahead (anatomy of the winner's 150 evaluation
  episodes: 39 collisions, 34 with a parked car or stopped traffic, 30 ahead; 34 of 39 braking only in the
  last second), as does the privileged reference (45 of 90). Their exploration noise is white (sd 0.15 per
  step), so a steer or a brake it tries averages out within a step or two: a lane change around a parked
  car, or a stop behind one, is rarely explored. This round changes only that, with algo.noise_correlation
  0.9 (AR(1) noise of the same stationary sd 0.15; a push lasts about 10 steps, 2 s), on both earlier
  configurations. Both references are kept (their records are reused). DDPG only. The same 100,000
  transitions.
rule: 2
seeds: [100, 101, 102]
overrides:
  run.eval_episodes_per_map: 10
configs:
  - name: perception_ddpg_h2_g99
    overrides: {algo.encoder: perception, algo.history: 2, algo.gamma: 0.99, run.total_steps: 100000, run.checkpoint_every: 10000, algo.buffer_size: 100000}
  - name: perception_ddpg_h2_g99_256
    overrides: {algo.encoder: perception, algo.history: 2, algo.gamma: 0.99, algo.net_arch: [256, 256], algo.learning_rate: 0.0003, run.total_steps: 100000, run.checkpoint_every: 10000, algo.buffer_size: 100000}
  - name: perception_ddpg_h2_g99_ar09
    overrides: {algo.encoder: perception, algo.history: 2, algo.gamma: 0.99, algo.noise_correlation: 0.9, run.total_steps: 100000, run.checkpoint_every: 10000, algo.buffer_size: 100000}
  - name: perception_ddpg_h2_g99_256_ar09
    overrides: {algo.encoder: perception, algo.history: 2, algo.gamma: 0.99, algo.net_arch: [256, 256], algo.learning_rate: 0.0003, algo.noise_correlation: 0.9, run.total_steps: 100000, run.checkpoint_every: 10000, algo.buffer_size: 100000}
