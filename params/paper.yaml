# The second edition of the study (issue 19; make paper): figures/ and results/paper/, only from a
# committed work tree. Its pre-registration (figures/prereg.md, python -m uarl.analysis.prereg) is
# generated from this file and committed before its first run: 05 trains no run of it before
# (prereg.required). The first study: params/v1.yaml.
# Paper scale. Only values that differ from the defaults in uarl/config.py.
publish: true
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
  # the image-based signals: the defaults, MC dropout in fewer operations and a single-pass density on the RL encoder's features (issue 18)
  signals:
    - {estimator: mc_dropout}
    - {estimator: mc_dropout_fast, params: {compile: true, dtype: bfloat16}}   # MC dropout in fewer operations, bf16 (as 04 measured it, on any machine), compiled (issue 18)
    - {estimator: mc_dropout_last}
    - {estimator: ensemble}
    - {estimator: untrained}
    - {estimator: mahalanobis}
  signal_draws: 5             # every MC signal drawn 5 times: the AUROC's draw-to-draw spread, and fast vs the paper's MC over draws (issue 18)
  # 06 drives the final models of these runs only (their models must be built here)
  policy_conditions: [baseline, uncertainty_aware]
  policy_seeds: [0, 1, 2]
algo:
  encoder_compile: false       # EDITION2_NUMERICS (uarl.config): this profile's numerics, not the
  encoder_dtype: float32       # defaults' fast path (bf16, compiled; issue 18)
  # AGENT: the tuning's choice (results/tuning/chosen.yaml: round3/ddpg_v1_60k by RULE.md), the first
  # study's DDPG at 3x its transitions; it does not meet the competence goal (README, issue 18)
  buffer_size: 60000          # = total_steps: the buffer keeps all of training
  learning_starts: 3000
run:
  risk_schedule: episode       # EDITION2_NUMERICS
  total_steps: 60000
  checkpoint_every: 10000
  seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]      # every condition; the primary pair and the positive control more (below)
  random_episodes_per_map: 25
  eval_episodes_per_map: 10   # deployment: each final policy on the fixed evaluation episodes (uarl.rl.competence)
  common_random_numbers: true # paired runs share every random stream (uarl.rl.crn)
# DOSES, from the pilot (results/pilot/doses_summary.md; python -m uarl.rl.pilot summary doses): every
# constant's g = the aware agent's on-policy mean g, 0.0738 (3 seeds, sd 0.0018); the oracle's gain
# rescaled from 3.75 (on-policy g 0.0903) to that g: 3.06.
# SEEDS of the primary pair and the positive control: 40, at least what the pilot's paired spread
# (floored at the first study's 0.158) needs for both tests (uarl.analysis.prereg: 33 and 39).
conditions:
  - {name: baseline, role: control}
  - {name: uncertainty_aware, l_risk: 0.02, risk: {estimator: mc_dropout, params: {p: 0.3, N: 20}}, role: treatment,
     seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28, 29, 30, 31, 32, 33, 34, 35, 36, 37, 38, 39]}
  - {name: constant, l_risk: 0.02, risk: {estimator: constant, params: {g: 0.0738}}, role: dose,
     seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28, 29, 30, 31, 32, 33, 34, 35, 36, 37, 38, 39]}
  - {name: oracle, l_risk: 0.02, risk: {estimator: oracle, params: {gain: 3.06}}, role: positive_control,
     seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28, 29, 30, 31, 32, 33, 34, 35, 36, 37, 38, 39]}
  - {name: constant_quarter, l_risk: 0.005, risk: {estimator: constant, params: {g: 0.0738}}, role: dose}
  - {name: constant_half, l_risk: 0.01, risk: {estimator: constant, params: {g: 0.0738}}, role: dose}
  - {name: constant_double, l_risk: 0.04, risk: {estimator: constant, params: {g: 0.0738}}, role: dose}
  - {name: constant_quadruple, l_risk: 0.08, risk: {estimator: constant, params: {g: 0.0738}}, role: dose}
results:
  n_boot: 10000
  primary_treatment: uncertainty_aware
  primary_controls: [constant, baseline]
prereg:
  required: true
  secondary: [[oracle, constant], [uncertainty_aware, baseline], [oracle, baseline]]
  pilot_sd_log_ratio: 0.158
  ms_per_transition: 12.0      # the pilot's constant and oracle runs (Intel Xeon, 2 runs at a time): 11.3-13.9
  ms_per_transition_il: 25.4   # the pilot's aware runs (same machine): 24.9-26.3
  parallel_runs: 2
  notes:
    - "Agent: results/tuning/chosen.yaml (round3/ddpg_v1_60k by results/tuning/RULE.md): DDPG on the frozen IL features, 60,000 transitions; it does not meet issue 18's competence goal (pooled limit rate on the training maps 0.24 / 0.46), so the competence gate will fail most runs: they are reported, never dropped"
    - "Doses from the pilot results/pilot/rounds/doses.yaml (seeds 200-202, 60,000 transitions, without common random numbers): aware on-policy mean g 0.0738 (sd 0.0018) -> every constant's g; oracle on-policy g 0.0903 at gain 3.75 -> gain 3.06 (its g is linear in the gain)"
    - "Spread: the pilot's paired sd of log(aware / constant) 0.079 (3 seeds) is below the first study's 0.158; the seeds are planned for 0.158"
    - "The pilot ran without common random numbers (added after it): its doses do not depend on them"
