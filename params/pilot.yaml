# Pilot scale for the risk-signal study (01-04 in ~15 min on 2 cores): preliminary numbers only.
seed: 0
env:
  train_maps: [track, oval]
  heldout_map: large
data:
  episodes_per_map: 10
  duration: 30.0
il:
  max_epochs: 8
  patience: 3
  ensemble_size: 3
table1:
  max_eval_samples: 500
  max_val_samples: 300
calibration:
  estimator: mc_dropout        # EDITION2_NUMERICS: the placebos' bank from the paper's MC forward
  max_states: 300
risk_study:
  episodes_per_map: 6
  duration: 30.0
  n_boot: 300
  cost_calls: 20
  signals:
    - {estimator: mc_dropout}
    - {estimator: mc_dropout_last}
    - {estimator: ensemble, params: {K: 3}}
    - {estimator: untrained}
algo:
  encoder_compile: false       # EDITION2_NUMERICS (uarl.config): this profile's numerics, not the
  encoder_dtype: float32       # defaults' fast path (bf16, compiled; issue 18)
run:
  risk_schedule: episode       # EDITION2_NUMERICS
  total_steps: 2000
  seeds: [0]
# the defaults' two conditions at the second edition's estimator (the default aware condition runs
# mc_dropout_fast since issue 18)
conditions:
  - {name: baseline}
  - {name: uncertainty_aware, l_risk: 0.02, risk: {estimator: mc_dropout}}
