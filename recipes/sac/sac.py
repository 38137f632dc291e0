"""SAC with one of the three rewards of the paper's comparison (Sec. IV-B), TorchRL sota style.

    python recipes/sac/sac.py preset=smoke reward=distance logger.runs_dir=/tmp/runs
    python recipes/sac/sac.py reward=dense                       # the documented learned reward, preset=cpu
    python recipes/sac/sac.py reward=dense reward.precision=bfloat16  # one field changed
    python recipes/sac/sac.py -m task=lap_joint reward=dense,distance,sparse seed=0,1,2

The script reads top to bottom: config checks, run directory, seeding, envs, agent, loss, buffer,
logger, resume, what the loop records, collector, then the loop (collect -> store -> update -> log ->
evaluate -> checkpoint). The factories live in ``tvr_rl.rl`` and take explicit arguments; only this
script reads the config (its keys: ``tvr_rl.rl.config.SACConfig``). Killing the run and rerunning the same
command continues from the last checkpoint (``checkpoint.resume=true``; ``tvr_rl.rl.resume``); the statistics of ``train.csv`` rows, the
phase timers and the progress bar are in ``tvr_rl.rl.statistics``; ``tvr_rl.rl.RunRecorder`` runs
the evaluations and writes the metric rows, the checkpoints and ``metrics/timing.json``. See
docs/recipes.md.
"""

from __future__ import annotations

import random
import shutil
import sys
from functools import partial
from pathlib import Path

import hydra
import numpy as np
import torch
from hydra.utils import to_absolute_path
from omegaconf import DictConfig, OmegaConf

from tvr_rl.diagnostics import apply_diagnostic
from tvr_rl.io import DiskFullError, disk_full, is_disk_full
from tvr_rl.logging import MetricLogger, run_directory
from tvr_rl.rewards import RewardSpec
from tvr_rl.rl import (
    EVAL_METRICS,
    LoopProgress,
    PhaseTimers,
    RunRecorder,
    TrainingWindow,
    environment_factory,
    evaluation_seeds,
    make_batched_reward,
    make_collector,
    make_environment,
    make_loss_module,
    make_optimizers,
    make_replay_buffer,
    make_sac_agent,
    open_run,
    restore_run,
    sac_update,
    training_env_seed,
)
from tvr_rl.rl.config import register_config, upgrade_config, validate

PHASES = ("collect", "train", "eval", "checkpoint")
TRAIN_COLUMNS = (
    "env_steps epoch updates episodes loss_actor loss_qvalue loss_alpha alpha entropy reward_mean env_reward_mean "
    "success_frac episode_return fps updates_per_s time_s time_collect_s time_train_s time_eval_s time_checkpoint_s"
).split()  # the statistics of tvr_rl.rl.TrainingWindow.row and PhaseTimers.columns, placed by LoopCounters.row
EVAL_COLUMNS = ["env_steps", "epoch", "updates", *EVAL_METRICS, "episodes", "time_s"]
STOCHASTIC_COLUMNS = [f"{key}_stochastic" for key in EVAL_METRICS]  # eval.stochastic=true: the sampled policy's
# Keys whose change between a run and its resumption is harmless (extending a run is allowed).
RESUMABLE_CHANGES = set(
    "collector.total_frames collector.backend collector.num_workers collector.reward_mode logger.backend logger.wandb "
    "logger.runs_dir logger.progress_bar checkpoint.resume checkpoint.keep device optim.num_threads reward.model "
    "eval.learned_return".split()
    # collector.reward_mode: the same numbers, computed elsewhere; eval.learned_return: only eval.csv's return column
)
register_config()


