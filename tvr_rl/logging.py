"""Run directories and metric sinks: a headered CSV per split always; wandb and TensorBoard optional.

A run directory is ``<runs_dir>/<experiment>/<task>/<reward>/seed_<k>/``::

    config.yaml          # the resolved config of the run
    meta.json            # git commit, package versions, command line, host, CPU model, start times (one per launch)
    metrics/train.csv    # one row per log interval; append-only, flushed after every row
    metrics/eval.csv     # one row per evaluation; columns include env_steps and success_rate
    checkpoints/         # tvr_rl.rl.checkpoint

The CSV files are the source of truth (readable with no account); wandb and TensorBoard mirror them.
Only scalars are logged: 1-element tensors and numpy scalars become Python numbers, and a
multi-element tensor raises instead of being written as a string.

Examples:
    >>> import tempfile
    >>> sink = CSVSink(tempfile.mkdtemp() + "/eval.csv", ["env_steps", "success_rate"])
    >>> sink.write({"env_steps": 0, "success_rate": torch.tensor([0.5])})
    >>> sink.rows()[0]["success_rate"]
    '0.5'
"""

from __future__ import annotations

import csv
import io
import json
import os
import platform
import subprocess
import sys
import time
import uuid
import warnings
from collections.abc import Iterable, Sequence
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from tvr_rl.extras import missing_extra
from tvr_rl.io import atomic_write

LOGGERS = ("csv", "wandb", "tensorboard")
WANDB_MODES = ("auto", "online", "offline", "disabled")
"""The wandb mirror's modes: ``auto`` is ``WANDB_MODE`` when set, else online when ``WANDB_API_KEY`` is set, else
offline."""
PACKAGES = (
    "tvr_rl",
    "torch",
    "torchrl",
    "tensordict",
    "numpy",
    "pybullet",
    "robosuite",
    "mujoco",
    "hydra-core",
    "wandb",
)


def check_backend(backend: str) -> None:
    """Refuse an unknown metric backend, or one whose package is missing, before anything is written."""
    if backend not in LOGGERS:
        raise ValueError(f"unknown logger {backend!r}; valid loggers: {list(LOGGERS)}")
    if backend == "wandb":
        try:
            import wandb  # noqa: F401
        except ModuleNotFoundError as err:
            raise missing_extra(err.name, "wandb", "logger=wandb", instead="use logger=csv") from None
    if backend == "tensorboard":
        try:
            from torch.utils.tensorboard import SummaryWriter  # noqa: F401
        except ImportError:  # torch's own ImportError, which names no module
            raise missing_extra(
                "tensorboard", "tensorboard", "logger=tensorboard", instead="pip install tensorboard, or use logger=csv"
            ) from None


def progress_bar(
    total: int | None, *, initial: int = 0, enabled: bool | str = True, desc: str | None = None, unit: str = "it"
) -> tqdm:
    """A tqdm bar on stderr (rate, elapsed and ETA; callers add their own fields with ``set_postfix``).

    ``enabled``: ``True`` / ``False``, or ``"auto"``: shown only when stderr is a terminal (so the logs of a sweep's
    jobs do not fill with redrawn bars). Its ``write(text, file=sys.stdout)`` prints a line above the bar.
    """
    if enabled not in (True, False, "auto"):
        raise ValueError(f"a progress bar is enabled by true, false or auto (on a terminal only), got {enabled!r}")
    disable = None if enabled == "auto" else not enabled  # tqdm: None = off unless a terminal
    return tqdm(
        total=total, initial=initial, disable=disable, desc=desc, unit=unit, dynamic_ncols=True, file=sys.stderr
    )


def run_directory(runs_dir: str | os.PathLike, experiment: str, task: str, reward: str, seed: int) -> Path:
    """``<runs_dir>/<experiment>/<task>/<reward>/seed_<seed>`` (not created)."""
    for name, value in (("experiment", experiment), ("task", task), ("reward", reward)):
        if not value or "/" in str(value) or str(value).startswith("."):
            raise ValueError(f"{name} must be a plain folder name (no '/', not starting with '.'), got {value!r}")
    return Path(runs_dir) / experiment / task / reward / f"seed_{int(seed)}"


