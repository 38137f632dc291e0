"""Representation training loop: TVFS pairs on disk -> ``checkpoint.pt`` (weights, anchors, resume state).

Reads ``data_dir/pairs/`` (a TensorDict memmap ``[N]`` with ``pixels, depth, force_torque, velocity`` and the same
under ``"next"``) and ``data_dir/meta.json``; writes ``out_dir/train.csv``, ``out_dir/config.json`` and
``out_dir/checkpoint.pt`` (layout in :mod:`tvr_rl.training.checkpoint`). See ``docs/representation.md``.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase

from tvr_rl.analysis.training import LOSS_CURVE, plot_loss_curve
from tvr_rl.io import holding_folder
from tvr_rl.logging import MetricLogger, check_backend, progress_bar
from tvr_rl.models.assembly import DYNAMIC_KEYS, TemporalVariantModel
from tvr_rl.models.demo_distance import demo_anchors
from tvr_rl.models.latent import latent_distance
from tvr_rl.objectives.temporal import TemporalVariantLoss, total_loss
from tvr_rl.objectives.vip import VIPLoss, vip_batch, vip_pair_batch
from tvr_rl.training.checkpoint import (
    FORMAT_VERSION,
    compute_anchors,
    demo_endpoints,
    load_checkpoint,
    reference_recon_error,
    resume_state,
    rng_state,
    save_checkpoint,
    set_rng_state,
)

PRESETS: dict[str, dict[str, Any]] = {
    # Under a minute on one CPU thread (64 px, batch 16, ~7 it/s); for tests and quick end-to-end checks.
    "smoke": {"iterations": 200, "batch_size": 16, "image_size": 64, "eval_every": 100, "checkpoint_every": 100},
    # ~7-8 min on one CPU thread (64 px, batch 32, ~3.5 it/s); images of any size are resized to 64 inside the model.
    "default": {"iterations": 1500, "batch_size": 32, "image_size": 64, "eval_every": 250, "checkpoint_every": 250},
    # Section IV: 256x256 RGB-D, ~5,000 iterations (a GPU is advised).
    "paper": {"iterations": 5000, "batch_size": 64, "image_size": 256, "eval_every": 500, "checkpoint_every": 500},
}
"""Named defaults for :func:`train`; an explicit argument always wins over the preset."""

MAX_LATENT_DIM = 4096
"""The largest embedding ``train`` accepts (the paper's is 64)."""

_COMMON_DEFAULTS: dict[str, Any] = {
    "lr": 1e-3,
    "objective": "temporal",  # the representation objective: OBJECTIVES
    "lambda_temporal": 10.0,  # the paper's lambda (Section III-B)
    "vip_tvfs_share": 0.0,  # objective=vip: the share of each batch drawn from the TVFS pairs (0: the demos alone)
    "latent_dim": 64,  # the paper's embedding size
    "modalities": "rgbd",
    "depth_scale": 2.0,
    "log_every": 10,
}

# Changing one of these mid-run would silently train a different model; anything else may change on resume.
_RESUME_FIXED = (
    "objective",
    "modalities",
    "latent_dim",
    "image_size",
    "depth_scale",
    "batch_size",
    "lr",
    "lambda_temporal",
    "vip_tvfs_share",
    "seed",
)

OBJECTIVES = ("temporal", "vip")
"""The representation objectives, one ``LossModule`` each over the same model: ``temporal``, the paper's hybrid
temporal / reconstruction loss on TVFS pairs (Eq. (8)); ``vip``, VIP's value-implicit objective on the demos
(:class:`~tvr_rl.objectives.vip.VIPLoss`, Ma et al. 2023; the encoder alone trains)."""
VIP_OPTIONS = {"gamma": 0.98, "num_negatives": 3, "l1_weight": 0.001, "l2_weight": 0.001}
"""VIP's settings, the authors' released model's (their negatives and embedding-norm penalties)."""
# The logged terms of each objective (train.csv columns, and the loss module's entries they read): the unweighted
# l_recon and l_temporal (the module's own loss_temporal is lambda * l_temporal); VIP's two terms and the embedding norm.
OBJECTIVE_TERMS = {
    "temporal": {"loss_recon": "recon_mse", "loss_temporal": "temporal_mse"},
    "vip": {"vip_initial": "vip_initial", "vip_log_mean_exp": "vip_log_mean_exp", "embedding_l2": "embedding_l2"},
}


def csv_columns(objective: str = "temporal") -> tuple[str, ...]:
    """The columns of ``train.csv``: the step, the total loss, the objective's terms, then the run's rates."""
    return ("step", "loss", *OBJECTIVE_TERMS[objective], "lr", "it_per_s", "elapsed_s", "eval_spearman")


CSV_COLUMNS = csv_columns("temporal")


@dataclass
class TrainResult:
    """What :func:`train` returns."""

    checkpoint: Path  # out_dir / "checkpoint.pt"
    step: int  # optimizer steps done in total
    metrics: dict[str, float | None]  # last loss, loss_recon, loss_temporal, eval_spearman


@dataclass
class _Run:
    """One call of :func:`train`: what it trains (config, model, loss, optimizer), on what (the TVFS pairs, the demos
    of the anchors), into which files, and where it stands."""

    config: dict[str, Any]
    device: torch.device
    model: TemporalVariantModel
    loss_fn: TemporalVariantLoss | VIPLoss
    optimizer: torch.optim.Optimizer
    pairs: TensorDictBase
    demos: list[TensorDictBase]
    out_dir: Path
    step: int = 0  # optimizer steps done, over all launches
    elapsed: float = 0.0  # seconds spent in optimizer steps, over all launches
    metrics: dict[str, float | None] = field(default_factory=dict)  # of the last step that computed them

    @property
    def checkpoint_path(self) -> Path:
        return self.out_dir / "checkpoint.pt"

    @property
    def csv_path(self) -> Path:
        return self.out_dir / "train.csv"

    @property
    def curve_path(self) -> Path:
        return self.out_dir / LOSS_CURVE


def resolve_config(preset: str = "default", **overrides: Any) -> dict[str, Any]:
    """The full training config: common defaults, then the ``preset``, then every override that is not ``None``.

    Raises:
        ValueError: on an unknown preset or option, listing the valid ones.
    """
    if preset not in PRESETS:
        raise ValueError(f"preset must be one of {sorted(PRESETS)}, got {preset!r}")
    config: dict[str, Any] = {**_COMMON_DEFAULTS, "preset": preset, "seed": 0, "device": "auto", **PRESETS[preset]}
    unknown = sorted(set(overrides) - set(config))
    if unknown:
        raise ValueError(f"unknown training option(s) {unknown}; valid ones are {sorted(config)}")
    config.update({key: value for key, value in overrides.items() if value is not None})
    if config["objective"] not in OBJECTIVES:
        raise ValueError(f"objective={config['objective']!r} is not one of {list(OBJECTIVES)}")
    for key in ("iterations", "batch_size", "eval_every", "checkpoint_every", "log_every"):
        if int(config[key]) < 1:
            raise ValueError(f"{key} must be >= 1, got {config[key]}")
    if config["lr"] <= 0:
        raise ValueError(f"lr must be > 0, got {config['lr']}")
    if isinstance(config["seed"], bool) or not isinstance(config["seed"], int) or config["seed"] < 0:
        raise ValueError(f"seed must be an integer >= 0 (numpy seeds are non-negative), got {config['seed']!r}")
    if not 1 <= int(config["latent_dim"]) <= MAX_LATENT_DIM:
        raise ValueError(
            f"latent_dim must be in [1, {MAX_LATENT_DIM}] (the paper's is 64; the decoder's first layer grows with "
            f"it), got {config['latent_dim']}"
        )
    share = config["vip_tvfs_share"]
    if not 0.0 <= float(share) < 1.0 or (share and config["objective"] != "vip"):
        raise ValueError(
            f"vip_tvfs_share={share!r} must be in [0, 1) and is an option of objective=vip only "
            f"(objective={config['objective']!r}); pass e.g. --objective vip --vip-tvfs-share 0.5, or leave it out"
        )
    return config


def resolve_device(device: str | torch.device) -> torch.device:
    """``"auto"`` -> CUDA when present, else CPU; anything else as ``torch.device`` reads it."""
    if str(device) == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        dev = torch.device(device)
    except (RuntimeError, ValueError, TypeError):
        raise ValueError(f"device {device!r} is not a torch device; pass auto, cpu, cuda or cuda:<index>") from None
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(
                f"device {str(device)!r} needs CUDA, which this torch does not see; pass --device cpu or auto"
            )
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            raise ValueError(
                f"device {str(device)!r}: there are {torch.cuda.device_count()} CUDA device(s); pass cuda:0 .. "
                f"cuda:{torch.cuda.device_count() - 1}"
            )
    elif dev.type != "cpu" and dev.type != "mps":
        raise ValueError(f"device {str(device)!r} is not supported; pass auto, cpu, cuda or cuda:<index>")
    return dev


def batch_indices(seed: int, step: int, n: int, batch_size: int) -> torch.Tensor:
    """Indices of the batch at ``step``: a function of ``(seed, step)`` only, so a resumed run draws the same ones.

    Without replacement inside a batch (with replacement only when ``batch_size > n``); sorted, so reads from
    the memmap go forward through the file.
    """
    rng = np.random.default_rng([int(seed), int(step)])
    idx = rng.choice(n, size=batch_size, replace=batch_size > n)
    return torch.from_numpy(np.sort(idx))


def load_training_pairs(data_dir: str | os.PathLike, keys: Sequence[str]) -> tuple[TensorDictBase, dict[str, Any]]:
    """The TVFS dataset in ``data_dir`` (:func:`tvr_rl.sampling.load_pairs`, a memmap: nothing is read yet),
    checked, narrowed to what a model reading ``keys`` trains on (and ``("next", "pose")`` where the data has it, for
    the pose demo distance's ``demo_pose_ref``), and its ``meta.json``: ``(pairs, meta)``.

    The dataset is first checked against the checksum its ``meta.json`` records.

    Raises:
        KeyError: the dataset lacks one of ``keys`` (at ``s_t``, or at ``s_{t+1}`` for a static key).
        ValueError: the dataset's files are truncated, garbled or differ from its checksum.
    """
    from tvr_rl.sampling.dataset import load_pairs, load_pairs_meta, verify_dataset

    verify_dataset(data_dir)  # a truncated or garbled file must not train a model on zeros
    pairs, meta = load_pairs(data_dir), load_pairs_meta(data_dir)
    have = set(pairs.keys(True, True))
    need = [*keys, *(("next", key) for key in keys if key not in DYNAMIC_KEYS)]
    missing = [key for key in need if key not in have]
    if missing:
        raise KeyError(
            f"{Path(data_dir) / 'pairs'} lacks {missing} (has {sorted(map(str, have))}); pick modalities the data holds"
        )
    if ("next", "pose") in have and ("next", "pose") not in need:  # not trained on: the pose demo distance's reference
        need.append(("next", "pose"))
    return pairs.select(*need), meta


def _check_image_sizes(pairs, demos, keys, data_dir, demos_src) -> None:
    """The TVFS pairs and the demos must share the image size: the anchors come from the demos' images."""
    for key in keys:
        data_shape = tuple(pairs.get(key).shape[1:3])
        for i, demo in enumerate(demos):
            demo_shape = tuple(demo.get(key).shape[1:3])
            if demo_shape != data_shape:
                raise ValueError(
                    f"the dataset {data_dir} has {data_shape[0]}x{data_shape[1]} {key!r} but demo {i} of {demos_src} has "
                    f"{demo_shape[0]}x{demo_shape[1]}; train on the demos the dataset was sampled from (or resample it "
                    "from these demos)"
                )


def demos_digest(demos: Sequence[TensorDictBase], keys: Sequence[str]) -> str:
    """A fingerprint of the demos the anchors come from (their lengths and first and last images)."""
    import hashlib

    digest = hashlib.sha256()
    for demo in demos:
        digest.update(str(int(demo.shape[0])).encode())
        first, last = demo_endpoints(demo, keys)
        for key in keys:
            digest.update(first[key].contiguous().numpy().tobytes())
            digest.update(last[key].contiguous().numpy().tobytes())
    return digest.hexdigest()


def _check_task(meta: dict[str, Any], demos, data_dir) -> None:
    """The TVFS pairs and the demos (a folder: its recorded ``meta.json``) are of one task, as ``tvr-rl sample``
    and the SAC recipe require; one line naming both otherwise."""
    if not isinstance(demos, (str, os.PathLike)):
        return
    from tvr_rl.demos.storage import demo_dirs, load_demo_meta

    pairs_task = (meta.get("config") or {}).get("task") or meta.get("task")
    tasks = sorted({str(m["task"]) for m in map(load_demo_meta, demo_dirs(demos)) if m.get("task")})
    if pairs_task and tasks and tasks != [pairs_task]:
        raise ValueError(
            f"the TVFS pairs {data_dir} are of task {pairs_task!r}, the demos {demos} of {tasks}: pass the demos the "
            "pairs were sampled around"
        )


def _load_demos(demos: str | os.PathLike | Sequence[TensorDictBase]) -> list[TensorDictBase]:
    if isinstance(demos, (str, os.PathLike)):
        from tvr_rl.demos import load_demos  # lazy: the demos package pulls in the simulators

        demos = load_demos(demos)
    demos = list(demos)
    if not demos:
        raise ValueError("train needs at least one demo for the anchors h(s_0), h(s_g) of Eq. (1); got none")
    return demos


@torch.no_grad()
def progress_spearman(
    model: TemporalVariantModel,
    demos: Sequence[TensorDictBase],
    anchors: dict[str, torch.Tensor],
    distance: str = "l2",
) -> float:
    """VOC (:func:`tvr_rl.analysis.ranks.value_order_correlation`) of the progress of Eq. (1) along the demos'
    stored observations: the mean over demos of Spearman's rank correlation between p and time. Eq. (1),
    ``p = 1 - d(h, h_g) / d(h_0, h_g)``, falls as ``d(h, h_g)`` rises, so its ranks are those of ``-d(h, h_g)``.

    1.0 means the learned progress rises monotonically along every demo; NaN if it is constant along each.
    """
    from tvr_rl.analysis.ranks import value_order_correlation  # lazy: scipy

    device = next(model.parameters()).device
    h_g = anchors["h_g"].to(device)
    was_training = model.training
    model.eval()
    ps = []
    for demo in demos:
        frames = demo.select(*model.static_keys)
        h = torch.cat([model.embed(**{k: v.to(device) for k, v in chunk.items()}) for chunk in frames.split(64)])
        ps.append(-latent_distance(h, h_g, distance).cpu())  # Eq. (1)'s ranks
    model.train(was_training)
    return value_order_correlation(ps)


def _build_model(config: dict[str, Any], device: torch.device):
    """The model of ``config`` with its initial weights from ``config["seed"]``, its loss and its optimizer."""
    torch.manual_seed(config["seed"])  # the only randomness: the initial weights
    model = TemporalVariantModel(
        modalities=config["modalities"],
        latent_dim=config["latent_dim"],
        image_size=config["image_size"],
        depth_scale=config["depth_scale"],
    ).to(device)
    if config["objective"] == "vip":
        loss_fn = VIPLoss(model, **VIP_OPTIONS).to(device)
    else:
        loss_fn = TemporalVariantLoss(model, lambda_temporal=config["lambda_temporal"]).to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=config["lr"])
    return model, loss_fn, optimizer


