"""``tvr-rl evaluate``: the quality of a learned dense reward on demos, as numbers and as the paper's figures.

Runs a trained model over recorded demos (and, optionally, failed trajectories), computes the progress p of
Eq. (1) for every observation and writes to ``out_dir``::

    metrics.json                      # see evaluate() for the keys
    progress.csv                      # one row per observation: trajectory, t, p, progress_gt, rewards
    progress_success_vs_failure.png   # p along a successful and a failed trajectory (paper Fig. 4, lap joint)
    progress_vs_handcrafted.png       # p against hand-crafted rewards along one demo (paper Fig. 5, door)

Examples:
    >>> metrics = evaluate("docs/results/models/lap_joint_seated", "demos/expert", "reports/lap_joint",
    ...                    failures="demos/failing")  # doctest: +SKIP
    >>> metrics["voc"], metrics["auroc"]  # doctest: +SKIP
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase

import tvr_rl.evaluation.offdemo as offdemo
from tvr_rl.analysis.figures import new_figure, save_png
from tvr_rl.evaluation.metrics import (
    auroc,
    correlation_with_ground_truth,
    demo_observations,
    monotonicity_rate,
    progress_along_demo,
    value_order_correlation,
)
from tvr_rl.io import atomic_write, shown_path
from tvr_rl.logging import progress_bar
from tvr_rl.models.latent import latent_distance
from tvr_rl.rewards import (
    DemoDiscount,
    LearnedReward,
    NoveltyDiscount,
    RewardSpec,
    load_reward_model,
    make_learned_reward,
)
from tvr_rl.rewards.builder import RewardModel

FIGURES = ("progress_success_vs_failure.png", "progress_vs_handcrafted.png")
CSV_COLUMNS = ("trajectory", "source", "policy", "success", "t", "p", "progress_gt", "env_reward", "distance_reward")


@dataclass
class Trajectory:
    """One evaluated demo: the learned progress and the env's yardsticks on its ``T + 1`` observations."""

    name: str  # "<folder>/<demo_dir>"
    source: str  # "demos" or "failures"
    policy: str  # meta["policy"]: expert / inexpert / failing / ...
    success: bool  # meta["success"] (ground truth)
    p: np.ndarray  # [T + 1] learned progress, Eq. (1)
    progress_gt: np.ndarray | None = None  # [T + 1] the env's ground-truth progress
    env_reward: np.ndarray | None = None  # [T + 1], NaN at t = 0: the env's reward for arriving at obs t
    distance_reward: np.ndarray | None = None  # [T + 1] 1 - ||x_t - x_g|| / ||x_0 - x_g||
    scores: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class _LearnedReward:
    """The reward under evaluation: its spec, the composed transform, and the checkpoint's model and anchors."""

    spec: RewardSpec
    transform: LearnedReward
    loaded: RewardModel  # the checkpoint: model (eval mode), anchors, task, step

    @property
    def net(self) -> torch.nn.Module:
        return self.loaded.model

    @property
    def anchors(self) -> dict[str, torch.Tensor]:
        return self.loaded.anchors

    def discounts(self) -> str | None:
        """The discounts the reward applies to Eq. (1), named with their weights (``None``: Eq. (1) alone)."""
        novelty, demo = self.transform.part(NoveltyDiscount), self.transform.part(DemoDiscount)
        terms = [f"{novelty.weight:g} * novelty"] if novelty else []
        terms += [f"{demo.weight:g} * clip(p) * demo novelty"] if demo else []
        return " - ".join(terms) or None

    def options(self) -> dict[str, Any]:
        """What ``metrics.json`` records of the reward: the spec's fields, the novelty weight as resolved."""
        novelty = self.transform.part(NoveltyDiscount)
        options = {k: v for k, v in dataclasses.asdict(self.spec).items() if k not in ("model", "views", "weights")}
        return {**options, "novelty_weight": novelty.weight if novelty else 0.0}


