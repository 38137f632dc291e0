"""What a SAC run's policy does: one evaluation episode of a checkpoint, as frames with the rewards beside them.

    python tools/episode_frames.py <run dir> --frames 100000 [--episode 0] --out figure.png

:func:`tvr_rl.rl.reevaluate.episode_figure`: the run's evaluation env and deterministic actor play evaluation
episode ``--episode`` (seed ``eval.seed_offset + episode``, as the run's evaluation does); six camera frames (a run
whose reward renders them) above the learned progress p and ``progress_gt`` against the step.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from tvr_rl.rl.reevaluate import episode_figure


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", type=Path, help="a SAC run directory (config.yaml, checkpoints/)")
    parser.add_argument("--frames", type=int, required=True, help="the checkpoint's env steps")
    parser.add_argument("--episode", type=int, default=0, help="which evaluation episode (0 .. eval.episodes - 1)")
    parser.add_argument("--out", type=Path, required=True, help="the figure to write (.png)")
    args = parser.parse_args()
    try:
        summary = episode_figure(args.run, args.frames, args.out, args.episode)
    except ValueError as err:
        raise SystemExit(str(err)) from None
    p = "" if summary["p"] is None else f", final p={summary['p']:.3f}"
    print(f"wrote {args.out}: {summary['steps']} steps, success={summary['success']}, "
          f"final progress_gt={summary['progress_gt']:.3f}{p}")  # fmt: skip


if __name__ == "__main__":
    main()
