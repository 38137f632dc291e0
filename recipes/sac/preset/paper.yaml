# @package _global_
# The paper's door experiment (Sec. IV-B): SAC for 500 epochs, 3 seeds per reward. The paper does not define an
# epoch; here an epoch is 1000 env steps followed by 1000 gradient updates (utd_ratio 1, the rlkit convention
# robosuite's SAC benchmarks use), so 500 epochs = 500k env steps. Needs hours; run it on a cluster or a GPU.
preset: paper
task: door
env:
  image_size: 128
  horizon: 300
collector:
  frames_per_batch: 1000
  total_frames: 500000
  init_random_frames: 10000
replay_buffer:
  size: 1000000
optim:
  batch_size: 256
network:
  hidden_sizes: [256, 256]
eval:
  every: 10000
  episodes: 10
logger:
  experiment: paper_door
  epoch_frames: 1000
  log_every: 1000
