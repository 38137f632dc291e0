"""Checkpoint layout, atomic writes, anchors :math:`h(s_0), h(s_g)`, and loading a trained model back.

Layout of ``checkpoint.pt`` (a ``torch.save`` dict of tensors, numbers, strings, lists and dicts only, so that
``torch.load(path, weights_only=True)`` reads it; ``FORMAT_VERSION`` = 1)::

    {
        "format_version": 1,
        "step": int,                     # optimizer steps done
        "config": dict,                  # the resolved training config (see tvr_rl.training.trainer.PRESETS)
        "model_config": dict,            # TemporalVariantModel(**model_config) rebuilds the architecture
        "model": state_dict,             # TemporalVariantModel weights
        "optimizer": state_dict,         # Adam (training checkpoints only: a serving one has no optimizer, rng)
        "rng": {"torch": ByteTensor, "numpy": tuple, "python": tuple, "cuda": list[ByteTensor] | None},
                                         # numpy: np.random.get_state() with its key as a list of ints
        "anchors": {"h_0": Tensor[latent_dim], "h_g": Tensor[latent_dim],       # mean over demos (Eq. (1))
                    "h_0_per_demo": Tensor[D, latent_dim], "h_g_per_demo": Tensor[D, latent_dim],
                    "recon_ref": Tensor[],  # 95th pct. reconstruction error of the training pairs (novelty)
                    "demo_pixels", "demo_depth", "demo_ref", ...},  # the demo discount's (tvr_rl.models.demo_distance)
        "metrics": {"loss": float, "loss_recon": float, "loss_temporal": float, "eval_spearman": float | None},
        "elapsed_s": float,              # training wall time summed over resumed runs
    }

A *serving* checkpoint (:func:`serving_checkpoint`, :func:`save_serving_checkpoint`) is the same format, same
``format_version``, without the keys that only resuming training reads (:data:`RESUME_KEYS`: ``optimizer``,
``rng``): about half the file. It loads with :func:`load_checkpoint` and :func:`load_model` like any other and
scores, evaluates and serves as a reward the same; only resuming training from it is refused
(:func:`resume_state`). The models committed under ``docs/results/models`` are serving checkpoints.
"""

from __future__ import annotations

import os
import random
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy._core.multiarray import _reconstruct  # numpy 1.26 aliases numpy._core to numpy.core
from tensordict import TensorDictBase

from tvr_rl.io import disk_full, is_disk_full, remove_stale
from tvr_rl.models.assembly import TemporalVariantModel

FORMAT_VERSION = 1

# Checkpoints written before the numpy RNG key was stored as a list hold it as a numpy array: these are the only
# globals their pickles name beyond torch's weights-only set (``torch.serialization.get_unsafe_globals_in_checkpoint``).
# The names are numpy 1.x's, as pickled; under numpy 2 the same objects live in ``numpy._core``.
_NUMPY_ARRAY_GLOBALS = [
    (_reconstruct, "numpy.core.multiarray._reconstruct"),
    (np.ndarray, "numpy.ndarray"),
    (np.dtype, "numpy.dtype"),
    type(np.dtype(np.uint32)),  # numpy.dtypes.UInt32DType, which the array's dtype is built as
]