def _load_inputs(data_dir, demos, model: TemporalVariantModel, config: dict[str, Any]):
    """The TVFS pairs and the demos, checked against the model and each other: ``(pairs, demos)``; records
    ``data_dir``, ``num_pairs``, ``data_meta`` and ``demos_digest`` in ``config``."""
    pairs, meta = load_training_pairs(data_dir, model.in_keys)
    if config["batch_size"] > pairs.shape[0]:
        raise ValueError(
            f"batch_size {config['batch_size']} is larger than the dataset {data_dir} ({pairs.shape[0]} pairs); "
            f"pass a batch size <= {pairs.shape[0]} or sample more pairs"
        )
    demo_list = _load_demos(demos)
    _check_task(meta, demos, data_dir)
    _check_image_sizes(pairs, demo_list, model.image_keys, data_dir, demos)
    config["data_dir"], config["num_pairs"], config["data_meta"] = str(data_dir), int(pairs.shape[0]), meta
    config["demos_digest"] = demos_digest(demo_list, model.static_keys)
    return pairs, demo_list


def _checkpoint_payload(run: _Run) -> dict[str, Any]:
    """What ``checkpoint.pt`` holds (layout in :mod:`tvr_rl.training.checkpoint`): weights, optimizer and RNG state
    to resume, and the anchors of Eq. (1) and the novelty references from the current weights."""
    return {
        "format_version": FORMAT_VERSION,
        "step": run.step,
        "config": run.config,
        "model_config": run.model.config,
        "model": run.model.state_dict(),
        "optimizer": run.optimizer.state_dict(),
        "rng": rng_state(),
        "anchors": {
            **compute_anchors(run.model, run.demos),
            # the reconstruction novelty's reference: a decoder the objective trained (VIP trains the encoder alone)
            **(
                {"recon_ref": reference_recon_error(run.model, run.pairs)}
                if run.config["objective"] == "temporal"
                else {}
            ),
            **demo_anchors(run.model, run.demos, run.pairs),  # the demo-distance novelty (ours)
        },
        "metrics": run.metrics,
        "elapsed_s": run.elapsed,
    }


