"""The SAC recipe's config, typed: every key declared once, here, with its default and its meaning.

``recipes/sac/config.yaml`` composes it with Hydra (the ``reward``, ``preset`` and ``diagnostic`` config groups
fill it); OmegaConf refuses an unknown key or a value of the wrong type, and :func:`to_specs` turns the sections
that have their own validation (the reward, the diagnostic) into their specs, each bad value a one-line error.
:func:`translate_legacy` reads the flat configs of runs recorded before the reward had its own section.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from tvr_rl.diagnostics import DiagnosticSpec
from tvr_rl.rewards import RewardSpec
from tvr_rl.rewards.spec import LEARNED_FIELDS


@dataclass
class EnvConfig:
    """Attributes:
    image_size: camera side in pixels; the camera is on only for reward kind=dense (the model's resolution).
    horizon: control steps per episode; the end is ``truncated``, so SAC bootstraps through it.
    terminate_on_success: end an episode (``terminated``) at its first successful step.
    num_envs: > 1: a ParallelEnv of this many simulators inside each collector.
    """

    image_size: int = 64
    horizon: int = 200
    terminate_on_success: bool = False
    num_envs: int = 1


@dataclass
class CollectorConfig:
    """Attributes:
    backend: single (this process) | multisync | multiasync (TorchRL multi-process) | ray.
    num_workers: collector processes / Ray actors of the multi-* and ray backends.
    frames_per_batch: env steps per collected batch (all envs and workers together).
    total_frames: env steps of the whole run; a multiple of frames_per_batch.
    init_random_frames: the first env steps act uniformly at random; updates start after them.
    reward_mode: a learned reward: batched (once per collected batch, images dropped after) | step (in the env).
    """

    backend: str = "single"
    num_workers: int = 2
    frames_per_batch: int = 1000
    total_frames: int = 100000
    init_random_frames: int = 5000
    reward_mode: str = "batched"


@dataclass
class ReplayBufferConfig:
    """Attributes:
    size: transitions kept (FIFO); images are never stored, so a slot is ~230 bytes on the lap joint and ~380 on
        the door (11.6 MB for 50k lap-joint transitions).
    storage: tensor (RAM) | memmap (files).
    scratch_dir: memmap files' folder; null: <run_dir>/replay_buffer.
    prefetch: batches sampled ahead in a thread (null: off).
    save_in_checkpoint: dump the buffer with each checkpoint (exact resume; costs disk and time).
    """

    size: int = 1000000
    storage: str = "tensor"
    scratch_dir: str | None = None
    prefetch: int | None = None
    save_in_checkpoint: bool = True


@dataclass
class NetworkConfig:
    """Attributes:
    hidden_sizes: hidden widths of the actor and of each of the two critics.
    activation: relu | tanh | elu | silu.
    """

    hidden_sizes: list[int] = field(default_factory=lambda: [256, 256])
    activation: str = "relu"


@dataclass
class OptimConfig:
    """Attributes:
    utd_ratio: gradient updates per env step.
    batch_size: transitions per update.
    lr: Adam learning rate of actor, critics and temperature.
    weight_decay: Adam weight decay of actor and critics.
    gamma: discount.
    loss_function: Q regression: l2 | l1 | smooth_l1.
    target_update: soft (Polyak averaging with tau) | hard (a copy every hard_update_interval updates).
    tau: soft target update rate per update.
    hard_update_interval: updates between target copies for target_update=hard.
    alpha_init: initial entropy temperature.
    fixed_alpha: keep alpha at alpha_init.
    target_entropy: auto (-action_dim) or a number.
    num_threads: torch intra-op threads of this process, where the updates run (collector workers use 1).
    """

    utd_ratio: float = 1.0
    batch_size: int = 256
    lr: float = 3.0e-4
    weight_decay: float = 0.0
    gamma: float = 0.99
    loss_function: str = "l2"
    target_update: str = "soft"
    tau: float = 0.005
    hard_update_interval: int = 1000
    alpha_init: float = 1.0
    fixed_alpha: bool = False
    target_entropy: Any = "auto"
    num_threads: int = 1


@dataclass
class EvalConfig:
    """Attributes:
    every: env steps between evaluations (a multiple of collector.frames_per_batch).
    episodes: episodes per evaluation, one whole episode at a time, deterministic policy.
    seed_offset: eval episode i resets with seed seed_offset + i (never a training seed).
    at_start: also evaluate the untrained policy at env step 0.
    stochastic: also the stochastic policy on the same episodes (eval.csv's <metric>_stochastic columns; torch's RNG
        is forked, so the run itself is unchanged).
    learned_return: a learned reward: also score the eval episodes with it (eval.csv's return; the eval env renders
        the camera); false: no images in evaluation, return is NaN (success and progress_gt are the same numbers).
    """

    every: int = 10000
    episodes: int = 10
    seed_offset: int = 10000
    at_start: bool = True
    stochastic: bool = False
    learned_return: bool = False


@dataclass
class CheckpointConfig:
    """Attributes:
    every: env steps between checkpoints; null: after every evaluation (and always at the end).
    keep: checkpoints kept on disk.
    resume: an existing run with a checkpoint continues; false: an existing run is an error.
    """

    every: int | None = None
    keep: int = 2
    resume: bool = True


@dataclass
class WandbConfig:
    """Attributes:
    project: wandb project of logger.backend=wandb.
    mode: auto (online if WANDB_API_KEY is set, else offline) | online | offline | disabled.
    """

    project: str = "tvr_rl"
    mode: str = "auto"


@dataclass
class LoggerConfig:
    """Attributes:
    backend: csv (always written) | wandb (CSV + wandb mirror) | tensorboard (CSV + event files).
    experiment: runs go to <runs_dir>/<experiment>/<task>/<reward.name>/seed_<seed>/.
    runs_dir: relative paths are relative to the directory the command ran in.
    log_every: env steps between rows of metrics/train.csv.
    epoch_frames: what an "epoch" is: this many env steps; logged as ``epoch``.
    progress_bar: a bar on stderr: auto (on a terminal only) | true | false.
    wandb: the wandb mirror's settings.
    """

    backend: str = "csv"
    experiment: str = "default"
    runs_dir: str = "runs"
    log_every: int = 1000
    epoch_frames: int = 1000
    progress_bar: Any = "auto"
    wandb: WandbConfig = field(default_factory=WandbConfig)


@dataclass
class SACConfig:
    """The recipe's config. Attributes:
    preset: the preset in use (preset/<name>.yaml sets it): smoke | quickstart | cpu | paper.
    task: lap_joint | door | any task in tvr_rl.envs.TASKS.
    seed: training seed: torch, numpy, random and the training env's resets (eval seeds are separate).
    device: where the networks and the learned reward run (cpu | cuda).
    reward: the reward (:class:`~tvr_rl.rewards.RewardSpec`; the config group reward/<name>.yaml).
    diagnostic: a diagnostic, not a method (+diagnostic=<name>; :mod:`tvr_rl.diagnostics`).
    env: the simulator: camera, horizon, parallel envs (:class:`EnvConfig`).
    collector: how env steps are collected, and where the learned reward is computed (:class:`CollectorConfig`).
    replay_buffer: the transitions SAC samples from (:class:`ReplayBufferConfig`).
    network: the actor's and the critics' MLPs (:class:`NetworkConfig`).
    optim: SAC's updates (:class:`OptimConfig`).
    eval: the deterministic evaluations on fixed seeds (:class:`EvalConfig`).
    checkpoint: checkpoints and resume (:class:`CheckpointConfig`).
    logger: metric files, their mirrors, the progress bar (:class:`LoggerConfig`).
    """

    preset: str = "cpu"
    task: str = "lap_joint"
    seed: int = 0
    device: str = "cpu"
    reward: RewardSpec = field(default_factory=RewardSpec)
    diagnostic: DiagnosticSpec | None = None
    env: EnvConfig = field(default_factory=EnvConfig)
    collector: CollectorConfig = field(default_factory=CollectorConfig)
    replay_buffer: ReplayBufferConfig = field(default_factory=ReplayBufferConfig)
    network: NetworkConfig = field(default_factory=NetworkConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    checkpoint: CheckpointConfig = field(default_factory=CheckpointConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)


def register_config() -> None:
    """Register :class:`SACConfig` as Hydra's ``sac_schema`` (config.yaml's first default)."""
    from hydra.core.config_store import ConfigStore

    ConfigStore.instance().store(name="sac_schema", node=SACConfig)


def to_specs(cfg) -> tuple[RewardSpec, DiagnosticSpec | None]:
    """The reward's and the diagnostic's specs of a composed config, validated (one-line errors naming the key)."""
    from omegaconf import OmegaConf

    try:
        reward = RewardSpec(**OmegaConf.to_container(cfg.reward, resolve=True))
    except (TypeError, ValueError) as err:
        raise ValueError(f"reward.{err}") from None
    diagnostic = cfg.get("diagnostic")
    try:
        diagnostic = None if diagnostic is None else DiagnosticSpec(**OmegaConf.to_container(diagnostic, resolve=True))
    except (TypeError, ValueError) as err:
        raise ValueError(f"diagnostic: {err}") from None
    return reward, diagnostic


LEGACY_REWARD_KEYS = {
    "reward_model": "model",
    "reward_views": "views",
    "reward_views_reduce": "reduce",
    "reward_views_weights": "weights",
    "reward_precision": "precision",
    "progress_mode": "mode",
    "reward_scale": "scale",
    "success_bonus": "success_bonus",
    **{key: key for key in LEARNED_FIELDS if key != "model"},  # the view's options kept their names
}
"""Flat keys of runs recorded before the reward section -> :class:`~tvr_rl.rewards.RewardSpec` fields."""
LEGACY_DIAGNOSTICS = ("oracle_lateral", "oracle_rotation", "oracle_pose_error", "oracle_progress")


def translate_legacy(config: dict) -> tuple[RewardSpec, DiagnosticSpec | None]:
    """The reward and diagnostic specs of a run's recorded ``config.yaml`` (a plain dict), old or new layout."""
    if isinstance(config.get("reward"), dict):
        spec = RewardSpec(**config["reward"])
        diag = config.get("diagnostic")
        return spec, None if diag is None else DiagnosticSpec(**diag)
    name = config["reward"]
    if name == "progress_gt":
        raise ValueError(
            "reward=progress_gt, a diagnostic replaced by pose_error before the reward spec existed: its runs are "
            "kept for plotting, not rebuilt"
        )
    fields_ = {new: config[old] for old, new in LEGACY_REWARD_KEYS.items() if config.get(old) is not None}
    if "views" in fields_:
        fields_["views"] = [{"model" if k == "model" else k: v for k, v in view.items()} for view in fields_["views"]]
    diagnostic = None
    for key in LEGACY_DIAGNOSTICS:
        value = config.get(key)
        if value:
            diagnostic = DiagnosticSpec(key, 0.0 if value is True else float(value))
    if name == "pose_error":
        name, diagnostic = "distance", DiagnosticSpec("pose_error")
        spec = RewardSpec(name="pose_error", kind="distance", **fields_)
        return spec, diagnostic
    if name != "dense":
        fields_ = {k: v for k, v in fields_.items() if k in ("success_bonus", "scale")}
        fields_.pop("scale", None)  # reward_scale applied to dense only
    return RewardSpec(name=name, kind=name, **fields_), diagnostic