def save_checkpoint(path: str | os.PathLike, payload: dict[str, Any]) -> Path:
    """Write ``payload`` with ``torch.save`` atomically: a temporary file in the same folder, then ``os.replace``.

    A kill during the write leaves the previous checkpoint intact, and its temporary file is removed by the next
    write; a full disk is a :class:`~tvr_rl.io.DiskFullError` naming the path, nothing left behind.
    """
    path = Path(path)
    remove_stale(path.parent, f".{path.name}.tmp-")  # what a killed run left
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            torch.save(payload, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as err:
        tmp.unlink(missing_ok=True)
        if is_disk_full(err):
            raise disk_full(path, "a checkpoint") from None
        raise
    return path


REQUIRED_KEYS = ("step", "config", "model_config", "model", "anchors")
"""What every reader of a training checkpoint needs (resume also reads :data:`RESUME_KEYS`)."""

RESUME_KEYS = ("optimizer", "rng")
"""What only resuming training reads: a serving checkpoint leaves them out."""


def load_weights_only(path: str | os.PathLike, map_location: str | torch.device = "cpu") -> Any:
    """``torch.load(path, weights_only=True)``: tensors, numbers, strings, lists and dicts, no arbitrary objects.

    Checkpoints written before the numpy RNG state was stored as a list (a numpy ``uint32`` array) load too: numpy
    arrays are the one thing allowed beyond torch's weights-only set.
    """
    with torch.serialization.safe_globals(_NUMPY_ARRAY_GLOBALS):
        return torch.load(path, map_location=map_location, weights_only=True)


def weights_only_refusal(err: BaseException) -> str | None:
    """What ``torch.load(weights_only=True)`` refused to build (``"GLOBAL pathlib.PosixPath"``), or ``None`` when
    ``err`` is another failure (a truncated or garbled file)."""
    for line in str(err).splitlines():
        if "Unsupported global:" in line:
            return line.split("Unsupported global:", 1)[1].split(" was not an allowed global")[0].strip()[:200]
        if "types allowlisted via `add_safe_globals`, but got " in line:
            return line.split(", but got ", 1)[1].strip()[:200]
    return None


def load_checkpoint(path: str | os.PathLike, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Read a checkpoint written by :func:`save_checkpoint`; accepts the file or the training ``out_dir``."""
    path = Path(path)
    if path.is_dir():
        path = path / "checkpoint.pt"
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}; pass the checkpoint.pt written by tvr_rl.training.train")
    if torch.device(map_location).type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"cannot load {path} onto {str(map_location)!r}: this torch sees no CUDA; pass device cpu")
    try:
        ckpt = load_weights_only(path, map_location=map_location)
    except Exception as err:  # noqa: BLE001 - zip, pickle or EOF errors of a truncated or garbled file
        refused = weights_only_refusal(err)
        if refused is not None:
            raise ValueError(
                f"{path} holds an object that torch.load(weights_only=True) refuses ({refused}); a tvr_rl checkpoint "
                "holds tensors, numbers, strings, lists and dicts only: retrain it (tvr-rl train --restart)"
            ) from err
        raise ValueError(
            f"{path} is corrupted, torch.load failed ({type(err).__name__}: {_first_line(err)}); "
            "retrain it (tvr-rl train --restart) or restore the file"
        ) from err
    if not isinstance(ckpt, dict):
        raise ValueError(
            f"{path} is not a tvr_rl checkpoint (it holds a {type(ckpt).__name__}); pass a tvr-rl train output"
        )
    version = ckpt.get("format_version")
    if version != FORMAT_VERSION:
        raise ValueError(f"{path} has checkpoint format_version {version!r}; this code reads {FORMAT_VERSION}")
    missing = [key for key in REQUIRED_KEYS if key not in ckpt]
    if missing:
        raise ValueError(
            f"{path} is not a `tvr-rl train` checkpoint: it lacks {missing} (it holds {sorted(map(str, ckpt))}); pass "
            "the checkpoint.pt that `tvr-rl train --out DIR` writes (a SAC run's checkpoints/ hold another format)"
        )
    return ckpt


def serving_checkpoint(ckpt: dict[str, Any]) -> dict[str, Any]:
    """``ckpt`` without :data:`RESUME_KEYS` (the optimizer and RNG state): a new dict sharing the same tensors, the
    weights and anchors untouched. What is left serves the reward and the evaluation, not a resumed training."""
    return {key: value for key, value in ckpt.items() if key not in RESUME_KEYS}


def save_serving_checkpoint(src: str | os.PathLike, dst: str | os.PathLike | None = None) -> Path:
    """Write the serving copy of the checkpoint at ``src`` (a ``checkpoint.pt`` or a training ``out_dir``) to ``dst``
    (a file or a folder; default: over ``src`` itself), atomically; returns the path written.

    Before committing a model: ``python -c "from tvr_rl.training.checkpoint import save_serving_checkpoint;
    save_serving_checkpoint('models/door')"``.
    """
    src = Path(src)
    src_file = src / "checkpoint.pt" if src.is_dir() else src
    ckpt = load_checkpoint(src_file)
    if dst is None:
        dst = src_file
    dst = Path(dst)
    if dst.is_dir():
        dst = dst / "checkpoint.pt"
    return save_checkpoint(dst, serving_checkpoint(ckpt))


def resume_state(ckpt: dict[str, Any], path: str | os.PathLike) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(optimizer_state, rng_state)`` of a training checkpoint read from ``path``, to resume its training; a
    serving checkpoint (no :data:`RESUME_KEYS`) is a one-line error."""
    missing = [key for key in RESUME_KEYS if key not in ckpt]
    if missing:
        raise ValueError(
            f"{path} is a serving checkpoint (weights and anchors only, no {' or '.join(missing)} state): it cannot "
            "resume training; train into another out_dir (--out), or pass resume=False (--restart) to start over"
        )
    return ckpt["optimizer"], ckpt["rng"]


def _first_line(err: BaseException) -> str:
    text = str(err).strip()
    return text.splitlines()[0][:200] if text else "no message"


def load_model(
    path: str | os.PathLike, device: str | torch.device = "cpu"
) -> tuple[TemporalVariantModel, dict[str, torch.Tensor]]:
    """Rebuild the trained model (in eval mode) and its anchors from a checkpoint.

    Args:
        path: ``checkpoint.pt`` or the training ``out_dir``.
        device: where to put the model and the anchors.

    Returns:
        ``(model, anchors)``; ``anchors["h_0"]`` and ``anchors["h_g"]`` are ``[latent_dim]`` (mean over demos),
        ``anchors["h_0_per_demo"]`` / ``["h_g_per_demo"]`` are ``[D, latent_dim]``.

    Examples:
        The lap-joint model committed with the docs (run from the repository root; any ``tvr-rl train`` output
        works the same):

        >>> import torch
        >>> from tensordict import TensorDict
        >>> from tvr_rl.models import make_embedding_module
        >>> from tvr_rl.rewards import progress
        >>> model, anchors = load_model("docs/results/models/lap_joint")
        >>> td = TensorDict({"pixels": torch.zeros(2, 64, 64, 3, dtype=torch.uint8), "depth": torch.ones(2, 64, 64, 1)}, [2])
        >>> h = make_embedding_module(model)(td)["embedding"]
        >>> progress(h, anchors["h_0"], anchors["h_g"]).shape  # Eq. (1)
        torch.Size([2])
    """
    ckpt = load_checkpoint(path, map_location=device)
    model = TemporalVariantModel(**ckpt["model_config"]).to(device)
    model.load_state_dict(ckpt["model"])
    model.eval()
    anchors = {key: value.to(device) for key, value in ckpt["anchors"].items()}
    return model, anchors


def rng_state() -> dict[str, Any]:
    """Every RNG the process uses (torch CPU and CUDA, numpy's global, python's ``random``), in types that
    ``torch.load(weights_only=True)`` reads: numpy's ``(name, key, pos, has_gauss, cached_gaussian)`` with the
    ``uint32`` key as a list of ints (``np.random.set_state`` takes it back as it is)."""
    name, key, pos, has_gauss, cached_gaussian = np.random.get_state()
    return {
        "torch": torch.get_rng_state(),
        "numpy": (str(name), key.tolist(), int(pos), int(has_gauss), float(cached_gaussian)),
        "python": random.getstate(),
        "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else None,
    }


def set_rng_state(state: dict[str, Any]) -> None:
    """Restore what :func:`rng_state` captured (also the numpy array key of older checkpoints)."""
    torch.set_rng_state(state["torch"])
    name, key, *rest = state["numpy"]
    np.random.set_state((name, np.asarray(key, dtype=np.uint32), *rest))
    random.setstate(state["python"])
    if state.get("cuda") is not None and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def demo_endpoints(
    demo: TensorDictBase, keys: Sequence[str]
) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
    """First and last observation of one demo ``[T]``: ``s_0 = demo[0]``, ``s_g`` = ``demo[-1]["next"]`` if the demo
    stores next observations (the state after the last action), else ``demo[-1]``."""
    if demo.ndim != 1 or demo.shape[0] < 1:
        raise ValueError(f"a demo must be a TensorDict of batch size [T] with T >= 1, got {tuple(demo.shape)}")
    missing = [key for key in keys if key not in demo.keys()]
    if missing:
        raise KeyError(f"demo lacks {missing} (has {sorted(map(str, demo.keys()))}); the model reads {list(keys)}")
    first = {key: demo[key][0] for key in keys}
    last_step = demo[-1]
    has_next = "next" in demo.keys() and all(key in last_step["next"].keys() for key in keys)
    last = {key: (last_step["next"][key] if has_next else last_step[key]) for key in keys}
    return first, last


@torch.no_grad()
def compute_anchors(model: TemporalVariantModel, demos: Sequence[TensorDictBase]) -> dict[str, torch.Tensor]:
    """Anchor embeddings :math:`h(s_0)`, :math:`h(s_g)` of Eq. (1): per demo, and their mean over demos.

    Returns:
        ``{"h_0": [L], "h_g": [L], "h_0_per_demo": [D, L], "h_g_per_demo": [D, L]}`` on the CPU.
    """
    if len(demos) == 0:
        raise ValueError("compute_anchors needs at least one demo; got an empty list")
    device = next(model.parameters()).device
    was_training = model.training
    model.eval()
    h0, hg = [], []
    for demo in demos:
        first, last = demo_endpoints(demo, model.static_keys)
        h0.append(model.embed(**{k: v.to(device) for k, v in first.items()}))
        hg.append(model.embed(**{k: v.to(device) for k, v in last.items()}))
    model.train(was_training)
    h0_all, hg_all = torch.stack(h0).cpu(), torch.stack(hg).cpu()
    return {"h_0": h0_all.mean(0), "h_g": hg_all.mean(0), "h_0_per_demo": h0_all, "h_g_per_demo": hg_all}


def checkpoint_task(config: dict[str, Any]) -> str | None:
    """The task a model was trained on, from its checkpoint's ``config``: the TVFS dataset's own record
    (``data_meta["config"]["task"]``), else a top-level ``data_meta["task"]``; ``None`` when neither says."""
    data_meta = config.get("data_meta") or {}
    return (data_meta.get("config") or {}).get("task") or data_meta.get("task")


def checkpoint_render_options(config: dict[str, Any]) -> dict[str, Any]:
    """The rendering options of the demos a model was trained on (their ``env_options``, e.g. the door's
    ``camera_quality``), from its checkpoint's ``config``; door demos recorded before ``camera_quality`` existed
    were rendered ``"full"``. ``{}`` when the dataset does not say."""
    from tvr_rl.envs import recorded_render_options

    data_config = (config.get("data_meta") or {}).get("config") or {}
    demos = data_config.get("demos") or []
    if not demos:
        return {}
    return recorded_render_options(data_config.get("task"), demos[0].get("env_options") or {})


RECON_REF_QUANTILE = 0.95
RECON_REF_MAX_PAIRS = 1024


@torch.no_grad()
def reference_recon_error(
    model: TemporalVariantModel, pairs: TensorDictBase, quantile: float = RECON_REF_QUANTILE
) -> torch.Tensor:
    """The reference reconstruction error ``e_ref`` of :func:`tvr_rl.rewards.progress.novelty`: the ``quantile`` of
    the autoencoder's error over the training pairs' ``s_t`` (at most ``RECON_REF_MAX_PAIRS``, evenly spaced, so
    the value is a function of the weights and the dataset only). A scalar tensor on the CPU."""
    n = int(pairs.shape[0])
    if n < 1:
        raise ValueError("reference_recon_error needs at least one training pair")
    index = torch.linspace(0, n - 1, min(n, RECON_REF_MAX_PAIRS)).round().long().unique()
    device = next(model.parameters()).device
    was_training = model.training
    model.eval()
    errors = []
    for chunk in index.split(64):
        batch = pairs[chunk]
        _, err = model.embed_with_recon_error(**{k: batch.get(k).to(device) for k in model.static_keys})
        errors.append(err.cpu())
    model.train(was_training)
    return torch.quantile(torch.cat(errors).double(), quantile).float()
