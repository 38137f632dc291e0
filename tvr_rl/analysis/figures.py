"""The figure helpers every PNG of the package shares (the learning curves' neighbours: ``tvr-rl evaluate``'s
progress figures, the off-demo reward landscape, the training loss curve): a matplotlib ``Figure`` without pyplot,
written atomically as a PNG."""

from __future__ import annotations

import io
import os
from pathlib import Path

from tvr_rl.io import atomic_write

HEIGHT = 3.2
DPI = 110


def new_figure(width: float):
    """A ``matplotlib.figure.Figure`` ``width`` inches wide, :data:`HEIGHT` high, constrained layout. No pyplot:
    the Agg canvas renders PNGs without touching matplotlib's global state."""
    from matplotlib.figure import Figure  # lazy: matplotlib only for the commands that draw

    return Figure(figsize=(width, HEIGHT), dpi=DPI, layout="constrained")


def save_png(fig, path: str | os.PathLike) -> Path:
    """Write ``fig`` to ``path`` as a PNG so that a reader sees the old file or the new one, never half; returns
    the path."""
    path = Path(path)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    atomic_write(path, buf.getvalue(), fsync=False)
    return path
