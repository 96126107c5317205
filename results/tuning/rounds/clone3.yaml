note: >
  Round clone3 (written 2026-12-24, before any of its runs; a reference, as clone1 and clone2). The cloned actor
  alone, no RL, on the lane-frame affordances within the camera's view (perception.affordances lane_view: the
  in-lane gap and its closing speed from objects at most 28 m ahead, objects listed from alongside in road
  order; set lane's 40 m reach made its closing and inv_ttc answer to cars out of the frame, read by
  perception-9d5104abaea6 at held-out R^2 -0.09 and -0.06). Two observations: the perception network of that
  set (the v1 scenario's noisy expert rollouts at 120 episodes per training map and 20 on large, 30 epochs, as
  clone2's) and the simulator's values of the same set (the privileged reference). The same demonstrations and
  cloning as clone1 and clone2 (20,000 transitions, half DART, 30 epochs, history 2).
rule: 2
seeds: [100, 101, 102]
overrides:
  run.eval_episodes_per_map: 10
  run.total_steps: 2
  algo.history: 2
  algo.demonstrations: {clone_epochs: 30}
  perception.affordances: lane_view
  perception.episodes_per_map: 120
  perception.heldout_episodes: 20
  perception.epochs: 30
configs:
  - name: clone_perception_lane_view
    overrides: {algo.encoder: perception}
  - name: clone_privileged_lane_view
    overrides: {algo.encoder: privileged}