def validate(cfg, resolve=None) -> tuple[RewardSpec, DiagnosticSpec | None]:
    """Every check of a composed config before anything runs: :func:`check_config`, the specs (:func:`to_specs`),
    and that the reward's models exist (``resolve``: how a relative path is read, e.g. Hydra's
    ``to_absolute_path``). Returns the specs, model paths resolved."""
    import os

    from tvr_rl.rewards import resolve_model_paths

    check_config(cfg)
    reward, diagnostic = to_specs(cfg)
    reward = resolve_model_paths(reward, resolve or os.path.abspath)
    for view in reward.learned_views() if reward.kind == "dense" else ():
        if not os.path.exists(view.model):
            raise FileNotFoundError(
                f"reward model {view.model} does not exist: run from the repository root, or pass reward.model=<a "
                "`tvr-rl train` output>"
            )
    if diagnostic is not None and cfg.task != "lap_joint":
        raise ValueError(f"diagnostic {diagnostic.name} reads the lap joint's privileged state; task={cfg.task!r}")
    if diagnostic is not None and diagnostic.name != "pose_error" and reward.kind != "dense":
        raise ValueError(f"diagnostic {diagnostic.name} acts on the learned reward; use a reward of kind=dense")
    return reward, diagnostic


def unknown_keys(cfg, schema: type = SACConfig, prefix: str = "") -> list[str]:
    """Keys of ``cfg`` that ``schema`` does not declare (a ``+key=value`` override adds them past Hydra's check)."""
    import dataclasses
    import typing

    hints = typing.get_type_hints(schema)
    out = []
    for key, value in cfg.items():
        if key not in hints:
            out.append(f"{prefix}{key}")
            continue
        inner = [a for a in typing.get_args(hints[key]) if dataclasses.is_dataclass(a)] or [hints[key]]
        if dataclasses.is_dataclass(inner[0]) and hasattr(value, "items"):
            out += unknown_keys(value, inner[0], f"{prefix}{key}.")
    return out


