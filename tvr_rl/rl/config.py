"""The SAC recipe's config, typed: every key declared once, here, with its default and its meaning.

``recipes/sac/config.yaml`` composes it with Hydra (the ``reward``, ``preset`` and ``diagnostic`` config groups
fill it); OmegaConf refuses an unknown key or a value of the wrong type, and :func:`to_specs` turns the sections
that have their own validation (the reward, the diagnostic) into their specs, each bad value a one-line error.
:func:`translate_legacy` reads the flat configs of runs recorded before the reward had its own section.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from tvr_rl.diagnostics import DiagnosticSpec
from tvr_rl.envs import IMAGE_SIZE_RANGE
from tvr_rl.logging import LOGGERS, WANDB_MODES
from tvr_rl.rewards import RewardSpec
from tvr_rl.rewards.spec import LEARNED_FIELDS
from tvr_rl.rl.agent import ACTIVATIONS
from tvr_rl.rl.collector import BACKENDS
from tvr_rl.rl.env import REWARD_MODES


@dataclass(frozen=True)
class Allowed:
    """The values a key accepts, declared beside the key (:func:`allowed`) and checked by :func:`check_values`
    before anything is written. A list value is checked element by element and must not be empty.

    Attributes:
        low: the smallest value (``above=True``: values must be greater).
        above: ``low`` itself is refused.
        high: the largest value.
        choices: the only values (strings).
        null: ``null`` (unset) is accepted too.
        number_or: besides a number, these strings (e.g. ``auto``).
    """

    low: float | None = None
    above: bool = False
    high: float | None = None
    choices: tuple = ()
    null: bool = False
    number_or: tuple = ()

    def describe(self) -> str:
        """What is allowed, in words: ``>= 1``, ``in [0, 1]``, ``one of relu, tanh``, ``null or >= 1``."""
        if self.choices:
            text = "one of " + ", ".join(map(str, self.choices))
        elif self.low is not None and self.high is not None:
            text = f"in {'(' if self.above else '['}{_num(self.low)}, {_num(self.high)}]"
        elif self.low is not None:
            text = f"{'>' if self.above else '>='} {_num(self.low)}"
        else:
            text = f"<= {_num(self.high)}"
        if self.number_or:
            text = " or ".join(self.number_or) + " or a number" + ("" if self.low == float("-inf") else " " + text)
        return ("null or " + text) if self.null else text

    def accepts(self, value: Any) -> bool:
        if value is None:
            return self.null
        if self.choices:
            return value in self.choices
        if isinstance(value, str) and value in self.number_or:
            return True
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            return False
        if self.low is not None and (value <= self.low if self.above else value < self.low):
            return False
        return self.high is None or value <= self.high


def _num(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else str(x)


def allowed(default: Any = None, *, factory: Any = None, **rule: Any) -> Any:
    """A dataclass field with its default and what it accepts (:class:`Allowed`)."""
    if factory is not None:
        return field(default_factory=factory, metadata={"allowed": Allowed(**rule)})
    return field(default=default, metadata={"allowed": Allowed(**rule)})


@dataclass
class EnvConfig:
    """Attributes:
    image_size: camera side in pixels; the camera is on only for reward kind=dense (the model's resolution).
    horizon: control steps per episode; the end is ``truncated``, so SAC bootstraps through it.
    terminate_on_success: end an episode (``terminated``) at its first successful step.
    num_envs: > 1: a ParallelEnv of this many simulators inside each collector.
    """

    image_size: int = allowed(64, low=IMAGE_SIZE_RANGE[0], high=IMAGE_SIZE_RANGE[1])
    horizon: int = allowed(200, low=1)
    terminate_on_success: bool = False
    num_envs: int = allowed(1, low=1)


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

    backend: str = allowed("single", choices=BACKENDS)
    num_workers: int = allowed(2, low=1)
    frames_per_batch: int = allowed(1000, low=1)
    total_frames: int = allowed(100000, low=1)
    init_random_frames: int = allowed(5000, low=0)
    reward_mode: str = allowed("batched", choices=REWARD_MODES)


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

    size: int = allowed(1000000, low=1)
    storage: str = allowed("tensor", choices=("tensor", "memmap"))
    scratch_dir: str | None = None
    prefetch: int | None = allowed(None, low=1, null=True)
    save_in_checkpoint: bool = True


@dataclass
class NetworkConfig:
    """Attributes:
    hidden_sizes: hidden widths of the actor and of each of the two critics.
    activation: the MLPs' activation.
    """

    hidden_sizes: list[int] = allowed(factory=lambda: [256, 256], low=1)
    activation: str = allowed("relu", choices=tuple(ACTIVATIONS))


@dataclass
class OptimConfig:
    """Attributes:
    utd_ratio: gradient updates per env step.
    batch_size: transitions per update.
    lr: Adam learning rate of actor, critics and temperature.
    weight_decay: Adam weight decay of actor and critics.
    gamma: discount.
    loss_function: the loss of the Q regression.
    target_update: soft (Polyak averaging with tau) | hard (a copy every hard_update_interval updates).
    tau: soft target update rate per update.
    hard_update_interval: updates between target copies for target_update=hard.
    alpha_init: initial entropy temperature.
    fixed_alpha: keep alpha at alpha_init.
    target_entropy: auto (-action_dim) or a number.
    num_threads: torch intra-op threads of this process, where the updates run (collector workers use 1).
    """

    utd_ratio: float = allowed(1.0, low=0, above=True)
    batch_size: int = allowed(256, low=1)
    lr: float = allowed(3.0e-4, low=0, above=True)
    weight_decay: float = allowed(0.0, low=0)
    gamma: float = allowed(0.99, low=0, high=1)
    loss_function: str = allowed("l2", choices=("l2", "l1", "smooth_l1"))
    target_update: str = allowed("soft", choices=("soft", "hard"))
    tau: float = allowed(0.005, low=0, above=True, high=1)
    hard_update_interval: int = allowed(1000, low=1)
    alpha_init: float = allowed(1.0, low=0, above=True)
    fixed_alpha: bool = False
    target_entropy: Any = allowed("auto", number_or=("auto",), low=float("-inf"))
    num_threads: int = allowed(1, low=1)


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

    every: int = allowed(10000, low=1)
    episodes: int = allowed(10, low=1)
    seed_offset: int = allowed(10000, low=1)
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

    every: int | None = allowed(None, low=1, null=True)
    keep: int = allowed(2, low=1)
    resume: bool = True


@dataclass
class WandbConfig:
    """Attributes:
    project: wandb project of logger.backend=wandb.
    mode: auto (online if WANDB_API_KEY is set, else offline) | online | offline | disabled.
    """

    project: str = "tvr_rl"
    mode: str = allowed("auto", choices=WANDB_MODES)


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

    backend: str = allowed("csv", choices=LOGGERS)
    experiment: str = "default"
    runs_dir: str = "runs"
    log_every: int = allowed(1000, low=1)
    epoch_frames: int = allowed(1000, low=1)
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
    seed: int = allowed(0, low=0)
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
    hints = typing.get_type_hints(schema)
    out = []
    for key, value in cfg.items():
        if key not in hints:
            out.append(f"{prefix}{key}")
            continue
        section = _section(hints[key])
        if section is not None and hasattr(value, "items"):
            out += unknown_keys(value, section, f"{prefix}{key}.")
    return out


def _section(hint: Any) -> type | None:
    """The dataclass a field's type names (``X`` or ``X | None``), or None: a section of the config."""
    return next((t for t in (hint, *typing.get_args(hint)) if dataclasses.is_dataclass(t)), None)


def _is_list(value: Any) -> bool:
    return isinstance(value, Sequence) and not isinstance(value, str)  # a list, tuple or OmegaConf ListConfig


def check_values(cfg, schema: type = SACConfig, prefix: str = "") -> None:
    """Each key's value against what its field allows (:class:`Allowed`); the reward's and the diagnostic's specs
    check their own. A bad value is one ``ValueError`` naming the key, the value and what is allowed."""
    hints = typing.get_type_hints(schema)
    for f in dataclasses.fields(schema):
        value = cfg[f.name]
        rule = f.metadata.get("allowed")
        if rule is not None:
            if _is_list(value) and not value:
                raise ValueError(f"{prefix}{f.name}=[] must not be empty: a list of values {rule.describe()}")
            for item in value if _is_list(value) else [value]:
                if not rule.accepts(item):
                    raise ValueError(f"{prefix}{f.name}={_show(value)} must be {rule.describe()}")
        section = _section(hints[f.name])
        if section is not None and value is not None and section not in (RewardSpec, DiagnosticSpec):
            check_values(value, section, f"{prefix}{f.name}.")


def _show(value: Any) -> str:
    if value is None or isinstance(value, bool):
        return {None: "null", True: "true", False: "false"}[value]
    if _is_list(value):
        value = list(value)
    return repr(value) if isinstance(value, str) else str(value)


def check_config(cfg) -> None:
    """Every value against its field (:func:`check_values`), then the checks that span keys (the reward's and the
    diagnostic's specs check their own values)."""
    from tvr_rl.envs import TASKS

    unknown = unknown_keys({k: v for k, v in cfg.items() if k != "hydra"})
    if unknown:
        raise ValueError(
            f"unknown config keys {unknown}: nothing reads them (a '+' override adds a key); the keys are "
            "tvr_rl/rl/config.py's SACConfig"
        )
    check_values(cfg)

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
    if cfg.logger.progress_bar not in ("auto", True, False):
        raise ValueError(
            f"logger.progress_bar={cfg.logger.progress_bar!r} must be auto (on a terminal only), true or false"
        )
    fpb = cfg.collector.frames_per_batch
    for key, value in (
        ("collector.total_frames", cfg.collector.total_frames),
        ("eval.every", cfg.eval.every),
        ("checkpoint.every", cfg.eval.every if cfg.checkpoint.every is None else cfg.checkpoint.every),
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