def to_scalar(value: Any) -> float | int | str | None:
    """A loggable Python scalar from a number, 1-element tensor / array, bool or string.

    Raises:
        ValueError: for a tensor or array of more than one element (log its mean or each element).
        TypeError: for any other type.
    """
    if value is None or isinstance(value, (str, bool, int, float)):
        return value
    if isinstance(value, (torch.Tensor, np.ndarray)):
        count = value.size if isinstance(value, np.ndarray) else value.numel()
        if count != 1:
            raise ValueError(
                f"only scalars are logged, got a tensor of shape {tuple(value.shape)}; log value.mean() or one element"
            )
        return value.item()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"cannot log a {type(value).__name__}; pass a number, a 1-element tensor or a string")


def git_commit(cwd: str | os.PathLike | None = None) -> str | None:
    """``git rev-parse HEAD`` of ``cwd`` (None outside a repository or without git)."""
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


def package_versions(packages: Iterable[str] = PACKAGES) -> dict[str, str | None]:
    """Installed versions of ``packages`` (None where absent)."""
    versions = {}
    for name in packages:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions


def _cpuinfo() -> dict[str, str]:
    """The first processor's fields of ``/proc/cpuinfo`` (empty where there is none)."""
    fields: dict[str, str] = {}
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            fields.setdefault(key.strip(), value.strip())
    except OSError:
        pass
    return fields


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``; ``platform.processor()`` elsewhere): float results, and so a seed's
    curve, are only the same on the same kind of CPU, so every run records it."""
    return _cpuinfo().get("model name") or platform.processor() or platform.machine()


def cpu_kind() -> dict[str, str | None]:
    """What tells two CPUs with one model name apart (``/proc/cpuinfo``'s family and model numbers, e.g. an "AMD EPYC"
    of family 25 or 26) and the vector instructions torch's kernels dispatch to (``torch.backends.cpu``: ``"AVX2"``,
    ``"AVX512"``, ...): both change float round-off, so a seed's curve is the same run only where they match."""
    fields = _cpuinfo()
    try:
        import torch

        capability = torch.backends.cpu.get_cpu_capability()
    except (ImportError, AttributeError):
        capability = None
    return {
        "cpu_family": fields.get("cpu family"),
        "cpu_model_number": fields.get("model"),
        "cpu_capability": capability,
    }


def write_meta(run_dir: str | os.PathLike, *, command: Sequence[str] | None = None, extra: dict | None = None) -> dict:
    """Write (or extend, on resume) ``meta.json``: git commit, versions, command line; one entry per launch."""
    path = Path(run_dir) / "meta.json"
    meta = json.loads(path.read_text()) if path.is_file() else {"launches": []}
    launch = {
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "command": list(sys.argv if command is None else command),
        "cwd": os.getcwd(),
        "git_commit": git_commit(Path(__file__).resolve().parent),
        "packages": package_versions(),
        "python": sys.version.split()[0],
        "host": platform.node(),
        "platform": platform.platform(),
        "cpu": cpu_model(),
        "cpu_count": os.cpu_count(),
        **cpu_kind(),
        **(extra or {}),
    }
    meta["launches"].append(launch)
    meta.update({k: launch[k] for k in ("git_commit", "packages", "command")})
    atomic_write(path, json.dumps(meta, indent=2), fsync=False)
    return meta


