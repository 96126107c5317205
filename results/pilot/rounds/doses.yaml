note: >
  The second edition's pilot (written 2026-12-16, before any pilot run): the tuned agent of
  params/paper.yaml under the aware condition, the constant at its placeholder dose and the oracle
  at its placeholder gain, on seeds 200-202 (disjoint from the study's 0-99 and the tuning's
  100-199). It measures (1) the aware agent's on-policy mean g, the dose the constant must match;
  (2) the oracle's on-policy mean g at gain 3.75, from which its gain is rescaled to that dose;
  (3) the paired spread of log(aware / constant) of the mean collision speed, from which the
  seeds of the primary pair and the positive control follow (uarl.analysis.prereg). It reads no
  risk condition's outcome for anything else; the protocol is committed after it, before the study.
profile: paper
seeds: [200, 201, 202]
conditions: [uncertainty_aware, constant, oracle]
# Pinned after the runs (2026-12-16), when params/paper.yaml took the pilot's doses and common random
# numbers: the conditions and the run options exactly as these runs were made (their identities).
overrides:
  run.common_random_numbers: false
  conditions:   # (the baseline only because the profile's results section names it; the pilot runs the three)
    - {name: baseline, role: control}
    - {name: uncertainty_aware, l_risk: 0.02, risk: {estimator: mc_dropout, params: {p: 0.3, N: 20}}, role: treatment}
    - {name: constant, l_risk: 0.02, risk: {estimator: constant, params: {g: 0.0863}}, role: dose}
    - {name: oracle, l_risk: 0.02, risk: {estimator: oracle, params: {gain: 3.75}}, role: positive_control}
