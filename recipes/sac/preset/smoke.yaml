# @package _global_
# Seconds on a CPU: exercises every part of the loop (collection, updates, eval, checkpoints); used by the tests.
preset: smoke
env:
  horizon: 50
collector:
  frames_per_batch: 50
  total_frames: 400
  init_random_frames: 100
replay_buffer:
  size: 10000
optim:
  batch_size: 32
network:
  hidden_sizes: [32, 32]
eval:
  every: 200
  episodes: 2
logger:
  experiment: smoke
  epoch_frames: 100
  log_every: 100