class CSVSink:
    """An append-only, headered CSV file with a fixed set of columns, flushed after every row.

    Args:
        path: the file (its folder is created).
        columns: the header; a row may omit columns (empty cells) but not add new ones.

    Reopening an existing file checks its header is ``columns`` and appends after its rows. A file replaced or
    deleted under a running sink (``git stash`` / ``git checkout`` of committed run metrics while the run goes on)
    would otherwise take the rows that follow into the unlinked file, silently: the next :meth:`write` puts this
    sink's own rows back at ``path`` instead, and warns.
    """

    def __init__(self, path: str | os.PathLike, columns: Sequence[str]):
        self.path = Path(path)
        self.columns = list(columns)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.path.is_file() and self.path.stat().st_size > 0:
            with open(self.path, newline="") as f:
                header = next(csv.reader(f), None)
            if header != self.columns:
                raise ValueError(
                    f"{self.path} has columns {header}, this run writes {self.columns}; "
                    "use a new experiment name (or delete the file) instead of mixing two layouts"
                )
        else:
            with open(self.path, "w", newline="") as f:
                csv.writer(f).writerow(self.columns)
        self._open()

    def _open(self) -> None:
        self._file = open(self.path, "a+", newline="")  # noqa: SIM115 - held for appends; "+" to read it back
        self._writer = csv.DictWriter(self._file, fieldnames=self.columns)

    def _restore_if_replaced(self) -> None:
        """If ``path`` is no longer the file this sink appends to, write this sink's rows back there."""
        try:
            same = os.path.samestat(os.fstat(self._file.fileno()), os.stat(self.path))
        except FileNotFoundError:
            same = False
        if same:
            return
        self._file.seek(0)
        mine = self._file.read()
        self._file.close()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(self.path, mine)
        warnings.warn(
            f"{self.path} was replaced or deleted while this run wrote it (a git stash or checkout?); "
            "rewrote it with this run's rows",
            stacklevel=3,
        )
        self._open()

    def write(self, row: dict[str, Any]) -> None:
        """Append ``row`` (values through :func:`to_scalar`) and flush it to disk."""
        unknown = sorted(set(row) - set(self.columns))
        if unknown:
            raise KeyError(f"{self.path.name} has no column(s) {unknown}; its columns are {self.columns}")
        self._restore_if_replaced()
        self._writer.writerow({key: to_scalar(value) for key, value in row.items()})
        self._file.flush()
        os.fsync(self._file.fileno())

    def rows(self) -> list[dict[str, str]]:
        """Every row written so far, as strings."""
        with open(self.path, newline="") as f:
            return list(csv.DictReader(f))

    def truncate_after(self, column: str, value: float) -> int:
        """Drop rows whose ``column`` is greater than ``value`` (resume); returns how many were dropped."""
        self._file.close()
        rows = self.rows()
        kept = [row for row in rows if row.get(column) not in (None, "") and float(row[column]) <= value]
        text = io.StringIO(newline="")
        writer = csv.DictWriter(text, fieldnames=self.columns)
        writer.writeheader()
        writer.writerows(kept)
        atomic_write(self.path, text.getvalue())
        self._open()
        return len(rows) - len(kept)

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()


class WandbSink:
    """Mirror of the CSV rows to wandb; ``mode="auto"`` is ``WANDB_MODE`` when set, else online when ``WANDB_API_KEY``
    is set, else offline."""

    def __init__(
        self, run_dir: Path, *, project: str, name: str, config: dict, mode: str = "auto", group: str | None = None
    ):
        try:
            import wandb
        except ModuleNotFoundError as err:
            raise missing_extra(err.name, "wandb", "logger=wandb", instead="use logger=csv") from None

        if mode == "auto":
            mode = os.environ.get("WANDB_MODE") or ("online" if os.environ.get("WANDB_API_KEY") else "offline")
        if mode == "auto" or mode not in WANDB_MODES:  # auto resolved above; WANDB_MODE may say anything
            raise ValueError(f"logger.wandb_mode must be auto, online, offline or disabled, got {mode!r}")
        id_file = run_dir / "wandb_id.txt"
        run_id = id_file.read_text().strip() if id_file.is_file() else uuid.uuid4().hex[:12]
        id_file.write_text(run_id)
        self.run = wandb.init(
            project=project,
            name=name,
            group=group,
            id=run_id,
            resume="allow",
            dir=str(run_dir),
            config=config,
            mode=mode,
        )

    def write(self, split: str, row: dict[str, Any], step: int) -> None:
        self.run.log({f"{split}/{k}": to_scalar(v) for k, v in row.items() if v is not None}, step=int(step))

    def close(self) -> None:
        self.run.finish()


