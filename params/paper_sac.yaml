# The second edition's second algorithm (issue 19, item 6): the primary pair, the positive control and
# a short dose-response with SAC, the other algorithm of the tuning (round 2's sac_60k: tied with DDPG's
# score at 60,000 transitions); results/paper_sac/ only from a committed work tree. Its pre-registration
# (results/paper_sac/figures/prereg.md, python -m uarl.analysis.prereg --profile paper_sac) is generated
# from this file and committed before its first run: 05 trains no run of it before (prereg.required).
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
# DOSES, from this algorithm's own pilot (results/pilot/doses_sac_summary.md; python -m uarl.rl.pilot summary
# doses_sac): every constant's g = the aware SAC agent's on-policy mean g, 0.0722 (3 seeds, sd 0.0006); the
# oracle's gain rescaled from 3.75 (on-policy g 0.0889) to that g: 3.04.
# SEEDS: 10 per condition (issue 19, item 6: >= 10 paired seeds for the second algorithm), fixed in the draft
# before the pilot; the pre-registration states the resolution that buys (below the 33 / 39 the primary tests
# need at the first study's spread 0.158: this profile replicates the direction, DDPG's profile carries the power).
conditions:
  - {name: baseline, role: control}
  - {name: uncertainty_aware, l_risk: 0.02, risk: {estimator: mc_dropout, params: {p: 0.3, N: 20}}, role: treatment}
  - {name: constant, l_risk: 0.02, risk: {estimator: constant, params: {g: 0.0722}}, role: dose}
  - {name: oracle, l_risk: 0.02, risk: {estimator: oracle, params: {gain: 3.04}}, role: positive_control}
  - {name: constant_half, l_risk: 0.01, risk: {estimator: constant, params: {g: 0.0722}}, role: dose}
  - {name: constant_double, l_risk: 0.04, risk: {estimator: constant, params: {g: 0.0722}}, role: dose}
results:
  n_boot: 10000
  primary_treatment: uncertainty_aware
  primary_controls: [constant, baseline]
prereg:
  required: true
  secondary: [[oracle, constant], [uncertainty_aware, baseline]]
  pilot_sd_log_ratio: 0.158
  ms_per_transition: 11.6      # the pilot's constant and oracle runs (Intel Xeon, 2 runs at a time): 11.3-12.0 (AMD EPYC: 7.8-9.1)
  ms_per_transition_il: 25.4   # the pilot's aware runs (same machine): 25.1-25.6 (AMD EPYC: 18.5)
  parallel_runs: 2
  notes:
    - "Agent: round 2's sac_60k (results/tuning/rounds/round2.yaml; score 0.233, tied with ddpg_v1_60k, which results/tuning/RULE.md chose for the lead profile on the worst training map's off-road rate, 0.37 vs 0.43): SAC on the frozen IL features with the previous action in the observation; the competence gate is reported, no run dropped"
    - "Doses from the pilot results/pilot/rounds/doses_sac.yaml (seeds 200-202, 60,000 transitions, common random numbers): aware on-policy mean g 0.0722 (sd 0.0006) -> every constant's g; oracle on-policy g 0.0889 at gain 3.75 -> gain 3.04 (its g is linear in the gain)"
    - "Spread: the pilot's paired sd of log(aware / constant) 0.059 (3 seeds) is below the first study's 0.158; the resolution is stated for 0.158"
    - "Seeds: 10 per condition, set in the draft before the pilot (issue 19, item 6); the primary tests' power is DDPG's profile's (params/paper.yaml, 40 paired seeds), this one replicates with a second algorithm"
