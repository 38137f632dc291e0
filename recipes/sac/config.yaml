# SAC on one task with one reward: python recipes/sac/sac.py preset=smoke reward=distance
# Every knob is documented where it is declared; unknown keys fail (Hydra struct mode).
# Order: this file, then the chosen preset (preset/<name>.yaml), then the command line.
defaults:
  - _self_
  - preset: cpu          # smoke (seconds, for tests) | cpu (lap joint on a 2-core CPU) | paper (door, 500 epochs)

task: lap_joint          # lap_joint | door | any task in tvr_rl.envs.TASKS (docs/bring-your-own-env.md)
reward: distance         # dense (learned, needs reward_model) | distance (-gamma ||x - x_g||) | sparse (1 on success) | env (the task's own: door = robosuite's shaped) | pose_error (lap joint; a diagnostic ceiling, NOT a method: -10 x the ground-truth pose error, rotation included)
seed: 0                  # training seed: torch, numpy, random and the training env's resets (eval seeds are separate)
preset: cpu              # name of the preset in use (each preset file sets it; recorded in config.yaml)
experiment: default      # runs go to <runs_dir>/<experiment>/<task>/<reward>/seed_<seed>/
runs_dir: runs           # relative paths are relative to the directory the command ran in (no hydra.job.chdir)
reward_model: null       # checkpoint (file or folder) of `tvr-rl train`, required for reward=dense
reward_views: []         # reward=dense (ours): more models, each trained on another camera's demos, e.g. [{model: docs/results/models/door_birdview, novelty_weight: 0}]; the reward is the smallest p of all (the views must agree)
reward_views_reduce: null  # with reward_views (ours): null/min (the smallest p: every view must agree) | mean (their mean: views of different things, e.g. the arm's approach and the door alone)
reward_views_weights: null  # with reward_views_reduce=mean (ours): one weight per model, reward_model first (null: equal), e.g. [0.1,0.9]
reward_mode: batched     # reward=dense: batched (once per collected batch, images dropped after) | step (inside the env, every step)
novelty: null            # reward=dense: the novelty measure (ours): null/recon (reconstruction error) | demo (distance to the demo frames)
novelty_weight: null     # reward=dense: w of p - w * novelty (ours); null: 2 for models with recon_ref; 0: the paper's Eq. (1)
demo_weight: null        # reward=dense: v of the near-goal demo discount - v * clip(p,0,1) * demo novelty (ours); null/0: off
demo_mode: null          # reward=dense: how that discount applies (ours): null/subtract | scale (Eq. (1) x exp(-v * demo novelty))
demo_modality: null      # reward=dense: what that discount compares with the demos' frames (ours): null/images | pose (the lap joint's B pose)
progress_mode: null      # reward=dense: null/progress (the paper's: p of s_t+1, Eq. (1)) | delta (p_t+1 - p_t, potential-based shaping)
reward_scale: null       # reward=dense: multiplies the learned reward; null: 1
oracle_lateral: null     # a diagnostic, NOT a method (lap joint, reward=dense, batched): - w * min(||(x - x_g)_xy||, 20 mm) added to the learned reward (privileged state; measures what lateral resolution near the seat is worth); null/0: off
oracle_rotation: null    # a diagnostic, NOT a method (same conditions): - w * ||theta|| (B's rotation vector, radians) added to the learned reward; null/0: off
oracle_pose_error: null  # a diagnostic, NOT a method (same conditions): - w * (||x - x_g|| + 0.05 ||theta||) added to the learned reward (w=10: the pose_error reward, whole); null/0: off
oracle_progress: null    # a diagnostic, NOT a method (same conditions): Eq. (1) replaced by the ground-truth progress 1 - 10 (||x - x_g|| + 0.05 ||theta||) under the learned discounts (the pose_error ceiling with the learned parts put back); null/false: off
success_bonus: null      # any reward: + b on every transition into a successful state (ours; the sparse signal added); null/0: off
reward_precision: null   # reward=dense: null/float32 | bfloat16 (ours, for speed: the model under torch.autocast; 2-4x on CPUs with AMX/AVX-512 BF16, rewards within ~0.03)
demo_tolerance: null     # reward=dense: kappa of that discount: the demo distance is free up to kappa * demo_ref (ours); null: 1
logger: csv              # csv (always written) | wandb (CSV + wandb mirror) | tensorboard (CSV + event files)
progress_bar: auto       # a bar on stderr (env steps, fps, last eval's success, ETA): auto (on a terminal only) | true | false
resume: true             # true: an existing run with a checkpoint continues; false: an existing run is an error
device: cpu              # where the networks and the learned reward run (cpu | cuda)
num_threads: 1           # torch intra-op threads of this process (collector workers use 1)
epoch_frames: 1000       # what an "epoch" is: this many env steps (and utd_ratio x as many updates); logged as `epoch`
log_every: 1000          # env steps between rows of metrics/train.csv