class TensorBoardSink:
    """Mirror of the CSV rows to TensorBoard event files in ``<run_dir>/tensorboard`` (needs ``tensorboard``)."""

    def __init__(self, run_dir: Path):
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:  # torch's own ImportError, which names no module
            raise missing_extra(
                "tensorboard", "tensorboard", "logger=tensorboard", instead="pip install tensorboard, or use logger=csv"
            ) from None
        self.writer = SummaryWriter(str(run_dir / "tensorboard"))

    def write(self, split: str, row: dict[str, Any], step: int) -> None:
        for key, value in row.items():
            value = to_scalar(value)
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                self.writer.add_scalar(f"{split}/{key}", value, int(step))
        self.writer.flush()

    def close(self) -> None:
        self.writer.close()


class MetricLogger:
    """The metric sinks of one run: ``metrics/<split>.csv`` always, plus the optional mirror.

    Args:
        run_dir: the run directory.
        columns: ``{split: [column, ...]}``; every split has a CSV file with that header.
        backend: ``csv``, ``wandb`` or ``tensorboard`` (the latter two also write the CSVs).
        step_key: the column that orders rows (``env_steps``), used as the mirrors' step and by :meth:`truncate`.
        wandb_options: ``project``, ``name``, ``group``, ``mode``, ``config`` for :class:`WandbSink`.
        metrics_dir: the CSV files' folder, relative to ``run_dir`` (``"."``: ``run_dir`` itself, as ``tvr-rl train``
            writes ``train.csv`` beside its checkpoint).
    """

    def __init__(
        self,
        run_dir: str | os.PathLike,
        columns: dict[str, Sequence[str]],
        *,
        backend: str = "csv",
        step_key: str = "env_steps",
        wandb_options: dict | None = None,
        metrics_dir: str = "metrics",
    ):
        if backend not in LOGGERS:
            raise ValueError(f"unknown logger {backend!r}; valid loggers: {list(LOGGERS)}")
        self.run_dir = Path(run_dir)
        self.step_key = step_key
        for split, cols in columns.items():
            if step_key not in cols:
                raise ValueError(f"split {split!r} must have a {step_key!r} column, got {list(cols)}")
        folder = self.run_dir / metrics_dir
        self.csv = {split: CSVSink(folder / f"{split}.csv", cols) for split, cols in columns.items()}
        self.mirror: WandbSink | TensorBoardSink | None = None
        if backend == "wandb":
            self.mirror = WandbSink(self.run_dir, **(wandb_options or {}))
        elif backend == "tensorboard":
            self.mirror = TensorBoardSink(self.run_dir)

    def log(self, split: str, row: dict[str, Any]) -> None:
        """Append ``row`` (which must hold the step key) to ``split``'s CSV and the mirror."""
        if split not in self.csv:
            raise KeyError(f"unknown split {split!r}; this logger has {sorted(self.csv)}")
        if self.step_key not in row:
            raise KeyError(f"a row must hold {self.step_key!r}, got {sorted(row)}")
        self.csv[split].write(row)
        if self.mirror is not None:
            self.mirror.write(split, row, to_scalar(row[self.step_key]))

    def truncate(self, step: float) -> dict[str, int]:
        """Drop CSV rows newer than ``step`` (rows a killed run wrote after its last checkpoint)."""
        return {split: sink.truncate_after(self.step_key, step) for split, sink in self.csv.items()}

    def close(self) -> None:
        for sink in self.csv.values():
            sink.close()
        if self.mirror is not None:
            self.mirror.close()
