note: >
  Round drive2 (written 2026-12-21 while drive1 trained, after its seeds 100 and 101 of every
  configuration and before any drive2 run; scored by RULE.md version 2). drive1's perception agents
  either leave the road (DDPG seed 100: 0.4 of its track and oval episodes) or collide (SAC: 0.6-0.9 on
  the training maps), and so does the privileged reference, which reads every closing speed exactly
  (0.2-0.8 of its episodes on the training maps end in a collision, at 6-11 m/s): what the agents miss is
  not only in the picture. Two changes at once, since the round looks for an agent that drives, not for
  why: the last two affordance vectors in the observation (algo.history 2: the change from one step to the
  next, the closing speeds that one frame does not show; the perception network reads the in-path
  closing speed at R^2 0.24) and a horizon of about 100 steps (gamma 0.99 instead of 0.98: a collision
  then costs most of the rest of the episode's waypoints; with the frozen IL features, round 3, the
  agents could not see what to avoid and it did not help). Both algorithms, drive1's 100,000
  transitions. drive1's perception_ddpg and perception_sac are kept as references (the same runs: their
  records are reused, nothing is retrained), so that the winner is chosen among all four.
rule: 2
seeds: [100, 101, 102]
overrides:
  run.eval_episodes_per_map: 10
configs:
  - name: perception_ddpg
    overrides: {algo.encoder: perception, run.total_steps: 100000, run.checkpoint_every: 10000, algo.buffer_size: 100000}
  - name: perception_sac
    overrides: {algo.encoder: perception, algo.name: sac, run.total_steps: 100000, run.checkpoint_every: 10000, algo.buffer_size: 100000}
  - name: perception_ddpg_h2_g99
    overrides: {algo.encoder: perception, algo.history: 2, algo.gamma: 0.99, run.total_steps: 100000, run.checkpoint_every: 10000, algo.buffer_size: 100000}
  - name: perception_sac_h2_g99
    overrides: {algo.encoder: perception, algo.history: 2, algo.gamma: 0.99, algo.name: sac, run.total_steps: 100000, run.checkpoint_every: 10000, algo.buffer_size: 100000}