# ---- files ---------------------------------------------------------------------------------------------------------
def _write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so that a reader sees the old file or the new one, never half."""
    atomic_write(path, data, fsync=False)


def _json_safe(value: Any) -> Any:
    """NaN / inf -> ``None`` (JSON has no NaN), numpy scalars -> python, recursively."""
    if isinstance(value, dict):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def resolve_checkpoint(model: str | os.PathLike) -> Path:
    """``checkpoint.pt`` itself or a training ``out_dir`` holding one; a clear error when there is none."""
    path = Path(model)
    ckpt = path / "checkpoint.pt" if path.is_dir() else path
    if not ckpt.is_file():
        raise FileNotFoundError(
            f"no trained model at {ckpt}; `tvr-rl train --out DIR` makes one (pass DIR or DIR/checkpoint.pt)"
        )
    return ckpt


def _load_trajectories(directory: str | os.PathLike) -> list[tuple[str, TensorDictBase, dict]]:
    from tvr_rl.demos.storage import demo_dirs, load_demo, load_demo_meta  # lazy: pulls in the simulators

    directory = Path(directory)
    return [(f"{directory.name}/{d.name}", load_demo(d), load_demo_meta(d)) for d in demo_dirs(directory)]


def check_demo_matches_model(model: torch.nn.Module, demo: TensorDictBase, name: str, allow_resize: bool) -> None:
    """Raise ``ValueError`` if ``demo`` lacks the model's modalities or (unless ``allow_resize``) has another size."""
    config = model.config
    have = [key for key in ("pixels", "depth") if key in demo.keys()]
    missing = [key for key in model.static_keys if key not in demo.keys()]
    if missing:
        raise ValueError(
            f"the model was trained on modalities {config['modalities']!r} (keys {list(model.static_keys)}) but demo "
            f"{name} has only {have}; record demos with the camera on, or evaluate a model trained on {have}"
        )
    size = int(config["image_size"])
    for key in model.image_keys:
        h, w = demo.get(key).shape[1:3]
        if (h, w) != (size, size) and not allow_resize:
            raise ValueError(
                f"the model was trained on {size}x{size} images but demo {name} has {key} of {h}x{w}; record demos "
                f"with `--image-size {size}`, evaluate a model trained at image_size={h}, or pass allow_resize=True"
            )


def _trajectory(
    reward: _LearnedReward, name: str, demo: TensorDictBase, meta: dict[str, Any], source: str
) -> Trajectory:
    """p of Eq. (1) on the ``T + 1`` observations of ``demo``, the env's yardsticks beside it, and the scores."""
    p = progress_along_demo(reward.transform, demo).double().numpy()
    n = len(p)
    keys = set(demo.keys())
    traj = Trajectory(name, source, str(meta.get("policy", "?")), bool(meta.get("success", False)), p)
    if "progress_gt" in keys:
        traj.progress_gt = demo_observations(demo, ["progress_gt"])["progress_gt"].double().reshape(-1).numpy()[:n]
    if ("next", "reward") in demo.keys(True):
        env_reward = demo.get(("next", "reward")).double().reshape(-1).numpy()
        traj.env_reward = np.concatenate([[np.nan], env_reward])[:n]
    if {"position", "goal_position"} <= keys:
        obs = demo_observations(demo, ["position", "goal_position"])
        dist = (obs["position"] - obs["goal_position"]).double().norm(dim=-1).numpy()[:n]
        traj.distance_reward = 1.0 - dist / max(float(dist[0]), 1e-8)  # -||x - x_g||, 0 at start, 1 at the goal
    traj.scores["voc"] = value_order_correlation(p)
    traj.scores["monotonicity"] = monotonicity_rate(p)
    traj.scores["final_p"] = float(p[-1])
    if traj.progress_gt is not None:
        corr = correlation_with_ground_truth(p, traj.progress_gt)
        traj.scores["corr_progress_gt"] = corr["spearman"]
        traj.scores["corr_progress_gt_pearson"] = corr["pearson"]
    return traj


# ---- figures -------------------------------------------------------------------------------------------------------
def reward_label(discounts: str | None = None) -> str:
    """The legend of the learned reward: Eq. (1), or Eq. (1) less its discounts (ours)."""
    return "learned progress p (Eq. 1)" if not discounts else f"learned p (Eq. 1) - {discounts}"


def _plot_progress(ax, traj: Trajectory, title: str, label: str = reward_label()) -> None:
    t = np.arange(len(traj.p))
    ax.axhline(0.0, color="0.7", lw=0.8, ls=":")
    ax.axhline(1.0, color="0.7", lw=0.8, ls=":")
    if traj.progress_gt is not None:
        ax.plot(t, traj.progress_gt, color="0.5", alpha=0.4, lw=1.5, label="ground-truth progress")
    ax.plot(t, traj.p, color="tab:blue", lw=1.5, label=label)
    ax.set_title(f"{title}\n{traj.name} ({traj.policy})", fontsize=9)
    ax.set_xlabel("step t")


