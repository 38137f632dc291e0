"""SAC with one of the three rewards of the paper's comparison (Sec. IV-B), TorchRL sota style.

    python recipes/sac/sac.py preset=smoke reward=distance runs_dir=/tmp/runs
    python recipes/sac/sac.py reward=dense reward_model=models/lap_joint          # preset=cpu
    python recipes/sac/sac.py -m task=lap_joint reward=dense,distance,sparse seed=0,1,2

The script reads top to bottom: config checks, run directory, seeding, env, agent, loss, buffer,
logger, resume, what the loop records, collector, then the loop (collect -> store -> update -> log ->
evaluate -> checkpoint). The factories live in ``tvr_rl.rl`` and take explicit arguments; only this
script reads the config. Killing the run and rerunning the same command continues from the last
checkpoint (``resume=true``; ``tvr_rl.rl.resume``); the statistics of ``train.csv`` rows, the
phase timers and the progress bar are in ``tvr_rl.rl.statistics``; ``tvr_rl.rl.RunRecorder`` runs
the evaluations and writes the metric rows, the checkpoints and ``metrics/timing.json``. See
docs/recipes.md.
"""

from __future__ import annotations

import random
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

import hydra
import numpy as np
import torch
from hydra.utils import to_absolute_path
from omegaconf import DictConfig, OmegaConf

