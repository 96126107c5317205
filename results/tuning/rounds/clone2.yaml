note: >
  Round clone2 (written 2026-12-24, before any of its runs; a reference, as clone1). The cloned actor alone,
  no RL, on the perception network of the lane-frame affordance set (perception-9d5104abaea6: the v1
  scenario's noisy expert rollouts at 120 episodes per training map and 20 on large, 30 epochs; its
  held-out R^2 on large: nearest object's distance along the road 0.92, its offset from the ego's lane 0.90),
  with the same demonstrations and cloning as clone1 (20,000 transitions, half DART, 30 epochs, history 2).
  The first lane-frame network (perception-ffca8eb8ed36, the v1 rollouts as they were: 40 episodes per map)
  reached 0.90 / 0.90 and is kept as a record, not run.
rule: 2
seeds: [100, 101, 102]
overrides:
  run.eval_episodes_per_map: 10
  run.total_steps: 2
  algo.history: 2
  algo.demonstrations: {clone_epochs: 30}
  perception.affordances: lane
  perception.episodes_per_map: 120
  perception.heldout_episodes: 20
  perception.epochs: 30
configs:
  - name: clone_perception_lane
    overrides: {algo.encoder: perception}
