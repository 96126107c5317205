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
