"""The held-out scores of a learned reward two cameras must agree on (``reward_views``, ours): VOC and AUROC of each
camera's reward and of their minimum (and mean), on the same episodes recorded once per camera.

    python tools/views_quality.py --model models/door --demos demos/door_eval --failures demos/door_failing \\
        --view-model models/door_birdview --view-demos demos/door_birdview_eval \\
        --view-failures demos/door_birdview_failing --view-novelty-weight 0 --out docs/results/door_reward_metrics_views.json

The scripted policies act on the simulator's state, not on the images, so the same seeds give the same episodes
from every camera: the tool checks that the paired episodes' observations are identical, then scores p along each
(:func:`tvr_rl.evaluation.views.paired_views_quality`: each model with its options) and the elementwise minimum, with
the metrics of ``tvr-rl evaluate``: VOC over the successful held-out demos, AUROC of the final p (successful vs
failed episodes).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch


def _trace(demo, p: dict[str, np.ndarray], every: int = 3) -> None:
    """Every ``every``-th step of one episode: the door's lever angle and hinge progress beside each reward's p."""

    def along(key):  # [T + 1]: the observations and the final next observation, as p is
        return torch.cat(
            [demo[key].reshape(demo.shape[0], -1)[:, 0], demo["next", key].reshape(demo.shape[0], -1)[-1:, 0]]
        )

    lever, hinge = along("handle_angle").numpy(), along("progress_gt").numpy()
    print("| step | lever (rad) | hinge progress | " + " | ".join(f"p {k}" for k in p) + " |")
    print("|---" * (3 + len(p)) + "|")
    for t in [*range(0, len(lever) - 1, every), len(lever) - 1]:
        print(f"| {t} | {lever[t]:.2f} | {hinge[t]:.2f} | " + " | ".join(f"{v[t]:.2f}" for v in p.values()) + " |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    for prefix in ("", "view-"):
        parser.add_argument(f"--{prefix}model", required=True)
        parser.add_argument(f"--{prefix}demos", type=Path, required=True, help="held-out expert demos of this camera")
        parser.add_argument(f"--{prefix}failures", type=Path, required=True, help="failing demos of this camera")
        parser.add_argument(f"--{prefix}novelty-weight", type=float, default=None, help="w; default: the model's")
    parser.add_argument(
        "--view-weight",
        type=float,
        default=None,
        help="also score the weighted mean (1 - W) p_model + W p_view (reward_views_weights=[1-W,W], ours)",
    )
    parser.add_argument(
        "--trace", type=int, default=None, metavar="K", help="print each view's p along held-out expert K (door)"
    )
    parser.add_argument("--out", type=Path, default=None, help="write the metrics here (JSON)")
    args = parser.parse_args()

    from tvr_rl.demos import load_demos_with_meta
    from tvr_rl.evaluation.views import paired_views_quality
    from tvr_rl.rewards import RewardSpec

    sets = {}
    for prefix, (demos, failures) in {
        "main": (args.demos, args.failures),
        "view": (args.view_demos, args.view_failures),
    }.items():
        sets[prefix] = [(d, m, "demos") for d, m in load_demos_with_meta(demos)]
        sets[prefix] += [(d, m, "failures") for d, m in load_demos_with_meta(failures)]
    main_spec = RewardSpec(kind="dense", model=str(args.model), novelty_weight=args.novelty_weight)
    view_spec = RewardSpec(kind="dense", model=str(args.view_model), novelty_weight=args.view_novelty_weight)
    try:
        out, p = paired_views_quality(main_spec, view_spec, sets["main"], sets["view"], view_weight=args.view_weight)
    except ValueError as err:
        raise SystemExit(str(err)) from None
    if args.trace is not None:
        _trace(sets["main"][args.trace][0], {k: v[args.trace] for k, v in p.items() if k not in ("min", "mean")})
    for name in p:
        m = out[name]
        print(
            f"{name:8s}: VOC {m['voc']:.3f}, AUROC {m['auroc']:.3f} (final p: successes >= "
            f"{m['final_p_success_min']:.3f}, failures <= {m['final_p_failure_max']:.3f})"
        )
    out["config"] = {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()}
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(out, indent=2) + "\n")
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
