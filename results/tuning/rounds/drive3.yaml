note: >
  Round drive3 (written 2026-12-21 after drive2's 12 runs and before any drive3 run; scored by RULE.md
  version 2). drive2's winner, perception_ddpg_h2_g99 (history 2, gamma 0.99: late-training collisions 0.21
  against drive1's 0.49), still fails the goal on track (success 0.6 / 0.5 / 0.4 on seeds 100-102): its
  evaluation episodes (90 over its 3 seeds; results/tuning/anatomy/drive2_perception_ddpg_h2_g99) end in 16
  collisions, 14 of them with a parked car or stopped traffic (10 ahead, 4 alongside), 14 of the 16 braking
  in the last second from about 6 m/s, i.e. too late; 8 leave the road and 7 reach the time limit short of
  150 m. The agent's networks
  and updates are still those tuned for the frozen 512-dim IL features: 64x64 MLPs at learning rate 1e-4 and
  one gradient step per step of the 2 environments (half an update per transition, 50,000 updates in
  100,000 transitions). This round gives the 47 inputs the sizes and rate that are stable-baselines3's and
  the RL zoo's usual ones for low-dimensional state (256x256, 3e-4), once at drive2's update rate and once
  at one update per transition (gradient_steps 2). DDPG only, the paper's algorithm: SAC parked or crawled
  in both earlier rounds (drive2's perception_sac_h2_g99: 0.85 of track episodes at the time limit, 0.15
  success). drive2's winner is kept as the reference (the same runs: its records are reused). The same
  100,000 transitions.
rule: 2
seeds: [100, 101, 102]
overrides:
  run.eval_episodes_per_map: 10
configs:
  - name: perception_ddpg_h2_g99
    overrides: {algo.encoder: perception, algo.history: 2, algo.gamma: 0.99, run.total_steps: 100000, run.checkpoint_every: 10000, algo.buffer_size: 100000}
  - name: perception_ddpg_h2_g99_256
    overrides: {algo.encoder: perception, algo.history: 2, algo.gamma: 0.99, algo.net_arch: [256, 256], algo.learning_rate: 0.0003, run.total_steps: 100000, run.checkpoint_every: 10000, algo.buffer_size: 100000}
  - name: perception_ddpg_h2_g99_256_utd1
    overrides: {algo.encoder: perception, algo.history: 2, algo.gamma: 0.99, algo.net_arch: [256, 256], algo.learning_rate: 0.0003, algo.gradient_steps: 2, run.total_steps: 100000, run.checkpoint_every: 10000, algo.buffer_size: 100000}
