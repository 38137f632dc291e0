"""The loss curve of a representation training run: ``train.csv`` of ``tvr-rl train`` as ``loss_curve.png``.

Examples:
    >>> from tvr_rl.analysis.training import plot_loss_curve
    >>> plot_loss_curve("models/lap_joint/train.csv", "models/lap_joint/loss_curve.png")  # doctest: +SKIP
    PosixPath('models/lap_joint/loss_curve.png')
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from tvr_rl.analysis.curves import read_csv_column
from tvr_rl.analysis.figures import new_figure, save_png

LOSS_CURVE = "loss_curve.png"
"""The figure's name beside the checkpoint (``out_dir/loss_curve.png``)."""

LOSS_TERMS = {
    "loss": "total loss (the paper's: l = l_recon + λ l_temporal, Eq. 8)",
    "loss_recon": "l_recon (unweighted)",
    "loss_temporal": "l_temporal (unweighted)",
    "vip_initial": "VIP: (1 - γ) E[-V(o_0; g)]",
    "vip_log_mean_exp": "VIP: log E[exp(-(r + γ V' - V))]",
}
"""The columns drawn (those a ``train.csv`` has): the total and each objective's terms."""


def plot_loss_curve(csv_path: str | os.PathLike, png_path: str | os.PathLike) -> Path:
    """Draw the losses of ``train.csv`` against the optimizer step (log scale), and the demos' ``eval_spearman``
    (the VOC of Eq. (1) along the training demos) on a second panel; write the PNG atomically.

    Args:
        csv_path: a ``train.csv`` of :func:`tvr_rl.training.train` (columns ``step``, ``loss``, ``loss_recon``,
            ``loss_temporal``, ``eval_spearman`` ...). Rows with an empty cell are skipped per column.
        png_path: the figure to write.

    Returns:
        ``png_path``.

    Raises:
        FileNotFoundError: there is no ``csv_path``.
    """
    csv_path, png_path = Path(csv_path), Path(png_path)
    if not csv_path.is_file():
        raise FileNotFoundError(f"no training log at {csv_path}; `tvr-rl train --out DIR` writes DIR/train.csv")
    fig = new_figure(9.0)
    ax_loss, ax_eval = fig.subplots(1, 2, gridspec_kw={"width_ratios": [2, 1]})
    with open(csv_path, newline="") as f:
        header = f.readline().strip().split(",")
    for column, label in LOSS_TERMS.items():
        if column not in header:
            continue
        steps, values = read_csv_column(csv_path, column, step_key="step")
        positive = values > 0  # a log axis shows no zero
        if positive.any():
            ax_loss.plot(steps[positive], values[positive], lw=1.3, label=label)
    ax_loss.set_yscale("log")
    ax_loss.set_xlabel("optimizer step")
    ax_loss.set_ylabel("loss")
    ax_loss.set_title(f"training loss: {csv_path.parent.name}", fontsize=9)
    ax_loss.grid(alpha=0.3)
    if ax_loss.get_lines():
        ax_loss.legend(fontsize=7, loc="best")
    steps, values = read_csv_column(csv_path, "eval_spearman", step_key="step")
    finite = np.isfinite(values)
    ax_eval.plot(steps[finite], values[finite], color="tab:purple", marker="o", ms=3, lw=1.2)
    ax_eval.set_ylim(-1.05, 1.05)
    ax_eval.axhline(1.0, color="0.7", lw=0.8, ls=":")
    ax_eval.set_xlabel("optimizer step")
    ax_eval.set_ylabel("eval_spearman")
    ax_eval.set_title("VOC of Eq. (1) along the training demos", fontsize=9)
    ax_eval.grid(alpha=0.3)
    return save_png(fig, png_path)
