note: >
  The learning comparison at the chosen settings (issue 18: DDPG vs TD3 vs SAC, >= 3 seeds each, equal
  transitions), written 2026-12-16 after the tuning chose ddpg_v1_60k (confirm3), before any of its
  runs. It selects nothing: TD3 with the chosen configuration's settings is the one new run set;
  DDPG (ddpg_v1_60k) and SAC (sac_60k) are round 2's runs, the same identities, their records reused.
seeds: [100, 101, 102]
overrides:
  run.eval_episodes_per_map: 10
  run.total_steps: 60000
  run.checkpoint_every: 10000
  algo.buffer_size: 60000
configs:
  - name: ddpg_v1_60k
    overrides: {}
  - name: sac_60k
    overrides: {algo.name: sac, algo.learning_rate: 3.0e-4, algo.previous_action: true}
  - name: td3_60k
    overrides: {algo.name: td3}
