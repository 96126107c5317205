note: >
  Round clone1 (written 2026-12-24, before any of its runs; scored by RULE.md version 2, though it selects
  nothing a study uses: the clones are references). The cloned actor alone, no RL (issue 51 item 4): the
  IDM/MOBIL expert's demonstrations (uarl.rl.demos: 20,000 transitions on track and oval, half of the
  episodes with DART noise, AR(1) sd 0.3 correlation 0.8, on the executed action; labels the expert's own
  commands), seen through the run's own observation (history 2); the actor (a 64 x 64 MLP) cloned for 30
  epochs (algo.demonstrations.clone_epochs), then one vector step with no update (run.total_steps 2 is
  below learning_starts), so that the final policy evaluated is the clone. On the simulator's affordances
  in the lane's frame (perception.affordances lane) and in the ego's frame (every earlier record's), and on
  the perception network of the ego-frame set (perception-a5246a642882, the drive rounds'). The perception
  network of the lane-frame set is round clone2's (it is trained after this file).
rule: 2
seeds: [100, 101, 102]
overrides:
  run.eval_episodes_per_map: 10
  run.total_steps: 2
  algo.history: 2
  algo.demonstrations: {clone_epochs: 30}
configs:
  - name: clone_privileged_lane
    overrides: {algo.encoder: privileged, perception.affordances: lane}
  - name: clone_privileged_ego
    overrides: {algo.encoder: privileged}
  - name: clone_perception_ego
    overrides: {algo.encoder: perception}