def plot_success_vs_failure(
    success: Trajectory | None, failure: Trajectory | None, path: Path, label: str = reward_label()
) -> None:
    """Fig. 4 of the paper: p along a successful (left) and a failed (right) trajectory."""
    panels = [(traj, title) for traj, title in ((success, "successful"), (failure, "failed")) if traj is not None]
    fig = new_figure(4.0 * max(len(panels), 1))
    axes = fig.subplots(1, max(len(panels), 1), sharey=True, squeeze=False)[0]
    for ax, (traj, title) in zip(axes, panels, strict=False):
        _plot_progress(ax, traj, f"{title} trajectory", label)
    if len(panels) < 2:
        missing = "failed" if success is not None else "successful"
        axes[-1].text(0.5, 0.05, f"no {missing} trajectory given", transform=axes[-1].transAxes, ha="center")
    axes[0].set_ylabel("progress")
    axes[0].legend(fontsize=7, loc="best")
    save_png(fig, path)


def plot_vs_handcrafted(traj: Trajectory, path: Path, label: str = reward_label()) -> None:
    """Fig. 5 of the paper: learned p against the env's hand-crafted rewards along one demo."""
    fig = new_figure(6.0)
    ax = fig.subplots()
    t = np.arange(len(traj.p))
    ax.plot(t, traj.p, color="tab:blue", lw=1.5, label=label)
    if traj.env_reward is not None:
        ax.plot(t, traj.env_reward, color="tab:orange", lw=1.2, label="env reward")
    if traj.distance_reward is not None:
        ax.plot(t, traj.distance_reward, color="tab:green", lw=1.2, ls="--", label="1 - ||x - x_g|| / ||x_0 - x_g||")
    if traj.progress_gt is not None:
        ax.plot(t, traj.progress_gt, color="0.5", alpha=0.4, lw=1.5, label="ground-truth progress")
    ax.set_title(f"learned vs hand-crafted reward: {traj.name} ({traj.policy})", fontsize=9)
    ax.set_xlabel("step t")
    ax.set_ylabel("reward")
    ax.legend(fontsize=7, loc="best")
    save_png(fig, path)


def _write_csv(trajectories: list[Trajectory], path: Path) -> None:
    def cell(arr: np.ndarray | None, t: int) -> str:
        return "" if arr is None or not math.isfinite(arr[t]) else f"{arr[t]:.6g}"

    buf = io.StringIO()
    writer = csv.writer(buf)
    writer.writerow(CSV_COLUMNS)
    for traj in trajectories:
        for t in range(len(traj.p)):
            writer.writerow(
                [
                    traj.name,
                    traj.source,
                    traj.policy,
                    int(traj.success),
                    t,
                    cell(traj.p, t),
                    cell(traj.progress_gt, t),
                    cell(traj.env_reward, t),
                    cell(traj.distance_reward, t),
                ]
            )
    _write_atomic(path, buf.getvalue().encode())


