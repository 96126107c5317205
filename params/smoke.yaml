# Tiny scale: every notebook end to end in a few minutes on 2 cores (make smoke, make test).
# Only values that differ from the defaults in uarl/config.py (the one source of defaults).
seed: 0
env:
  train_maps: [track, oval]
  heldout_map: large
  # parked cars close together and close to the start: tiny runs collide, so that every figure
  # path (Fig. 5, the animations) runs at smoke scale
  obstacles: 12
  obstacle_min_gap: 8.0
data:
  episodes_per_map: 2
  duration: 20.0
il:
  max_epochs: 2
  ensemble_size: 2
table1:
  max_eval_samples: 200
  max_val_samples: 100
calibration:
  estimator: mc_dropout        # EDITION2_NUMERICS: the placebos' bank from the paper's MC forward
  max_states: 100
risk_study:
  episodes_per_map: 1
  policy_episodes_per_map: 1
  duration: 12.0
  n_boot: 30
  cv_folds: 2
  cost_calls: 3
  signal_draws: 2
  signals:
    - {estimator: mc_dropout}
    - {estimator: mc_dropout_fast}
    - {estimator: mc_dropout_last}
    - {estimator: ensemble, params: {K: 2}}
    - {estimator: untrained}
    - {estimator: mahalanobis, params: {max_states: 2000}}
  policy_conditions: [baseline, uncertainty_aware]
  policy_seeds: [0]
algo:
  encoder_compile: false       # EDITION2_NUMERICS (uarl.config): this profile's numerics, not the
  encoder_dtype: float32       # defaults' fast path (bf16, compiled; issue 18)
  buffer_size: 2000
  learning_starts: 200         # random warm-up episodes collide with the close parked cars: Fig. 5 and the animations run
run:
  risk_schedule: episode       # EDITION2_NUMERICS
  total_steps: 300
  seeds: [0, 1]
  checkpoint_every: 1000
  random_episodes_per_map: 3
  record_every: 1
  max_recorded: 12
  eval_episodes_per_map: 1       # the final policies' evaluation (uarl.rl.competence) runs at smoke scale
gate:
  max_policies: 1               # 08's deployment gate on one final policy, at one share
  shares: [0.2]
# every kind of condition of the paper profile's study, once
conditions:
  - {name: baseline, role: control}
  - {name: uncertainty_aware, l_risk: 0.02, risk: {estimator: mc_dropout, params: {p: 0.3, N: 20}}, role: treatment}
  - {name: constant, l_risk: 0.02, risk: {estimator: constant}, role: dose}
  - {name: constant_high, l_risk: 0.04, risk: {estimator: constant}, role: dose}
  - {name: untrained, l_risk: 0.02, risk: {estimator: untrained}, role: placebo}
  - {name: oracle, l_risk: 0.02, risk: {estimator: oracle, params: {ttc_scale: 1.0}}, role: positive_control}
results:
  n_boot: 500
  primary_treatment: uncertainty_aware
  primary_controls: [constant, baseline]
competence:
  episodes_per_map: 1
prereg:
  secondary: [[oracle, constant], [uncertainty_aware, baseline]]   # the second edition's family, at smoke scale
perception:                      # the perception network (uarl.perception) at tiny scale
  episodes_per_map: 2
  heldout_episodes: 1
  duration: 12.0
  epochs: 2
