preset: cpu
task: lap_joint
seed: 106
device: cpu
reward:
  model: docs/results/models/lap_joint_seated
  novelty_weight: null
  novelty: recon
  demo_weight: 2.0
  demo_tolerance: 1.0
  demo_mode: subtract
  demo_modality: images
  name: dense
  kind: dense
  views: []
  reduce: min
  weights: null
  distance: l2
  precision: float32
  mode: progress
  scale: 1.0
  success_bonus: 0.0
  gamma: null
diagnostic: null
env:
  image_size: 64
  horizon: 200
  terminate_on_success: false
  num_envs: 1
collector:
  backend: single
  num_workers: 2
  frames_per_batch: 1000
  total_frames: 50000
  init_random_frames: 5000
  reward_mode: batched
replay_buffer:
  size: 50000
  storage: tensor
  scratch_dir: null
  prefetch: null
  save_in_checkpoint: true
network:
  hidden_sizes:
  - 128
  - 128
  activation: relu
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
  num_threads: 1
eval:
  every: 5000
  episodes: 30
  seed_offset: 20000
  at_start: true
  stochastic: false
  learned_return: false
checkpoint:
  every: null
  keep: 2
  resume: true
logger:
  backend: csv
  experiment: comparison
  runs_dir: /work/main/docs/results/lap_joint_sac/runs
  log_every: 1000
  epoch_frames: 1000
  progress_bar: false
  wandb:
    project: tvr_rl
    mode: auto
