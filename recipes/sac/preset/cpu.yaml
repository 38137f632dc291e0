# @package _global_
# The lap-joint comparison on a 2-core CPU: 50 epochs of 1000 env steps, ~8 min per run alone on a core (dense is
# slower: it renders 64 px images and runs the encoder every step). Smaller networks than the paper's to fit the
# time; the nine runs (3 rewards x 3 seeds) take ~55 min with hydra/launcher=local (2 at a time).
preset: cpu
task: lap_joint
collector:
  frames_per_batch: 1000
  total_frames: 50000
  init_random_frames: 5000
replay_buffer:
  size: 50000
optim:
  batch_size: 128
network:
  hidden_sizes: [128, 128]
eval:
  every: 5000
  episodes: 10
logger:
  experiment: cpu_lap_joint
  epoch_frames: 1000
  log_every: 1000
