note: >
  The second algorithm's pilot (written 2026-12-16, before any of its runs): params/paper_sac.yaml's
  SAC agent under the aware condition, the constant at its placeholder dose and the oracle at its
  placeholder gain, on seeds 200-202. The same measurements as doses.yaml, on this agent's own
  states (its doses are its own; they are not carried over from DDPG's).
profile: paper_sac
seeds: [200, 201, 202]
conditions: [uncertainty_aware, constant, oracle]
