# The second edition's second algorithm (issue 19, item 6): the primary pair, the positive control and
# a short dose-response with SAC, the other algorithm of the tuning (round 2's sac_60k: tied with DDPG's
# # score at 60,000 transitions); results/paper_sac/ only from a committed work tree. DRAFT until its
# pre-registration (results/paper_sac/figures/prereg.md, python -m uarl.analysis.prereg --profile paper_sac)
# is committed: 05 trains no run of it before (prereg.required).
# Paper scale. Only values that differ from the defaults in uarl/config.py.
publish: true
figures_dir: results/paper_sac/figures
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
  # AGENT: round 2's sac_60k (results/tuning/rounds/round2.yaml), the same scenario, reward and length
  name: sac
  learning_rate: 3.0e-4
  previous_action: true
  buffer_size: 60000          # = total_steps: the buffer keeps all of training
  learning_starts: 3000
run:
  risk_schedule: episode       # EDITION2_NUMERICS
  total_steps: 60000
  checkpoint_every: 10000
  seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]      # every condition (>= 10 paired seeds)
  random_episodes_per_map: 25
  eval_episodes_per_map: 10   # deployment: each final policy on the fixed evaluation episodes (uarl.rl.competence)
  common_random_numbers: true # paired runs share every random stream (uarl.rl.crn); its pilot runs with them too
# DOSES: placeholders until this algorithm's own pilot (results/pilot/rounds/doses_sac.yaml) measures them on
# the agent's own states: constant g = the aware agent's on-policy mean g (the first study's: 6.1% below 0.0919 -> 0.0863);
# the oracle's gain such that its on-policy mean g is the constant's (the first study's 0.023 -> x3.75).
# SEEDS of the primary pair and the positive control: the pilot's paired spread decides (uarl.analysis.prereg).
conditions:
  - {name: baseline, role: control}
  - {name: uncertainty_aware, l_risk: 0.02, risk: {estimator: mc_dropout, params: {p: 0.3, N: 20}}, role: treatment}
  - {name: constant, l_risk: 0.02, risk: {estimator: constant, params: {g: 0.0863}}, role: dose}
  - {name: oracle, l_risk: 0.02, risk: {estimator: oracle, params: {gain: 3.75}}, role: positive_control}
  - {name: constant_half, l_risk: 0.01, risk: {estimator: constant, params: {g: 0.0863}}, role: dose}
  - {name: constant_double, l_risk: 0.04, risk: {estimator: constant, params: {g: 0.0863}}, role: dose}
results:
  n_boot: 10000
  primary_treatment: uncertainty_aware
  primary_controls: [constant, baseline]
prereg:
  required: true
  secondary: [[oracle, constant], [uncertainty_aware, baseline]]
  notes:
    - "DRAFT: doses, seeds and the agent are set from the tuning (results/tuning) and the pilot (results/pilot) before this protocol is committed"
