note: >
  Round drive2 (written 2026-12-21 while drive1 trained, after its seed-100 runs only, before any
  drive2 run; scored by RULE.md version 2). drive1's seed-100 perception agents leave the road (DDPG,
  0.4 of its track and oval episodes) or collide (SAC, 0.8-0.9), and the perception network reads the
  closing speed of the object in the path at R^2 0.24 from one frame: the agent cannot see how fast it
  closes in. Both algorithms again with the last two affordance vectors in the observation
  (algo.history 2: the change from one step to the next, from which closing speeds follow), at drive1's
  100,000 transitions. drive1's perception_ddpg and perception_sac are kept as references (the same
  runs: their records are reused, nothing is retrained), so that the winner is chosen among all four.
rule: 2
seeds: [100, 101, 102]
overrides:
  run.eval_episodes_per_map: 10
configs:
  - name: perception_ddpg
    overrides: {algo.encoder: perception, run.total_steps: 100000, run.checkpoint_every: 10000, algo.buffer_size: 100000}
  - name: perception_sac
    overrides: {algo.encoder: perception, algo.name: sac, run.total_steps: 100000, run.checkpoint_every: 10000, algo.buffer_size: 100000}
  - name: perception_ddpg_h2
    overrides: {algo.encoder: perception, algo.history: 2, run.total_steps: 100000, run.checkpoint_every: 10000, algo.buffer_size: 100000}
  - name: perception_sac_h2
    overrides: {algo.encoder: perception, algo.history: 2, algo.name: sac, run.total_steps: 100000, run.checkpoint_every: 10000, algo.buffer_size: 100000}
