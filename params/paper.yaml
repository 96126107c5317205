# Paper scale (make paper). Sizes chosen so that >= 10,000 pairs remain after balancing.
common:
  seed: 0
  maps: [track, large, oval]
  heldout_map: large
  image_size: 64

01_data:
  episodes_per_map: 40
  duration: 40.0
  workers: 0

02_imitation:
  width: 32
  max_epochs: 25
  patience: 5

03_mc_dropout:
  max_eval_samples: 2000
  max_val_samples: 1000

04_ddpg:
  seeds: [0, 1, 2]
  total_steps: 12000
  buffer_size: 12000
  learning_starts: 3000
  checkpoint_every: 4000
  random_episodes_per_map: 25
  workers: 0

05_results:
  n_boot: 10000
