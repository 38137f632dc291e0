"""The held-out quality of a reward of two views (ours): each view's reward and their combinations, on the same
episodes recorded once per camera.

The scripted policies act on the simulator's state, not on the images, so the same seeds give the same episodes
from every camera: :func:`paired_views_quality` checks that the paired episodes' observations are identical, scores
p along each with each view's learned reward (:func:`~tvr_rl.evaluation.metrics.progress_along_demo`) and combines
them (minimum, mean, optionally a weighted mean), with the metrics of ``tvr-rl evaluate``: VOC over the successful
held-out demos, AUROC of the final p (successful vs failed episodes).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from tensordict import TensorDictBase

from tvr_rl.analysis.ranks import auroc, value_order_correlation
from tvr_rl.evaluation.metrics import progress_along_demo
from tvr_rl.rewards import RewardSpec, make_reward_transform

Episode = tuple[TensorDictBase, dict, str]  # (demo, meta, "demos" | "failures")


def paired_views_quality(
    main: RewardSpec,
    view: RewardSpec,
    main_episodes: Sequence[Episode],
    view_episodes: Sequence[Episode],
    *,
    view_weight: float | None = None,
) -> tuple[dict, dict[str, list[np.ndarray]]]:
    """``(metrics, p)``: per combination (``main``, ``view``, ``min``, ``mean``, and ``weighted``, ``(1 - W) p_main +
    W p_view``, with ``view_weight`` W) its ``voc``, ``auroc``, ``final_p_success_min``, ``final_p_failure_max``, plus
    ``n_success`` / ``n_failed``; and each combination's p along every episode."""
    if len(main_episodes) != len(view_episodes):
        raise ValueError(f"{len(main_episodes)} episodes from the main camera, {len(view_episodes)} from the view's")
    for (a, _, _), (b, _, _) in zip(main_episodes, view_episodes, strict=True):
        if not torch.equal(a["observation"], b["observation"]):
            raise ValueError("the paired episodes differ: record both cameras with the same policy, seeds and horizon")
    if view_weight is not None and not 0 <= view_weight <= 1:
        raise ValueError(f"view_weight={view_weight} must be in [0, 1] (the view's share of the mean)")
    p = {}
    for name, spec, episodes in (("main", main, main_episodes), ("view", view, view_episodes)):
        reward = make_reward_transform(spec)
        p[name] = [progress_along_demo(reward, demo).double().numpy() for demo, _, _ in episodes]
    pairs = list(zip(p["main"], p["view"], strict=True))
    p["min"] = [np.minimum(a, b) for a, b in pairs]
    p["mean"] = [(a + b) / 2 for a, b in pairs]
    if view_weight is not None:
        p["weighted"] = [(1 - view_weight) * a + view_weight * b for a, b in pairs]
    success = [bool(meta.get("success", False)) for _, meta, _ in main_episodes]
    source = [src for _, _, src in main_episodes]
    metrics: dict = {"n_success": sum(success), "n_failed": len(success) - sum(success)}
    for name, trajs in p.items():
        good = [t for t, ok, src in zip(trajs, success, source, strict=True) if ok and src == "demos"]
        finals_s = [float(t[-1]) for t, ok in zip(trajs, success, strict=True) if ok]
        finals_f = [float(t[-1]) for t, ok in zip(trajs, success, strict=True) if not ok]
        metrics[name] = {
            "voc": value_order_correlation(good),
            "auroc": auroc(finals_s, finals_f),
            "final_p_success_min": min(finals_s),
            "final_p_failure_max": max(finals_f),
        }
    return metrics, p
