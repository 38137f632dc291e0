"""SAC with one of the three rewards of the paper's comparison (Sec. IV-B), TorchRL sota style.

    python recipes/sac/sac.py preset=smoke reward=distance runs_dir=/tmp/runs
    python recipes/sac/sac.py reward=dense reward_model=models/lap_joint          # preset=cpu
    python recipes/sac/sac.py -m task=lap_joint reward=dense,distance,sparse seed=0,1,2

The script reads top to bottom: config checks, run directory, seeding, env, agent, loss, buffer,
logger, resume, collector, then the loop (collect -> store -> update -> log -> evaluate ->
checkpoint). The factories live in ``tvr_rl.rl`` and take explicit arguments; only this script
reads the config. Killing the run and rerunning the same command continues from the last
checkpoint (``resume=true``). See docs/recipes.md.
"""

from __future__ import annotations

import json
import random
import sys
import time
from pathlib import Path

import hydra
import numpy as np
import torch
from hydra.utils import to_absolute_path
from omegaconf import DictConfig, OmegaConf

from tvr_rl.envs import TASKS
from tvr_rl.logging import MetricLogger, run_directory, write_meta
from tvr_rl.rewards.transforms import ENV_REWARD_KEY, REWARDS
from tvr_rl.rl import (
    EVAL_METRICS,
    check_reward_mode,
    environment_factory,
    evaluate,
    evaluation_seeds,
    latest_checkpoint,
    load_training_state,
    make_batched_reward,
    make_collector,
    make_environment,
    make_loss_module,
    make_optimizers,
    make_replay_buffer,
    make_sac_agent,
    sac_update,
    save_training_state,
)

