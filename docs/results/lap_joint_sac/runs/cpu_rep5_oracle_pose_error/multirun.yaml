hydra:
  run:
    dir: ${runs_dir}/${experiment}/${task}/${reward}/seed_${seed}/hydra
  sweep:
    dir: ${runs_dir}/${experiment}
    subdir: ${task}/${reward}/seed_${seed}/hydra
  launcher:
    _target_: hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher
    n_jobs: 1
    backend: loky
    prefer: processes
    require: null
    verbose: 0
    timeout: null
    pre_dispatch: 2*n_jobs
    batch_size: auto
    temp_folder: null
    max_nbytes: null
    mmap_mode: r
  sweeper:
    _target_: hydra._internal.core_plugins.basic_sweeper.BasicSweeper
    max_batch_size: null
    params: null
  help:
    app_name: ${hydra.job.name}
    header: '${hydra.help.app_name} is powered by Hydra.

      '
    footer: 'Powered by Hydra (https://hydra.cc)

      Use --hydra-help to view Hydra specific help

      '
    template: '${hydra.help.header}

      == Configuration groups ==

      Compose your configuration from those groups (group=option)


      $APP_CONFIG_GROUPS


      == Config ==

      Override anything in the config (foo.bar=value)


      $CONFIG


      ${hydra.help.footer}

      '
  hydra_help:
    template: 'Hydra (${hydra.runtime.version})

      See https://hydra.cc for more info.


      == Flags ==

      $FLAGS_HELP


      == Configuration groups ==

      Compose your configuration from those groups (For example, append hydra/job_logging=disabled
      to command line)


      $HYDRA_CONFIG_GROUPS


      Use ''--cfg hydra'' to Show the Hydra config.

      '
    hydra_help: ???
  hydra_logging:
    version: 1
    formatters:
      simple:
        format: '[%(asctime)s][HYDRA] %(message)s'
    handlers:
      console:
        class: logging.StreamHandler
        formatter: simple
        stream: ext://sys.stdout
    root:
      level: INFO
      handlers:
      - console
    loggers:
      logging_example:
        level: DEBUG
    disable_existing_loggers: false
  job_logging:
    version: 1
    formatters:
      simple:
        format: '[%(asctime)s][%(name)s][%(levelname)s] - %(message)s'
    handlers:
      console:
        class: logging.StreamHandler
        formatter: simple
        stream: ext://sys.stdout
      file:
        class: logging.FileHandler
        formatter: simple
        filename: ${hydra.runtime.output_dir}/${hydra.job.name}.log
    root:
      level: INFO
      handlers:
      - console
      - file
    disable_existing_loggers: false
  env: {}
  mode: MULTIRUN
  searchpath: []
  callbacks: {}
  output_subdir: .hydra
  overrides:
    hydra:
    - hydra/launcher=local
    - hydra.launcher.n_jobs=1
    - hydra.mode=MULTIRUN
    task:
    - preset=cpu
    - experiment=cpu_rep5_oracle_pose_error
    - task=lap_joint
    - reward=dense
    - demo_weight=2
    - oracle_pose_error=10
    - eval.stochastic=true
    - eval.learned_return=true
    - reward_model=docs/results/models/lap_joint_seated
    - runs_dir=docs/results/lap_joint_sac/runs
    - progress_bar=false
    - resume=true
    - seed=20,22,24,26
  job:
    name: sac
    chdir: false
    override_dirname: demo_weight=2,eval.learned_return=true,eval.stochastic=true,experiment=cpu_rep5_oracle_pose_error,oracle_pose_error=10,preset=cpu,progress_bar=false,resume=true,reward=dense,reward_model=docs/results/models/lap_joint_seated,runs_dir=docs/results/lap_joint_sac/runs,seed=20,22,24,26,task=lap_joint
    id: ???
    num: ???
    config_name: config
    env_set: {}
    env_copy: []
    config:
      override_dirname:
        kv_sep: '='
        item_sep: ','
        exclude_keys: []
  runtime:
    version: 1.3.8
    version_base: '1.3'
    cwd: /work/wt_d
    config_sources:
    - path: hydra.conf
      schema: pkg
      provider: hydra
    - path: /work/wt_d/recipes/sac
      schema: file
      provider: main
    - path: ''
      schema: structured
      provider: schema
    output_dir: ???
    choices:
      preset: cpu
      hydra/env: default
      hydra/callbacks: null
      hydra/job_logging: default
      hydra/hydra_logging: default
      hydra/hydra_help: default
      hydra/help: default
      hydra/sweeper: basic
      hydra/launcher: local
      hydra/output: default
  verbose: false
task: lap_joint
reward: dense
seed: 0
preset: cpu
experiment: cpu_rep5_oracle_pose_error
runs_dir: docs/results/lap_joint_sac/runs
reward_model: docs/results/models/lap_joint_seated
reward_views: []
reward_views_reduce: null
reward_views_weights: null
reward_mode: batched
novelty: null
novelty_weight: null
demo_weight: 2
demo_mode: null
demo_modality: null
progress_mode: null
reward_scale: null
oracle_lateral: null
oracle_rotation: null
oracle_pose_error: 10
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
  total_frames: 50000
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
  stochastic: true
  learned_return: true
checkpoint:
  every: null
  keep: 2