def _save_checkpoint(run: _Run) -> None:
    """Write ``checkpoint.pt`` and redraw ``loss_curve.png`` from ``train.csv``."""
    save_checkpoint(run.checkpoint_path, _checkpoint_payload(run))
    plot_loss_curve(run.csv_path, run.curve_path)


def _check_resumable(ckpt: dict[str, Any], ckpt_path: Path, config: dict[str, Any], data_dir, demos) -> None:
    """A checkpoint continues only with its dataset, its demos and the settings of :data:`_RESUME_FIXED`."""
    old_data = (ckpt["config"].get("data_meta") or {}).get("checksum")
    new_data = (config["data_meta"] or {}).get("checksum")
    if old_data is not None and old_data != new_data:
        raise ValueError(
            f"{ckpt_path} was trained on another dataset (checksum {old_data[:12]}…, {data_dir} has "
            f"{str(new_data)[:12]}…); pass its dataset, another out_dir, or resume=False (--restart)"
        )
    old_demos = ckpt["config"].get("demos_digest")
    if old_demos is not None and old_demos != config["demos_digest"]:
        raise ValueError(
            f"{ckpt_path} was trained with other demos than {demos} (their anchors differ); pass the same demos, "
            "another out_dir, or resume=False (--restart)"
        )
    recorded = {k: ckpt["config"].get(k, _COMMON_DEFAULTS.get(k)) for k in _RESUME_FIXED}  # older: the defaults
    changed = {k: (recorded[k], config[k]) for k in _RESUME_FIXED if recorded[k] != config[k]}
    if changed:
        raise ValueError(
            f"{ckpt_path} was trained with other settings {{option: (checkpoint, now)}} = {changed}; "
            "pass the checkpoint's values, another out_dir, or resume=False to start over"
        )


