note: >
  Round 3 (written 2026-12-16 after round 2's 9 runs, before any round-3 run). Round 2 showed that
  length is not what is missing: every configuration's distance per episode plateaus at 130-160 m
  from ~15,000 transitions on and its off-road share at 25-35% (learning_curves.png); three times
  the transitions moved the score from 0.13 to 0.23 (seed sd 0.25). Round 3 asks whether the
  horizon is: with gamma 0.98 the return looks ~50 steps ahead, so leaving the road or colliding
  costs only the next ~50 steps of waypoints; gamma 0.99 and 0.995 make the rest of the episode
  count. A third configuration also lowers the exploration noise (0.15 -> 0.05), which during
  training pushes the car off the road. At the first study's 20,000 transitions (the plateau is
  reached by then). The references ddpg_v1 (20,000) and ddpg_v1_60k (round 2's winner) are the
  same runs as before (same identities: their records are reused, nothing is retrained), so that
  this round's winner is chosen among all of them by RULE.md.
seeds: [100, 101, 102]
overrides:
  run.eval_episodes_per_map: 10
configs:
  - name: ddpg_v1
    overrides: {}
  - name: ddpg_v1_60k
    overrides: {run.total_steps: 60000, run.checkpoint_every: 10000, algo.buffer_size: 60000}
  - name: ddpg_g99
    overrides: {algo.gamma: 0.99}
  - name: ddpg_g995
    overrides: {algo.gamma: 0.995}
  - name: ddpg_g99_noise05
    overrides: {algo.gamma: 0.99, algo.action_noise: 0.05}
