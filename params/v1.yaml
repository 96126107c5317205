# The first study (issue 9; its records in results/v1/runs, its figures in results/v1/figures).
# Paper scale. Only values that differ from the defaults in uarl/config.py.
# Sizes: >= 10,000 pairs remain after balancing; IL at half width (CPU budget, see README).
# results/v1/figures and results/v1/, and only from a committed work tree
publish: true
figures_dir: results/v1/figures
seed: 0
env:
  train_maps: [track, oval]
  heldout_map: large
data:
  episodes_per_map: 40
  duration: 40.0
il:
  max_epochs: 25
  patience: 5
  ensemble_size: 5
table1:
  max_eval_samples: 2000
  max_val_samples: 1000
calibration:
  estimator: mc_dropout        # EDITION2_NUMERICS: the placebos' bank from the paper's MC forward
  max_states: 1000
risk_study:
  episodes_per_map: 12
  n_boot: 500
  # 06 drives the final models of these runs only (their models must be built here)
  policy_conditions: [baseline, uncertainty_aware]
  policy_seeds: [0, 1, 2]
algo:
  encoder_compile: false       # EDITION2_NUMERICS (uarl.config): this profile's numerics, not the
  encoder_dtype: float32       # defaults' fast path (bf16, compiled; issue 18)
  buffer_size: 20000          # = total_steps: the buffer keeps all of training
  learning_starts: 3000
run:
  risk_schedule: episode       # EDITION2_NUMERICS
  # Training length: the pilot (results/paper/pilot/README.md) found the baseline's distance per
  # episode flat over the last 20% at 20,000 transitions (fitted change +3.1% of its mean, mean
  # of 2 seeds; criterion |change| <= results.flat_tolerance); 07 re-checks it on every seed.
  total_steps: 20000
  seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
  checkpoint_every: 5000
  random_episodes_per_map: 25
# The controlled study (issue 9). l_risk = 0.02: the value of the earlier runs, where the risk
# cost at 8 m/s and the calibrated mean g (0.092) is 37% of the task reward per step (05 prints it), enough to
# slow the agent, not enough to stop it learning (3.2-7.3x the random policy's distance);
# 0.01 is the sensitivity check. The pure speed penalty (constant g = the calibrated mean g) at
# 0.01, 0.02, 0.04 and the baseline (0) map its dose-response.
conditions:
  - {name: baseline, role: control}
  - {name: uncertainty_aware, l_risk: 0.02, risk: {estimator: mc_dropout, params: {p: 0.3, N: 20}}, role: treatment}
  - {name: constant, l_risk: 0.02, risk: {estimator: constant}, role: dose}
  - {name: untrained, l_risk: 0.02, risk: {estimator: untrained}, role: placebo}
  - {name: oracle, l_risk: 0.02, risk: {estimator: oracle, params: {ttc_scale: 1.0}}, role: positive_control}
  - {name: uncertainty_aware_low, l_risk: 0.01, risk: {estimator: mc_dropout, params: {p: 0.3, N: 20}}, role: treatment}
  - {name: constant_low, l_risk: 0.01, risk: {estimator: constant}, role: dose}
  - {name: constant_high, l_risk: 0.04, risk: {estimator: constant}, role: dose}
results:
  n_boot: 10000
  protocol: exploratory       # the first study's analysis (no pre-registration): its figures byte for byte
  # the primary comparison, fixed before the runs: mean collision speed, all of training
  primary_treatment: uncertainty_aware
  primary_controls: [constant, baseline]