def _resume_or_start_over(run: _Run, resume: bool, data_dir, demos) -> bool:
    """Continue from ``checkpoint.pt`` (weights, optimizer, RNG state, step, training time, last metrics) if
    ``resume`` and there is one, checked by :func:`_check_resumable`; else remove the files of an earlier run, which
    would be mistaken for this one's. Returns whether the run resumed."""
    if not (resume and run.checkpoint_path.is_file()):
        for stale in (run.csv_path, run.checkpoint_path, run.curve_path):
            stale.unlink(missing_ok=True)
        return False
    ckpt = load_checkpoint(run.checkpoint_path, map_location=run.device)
    _check_resumable(ckpt, run.checkpoint_path, run.config, data_dir, demos)
    run.model.load_state_dict(ckpt["model"])
    optimizer_state, rng = resume_state(ckpt, run.checkpoint_path)
    run.optimizer.load_state_dict(optimizer_state)
    set_rng_state(rng)
    run.step, run.elapsed, run.metrics = ckpt["step"], ckpt.get("elapsed_s", 0.0), ckpt.get("metrics", {})
    return True


def _optimizer_step(run: _Run) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """One step of Adam on the hybrid loss of Eq. (8) over batch ``run.step`` (a function of the seed and the step
    only); returns the total loss and the loss module's terms."""
    t0 = time.perf_counter()
    seed, size = run.config["seed"], run.config["batch_size"]
    if run.config["objective"] == "vip":  # VIP's samples of the demos: a function of the seed and the step only
        generator = torch.Generator().manual_seed(seed * 1_000_003 + run.step)
        from_pairs = round(run.config["vip_tvfs_share"] * size)
        batch = vip_batch(run.demos, size - from_pairs, generator, keys=run.model.static_keys)
        if from_pairs:  # the TVFS pairs as extra 2-observation trajectories
            index = batch_indices(seed, run.step, int(run.pairs.shape[0]), from_pairs)
            batch = torch.cat([batch, vip_pair_batch(run.pairs[index], keys=run.model.static_keys)])
        batch = batch.to(run.device)
    else:
        batch = run.pairs[batch_indices(seed, run.step, int(run.pairs.shape[0]), size)].to(run.device)
    losses = run.loss_fn(batch)
    loss = total_loss(losses)
    run.optimizer.zero_grad(set_to_none=True)
    loss.backward()
    run.optimizer.step()
    run.step += 1
    run.elapsed += time.perf_counter() - t0
    return loss, losses


