# Tiny scale: every notebook end to end in a few minutes on 2 cores (make smoke, make test).
common:
  seed: 0
  maps: [track, large, oval]
  heldout_map: large
  image_size: 64

01_data:
  episodes_per_map: 2
  duration: 20.0
  workers: 0

02_imitation:
  width: 32
  max_epochs: 2

03_mc_dropout:
  max_eval_samples: 200
  max_val_samples: 100

04_ddpg:
  seeds: [0]
  total_steps: 300
  learning_starts: 100
  buffer_size: 2000
  checkpoint_every: 1000
  random_episodes_per_map: 3

05_results:
  n_boot: 2000