def check_config(cfg) -> None:
    """The checks that span keys (the types and each spec's own values are checked where they are declared)."""
    from tvr_rl.envs import TASKS

    unknown = unknown_keys({k: v for k, v in cfg.items() if k != "hydra"})
    if unknown:
        raise ValueError(
            f"unknown config keys {unknown}: nothing reads them (a '+' override adds a key); the keys are "
            "tvr_rl/rl/config.py's SACConfig"
        )

    if cfg.task not in TASKS:
        raise ValueError(f"task={cfg.task!r} is not a task; valid tasks: {sorted(TASKS)}")
    import torch

    try:
        device = torch.device(cfg.device)
    except RuntimeError:
        raise ValueError(f"device={cfg.device!r} is not a device; pass cpu, cuda or cuda:<index>") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(
            f"device={cfg.device} but this torch ({torch.__version__}) sees no CUDA device; pass device=cpu"
        )
    if cfg.collector.reward_mode not in ("batched", "step"):
        raise ValueError(f"collector.reward_mode={cfg.collector.reward_mode!r} is not one of ['batched', 'step']")
    if cfg.logger.progress_bar not in ("auto", True, False):
        raise ValueError(
            f"logger.progress_bar={cfg.logger.progress_bar!r} must be auto (on a terminal only), true or false"
        )
    fpb = cfg.collector.frames_per_batch
    for key, value in (
        ("collector.total_frames", cfg.collector.total_frames),
        ("eval.every", cfg.eval.every),
        ("checkpoint.every", cfg.checkpoint.every or cfg.eval.every),
        ("logger.log_every", cfg.logger.log_every),
    ):
        if fpb < 1 or value < fpb or value % fpb:
            raise ValueError(f"{key}={value} must be a positive multiple of collector.frames_per_batch={fpb}")
    envs = cfg.env.num_envs * (cfg.collector.num_workers if cfg.collector.backend != "single" else 1)
    if not (0 <= cfg.seed and cfg.seed + envs <= cfg.eval.seed_offset):
        raise ValueError(
            f"seed={cfg.seed} must be in [0, eval.seed_offset - {envs}) so training resets never use eval seeds"
        )