def _optimize(run: _Run, log: MetricLogger, progress: bool, on_step: Callable[[int, dict[str, float]], None] | None):
    """Optimizer steps up to ``iterations``; after each, when due (and all at the last step): the step's metrics, the
    evaluation (``eval_spearman``: :func:`progress_spearman` with the current anchors), a row of ``train.csv``, a
    checkpoint; then ``on_step``. ``progress``: a tqdm bar (loss, it/s, ETA)."""
    config, total = run.config, int(run.config["iterations"])
    run.model.train()
    t_row, step_row = time.perf_counter(), run.step
    with progress_bar(total, initial=run.step, enabled=progress, desc="train") as bar:
        while run.step < total:
            loss, losses = _optimizer_step(run)
            bar.update(1)
            log_now = run.step % config["log_every"] == 0 or run.step == total
            eval_now = run.step % config["eval_every"] == 0 or run.step == total
            if log_now or eval_now or on_step is not None:
                run.metrics = {"loss": float(loss.detach())}
                terms = OBJECTIVE_TERMS[config["objective"]]
                run.metrics.update({key: float(losses[term]) for key, term in terms.items()})
                run.metrics["eval_spearman"] = None
            if eval_now:
                run.metrics["eval_spearman"] = progress_spearman(
                    run.model, run.demos, compute_anchors(run.model, run.demos)
                )
            if log_now or eval_now:
                now = time.perf_counter()
                it_per_s = (run.step - step_row) / max(now - t_row, 1e-9)
                row = _log_row(run.step, run.metrics, config, it_per_s, run.elapsed)
                log.log("train", row)
                t_row, step_row = now, run.step
                bar.set_postfix(loss=f"{row['loss']:.6g}", refresh=False)
            if run.step % config["checkpoint_every"] == 0 or run.step == total:
                _save_checkpoint(run)
            if on_step is not None:
                on_step(run.step, run.metrics)


