task: lap_joint
reward: sparse
seed: 1
preset: cpu
experiment: quickstart
runs_dir: /tmp/qs4/runs
reward_model: null
reward_views: []
reward_views_reduce: null
reward_views_weights: null
reward_mode: batched
novelty: null
novelty_weight: null
demo_weight: null
demo_mode: null
demo_modality: null
progress_mode: null
reward_scale: null
oracle_lateral: null
oracle_rotation: null
oracle_pose_error: null
oracle_progress: null
success_bonus: null
reward_precision: null
demo_tolerance: null
logger: csv
progress_bar: false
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
  total_frames: 15000
  init_random_frames: 5000
replay_buffer:
  size: 50000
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
  stochastic: null
  learned_return: null
checkpoint:
  every: null
  keep: 2