from tvr_rl.envs import TASKS
from tvr_rl.logging import MetricLogger, run_directory
from tvr_rl.rewards.progress import PRECISIONS
from tvr_rl.rewards.transforms import REWARDS, VIEWS_REDUCE, check_success_bonus, check_view_weights
from tvr_rl.rl import (
    EVAL_METRICS,
    LoopProgress,
    PhaseTimers,
    RunRecorder,
    TrainingWindow,
    check_oracle_weight,
    check_reward_mode,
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

PHASES = ("collect", "train", "eval", "checkpoint")
TRAIN_COLUMNS = (
    "env_steps epoch updates episodes loss_actor loss_qvalue loss_alpha alpha entropy reward_mean env_reward_mean "
    "success_frac episode_return fps updates_per_s time_s time_collect_s time_train_s time_eval_s time_checkpoint_s"
).split()  # the statistics of tvr_rl.rl.TrainingWindow.row and PhaseTimers.columns, placed by LoopCounters.row
EVAL_COLUMNS = ["env_steps", "epoch", "updates", *EVAL_METRICS, "episodes", "time_s"]
STOCHASTIC_COLUMNS = [f"{key}_stochastic" for key in EVAL_METRICS]  # eval.stochastic=true: the sampled policy's
# Keys whose change between a run and its resumption is harmless (extending a run is allowed).
RESUMABLE_CHANGES = set(
    "collector.total_frames collector.backend collector.num_workers logger wandb resume device num_threads runs_dir "
    "reward_model checkpoint.keep reward_mode progress_bar eval.learned_return".split()
    # reward_mode: the same numbers, computed elsewhere; eval.learned_return: only eval.csv's return column
)


def _dotted_keys(node: dict, prefix: str = "") -> set[str]:
    out = set()
    for key, value in node.items():
        out.add(f"{prefix}{key}")
        if isinstance(value, dict):
            out |= _dotted_keys(value, f"{prefix}{key}.")
    return out


def check_known_keys(cfg: DictConfig) -> None:
    """Every key is one that config.yaml declares: ``+optim.learning_rate=0.1`` would add a key nothing reads."""
    known = _dotted_keys(OmegaConf.to_container(OmegaConf.load(Path(__file__).with_name("config.yaml"))))
    given = _dotted_keys({k: v for k, v in OmegaConf.to_container(cfg).items() if k != "hydra"})
    unknown = sorted(k for k in given - known if not any(k.startswith(f"{w}.") for w in ("wandb",)))
    if unknown:
        raise ValueError(
            f"unknown config keys {unknown}: nothing reads them (a '+' override adds a key); see recipes/sac/config.yaml "
            "for the keys and fix the spelling"
        )


def check_config(cfg: DictConfig) -> None:
    """Fail early, naming the bad value and the fix."""
    check_known_keys(cfg)
    if cfg.task not in TASKS:
        raise ValueError(f"task={cfg.task!r} is not a task; valid tasks: {sorted(TASKS)}")
    if cfg.reward not in REWARDS:
        raise ValueError(f"reward={cfg.reward!r} is not a reward; valid rewards: {list(REWARDS)}")
    check_reward_mode(cfg.reward_mode)
    if cfg.reward_precision not in (None, *PRECISIONS):
        raise ValueError(
            f"reward_precision={cfg.reward_precision!r} must be null (float32) or one of {list(PRECISIONS)}"
        )
    if cfg.progress_mode not in (None, "progress", "delta"):
        raise ValueError(f"progress_mode={cfg.progress_mode!r} must be null/progress (Eq. (1)) or delta (p_t+1 - p_t)")
    if cfg.reward_scale is not None and not cfg.reward_scale > 0:
        raise ValueError(f"reward_scale={cfg.reward_scale} must be > 0 (null: 1)")
    check_success_bonus(cfg.success_bonus)
    for name in ("oracle_lateral", "oracle_rotation", "oracle_pose_error"):
        if check_oracle_weight(cfg[name], name) and (
            cfg.reward != "dense" or cfg.reward_mode != "batched" or cfg.task != "lap_joint"
        ):
            raise ValueError(
                f"{name}={cfg[name]} is a diagnostic of the lap joint's learned reward: it needs task=lap_joint "
                f"reward=dense reward_mode=batched (got task={cfg.task} reward={cfg.reward} "
                f"reward_mode={cfg.reward_mode}); set {name}=null otherwise"
            )
    if cfg.eval.get("learned_return") not in (None, True, False):
        raise ValueError(
            f"eval.learned_return={cfg.eval.learned_return!r} must be true or false (true: eval episodes scored with the "
            "learned reward too, the camera on; null/false: ground truth only)"
        )
    if cfg.oracle_progress not in (None, True, False):
        raise ValueError(
            f"oracle_progress={cfg.oracle_progress!r} must be true or false (a diagnostic; null/false: off)"
        )
    if cfg.oracle_progress and (
        cfg.reward != "dense" or cfg.reward_mode != "batched" or cfg.task != "lap_joint" or cfg.reward_views
    ):
        raise ValueError(
            f"oracle_progress=true is a diagnostic of the lap joint's learned reward: it needs task=lap_joint "
            f"reward=dense reward_mode=batched and no reward_views (got task={cfg.task} reward={cfg.reward} "
            f"reward_mode={cfg.reward_mode}); set oracle_progress=false otherwise"
        )
    if cfg.progress_bar not in ("auto", True, False):
        raise ValueError(f"progress_bar={cfg.progress_bar!r} must be auto (on a terminal only), true or false")
    if cfg.reward == "dense":
        if not cfg.reward_model:
            raise ValueError(
                "reward=dense needs reward_model=<checkpoint of `tvr-rl train`>, e.g. reward_model=models/lap_joint"
            )
        if not Path(to_absolute_path(cfg.reward_model)).exists():
            raise FileNotFoundError(
                f"reward_model={cfg.reward_model} does not exist; train one with `tvr-rl train` or fix the path"
            )
    for view in cfg.reward_views or ():
        if cfg.reward != "dense":
            raise ValueError(f"reward_views go with reward=dense (more cameras' learned rewards), not {cfg.reward}")
        if not isinstance(view, Mapping) or not view.get("model"):
            raise ValueError(
                f"reward_views entries are {{model: <checkpoint>, novelty_weight: ...}}, got {view}; e.g. "
                "reward_views=[{model:docs/results/models/door_birdview,novelty_weight:0}]"
            )
        if not Path(to_absolute_path(view["model"])).exists():
            raise FileNotFoundError(
                f"reward_views model {view['model']} does not exist; train one with `tvr-rl train` or fix the path"
            )
    if cfg.reward_views_reduce not in (None, *VIEWS_REDUCE):
        raise ValueError(f"reward_views_reduce={cfg.reward_views_reduce!r} must be null/min or mean")
    if cfg.reward_views_reduce not in (None, "min") and not cfg.reward_views:
        raise ValueError(f"reward_views_reduce={cfg.reward_views_reduce} combines reward_views; give reward_views too")
    if cfg.get("reward_views_weights") is not None:
        weights = cfg.reward_views_weights
        if not isinstance(weights, Sequence) or isinstance(weights, str):
            raise ValueError(f"reward_views_weights={weights} must be a list, one weight per model, e.g. [0.1,0.9]")
        check_view_weights(list(weights), 1 + len(cfg.reward_views or ()), cfg.reward_views_reduce or "min")
    fpb = cfg.collector.frames_per_batch
    for key, value in (
        ("collector.total_frames", cfg.collector.total_frames),
        ("eval.every", cfg.eval.every),
        ("checkpoint.every", cfg.checkpoint.every or cfg.eval.every),
        ("log_every", cfg.log_every),
    ):
        if value < fpb or value % fpb:
            raise ValueError(f"{key}={value} must be a positive multiple of collector.frames_per_batch={fpb}")
    envs = cfg.env.num_envs * (cfg.collector.num_workers if cfg.collector.backend != "single" else 1)
    if not (0 <= cfg.seed and cfg.seed + envs <= cfg.eval.seed_offset):
        raise ValueError(
            f"seed={cfg.seed} must be in [0, eval.seed_offset - {envs}) so training resets never use eval seeds"
        )


def env_settings(cfg: DictConfig) -> dict:
    """The options of every task env: image size, horizon, whether an episode ends at its first success."""
    return dict(
        image_size=cfg.env.image_size, horizon=cfg.env.horizon, terminate_on_success=cfg.env.terminate_on_success
    )


def learned_reward_options(cfg: DictConfig) -> dict:
    """The options of the learned reward (``reward=dense``; the other rewards ignore them): the novelty discount and
    the near-goal demo discount (ours), Eq. (1) or its difference, a scale, the precision, and where the model runs.
    Keys a run's ``config.yaml`` predates are ``None`` (their defaults), so a tool can rebuild an older run's reward.
    """
    return dict(
        novelty_weight=cfg.get("novelty_weight"),
        novelty=cfg.get("novelty"),
        demo_weight=cfg.get("demo_weight"),
        demo_tolerance=cfg.get("demo_tolerance"),
        demo_mode=cfg.get("demo_mode"),
        demo_modality=cfg.get("demo_modality"),
        precision=cfg.get("reward_precision"),
        progress_mode=cfg.get("progress_mode"),
        reward_scale=cfg.get("reward_scale"),
        reward_views=[dict(view) for view in cfg.get("reward_views") or ()],
        views_reduce=cfg.get("reward_views_reduce"),
        views_weights=None if cfg.get("reward_views_weights") is None else list(cfg.reward_views_weights),
        device=cfg.get("device", "cpu"),
    )


@hydra.main(config_path=".", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> None:
    check_config(cfg)
    torch.set_num_threads(cfg.num_threads)
    device = torch.device(cfg.device)

    # ---- run directory <runs_dir>/<experiment>/<task>/<reward>/seed_<k>/; rerunning the command continues it
    run_dir = run_directory(to_absolute_path(cfg.runs_dir), cfg.experiment, cfg.task, cfg.reward, cfg.seed)
    resolved = OmegaConf.to_container(cfg, resolve=True)
    total_frames = cfg.collector.total_frames
    start = open_run(run_dir, resolved, resume=cfg.resume, resumable=RESUMABLE_CHANGES, total_frames=total_frames)
    if start.complete:  # a finished run whose checkpoints are gone (a fresh clone of committed run metrics): keep it
        return

    # ---- seeding, once: python, numpy, torch here; the training env's resets via the collector below
    random.seed(cfg.seed)
    np.random.seed(cfg.seed)
    torch.manual_seed(cfg.seed)

    # ---- envs: the training env is built by the collector (in this process or in workers)
    reward_model = to_absolute_path(cfg.reward_model) if cfg.reward_model else None
    dense = learned_reward_options(cfg)
    dense["reward_views"] = [{**view, "model": to_absolute_path(view["model"])} for view in dense["reward_views"]]
    env_options = dict(
        reward_model=reward_model,
        reward_mode=cfg.reward_mode,
        success_bonus=cfg.success_bonus,
        **env_settings(cfg),
        **dense,
    )
    train_env_fn = environment_factory(cfg.task, cfg.reward, num_envs=cfg.env.num_envs, **env_options)
    # the evaluation scores the ground truth (success, progress_gt); the learned reward's own return only when asked
    # (eval.learned_return=true): otherwise the eval env renders no images, the same episodes at a distance run's cost
    learned_return = cfg.reward != "dense" or bool(cfg.eval.get("learned_return"))
    eval_env = (
        make_environment(cfg.task, cfg.reward, num_envs=1, **env_options)
        if learned_return
        else make_environment(cfg.task, "env", num_envs=1, **env_settings(cfg))  # its return is not recorded
    )
    # reward_mode=batched: the envs keep the model's images, the learned reward labels each collected batch
    batched = cfg.reward == "dense" and cfg.reward_mode == "batched"
    batched_reward = (
        make_batched_reward(
            cfg.task,
            reward_model,
            success_bonus=cfg.success_bonus,
            oracle_lateral=cfg.oracle_lateral,
            oracle_rotation=cfg.oracle_rotation,
            oracle_pose_error=cfg.oracle_pose_error,
            oracle_progress=bool(cfg.oracle_progress),
            **dense,
        )
        if batched
        else None
    )

    # ---- agent, loss, target updates, optimizers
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
    name = f"{cfg.experiment}/{cfg.task}/{cfg.reward}"
    logger = MetricLogger(
        run_dir,
        {"train": TRAIN_COLUMNS, "eval": EVAL_COLUMNS + (STOCHASTIC_COLUMNS if cfg.eval.stochastic else [])},
        backend=cfg.logger,
        wandb_options=dict(
            project=cfg.wandb.project, mode=cfg.wandb.mode, config=resolved, name=f"{name}/seed_{cfg.seed}", group=name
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
    progress = LoopProgress(total_frames, initial=counters.env_steps, enabled=cfg.progress_bar)
    recorder = RunRecorder(run_dir, logger, counters, timers, progress, epoch_frames=cfg.epoch_frames)
    # reward_mode=batched: the learned reward labels the eval episodes too (with eval.learned_return=true)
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
        if counters.env_steps - counters.last_log >= cfg.log_every:
            recorder.log_train(window)

        finished = counters.env_steps >= total_frames
        if counters.due(counters.last_eval, cfg.eval.every) or finished:
            recorder.evaluate(eval_env, actor, relabel=relabel, **evaluation)
        if counters.due(counters.last_checkpoint, checkpoint_every) or finished:
            recorder.checkpoint(**training_state)
        timers.start("collect")

    collector.shutdown()
    eval_env.close()
    recorder.finish()  # closes the bar and the logger; metrics/timing.json; "done: ..."


if __name__ == "__main__":
    sys.exit(main())
