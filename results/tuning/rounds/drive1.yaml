note: >
  Round drive1 (written 2026-12-21 before any of its runs; scored by RULE.md version 2, success rate).
  Issue 41: agents that see the road. The first study's parameters (params/v1.yaml: environment,
  reward, termination, DDPG settings) with only the observation changed: the affordances read from
  the camera frame and the speed by the perception network (uarl.perception; algo.encoder perception,
  the network committed under results/perception/), with DDPG and with SAC, at 100,000 transitions
  (the replay buffer keeps them all); and, as the reference that no study may use, the same
  affordances read from the simulator (algo.encoder privileged) at the issue's 60,000 transitions.
rule: 2
seeds: [100, 101, 102]
overrides:
  run.eval_episodes_per_map: 10
configs:
  - name: perception_ddpg
    overrides: {algo.encoder: perception, run.total_steps: 100000, run.checkpoint_every: 10000, algo.buffer_size: 100000}
  - name: perception_sac
    overrides: {algo.encoder: perception, algo.name: sac, run.total_steps: 100000, run.checkpoint_every: 10000, algo.buffer_size: 100000}
  - name: privileged_ddpg
    overrides: {algo.encoder: privileged, run.total_steps: 60000, run.checkpoint_every: 10000, algo.buffer_size: 60000}
  - name: privileged_sac
    overrides: {algo.encoder: privileged, algo.name: sac, run.total_steps: 60000, run.checkpoint_every: 10000, algo.buffer_size: 60000}
