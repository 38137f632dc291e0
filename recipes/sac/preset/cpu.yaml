# @package _global_
# The lap-joint SAC runs on a 2-core CPU: 50 epochs of 1000 env steps. A run takes 6-11 min on a 2-core AMD EPYC,
# two at a time (distance ~6, dense ~7-11: it renders 64 px images and runs the encoder; metrics/timing.json of the
# committed cpu_rep7_f32 and cpu_rep8_walltime runs), more on a loaded machine. Smaller networks than the paper's.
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
