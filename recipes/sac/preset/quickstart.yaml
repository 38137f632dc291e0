# @package _global_
# Short SAC runs to check the whole loop: about half a minute each on a CPU (a dense run about a minute). Far too
# short to learn the task. recipes/quickstart.py runs the first steps of preset=cpu instead (the comparison's).
preset: quickstart
env:
  horizon: 100
collector:
  frames_per_batch: 500
  total_frames: 4000
  init_random_frames: 1000
replay_buffer:
  size: 10000
  save_in_checkpoint: false
optim:
  batch_size: 64
network:
  hidden_sizes: [64, 64]
eval:
  every: 1000
  episodes: 3
logger:
  experiment: quickstart
  epoch_frames: 500
  log_every: 500