def _make_envs(cfg: DictConfig, reward: RewardSpec, diagnostic):
    """The training env's factory, the evaluation env, the batched reward (``collector.reward_mode=batched``: the
    envs keep the model's images, the learned reward labels each collected batch; else None), and whether the
    evaluation scores the learned return."""
    batched = reward.kind == "dense" and cfg.collector.reward_mode == "batched"
    hook = None if diagnostic is None else partial(apply_diagnostic, spec=diagnostic, task=cfg.task)
    settings = dict(
        image_size=cfg.env.image_size, horizon=cfg.env.horizon, terminate_on_success=cfg.env.terminate_on_success
    )
    train_env_fn = environment_factory(
        cfg.task,
        reward,
        reward_mode=cfg.collector.reward_mode,
        num_envs=cfg.env.num_envs,
        device="cpu" if batched else cfg.device,
        hook=None if batched else hook,
        **settings,
    )
    # the evaluation scores the ground truth (success, progress_gt); the learned reward's own return only when asked
    # (eval.learned_return=true): otherwise the eval env renders no images, the same episodes at a distance run's cost
    learned_return = reward.kind != "dense" or cfg.eval.learned_return
    eval_reward = reward if learned_return else RewardSpec(kind="env")  # its return is not recorded
    eval_options = {**train_env_fn.keywords, "num_envs": 1} if learned_return else settings
    eval_env = make_environment(cfg.task, eval_reward, **eval_options)
    batched_reward = make_batched_reward(cfg.task, reward, device=cfg.device, hook=hook) if batched else None
    return train_env_fn, eval_env, batched_reward, learned_return


def make_envs(cfg: DictConfig, reward: RewardSpec, diagnostic):
    """:func:`_make_envs`, before the run folder exists: a reward model that does not fit the task or the camera is
    one line, exit 2, with the job folder Hydra made for this launch removed."""
    try:
        return _make_envs(cfg, reward, diagnostic)
    except ValueError as err:
        remove_job_folder(cfg)
        refuse(str(err))


def make_agent(cfg: DictConfig, eval_env, device: torch.device):
    """The actor, the SAC loss with its target updater, and the optimizers, from the config's network and optim."""
    actor, qvalue = make_sac_agent(
        eval_env.observation_spec["observation"].shape[-1],
        eval_env.action_spec,
        hidden_sizes=cfg.network.hidden_sizes,
        activation=cfg.network.activation,
        device=device,
    )
    loss_module, target_updater = make_loss_module(
        actor,
        qvalue,
        eval_env.action_spec,
        gamma=cfg.optim.gamma,
        alpha_init=cfg.optim.alpha_init,
        fixed_alpha=cfg.optim.fixed_alpha,
        target_entropy=cfg.optim.target_entropy,
        loss_function=cfg.optim.loss_function,
        target_update=cfg.optim.target_update,
        tau=cfg.optim.tau,
        hard_update_interval=cfg.optim.hard_update_interval,
    )
    optimizers = make_optimizers(loss_module, lr=cfg.optim.lr, weight_decay=cfg.optim.weight_decay)
    return actor, loss_module, target_updater, optimizers


