"""The held-out scores of a learned reward two cameras must agree on (``reward_views``, ours): VOC and AUROC of each
camera's reward and of their minimum (and mean), on the same episodes recorded once per camera.

    python tools/views_quality.py --model models/door --demos demos/door_eval --failures demos/door_failing \\
        --view-model models/door_birdview --view-demos demos/door_birdview_eval \\
        --view-failures demos/door_birdview_failing --view-novelty-weight 0 --out docs/results/door_reward_metrics_views.json

The scripted policies act on the simulator's state, not on the images, so the same seeds give the same episodes
from every camera: the tool checks that the paired episodes' observations are identical, then scores p along each
(:func:`tvr_rl.evaluation.metrics.progress_along_demo`, each model with its options) and the elementwise minimum, with
the metrics of ``tvr-rl evaluate``: VOC over the successful held-out demos, AUROC of the final p (successful vs
failed episodes).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch


def _scores(model: str, novelty_weight: float | None, paired: list) -> list[np.ndarray]:
    from tvr_rl.evaluation.metrics import progress_along_demo
    from tvr_rl.rewards import RewardSpec, make_reward_transform

    reward = make_reward_transform(RewardSpec(kind="dense", model=str(model), novelty_weight=novelty_weight))
    return [progress_along_demo(reward, demo).double().numpy() for demo in paired]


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
    from tvr_rl.evaluation.metrics import auroc, value_order_correlation

    sets = {}
    for prefix, (demos, failures) in {
        "main": (args.demos, args.failures),
        "view": (args.view_demos, args.view_failures),
    }.items():
        sets[prefix] = [(d, m, "demos") for d, m in load_demos_with_meta(demos)]
        sets[prefix] += [(d, m, "failures") for d, m in load_demos_with_meta(failures)]
    if len(sets["main"]) != len(sets["view"]):
        raise SystemExit(f"{len(sets['main'])} episodes from the model's camera, {len(sets['view'])} from the view's")
    for (a, _, _), (b, _, _) in zip(sets["main"], sets["view"], strict=True):
        if not torch.equal(a["observation"], b["observation"]):
            raise SystemExit("the paired episodes differ (record both cameras with the same policy, seeds, horizon)")
    success = [bool(meta.get("success", False)) for _, meta, _ in sets["main"]]
    source = [src for _, _, src in sets["main"]]
    p = {
        "main": _scores(args.model, args.novelty_weight, [d for d, _, _ in sets["main"]]),
        "view": _scores(args.view_model, args.view_novelty_weight, [d for d, _, _ in sets["view"]]),
    }
    p["min"] = [np.minimum(a, b) for a, b in zip(p["main"], p["view"], strict=True)]
    p["mean"] = [(a + b) / 2 for a, b in zip(p["main"], p["view"], strict=True)]  # reward_views_reduce=mean
    if args.view_weight is not None:
        if not 0 <= args.view_weight <= 1:
            raise SystemExit(f"--view-weight {args.view_weight} must be in [0, 1] (the view's share of the mean)")
        w = args.view_weight
        p["weighted"] = [(1 - w) * a + w * b for a, b in zip(p["main"], p["view"], strict=True)]
    if args.trace is not None:
        _trace(sets["main"][args.trace][0], {k: v[args.trace] for k, v in p.items() if k not in ("min", "mean")})
    out = {"n_success": sum(success), "n_failed": len(success) - sum(success)}
    for name, trajs in p.items():
        good = [t for t, ok, src in zip(trajs, success, source, strict=True) if ok and src == "demos"]
        finals_s = [float(t[-1]) for t, ok in zip(trajs, success, strict=True) if ok]
        finals_f = [float(t[-1]) for t, ok in zip(trajs, success, strict=True) if not ok]
        out[name] = {
            "voc": value_order_correlation(good),
            "auroc": auroc(finals_s, finals_f),
            "final_p_success_min": min(finals_s),
            "final_p_failure_max": max(finals_f),
        }
        print(
            f"{name:8s}: VOC {out[name]['voc']:.3f}, AUROC {out[name]['auroc']:.3f} (final p: successes >= "
            f"{min(finals_s):.3f}, failures <= {max(finals_f):.3f})"
        )
    out["config"] = {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()}
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(out, indent=2) + "\n")
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