LEGACY_MOVES = {
    "experiment": ("logger", "experiment"),
    "runs_dir": ("logger", "runs_dir"),
    "logger": ("logger", "backend"),
    "wandb": ("logger", "wandb"),
    "progress_bar": ("logger", "progress_bar"),
    "log_every": ("logger", "log_every"),
    "epoch_frames": ("logger", "epoch_frames"),
    "resume": ("checkpoint", "resume"),
    "num_threads": ("optim", "num_threads"),
    "reward_mode": ("collector", "reward_mode"),
}
"""Top-level keys of runs recorded before the config had sections for them -> (section, key)."""


def upgrade_config(config: dict) -> dict:
    """A run's recorded ``config.yaml`` (a plain dict) in today's layout: the reward and diagnostic as their specs'
    fields (:func:`translate_legacy`), the moved keys in their sections (:data:`LEGACY_MOVES`), the eval flags that
    were ``null`` as ``false``. A config of today's layout is returned unchanged."""
    import copy
    import dataclasses

    if isinstance(config.get("reward"), dict):
        return config
    reward, diagnostic = translate_legacy(config)
    flat = set(LEGACY_REWARD_KEYS) | set(LEGACY_DIAGNOSTICS)
    out = {k: copy.deepcopy(v) for k, v in config.items() if k not in flat and k not in LEGACY_MOVES and k != "reward"}
    out["reward"] = dataclasses.asdict(reward)
    out["diagnostic"] = None if diagnostic is None else dataclasses.asdict(diagnostic)
    for old, (section, key) in LEGACY_MOVES.items():
        if old in config:
            out.setdefault(section, {})[key] = copy.deepcopy(config[old])
    for key in ("stochastic", "learned_return"):  # added later, off when unset
        out.setdefault("eval", {})
        if out["eval"].get(key) is None:
            out["eval"][key] = False
    return out
