# Paper scale (make paper). Only values that differ from the defaults in uarl/config.py.
# Sizes: >= 10,000 pairs remain after balancing; IL at half width (CPU budget, see README).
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
  max_states: 1000
risk_study:
  episodes_per_map: 12
  n_boot: 500
ddpg:
  buffer_size: 12000
  learning_starts: 3000
run:
  total_steps: 12000
  seeds: [0, 1, 2]
  checkpoint_every: 4000
  random_episodes_per_map: 25
conditions:
  - {name: baseline}
  - {name: uncertainty_aware, l_risk: 0.02, risk: {estimator: mc_dropout, params: {p: 0.3, N: 20}}}
results:
  n_boot: 10000