def _log_row(step: int, metrics: dict[str, float | None], config: dict[str, Any], it_per_s: float, elapsed: float):
    """A row of ``train.csv``, rounded as the log has always been: losses to 6 significant digits, ``it_per_s`` to 4,
    ``elapsed_s`` to 0.01 s, ``eval_spearman`` to 4 decimals (None: not evaluated at this step)."""
    spearman = metrics["eval_spearman"]
    return {
        "step": step,
        **{key: float(f"{metrics[key]:.6g}") for key in ("loss", *OBJECTIVE_TERMS[config["objective"]])},
        "lr": config["lr"],
        "it_per_s": float(f"{it_per_s:.4g}"),
        "elapsed_s": round(elapsed, 2),
        "eval_spearman": None if spearman is None else round(spearman, 4),
    }


def train(
    data_dir: str | os.PathLike,
    demos: str | os.PathLike | Sequence[TensorDictBase],
    out_dir: str | os.PathLike,
    *,
    preset: str = "default",
    iterations: int | None = None,
    batch_size: int | None = None,
    lr: float | None = None,
    lambda_temporal: float | None = None,
    objective: str | None = None,
    vip_tvfs_share: float | None = None,
    latent_dim: int | None = None,
    modalities: str | None = None,
    image_size: int | None = None,
    depth_scale: float | None = None,
    device: str | torch.device | None = None,
    seed: int | None = None,
    eval_every: int | None = None,
    checkpoint_every: int | None = None,
    log_every: int | None = None,
    resume: bool = True,
    progress: bool = True,
    logger: str = "csv",
    wandb_options: dict[str, Any] | None = None,
    on_step: Callable[[int, dict[str, float]], None] | None = None,
) -> TrainResult:
    """Train :math:`\\mathbf{E^s}, \\mathbf{\\bar E^d}, \\mathbf{D^s}` with the hybrid loss (Section III-B, Eq. (8)).

    Args:
        data_dir: folder with ``pairs/`` (TensorDict memmap ``[N]``) and ``meta.json``.
        demos: a demo folder or a list of TensorDicts ``[T]``; they give the anchors :math:`h(s_0), h(s_g)`.
        out_dir: receives ``train.csv``, ``config.json``, ``checkpoint.pt`` and ``loss_curve.png``.
        preset: ``"smoke"``, ``"default"`` or ``"paper"`` (:data:`PRESETS`); the arguments below override it.
        iterations: total optimizer steps (a resumed run continues up to it).
        batch_size: pairs per step.
        lr: Adam learning rate.
        lambda_temporal: :math:`\\lambda` of Eq. (8) (10 in the paper).
        objective: :data:`OBJECTIVES` (``vip``: VIP's on the demos; the pairs then set the demo discount's reference).
        vip_tvfs_share: ``objective="vip"``: the share of each batch from the TVFS pairs (``vip_pair_batch``).
        latent_dim: embedding size (64 in the paper).
        modalities: ``"rgb"``, ``"depth"``, ``"rgbd"`` or ``"rgbd+pose"`` (:data:`~tvr_rl.models.encoders.MODALITIES`).
        image_size: working resolution 64, 128 or 256 (other sizes are resized inside the model).
        depth_scale: metres mapped to 1.0 in the depth normalisation.
        device: ``"auto"`` (CUDA when present), ``"cpu"``, ``"cuda:0"``, ...
        seed: seeds the weights and the batch order (batch ``k`` is a function of ``(seed, k)``).
        eval_every: steps between evaluations (Eq. (1)'s VOC along the demos, column ``eval_spearman``).
        checkpoint_every: steps between checkpoints, and the end; ``loss_curve.png`` is redrawn with each.
        log_every: steps between CSV rows.
        resume: continue from ``out_dir/checkpoint.pt`` if present (bit-exact on CPU); ``False`` starts over.
        progress: a tqdm bar.
        logger: ``csv``, ``wandb`` or ``tensorboard`` (a mirror of the CSV, :class:`~tvr_rl.logging.MetricLogger`).
        wandb_options: ``logger="wandb"``: ``project``, ``mode``, ``name``, ``group`` (:class:`MetricLogger`).
        on_step: called as ``on_step(step, losses)`` after every step (for tests and custom monitoring).

    Returns :class:`TrainResult`: the checkpoint path, the step reached, the last metrics.
    """
    config = resolve_config(
        preset,
        iterations=iterations,
        batch_size=batch_size,
        lr=lr,
        lambda_temporal=lambda_temporal,
        objective=objective,
        vip_tvfs_share=vip_tvfs_share,
        latent_dim=latent_dim,
        modalities=modalities,
        image_size=image_size,
        depth_scale=depth_scale,
        device=None if device is None else str(device),
        seed=seed,
        eval_every=eval_every,
        checkpoint_every=checkpoint_every,
        log_every=log_every,
    )
    check_backend(logger)  # before a restart clears the folder
    run = _new_run(config, data_dir, demos, out_dir)
    _resume_and_optimize(run, resume, data_dir, demos, logger, wandb_options, progress, on_step)
    return TrainResult(checkpoint=run.checkpoint_path, step=run.step, metrics=run.metrics)