TRAIN_COLUMNS = (
    "env_steps epoch updates episodes loss_actor loss_qvalue loss_alpha alpha entropy reward_mean env_reward_mean "
    "success_frac episode_return fps updates_per_s time_s time_collect_s time_train_s time_eval_s time_checkpoint_s"
).split()
EVAL_COLUMNS = ["env_steps", "epoch", "updates", *EVAL_METRICS, "episodes", "time_s"]
# Keys whose change between a run and its resumption is harmless (extending a run is allowed).
RESUMABLE_CHANGES = set(
    "collector.total_frames collector.backend collector.num_workers logger wandb resume device num_threads runs_dir "
    "reward_model checkpoint.keep reward_mode".split()  # reward_mode: the same numbers, computed elsewhere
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
    if cfg.reward == "dense":
        if not cfg.reward_model:
            raise ValueError(
                "reward=dense needs reward_model=<checkpoint of `tvr-rl train`>, e.g. reward_model=models/lap_joint"
            )
        if not Path(to_absolute_path(cfg.reward_model)).exists():
            raise FileNotFoundError(
                f"reward_model={cfg.reward_model} does not exist; train one with `tvr-rl train` or fix the path"
            )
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


def new_window() -> dict:
    """Accumulators of the training statistics between two rows of train.csv."""
    return {"frames": 0, "updates": 0, "t": time.perf_counter(), "losses": {}, "reward": 0.0, "env_reward": 0.0,
            "success": 0.0, "returns": []}  # fmt: skip


def config_changes(old: dict, new: dict, prefix: str = "") -> list[str]:
    """Dotted keys whose values differ between two resolved configs."""
    keys = sorted(set(old) | set(new))
    out = []
    for key in keys:
        name = f"{prefix}{key}"
        a, b = old.get(key), new.get(key)
        if key not in old and b is None:
            continue  # a key added since the run started, at its neutral default (null)
        if isinstance(a, dict) and isinstance(b, dict):
            out += config_changes(a, b, f"{name}.")
        elif a != b:
            out.append(name)
    return out


@hydra.main(config_path=".", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> None:
    check_config(cfg)
    torch.set_num_threads(cfg.num_threads)
    device = torch.device(cfg.device)

    # ---- run directory: <runs_dir>/<experiment>/<task>/<reward>/seed_<k>/
    run_dir = run_directory(to_absolute_path(cfg.runs_dir), cfg.experiment, cfg.task, cfg.reward, cfg.seed)
    run_dir.mkdir(parents=True, exist_ok=True)
    resolved = OmegaConf.to_container(cfg, resolve=True)
    ckpt_path = latest_checkpoint(run_dir / "checkpoints")
    if (run_dir / "config.yaml").is_file():
        if not cfg.resume:
            raise FileExistsError(
                f"{run_dir} already holds a run; pass resume=true to continue it, or another experiment="
            )
        old = OmegaConf.to_container(OmegaConf.load(run_dir / "config.yaml"))
        changed = [
            k
            for k in config_changes(old, resolved)
            if k not in RESUMABLE_CHANGES and k.split(".")[0] not in RESUMABLE_CHANGES
        ]
        if changed:
            raise ValueError(
                f"{run_dir} was started with other values of {changed}; rerun with the same values or another experiment="
            )
        finished = run_dir / "metrics" / "timing.json"
        if ckpt_path is None and finished.is_file():
            reached = int(json.loads(finished.read_text()).get("env_steps", 0))
            if reached >= cfg.collector.total_frames:
                # A finished run whose checkpoints are gone (a fresh clone of committed run metrics): keep it.
                print(f"complete: {run_dir} already reached {reached} env steps (metrics/timing.json); nothing to do")
                return
    OmegaConf.save(resolved, run_dir / "config.yaml")
    write_meta(run_dir, extra={"resumed_from": str(ckpt_path) if ckpt_path else None})
    reward_model = to_absolute_path(cfg.reward_model) if cfg.reward_model else None

    # ---- seeding, once: python, numpy, torch here; the training env's resets via the collector below
    random.seed(cfg.seed)
    np.random.seed(cfg.seed)
    torch.manual_seed(cfg.seed)

    # ---- envs: the training env is built by the collector (in this process or in workers)
    env_options = dict(
        reward_model=reward_model,
        novelty_weight=cfg.novelty_weight,
        novelty=cfg.novelty,
        demo_weight=cfg.demo_weight,
        demo_tolerance=cfg.demo_tolerance,
        demo_mode=cfg.demo_mode,
        reward_mode=cfg.reward_mode,
        image_size=cfg.env.image_size,
        horizon=cfg.env.horizon,
        terminate_on_success=cfg.env.terminate_on_success,
        device=cfg.device,
    )
    train_env_fn = environment_factory(cfg.task, cfg.reward, num_envs=cfg.env.num_envs, **env_options)
    eval_env = make_environment(cfg.task, cfg.reward, num_envs=1, **env_options)
    # reward_mode=batched: the envs keep the model's images, the learned reward labels each collected batch
    batched_reward = (
        make_batched_reward(cfg.task, reward_model, novelty_weight=cfg.novelty_weight, novelty=cfg.novelty,
                            demo_weight=cfg.demo_weight, demo_tolerance=cfg.demo_tolerance,
                            demo_mode=cfg.demo_mode, device=cfg.device)
        if cfg.reward == "dense" and cfg.reward_mode == "batched"
        else None
    )
    action_spec = eval_env.action_spec
    observation_dim = eval_env.observation_spec["observation"].shape[-1]

    # ---- agent, loss, target updates, optimizers
    actor, qvalue = make_sac_agent(
        observation_dim,
        action_spec,
        hidden_sizes=cfg.network.hidden_sizes,
        activation=cfg.network.activation,
        device=device,
    )
    loss_module, target_updater = make_loss_module(
        actor,
        qvalue,
        action_spec,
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

    # ---- logger: metrics/train.csv and metrics/eval.csv (+ wandb / TensorBoard mirror)
    logger = MetricLogger(
        run_dir,
        {"train": TRAIN_COLUMNS, "eval": EVAL_COLUMNS},
        backend=cfg.logger,
        wandb_options=dict(
            project=cfg.wandb.project,
            mode=cfg.wandb.mode,
            config=resolved,
            name=f"{cfg.experiment}/{cfg.task}/{cfg.reward}/seed_{cfg.seed}",
            group=f"{cfg.experiment}/{cfg.task}/{cfg.reward}",
        ),
    )

    # ---- resume: restore everything the checkpoint holds; drop metric rows written after it
    counters = {
        "env_steps": 0,
        "updates": 0,
        "episodes": 0,
        "last_eval": -1,
        "last_log": 0,
        "last_checkpoint": 0,
        "utd_debt": 0.0,
        "elapsed_s": 0.0,
    }
    train_env_seed = cfg.seed
    if ckpt_path is not None:
        payload = load_training_state(
            ckpt_path,
            modules={"loss": loss_module},
            optimizers=optimizers,
            replay_buffer=replay_buffer if cfg.replay_buffer.save_in_checkpoint else None,
        )
        counters.update(payload["counters"])
        # Fresh training episodes after a resume, from a seed of (seed, env_steps) that no eval seed can equal.
        train_env_seed = (
            cfg.eval.seed_offset
            + 2**20
            + int(np.random.SeedSequence([cfg.seed, counters["env_steps"]]).generate_state(1)[0] % 2**30)
        )
        dropped = logger.truncate(counters["env_steps"])
        print(
            f"resuming {run_dir} at env step {counters['env_steps']} ({ckpt_path.name}); dropped rows newer than it: {dropped}"
        )
    else:
        logger.truncate(-1)  # a run killed before its first checkpoint starts over

    eval_seeds = evaluation_seeds(cfg.eval.episodes, cfg.eval.seed_offset)
    checkpoint_every = cfg.checkpoint.every or cfg.eval.every
    timers = dict.fromkeys(("collect", "train", "eval", "checkpoint"), 0.0)
    loop_start = time.perf_counter() - counters["elapsed_s"]

    def elapsed() -> float:
        return time.perf_counter() - loop_start

    def run_evaluation() -> None:
        t0 = time.perf_counter()
        actor.eval()
        metrics = evaluate(
            eval_env, actor, seeds=eval_seeds, max_steps=cfg.env.horizon,
            relabel=batched_reward.transform if batched_reward else None,
        )
        actor.train()
        timers["eval"] += time.perf_counter() - t0
        steps = counters["env_steps"]
        logger.log(
            "eval",
            {
                "env_steps": steps,
                "epoch": steps / cfg.epoch_frames,
                "updates": counters["updates"],
                **metrics,
                "episodes": counters["episodes"],
                "time_s": elapsed(),
            },
        )
        counters["last_eval"] = steps
        print(
            f"[eval] env_steps={steps} success_rate={metrics['success_rate']:.2f} progress_gt_final={metrics['progress_gt_final']:.3f}"
        )

    def write_checkpoint() -> None:
        t0 = time.perf_counter()
        counters["elapsed_s"] = elapsed()
        counters["last_checkpoint"] = counters["env_steps"]
        save_training_state(
            run_dir / "checkpoints",
            counters=counters,
            modules={"loss": loss_module},
            optimizers=optimizers,
            replay_buffer=replay_buffer if cfg.replay_buffer.save_in_checkpoint else None,
            keep=cfg.checkpoint.keep,
        )
        timers["checkpoint"] += time.perf_counter() - t0

    total_frames = cfg.collector.total_frames
    if counters["env_steps"] == 0 and cfg.eval.at_start and counters["last_eval"] < 0:
        run_evaluation()
    if counters["env_steps"] >= total_frames:
        print(f"{run_dir} already reached collector.total_frames={total_frames}; nothing to do")
        logger.close()
        return

    # ---- collector: the rest of the run's frames; random actions until init_random_frames
    collector = make_collector(
        train_env_fn,
        actor,
        frames_per_batch=cfg.collector.frames_per_batch,
        total_frames=total_frames - counters["env_steps"],
        init_random_frames=max(0, cfg.collector.init_random_frames - counters["env_steps"]),
        backend=cfg.collector.backend,
        num_workers=cfg.collector.num_workers,
        device=cfg.device,
        seed=train_env_seed,  # at construction: the collector's first reset is seeded too (same seed, same run)
    )

    # ---- the loop
    window = new_window()
    t_collect = time.perf_counter()
    for data in collector:
        if batched_reward is not None:
            data = batched_reward(data)  # [..., T]: the learned reward of the whole batch, images dropped
        timers["collect"] += time.perf_counter() - t_collect
        data = data.reshape(-1).exclude("loc", "scale", "collector")
        frames = data.numel()
        counters["env_steps"] += frames
        replay_buffer.extend(data)

        # updates: utd_ratio per env step once the random warm-up is over
        t_train = time.perf_counter()
        if counters["env_steps"] >= cfg.collector.init_random_frames:
            counters["utd_debt"] += frames * cfg.optim.utd_ratio
            n_updates = int(counters["utd_debt"])
            counters["utd_debt"] -= n_updates
            for _ in range(n_updates):
                out = sac_update(loss_module, optimizers, target_updater, replay_buffer.sample().to(device))
                for key in ("loss_actor", "loss_qvalue", "loss_alpha", "alpha", "entropy"):
                    window["losses"][key] = window["losses"].get(key, 0.0) + out[key].item()
            counters["updates"] += n_updates
            window["updates"] += n_updates
            collector.update_policy_weights_()
        timers["train"] += time.perf_counter() - t_train

        # training statistics of this batch (the training reward's scale differs between runs: eval compares them)
        done = data["next", "done"].squeeze(-1)
        window["returns"] += data["next", "episode_reward"][done].squeeze(-1).tolist()
        counters["episodes"] += int(done.sum())
        window["frames"] += frames
        window["reward"] += data["next", "reward"].sum().item()
        window["env_reward"] += data["next", ENV_REWARD_KEY].sum().item()
        window["success"] += data["next", "success"].float().sum().item()

        steps = counters["env_steps"]
        if steps - counters["last_log"] >= cfg.log_every:
            dt = time.perf_counter() - window["t"]
            n = max(window["updates"], 1)
            logger.log(
                "train",
                {
                    "env_steps": steps,
                    "epoch": steps / cfg.epoch_frames,
                    "updates": counters["updates"],
                    "episodes": counters["episodes"],
                    **{k: v / n for k, v in window["losses"].items()},
                    "reward_mean": window["reward"] / window["frames"],
                    "env_reward_mean": window["env_reward"] / window["frames"],
                    "success_frac": window["success"] / window["frames"],
                    "episode_return": float(np.mean(window["returns"])) if window["returns"] else None,
                    "fps": window["frames"] / dt,
                    "updates_per_s": window["updates"] / dt,
                    "time_s": elapsed(),
                    **{f"time_{k}_s": v for k, v in timers.items()},
                },
            )
            counters["last_log"] = steps
            window = new_window()

        if steps // cfg.eval.every > counters["last_eval"] // cfg.eval.every or steps >= total_frames:
            run_evaluation()
        if steps // checkpoint_every > counters["last_checkpoint"] // checkpoint_every or steps >= total_frames:
            write_checkpoint()
        t_collect = time.perf_counter()

    collector.shutdown()
    eval_env.close()
    logger.close()
    timing = {
        "env_steps": counters["env_steps"],
        "updates": counters["updates"],
        "loop_s": elapsed(),
        **{f"{k}_s": v for k, v in timers.items()},
    }
    (run_dir / "metrics" / "timing.json").write_text(json.dumps(timing, indent=2))
    print(f"done: {run_dir} ({counters['env_steps']} env steps, {counters['updates']} updates, {elapsed():.1f} s)")


if __name__ == "__main__":
    sys.exit(main())