# ---- the command ---------------------------------------------------------------------------------------------------
def evaluate(
    reward: RewardSpec | str | os.PathLike,
    demos: str | os.PathLike,
    out_dir: str | os.PathLike,
    *,
    failures: str | os.PathLike | None = None,
    device: str | torch.device = "cpu",
    tolerance: float = 0.0,
    allow_resize: bool = False,
    rollouts: int | None = None,
    rollout_horizon: int | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Evaluate a learned dense reward (Section IV-A) and write ``metrics.json``, ``progress.csv`` and two figures.

    Trajectories are labelled successful or failed by their recorded ``meta["success"]``, whichever folder they
    come from; p is Eq. (1) with the checkpoint's mean anchors ``h_0``, ``h_g``, on the ``T + 1`` observations of
    each demo (``[0..T-1]`` and the final next observation).

    Args:
        reward: the learned reward: a :class:`~tvr_rl.rewards.RewardSpec` of ``kind="dense"`` and one view (its
            model, discounts, distance, precision), or a ``checkpoint.pt`` / ``tvr-rl train`` folder (that model's
            defaults: Eq. (1) and the novelty discount where the checkpoint carries ``recon_ref``).
        demos: a demo folder (``demo_*/``, see :mod:`tvr_rl.demos.storage`) or one demo.
        out_dir: where the report goes (created).
        failures: an optional folder of failed trajectories (e.g. ``tvr-rl demo --policy failing``).
        device: where the model runs.
        tolerance: a drop of p by at most this much still counts as monotone (``monotonicity``).
        allow_resize: evaluate on demos whose images differ in size from the model's (it resizes them).
        rollouts: also roll out each off-demo policy this many times from the task's reset distribution
            (:mod:`tvr_rl.evaluation.offdemo`) and add ``offdemo_*`` to the metrics, ``offdemo.csv`` and
            ``reward_landscape.png``; ``None`` skips them.
        rollout_horizon: steps per off-demo rollout (default: the task's in ``offdemo.DEFAULT_HORIZON``).
        progress: show progress bars (trajectories scored, off-demo rollouts) on stderr.

    Returns:
        the dict written to ``metrics.json`` (NaN written as ``null``):
        ``voc`` (mean VOC over the successful demos of ``demos``), ``voc_per_demo`` (one per demo of ``demos``,
        order of ``demo_names``), ``demo_names``, ``corr_progress_gt`` / ``corr_progress_gt_pearson`` (mean over
        all trajectories), ``auroc`` (final p, successful vs failed; ``null`` with ``auroc_reason`` when one class is
        missing), ``monotonicity`` (mean over the successful demos of ``demos``), ``final_p_success``,
        ``final_p_failure``, ``n_demos``, ``n_failures`` (trajectories in the two folders), ``n_success``,
        ``n_failed`` (by label), ``trajectories`` (per-trajectory scores), ``model``, ``step``, ``model_config``,
        ``tolerance``, the reward's spec fields (``distance``, ``novelty_weight`` as resolved, ...), ``demos``,
        ``failures``, ``figures``, ``csv``; with
        ``rollouts``: ``offdemo_spearman``, ``offdemo_spearman_distance``, ``offdemo_far_high``,
        ``offdemo_spearman_raw``, ``offdemo_away_rewarded`` (each with the distance reward's), ``offdemo_per_policy``, ``offdemo_far_latent`` / ``offdemo_near_latent`` (median latent
        distances to the anchors in units of ``d(h_0, h_g)``, norms, reconstruction errors), ``offdemo_rollouts``,
        ``offdemo_seeds``, ``offdemo_task``.

    Raises:
        FileNotFoundError: no checkpoint at ``reward`` (or at its spec's ``model``) or no demos in a folder.
        ValueError: a bad ``distance``, ``rollouts`` < 1, a task without a reset distribution, or demos without the
            model's modalities / at another image size.
    """

    ckpt_path, reward = _load_reward(reward, device)

    # ---- the trajectories, checked against the model before anything is computed or written
    loaded = _load_checked(reward.net, demos, failures, allow_resize)
    task = _task(reward, loaded, ckpt_path)
    _check_rollouts(task, rollouts, rollout_horizon)  # before anything is written

    # ---- p of Eq. (1) along each trajectory, and the scores over them
    trajectories = _score_trajectories(reward, loaded, progress)
    metrics = demo_metrics(trajectories, tolerance, demos=demos, failures=failures)

    # ---- the report: figures, progress.csv, the off-demo rollouts, metrics.json
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    figures = _write_figures(trajectories, out_dir, reward_label(reward.discounts()))
    _write_csv(trajectories, out_dir / "progress.csv")
    if rollouts is not None:
        env_options = loaded[0][2].get("env_options", {})
        metrics.update(_offdemo(reward, task, int(rollouts), rollout_horizon, env_options, out_dir, progress))
    metrics.update(_what_was_evaluated(reward, ckpt_path, demos, failures, tolerance, figures))
    metrics = _json_safe(metrics)
    _write_atomic(out_dir / "metrics.json", (json.dumps(metrics, indent=2, sort_keys=True) + "\n").encode())
    return metrics


def _check_rollouts(task: str | None, rollouts: int | None, horizon: int | None) -> None:
    """The off-demo rollouts' arguments (:func:`offdemo.check_rollout_args`); a horizon without rollouts is refused."""
    if rollouts is not None:
        offdemo.check_rollout_args(task, rollouts, horizon=horizon)
    elif horizon is not None:
        raise ValueError(
            f"a rollout horizon ({horizon!r}) is for off-demo rollouts, and none were asked for; pass --rollouts N "
            "with it, or drop --rollout-horizon"
        )


def _task(reward: _LearnedReward, loaded, ckpt_path) -> str | None:
    """The task of the model and the trajectories (their recorded ``task``), which must agree; one line otherwise."""
    recorded = sorted({str(meta["task"]) for _, _, meta, _ in loaded if meta.get("task")})
    if reward.loaded.task and recorded and recorded != [reward.loaded.task]:
        raise ValueError(
            f"{ckpt_path} was trained on task {reward.loaded.task!r}, the trajectories are of {recorded}: pass "
            f"demos of {reward.loaded.task!r}, or a model of their task"
        )
    return reward.loaded.task or (recorded[0] if recorded else None)


def _load_reward(reward: RewardSpec | str | os.PathLike, device) -> tuple[Path, _LearnedReward]:
    """The checkpoint of ``reward`` (read once) and the reward it defines, built by the reward's one builder."""
    spec = reward if isinstance(reward, RewardSpec) else RewardSpec(kind="dense", model=str(reward))
    if spec.kind != "dense" or spec.views:
        raise ValueError(
            f"evaluate scores one learned model: a spec of kind=dense without views, got kind={spec.kind!r} with "
            f"{len(spec.views)} views"
        )
    ckpt_path = resolve_checkpoint(spec.model)
    spec = dataclasses.replace(spec, model=str(ckpt_path))
    loaded = load_reward_model(ckpt_path, device)
    transform = make_learned_reward(spec, device=device, models=[loaded])
    return ckpt_path, _LearnedReward(spec, transform, loaded)


def _score_trajectories(reward: _LearnedReward, loaded, progress: bool) -> list[Trajectory]:
    """:func:`_trajectory` of each loaded ``(name, demo, meta, source)``, under a progress bar."""
    trajectories = []
    with progress_bar(len(loaded), enabled=progress, desc="evaluate", unit="trajectory") as bar:
        for name, demo, meta, src in loaded:
            trajectories.append(_trajectory(reward, name, demo, meta, src))
            bar.update(1)
    return trajectories


def _what_was_evaluated(reward: _LearnedReward, ckpt_path, demos, failures, tolerance, figures) -> dict[str, Any]:
    """The keys of ``metrics.json`` that say what was evaluated, how, and which files the report holds."""
    return {
        "model": shown_path(ckpt_path),
        "step": reward.loaded.step,
        "model_config": reward.net.config,
        "tolerance": tolerance,
        **reward.options(),
        "discounts": reward.discounts(),  # what the reward subtracts from Eq. (1), with the weights; None: none
        "demos": shown_path(demos),
        "failures": None if failures is None else shown_path(failures),
        "figures": figures,
        "csv": "progress.csv",
    }


def _load_checked(net, demos, failures, allow_resize: bool) -> list[tuple[str, TensorDictBase, dict, str]]:
    """``(name, demo, meta, source)`` of every trajectory in ``demos`` (source ``"demos"``) and ``failures``
    (``"failures"``), each checked to hold the model's modalities at its image size."""
    loaded = [(*item, "demos") for item in _load_trajectories(demos)]
    if failures is not None:
        loaded += [(*item, "failures") for item in _load_trajectories(failures)]
    for name, demo, _, _ in loaded:
        check_demo_matches_model(net, demo, name, allow_resize)
    return loaded


def demo_metrics(
    trajectories: list[Trajectory],
    tolerance: float = 0.0,
    *,
    demos: str | os.PathLike = "demos",
    failures: str | os.PathLike | None = None,
) -> dict[str, Any]:
    """The on-demo scores of :func:`evaluate` over scored trajectories: VOC and monotonicity over the successful
    trajectories of ``demos``, correlation with ground truth over all, AUROC of the final p (successful vs failed),
    per-trajectory scores; ``voc_reason`` / ``auroc_reason`` say why one is missing (``demos``, ``failures``: the
    folders, for those sentences)."""
    ours = [traj for traj in trajectories if traj.source == "demos"]
    good = [traj for traj in ours if traj.success]
    final_success = [traj.scores["final_p"] for traj in trajectories if traj.success]
    final_failure = [traj.scores["final_p"] for traj in trajectories if not traj.success]
    metrics: dict[str, Any] = {
        "voc": value_order_correlation([traj.p for traj in good]) if good else None,
        "voc_per_demo": [traj.scores["voc"] for traj in ours],
        "demo_names": [traj.name for traj in ours],
        "monotonicity": float(np.mean([monotonicity_rate(traj.p, tolerance) for traj in good])) if good else None,
        "corr_progress_gt": _mean_score(trajectories, "corr_progress_gt"),
        "corr_progress_gt_pearson": _mean_score(trajectories, "corr_progress_gt_pearson"),
        "auroc": None,
        "final_p_success": final_success,
        "final_p_failure": final_failure,
        "n_demos": len(ours),
        "n_failures": len(trajectories) - len(ours),
        "n_success": len(final_success),
        "n_failed": len(final_failure),
    }
    if not good:
        metrics["voc_reason"] = f"no successful demo in {demos}; VOC and monotonicity are over successful demos"
    if final_success and final_failure:
        metrics["auroc"] = auroc(final_success, final_failure)
    else:
        missing = "failed" if final_success else "successful"
        metrics["auroc_reason"] = f"no {missing} trajectory to compare against" + (
            "; pass failures=<folder of failed demos> (tvr-rl demo --policy failing)" if failures is None else ""
        )
    metrics["trajectories"] = [
        {"name": t.name, "source": t.source, "policy": t.policy, "success": t.success, "length": len(t.p), **t.scores}
        for t in trajectories
    ]
    return metrics


def _write_figures(trajectories: list[Trajectory], out_dir: Path, label: str) -> dict[str, str]:
    """The paper's Fig. 4 (a successful and a failed trajectory, failures from ``failures`` first) and Fig. 5 (an
    inexpert demo, else the first demo, against the hand-crafted rewards); returns ``metrics["figures"]``."""
    ours = [t for t in trajectories if t.source == "demos"]
    first_success = next((t for t in trajectories if t.success), None)
    first_failure = next((t for t in trajectories if not t.success and t.source == "failures"), None)
    first_failure = first_failure or next((t for t in trajectories if not t.success), None)
    plot_success_vs_failure(first_success, first_failure, out_dir / FIGURES[0], label)
    inexpert = next((t for t in ours if t.policy == "inexpert"), ours[0])
    plot_vs_handcrafted(inexpert, out_dir / FIGURES[1], label)
    return {"success_vs_failure": FIGURES[0], "vs_handcrafted": FIGURES[1], "vs_handcrafted_demo": inexpert.name}


def _offdemo(
    reward: _LearnedReward, task, rollouts, horizon, env_options, out_dir: Path, progress: bool = False
) -> dict:
    """Off-demo rollouts, scored: the ``offdemo_*`` metrics, ``offdemo.csv`` and ``reward_landscape.png``."""

    # The task's settings that change what the camera sees or the physics, as the demos were recorded.
    options = {
        k: v for k, v in env_options.items() if k in ("clearance", "camera_quality", "reflections", "camera_name")
    }
    net, anchors = reward.net, reward.anchors
    runs = offdemo.offdemo_rollouts(
        task,
        rollouts,
        image_size=int(net.config["image_size"]),
        horizon=horizon,
        env_options=options,
        progress=progress,
    )
    scores = offdemo.score_rollouts(reward.transform, runs, model=net)
    scale = float(latent_distance(anchors["h_0"], anchors["h_g"], reward.spec.distance))
    result = offdemo.offdemo_metrics(scores, scale)
    result.update(
        offdemo_rollouts=rollouts,
        offdemo_seeds=[r.seed for r in runs],
        offdemo_task=task,
        offdemo_figure="reward_landscape.png",
        offdemo_csv="offdemo.csv",
    )
    offdemo.plot_reward_landscape(
        scores,
        out_dir / "reward_landscape.png",
        title=f"{task}: {len(runs)} off-demo rollouts from the reset distribution",
        discounts=reward.discounts(),
    )
    buf = io.StringIO()
    writer = csv.writer(buf)
    columns = list(scores)
    writer.writerow(["policy_name", *columns])
    for i in range(len(scores["p"])):
        writer.writerow([offdemo.OFFDEMO_POLICIES[int(scores["policy"][i])], *(f"{scores[c][i]:.6g}" for c in columns)])
    _write_atomic(out_dir / "offdemo.csv", buf.getvalue().encode())
    return result


def _mean_score(trajectories: list[Trajectory], key: str) -> float | None:
    values = [t.scores[key] for t in trajectories if key in t.scores and math.isfinite(t.scores[key])]
    return float(np.mean(values)) if values else None