wandb:
  project: tvr_rl        # wandb project of logger=wandb
  mode: auto             # auto (online if WANDB_API_KEY is set, else offline) | online | offline | disabled

env:
  image_size: 64         # camera side in pixels; the camera is on only for reward=dense (the model's resolution)
  horizon: 200           # control steps per episode; the end is `truncated`, so SAC bootstraps through it
  terminate_on_success: false  # end an episode (`terminated`) at its first successful step
  num_envs: 1            # > 1: a ParallelEnv of this many simulators inside each collector

collector:
  backend: single        # single (this process) | multisync | multiasync (TorchRL multi-process) | ray (pip install -e ".[ray]")
  num_workers: 2         # collector processes / Ray actors for the multi-* and ray backends
  frames_per_batch: 1000 # env steps per collected batch (all envs and workers together)
  total_frames: 100000   # env steps of the whole run; a multiple of frames_per_batch
  init_random_frames: 5000  # first env steps act uniformly at random; updates start after them

replay_buffer:
  size: 1000000          # transitions kept (FIFO); ~400 bytes each (images are never stored)
  storage: tensor        # tensor (RAM, LazyTensorStorage) | memmap (files, LazyMemmapStorage)
  scratch_dir: null      # memmap files' folder; null: <run_dir>/replay_buffer
  prefetch: null         # batches sampled ahead in a thread (null: off)
  save_in_checkpoint: true  # dump the buffer with each checkpoint (exact resume; costs disk and time)

optim:
  utd_ratio: 1.0         # gradient updates per env step (update-to-data ratio)
  batch_size: 256        # transitions per update
  lr: 3.0e-4             # Adam learning rate of actor, critics and temperature
  weight_decay: 0.0      # Adam weight decay of actor and critics
  gamma: 0.99            # discount
  loss_function: l2      # Q regression: l2 | l1 | smooth_l1
  target_update: soft    # soft (Polyak averaging with tau) | hard (copy every hard_update_interval updates)
  tau: 0.005             # soft target update rate per gradient update
  hard_update_interval: 1000  # updates between target copies for target_update=hard
  alpha_init: 1.0        # initial entropy temperature
  fixed_alpha: false     # true: keep alpha at alpha_init
  target_entropy: auto   # auto (-action_dim) or a number

network:
  hidden_sizes: [256, 256]  # hidden widths of the actor and of each of the two critics
  activation: relu       # relu | tanh | elu | silu

eval:
  every: 10000           # env steps between evaluations (a multiple of collector.frames_per_batch)
  episodes: 10           # episodes per evaluation, one whole episode at a time, deterministic policy
  seed_offset: 10000     # eval episode i resets with seed seed_offset + i (the same for every run, never a training seed)
  at_start: true         # also evaluate the untrained policy at env step 0
  stochastic: null       # true: also the stochastic policy (actions sampled as in training) on the same episodes:
                         #   eval.csv's <metric>_stochastic columns; torch's RNG is forked, so the run itself is unchanged
  learned_return: null   # reward=dense: true also scores the eval episodes with the learned reward (eval.csv's return; the eval
                         #   env renders the camera as training does); null/false: no images in evaluation, return is NaN
                         #   (success and progress_gt are the same numbers: the camera does not touch the physics)

checkpoint:
  every: null            # env steps between checkpoints; null: after every evaluation (and always at the end)
  keep: 2                # checkpoints kept on disk

hydra:
  job:
    chdir: false         # never change directory: relative paths mean what they say
  run:
    dir: ${runs_dir}/${experiment}/${task}/${reward}/seed_${seed}/hydra
  sweep:
    dir: ${runs_dir}/${experiment}
    subdir: ${task}/${reward}/seed_${seed}/hydra
