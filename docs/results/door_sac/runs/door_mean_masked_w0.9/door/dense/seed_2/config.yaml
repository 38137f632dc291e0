task: door
reward: dense
seed: 2
preset: cpu
experiment: door_mean_masked_w0.9
runs_dir: docs/results/door_sac/runs
reward_model: docs/results/models/door
reward_views:
- model: docs/results/models/door_masked
  novelty_weight: 0
reward_views_reduce: mean
reward_views_weights:
- 0.1
- 0.9
reward_mode: batched
novelty: null
novelty_weight: 0
demo_weight: null
demo_mode: null
demo_modality: null
progress_mode: null
reward_scale: null
success_bonus: null
reward_precision: null
demo_tolerance: null
logger: csv
progress_bar: auto
resume: true
device: cpu
num_threads: 1
epoch_frames: 1000
log_every: 1000
wandb:
  project: tvr_rl
  mode: auto
env:
  image_size: 64
  horizon: 200
  terminate_on_success: false
  num_envs: 1
collector:
  backend: single
  num_workers: 2
  frames_per_batch: 1000
  total_frames: 150000
  init_random_frames: 5000
replay_buffer:
  size: 30000
  storage: tensor
  scratch_dir: null
  prefetch: null
  save_in_checkpoint: true
optim:
  utd_ratio: 1.0
  batch_size: 128
  lr: 0.0003
  weight_decay: 0.0
  gamma: 0.99
  loss_function: l2
  target_update: soft
  tau: 0.005
  hard_update_interval: 1000
  alpha_init: 1.0
  fixed_alpha: false
  target_entropy: auto
network:
  hidden_sizes:
  - 128
  - 128
  activation: relu
eval:
  every: 5000
  episodes: 10
  seed_offset: 10000
  at_start: true
checkpoint:
  every: null
  keep: 2