@hydra.main(config_path=".", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> None:
    """One run of ``cfg`` (:func:`run`); a full disk is one line, exit 2 (the kept checkpoints stay intact)."""
    try:
        run(cfg)
    except (OSError, RuntimeError) as err:
        if not is_disk_full(err):
            raise
        where = getattr(err, "filename", None) or to_absolute_path(cfg.logger.runs_dir)
        full = err if isinstance(err, DiskFullError) else disk_full(where, "the run's files")
        refuse(f"{full.filename}: {full.strerror}")


def run(cfg: DictConfig) -> None:
    try:
        reward, diagnostic = validate(cfg, to_absolute_path)  # every check before anything is written
    except (ValueError, FileNotFoundError) as err:
        refuse(str(err))
    torch.set_num_threads(cfg.optim.num_threads)
    device = torch.device(cfg.device)

    # ---- seeding, once: python, numpy, torch here; the training env's resets via the collector below
    random.seed(cfg.seed)
    np.random.seed(cfg.seed)
    torch.manual_seed(cfg.seed)

    # ---- envs (the training env is built by the collector, in this process or in workers), before the run folder:
    # a reward model that does not fit the task or the camera is refused with nothing written
    train_env_fn, eval_env, batched_reward, learned_return = make_envs(cfg, reward, diagnostic)

    # ---- run directory <runs_dir>/<experiment>/<task>/<reward.name>/seed_<k>/; rerunning the command continues it
    run_dir = run_directory(
        to_absolute_path(cfg.logger.runs_dir), cfg.logger.experiment, cfg.task, reward.name, cfg.seed
    )
    resolved = OmegaConf.to_container(cfg, resolve=True)
    total_frames = cfg.collector.total_frames
    try:
        start = open_run(
            run_dir,
            resolved,
            resume=cfg.checkpoint.resume,
            resumable=RESUMABLE_CHANGES,
            total_frames=total_frames,
            upgrade=upgrade_config,  # runs recorded with the older, flat reward keys
        )
    except (ValueError, FileExistsError, RuntimeError) as err:  # another launch's run, or one of other values
        refuse(str(err))
    if start.complete:  # a finished run whose checkpoints are gone (a fresh clone of committed run metrics): keep it
        eval_env.close()
        return

    # ---- agent, loss, optimizers
    actor, loss_module, target_updater, optimizers = make_agent(cfg, eval_env, device)

    # ---- replay buffer (observation-only transitions: images were dropped inside the env)
    replay_buffer = make_replay_buffer(
        buffer_size=cfg.replay_buffer.size,
        batch_size=cfg.optim.batch_size,
        storage=cfg.replay_buffer.storage,
        scratch_dir=cfg.replay_buffer.scratch_dir or run_dir / "replay_buffer",
        prefetch=cfg.replay_buffer.prefetch,
        device=cfg.device,
    )
    saved_buffer = replay_buffer if cfg.replay_buffer.save_in_checkpoint else None

    # ---- logger: metrics/train.csv and metrics/eval.csv (+ wandb / TensorBoard mirror)
    name = f"{cfg.logger.experiment}/{cfg.task}/{reward.name}"
    logger = MetricLogger(
        run_dir,
        {"train": TRAIN_COLUMNS, "eval": EVAL_COLUMNS + (STOCHASTIC_COLUMNS if cfg.eval.stochastic else [])},
        backend=cfg.logger.backend,
        wandb_options=dict(
            project=cfg.logger.wandb.project,
            mode=cfg.logger.wandb.mode,
            config=resolved,
            name=f"{name}/seed_{cfg.seed}",
            group=name,
        ),
    )

    # ---- resume: restore everything the checkpoint holds; drop metric rows written after it
    modules = {"loss": loss_module}
    counters = restore_run(start.checkpoint, logger, modules=modules, optimizers=optimizers, replay_buffer=saved_buffer)
    # after a resume: fresh training episodes, from a seed no eval episode uses
    resumed_seed = training_env_seed(cfg.seed, counters.env_steps, cfg.eval.seed_offset)
    train_env_seed = cfg.seed if start.checkpoint is None else resumed_seed

    # ---- what the loop records: evaluations (fixed seeds, whole episodes), metric rows, checkpoints, timing.json
    timers = PhaseTimers(*PHASES, elapsed_s=counters.elapsed_s)
    progress = LoopProgress(total_frames, initial=counters.env_steps, enabled=cfg.logger.progress_bar)
    recorder = RunRecorder(run_dir, logger, counters, timers, progress, epoch_frames=cfg.logger.epoch_frames)
    # collector.reward_mode=batched: the learned reward labels the eval episodes too (with eval.learned_return=true)
    relabel = batched_reward.transform if batched_reward and learned_return else None
    evaluation = dict(
        seeds=evaluation_seeds(cfg.eval.episodes, cfg.eval.seed_offset),
        max_steps=cfg.env.horizon,
        stochastic_seed=cfg.seed if cfg.eval.stochastic else None,
        score_return=learned_return,
    )
    training_state = dict(modules=modules, optimizers=optimizers, replay_buffer=saved_buffer, keep=cfg.checkpoint.keep)
    checkpoint_every = cfg.checkpoint.every or cfg.eval.every

    if counters.env_steps == 0 and cfg.eval.at_start and counters.last_eval < 0:
        recorder.evaluate(eval_env, actor, relabel=relabel, **evaluation)
    if counters.env_steps >= total_frames:
        recorder.nothing_to_do(total_frames)
        return

    # ---- collector: the rest of the run's frames; random actions until init_random_frames
    collector = make_collector(
        train_env_fn,
        actor,
        frames_per_batch=cfg.collector.frames_per_batch,
        total_frames=total_frames - counters.env_steps,
        init_random_frames=max(0, cfg.collector.init_random_frames - counters.env_steps),
        backend=cfg.collector.backend,
        num_workers=cfg.collector.num_workers,
        device=cfg.device,
        seed=train_env_seed,  # at construction: the collector's first reset is seeded too (same seed, same run)
    )

    # ---- the loop: collect -> store -> update -> log -> evaluate -> checkpoint
    window = TrainingWindow()
    timers.start("collect")
    for data in collector:
        if batched_reward is not None:
            data = batched_reward(data)  # [..., T]: the learned reward of the whole batch, images dropped
        timers.stop("collect")
        data = data.reshape(-1).exclude("loc", "scale", "collector")
        counters.env_steps += data.numel()
        replay_buffer.extend(data)

        with timers.time("train"):  # utd_ratio updates per env step once the random warm-up is over
            if counters.env_steps >= cfg.collector.init_random_frames:
                n_updates = counters.updates_due(data.numel(), cfg.optim.utd_ratio)
                for _ in range(n_updates):
                    batch = replay_buffer.sample().to(device)
                    window.add_update(sac_update(loss_module, optimizers, target_updater, batch))
                counters.updates += n_updates
                collector.update_policy_weights_()

        counters.episodes += window.add_batch(data)
        progress.collected(data.numel(), window.fps())
        if counters.env_steps - counters.last_log >= cfg.logger.log_every:
            recorder.log_train(window)

        finished = counters.env_steps >= total_frames
        if counters.due(counters.last_eval, cfg.eval.every) or finished:
            recorder.evaluate(eval_env, actor, relabel=relabel, **evaluation)
        if counters.due(counters.last_checkpoint, checkpoint_every) or finished:
            recorder.checkpoint(**training_state)
        timers.start("collect")

    collector.shutdown()
    eval_env.close()
    compiled = (
        {"reward_compile_s": batched_reward.transform.compile_seconds} if batched_reward and reward.compile else {}
    )
    recorder.finish(compiled)  # closes the bar and the logger; metrics/timing.json; "done: ..."


def refuse(message: str) -> None:
    """A bad value: one line on stderr, exit status 2, nothing written."""
    print(f"sac.py: error: {message}", file=sys.stderr)
    raise SystemExit(2)


def remove_job_folder(cfg: DictConfig) -> None:
    """Remove the job folder Hydra made for this launch (``<run>/hydra``) when its run folder holds nothing else, and
    the folders above it this launch left empty, up to ``logger.runs_dir``: a refused launch leaves nothing."""
    from hydra.core.hydra_config import HydraConfig

    job = Path(HydraConfig.get().runtime.output_dir).resolve()
    if job.name != "hydra" or [p.name for p in job.parent.iterdir()] != ["hydra"]:
        return
    shutil.rmtree(job, ignore_errors=True)
    root, folder = Path(to_absolute_path(cfg.logger.runs_dir)).resolve(), job.parent
    while folder != root and root in folder.parents and not any(folder.iterdir()):
        folder.rmdir()
        folder = folder.parent


def check_overrides(argv: list[str]) -> None:
    """Compose and validate the config of a single run's command line before Hydra does, so that a key it does not
    declare, a value of the wrong type or a bad value is one line (the key, the value, the fix) instead of Hydra's
    report, and nothing is written. A sweep (``-m``) is composed by Hydra, job by job (``main`` refuses the same way)."""
    from hydra import compose, initialize_config_dir
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    if any(arg in ("-m", "--multirun") or arg.startswith("-") for arg in argv):
        return
    overrides = [arg for arg in argv if not arg.startswith("hydra.") and not arg.startswith("hydra/")]
    try:
        with initialize_config_dir(config_dir=str(Path(__file__).resolve().parent), version_base="1.3"):
            cfg = compose(config_name="config", overrides=overrides)
    except (HydraException, OmegaConfBaseException) as err:
        cause = err.__cause__ or err
        lines = [line.strip() for line in str(cause).splitlines() if line.strip() and "HYDRA_FULL_ERROR" not in line]
        where = next((line for line in lines if line.startswith("full_key:")), "")
        said = "; ".join(line for line in lines[:2] if not line.startswith(("full_key:", "object_type=")))
        if "Available options" in said:  # a config group's option that does not exist: name the ones that do
            options = lines[2 : next((i for i, line in enumerate(lines) if line.startswith("Config search")), None)]
            said = f"{lines[0]}; the options are {', '.join(options)}"
        refuse(f"{said}{f' ({where})' if where else ''}; the keys and their types: tvr_rl/rl/config.py (SACConfig)")
    try:
        validate(cfg)  # the values, before Hydra writes its job folder (relative paths: this directory, as in the run)
    except (ValueError, FileNotFoundError) as err:
        refuse(str(err))


if __name__ == "__main__":
    check_overrides(sys.argv[1:])
    sys.exit(main())