def _new_run(config: dict[str, Any], data_dir, demos, out_dir: str | os.PathLike) -> _Run:
    """The run of ``config`` on its device: model, loss, optimizer, then the inputs, checked against the model;
    ``out_dir`` is created only once every input is checked (nothing is written before)."""
    dev = resolve_device(config["device"])
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"out_dir {out_dir} is a file; pass a folder for checkpoint.pt, train.csv and config.json")

    # ---- model, loss, optimizer; then the inputs, checked against the model before anything is written
    model, loss_fn, optimizer = _build_model(config, dev)
    pairs, demo_list = _load_inputs(data_dir, demos, model, config)
    run = _Run(config, dev, model, loss_fn, optimizer, pairs, demo_list, out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)  # only once every input is checked
    return run


def _resume_and_optimize(run: _Run, resume: bool, data_dir, demos, logger, wandb_options, progress, on_step) -> None:
    """Resume or start over (:func:`_resume_and_open_log`), then optimize (:func:`_optimize_and_finish`), holding
    ``out_dir``'s lock: one launch per folder (a second one would overwrite the first), given back at the end."""
    with holding_folder(run.out_dir, "or pass another --out"):
        log = _resume_and_open_log(run, resume, data_dir, demos, logger, wandb_options)
        _optimize_and_finish(run, log, progress, on_step)


def _resume_and_open_log(
    run: _Run, resume: bool, data_dir, demos, logger: str, wandb_options: dict[str, Any] | None
) -> MetricLogger:
    """Resume from ``out_dir/checkpoint.pt`` or start over (:func:`_resume_or_start_over`), write ``config.json``
    and open the log (:func:`_training_logger`), kept up to the checkpoint's step."""
    # ---- resume from out_dir/checkpoint.pt, or start over; the log from the checkpoint's step on
    resumed = _resume_or_start_over(run, resume, data_dir, demos)
    (run.out_dir / "config.json").write_text(json.dumps(run.config, indent=2, default=str) + "\n")
    log = _training_logger(run.out_dir, logger, wandb_options, run.config)
    if resumed:
        log.truncate(run.step)  # rows logged after the checkpoint: the resumed run logs those steps again
    return log


def _optimize_and_finish(
    run: _Run, log: MetricLogger, progress: bool, on_step: Callable[[int, dict[str, float]], None] | None
) -> None:
    """The training loop (:func:`_optimize`), closing ``log`` however it ends; then the checkpoint and the loss
    curve of a resumed run that had nothing left to do, if they are missing."""
    # ---- the loop: batch (a function of seed and step) -> loss -> step -> log / evaluate / checkpoint
    try:
        _optimize(run, log, progress, on_step)
    finally:
        log.close()
    if not run.checkpoint_path.is_file():  # resumed with nothing left to do, from a run whose checkpoint is gone
        _save_checkpoint(run)
    elif not run.curve_path.is_file():  # resumed with nothing left to do, from a run of before the curve
        plot_loss_curve(run.csv_path, run.curve_path)


def _training_logger(out_dir: Path, backend: str, wandb_options: dict[str, Any] | None, config: dict[str, Any]):
    """``out_dir/train.csv`` (:data:`CSV_COLUMNS`, ordered by ``step``) and the ``backend``'s mirror of it."""
    options = {"project": "tvr_rl", "mode": "auto", "name": f"train/{out_dir.name}", "group": "train"}
    options.update(wandb_options or {})
    options["config"] = json.loads(json.dumps(config, default=str))  # plain values for wandb
    return MetricLogger(
        out_dir,
        {"train": csv_columns(config["objective"])},
        backend=backend,
        step_key="step",
        metrics_dir=".",
        wandb_options=options,
    )
