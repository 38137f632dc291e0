"""The learned reward where a policy goes: off-demo rollouts from the task's reset distribution, scored.

On the demos' path a reward can be excellent and still teach nothing: RL explores, and what counts is how the
reward ranks the states exploration visits. This module rolls out off-demo policies from the env's own reset
distribution, scores every visited observation with the learned progress p (Eq. (1)) and with the normalised
distance reward, and compares both with the simulator's ground-truth progress (never an input to the reward):

- ``offdemo_spearman``: Spearman of p against ``progress_gt`` over all visited states (pooled);
- ``offdemo_spearman_distance``: the same for ``1 - ||x - x_g|| / ||x_0 - x_g||`` (the yardstick);
- ``offdemo_far_high``: the share of far states (``progress_gt < 0.3``) with ``p > 0.5``;
- ``offdemo_spearman_raw``: Spearman of p against the *unclipped* ground truth (``TaskSim.progress_raw``: below 0
  when the state is farther from done than the rollout's start, which ``progress_gt``'s clipping hides);
- ``offdemo_away_rewarded``: the share of states farther from done than their rollout's start
  (``progress_raw < 0``) whose reward is higher than the reward at that start — moving away pays, the exploit
  RL finds first (0 is right; the distance reward's own share beside it).

The policies (``OFFDEMO_POLICIES``), the same for every task:

- ``random``: uniform random actions in the action box;
- ``noisy_expert``: the task's scripted expert with Gaussian action noise (sigma 0.5 of the action range);
- ``away_back``: the expert's action negated for a random 15-40 steps (it moves away from the goal: on the lap
  joint B rises and drifts off the seat, on the door the gripper backs away from the handle), then the expert,
  restarted, brings it back;
- ``drift``: one random action, drawn at the start, held for the whole rollout: it goes as far as the task's
  workspace lets it in one direction, as an early SAC policy does (the states where a reward is exploited).

Rollout ``i`` of policy ``k`` resets with seed ``OFFDEMO_SEED_OFFSET + 1000 * k + i`` (the ``eval`` block; a
``tune`` block 100,000 higher is for choosing settings): fixed, and disjoint from every other seed of the project
(demos use small seeds, SAC training seeds and their resumes stay below 2**31, SAC evaluation starts at 10,000).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict

from tvr_rl.analysis.figures import new_figure, save_png
from tvr_rl.evaluation.metrics import spearman
from tvr_rl.logging import progress_bar
from tvr_rl.models.latent import latent_distance

OFFDEMO_POLICIES = ("random", "noisy_expert", "away_back", "drift")
OFFDEMO_SEED_OFFSET = 2_000_000_000
NOISE_SIGMA = 0.5
AWAY_STEPS = (15, 40)
FAR_PROGRESS = 0.3  # progress_gt below this is "far from the goal"
HIGH_P = 0.5  # a learned p above this on a far state is a reward that points the wrong way
DEFAULT_HORIZON = {"lap_joint": 100, "door": 150}


@dataclass
class Rollout:
    """One off-demo rollout: the ``T + 1`` observations it visited (numpy), and where it came from."""

    policy: str
    seed: int
    # key -> [T + 1, ...]: pixels, depth, pose (where the task has it), position, goal_position, progress_gt and progress_raw (the unclipped
    # ground truth, TaskSim.progress_raw)
    obs: dict[str, np.ndarray]


SPLITS = {"eval": 0, "tune": 100_000}
"""Seed blocks: ``eval`` is what ``tvr-rl evaluate --rollouts`` reports; ``tune`` is for choosing settings (such
as the novelty weight) so that the reported states are never the ones tuned on."""


def offdemo_seed(policy: str, index: int, split: str = "eval") -> int:
    """The reset seed of rollout ``index`` of ``policy`` in ``split`` (fixed; see the module docstring)."""
    return OFFDEMO_SEED_OFFSET + SPLITS[split] + 1000 * OFFDEMO_POLICIES.index(policy) + int(index)


def check_rollout_args(
    task: str | None, rollouts: int, policies: Sequence[str] = OFFDEMO_POLICIES, horizon: int | None = None
) -> None:
    """A one-line ``ValueError`` for a bad rollout count or horizon, a task without a reset distribution or an
    unknown policy."""
    from tvr_rl.envs import TASKS

    if isinstance(rollouts, bool) or not isinstance(rollouts, (int, np.integer)) or not 1 <= rollouts <= 1000:
        raise ValueError(
            f"rollouts must be an integer >= 1 (rollouts per off-demo policy, at most 1000: one seed block), got {rollouts!r}"
        )
    if task not in TASKS:
        raise ValueError(
            f"off-demo rollouts need a task with a reset distribution, one of {sorted(TASKS)}; got task {task!r} "
            "(train on a TVFS dataset of one of them, or evaluate without rollouts)"
        )
    if horizon is not None and (isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 1):
        raise ValueError(f"the rollout horizon must be an integer >= 1 (steps per rollout), got {horizon!r}")
    if horizon is None and task not in DEFAULT_HORIZON:
        raise ValueError(
            f"task {task!r} has no default off-demo rollout horizon; pass one (--rollout-horizon, e.g. 100)"
        )
    bad = [name for name in policies if name not in OFFDEMO_POLICIES]
    if bad or not policies:
        raise ValueError(f"off-demo policies must be among {list(OFFDEMO_POLICIES)}, got {list(policies)}")


class _OffDemoPolicy:
    """``random`` / ``noisy_expert`` / ``away_back`` on top of the task's scripted expert."""

    def __init__(self, name: str, task: str, env, seed: int, action_dim: int):
        from tvr_rl.demos.policies import make_policy

        self.name, self.action_dim = name, action_dim
        self.rng = np.random.default_rng([seed, 7])
        self.expert = make_policy(task, "expert", env, seed) if name in ("noisy_expert", "away_back") else None
        self.away = int(self.rng.integers(AWAY_STEPS[0], AWAY_STEPS[1] + 1))
        self.held = self.rng.uniform(-1.0, 1.0, action_dim)
        self.t = 0

    def __call__(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        self.t += 1
        if self.name == "random":
            return self.rng.uniform(-1.0, 1.0, self.action_dim)
        if self.name == "drift":
            return self.held
        if self.name == "away_back" and self.t == self.away + 1:
            self.expert.reset()  # come back: the expert starts over from wherever B (the gripper) is now
        td = TensorDict({"observation": torch.from_numpy(np.asarray(obs["observation"]))}, batch_size=[])
        action = self.expert(td).get("action").double().numpy()
        if self.name == "noisy_expert":
            action = action + self.rng.normal(0.0, NOISE_SIGMA, self.action_dim)
        elif self.t <= self.away:
            action = -action
        return np.clip(action, -1.0, 1.0)


KEEP = ("pixels", "depth", "pose", "position", "goal_position", "progress_gt")  # "pose": where the task has it


def offdemo_rollouts(
    task: str,
    rollouts: int,
    *,
    image_size: int,
    horizon: int | None = None,
    policies: Sequence[str] = OFFDEMO_POLICIES,
    env_options: dict[str, Any] | None = None,
    split: str = "eval",
    progress: bool = False,
) -> list[Rollout]:
    """Roll out each off-demo policy ``rollouts`` times from the task's reset distribution (camera on).

    Args:
        task: a registered task (``"lap_joint"``, ``"door"``); ``noisy_expert`` and ``away_back`` need its scripted
            ``expert``, every rollout its ``TaskSim.progress_raw``.
        rollouts: rollouts per policy (>= 1).
        image_size: camera size (the reward model's, so that nothing is resized).
        horizon: steps per rollout (default ``DEFAULT_HORIZON[task]``); a rollout also ends when the env says done.
        policies: a subset of :data:`OFFDEMO_POLICIES`.
        env_options: more options of ``make_env`` (e.g. the demos' ``clearance``).
        split: the seed block, ``"eval"`` (reported) or ``"tune"`` (for choosing settings), see :data:`SPLITS`.
        progress: show a progress bar (one step per rollout) on stderr.

    Returns:
        one :class:`Rollout` per (policy, index), policies in the order given.
    """
    from tvr_rl.envs import make_env, task_options

    check_rollout_args(task, rollouts, policies, horizon)
    if split not in SPLITS:
        raise ValueError(f"split must be one of {sorted(SPLITS)}, got {split!r}")
    horizon = int(horizon if horizon is not None else DEFAULT_HORIZON[task])
    options = {**(env_options or {}), "image_size": int(image_size), "camera": True, "sim_state": False}
    options["horizon"] = max(horizon, int(options.get("horizon", horizon)))
    options.pop("terminate_on_success", None)
    valid = task_options(task)
    env = make_env(task, **{key: value for key, value in options.items() if key in valid})
    sim = env.sim
    out = []
    bar = progress_bar(len(policies) * rollouts, enabled=progress, desc="off-demo rollouts", unit="rollout")
    try:
        for name in policies:
            for i in range(rollouts):
                seed = offdemo_seed(name, i, split)
                env.set_seed(seed)
                obs = sim.reset(env._rng)
                policy = _OffDemoPolicy(name, task, env, seed, sim.action_dim)
                keys = [key for key in KEEP if key in obs]
                frames = {key: [obs[key]] for key in keys}
                frames["progress_raw"] = [np.array([sim.progress_raw()])]
                for _ in range(horizon):
                    result = sim.step(policy(obs))
                    obs = result.obs
                    for key in keys:
                        frames[key].append(obs[key])
                    frames["progress_raw"].append(np.array([sim.progress_raw()]))
                    if result.terminated or result.truncated:
                        break
                out.append(Rollout(name, seed, {key: np.stack(value) for key, value in frames.items()}))
                bar.update(1)
    finally:
        bar.close()
        env.close()
    return out


@torch.no_grad()
def score_rollouts(
    reward, rollouts: Sequence[Rollout], *, model: torch.nn.Module | None = None
) -> dict[str, np.ndarray]:
    """Every visited state of ``rollouts`` scored by ``reward`` (a :class:`~tvr_rl.rewards.LearnedReward`): one flat
    array per column, ``[sum of T_i + 1]``.

    Columns: ``rollout`` (index), ``policy`` (index in :data:`OFFDEMO_POLICIES`), ``t``, ``p`` (the reward's
    progress: Eq. (1) and its discounts), ``p_eq1`` (Eq. (1) alone), ``progress_gt``, ``progress_raw`` (unclipped),
    ``distance_reward`` (``1 - ||x_t - x_g|| / ||x_0 - x_g||`` with ``x_0`` the rollout's start), ``d_goal`` /
    ``d_start`` (latent distance to ``h_g`` / ``h_0``), ``norm`` (``||h||``) and ``recon_error`` (the novelty
    discount's error; without one, ``model``'s reconstruction error, NaN without a model).
    """
    from tvr_rl.evaluation.metrics import label_states
    from tvr_rl.rewards import NoveltyDiscount, ProgressRewardTransform

    eq1, novelty = reward.part(ProgressRewardTransform), reward.part(NoveltyDiscount)
    h_0, h_g, distance = eq1.h_0, eq1.h_g, eq1.distance
    names = "rollout policy t p p_eq1 progress_gt progress_raw distance_reward d_goal d_start norm recon_error".split()
    cols: dict[str, list[np.ndarray]] = {k: [] for k in names}
    for index, ro in enumerate(rollouts):
        n = len(ro.obs["progress_gt"])
        states = TensorDict({k: torch.from_numpy(ro.obs[k]) for k in reward.input_keys}, batch_size=[n])
        out = label_states(reward, states)
        h = out[eq1.in_keys[0]]
        if novelty is not None:
            err = out[novelty.in_keys[1]][:, 0]
        elif model is not None:
            device = next(model.parameters()).device
            inputs = {k: v.to(device) for k, v in states.select(*model.static_keys).items()}
            err = torch.cat([model.embed_with_recon_error(**chunk)[1] for chunk in _chunks(inputs, 64)])
        else:
            err = torch.full((n,), math.nan)
        dist = np.linalg.norm(ro.obs["position"].astype(np.float64) - ro.obs["goal_position"], axis=-1)
        column = {
            "rollout": np.full(n, index),
            "policy": np.full(n, OFFDEMO_POLICIES.index(ro.policy)),
            "t": np.arange(n),
            "p": out["progress"][:, 0],
            "p_eq1": out[eq1.out_keys[0]][:, 0],
            "progress_gt": ro.obs["progress_gt"].reshape(-1),
            "progress_raw": ro.obs["progress_raw"].reshape(-1),
            "distance_reward": 1.0 - dist / max(float(dist[0]), 1e-8),
            "d_goal": latent_distance(h, h_g, distance),
            "d_start": latent_distance(h, h_0, distance),
            "norm": h.norm(dim=-1),
            "recon_error": err,
        }
        for key, value in column.items():
            value = value.double().cpu().numpy() if isinstance(value, torch.Tensor) else np.asarray(value)
            cols[key].append(value.astype(np.float64) if key not in ("rollout", "policy", "t") else value)
    return {key: np.concatenate(value) for key, value in cols.items()}


def _chunks(inputs: dict[str, torch.Tensor], size: int):
    n = next(iter(inputs.values())).shape[0]
    for i in range(0, n, size):
        yield {k: v[i : i + size] for k, v in inputs.items()}


def offdemo_metrics(scores: dict[str, np.ndarray], scale: float | None = None) -> dict[str, Any]:
    """The off-demo numbers from :func:`score_rollouts`' columns (see the module docstring), overall and per policy.

    Args:
        scores: the columns.
        scale: ``d(h_0, h_g)``, to report the latent distances in its units (optional).
    """
    raw = scores.get("progress_raw")
    start = scores["t"] == 0
    start_p = dict(zip(scores["rollout"][start].tolist(), scores["p"][start].tolist(), strict=True))
    start_dist = dict(zip(scores["rollout"][start].tolist(), scores["distance_reward"][start].tolist(), strict=True))

    def block(mask: np.ndarray) -> dict[str, Any]:
        gt, p, dist = scores["progress_gt"][mask], scores["p"][mask], scores["distance_reward"][mask]
        far = gt < FAR_PROGRESS
        out = {
            "n_states": int(mask.sum()),
            "spearman": spearman(p, gt),
            "spearman_distance": spearman(dist, gt),
            "far_high": float((p[far] > HIGH_P).mean()) if far.any() else math.nan,
            "far_high_distance": float((dist[far] > HIGH_P).mean()) if far.any() else math.nan,
            "n_far": int(far.sum()),
        }
        if raw is not None:
            r, ro = raw[mask], scores["rollout"][mask]
            away = r < 0  # farther from done than where the rollout started
            p0 = np.array([start_p[k] for k in ro.tolist()])
            d0 = np.array([start_dist[k] for k in ro.tolist()])
            out.update(
                spearman_raw=spearman(p, r),
                spearman_raw_distance=spearman(dist, r),
                away_rewarded=float((p[away] > p0[away]).mean()) if away.any() else math.nan,
                away_rewarded_distance=float((dist[away] > d0[away]).mean()) if away.any() else math.nan,
                n_away=int(away.sum()),
            )
        return out

    everything = block(np.ones_like(scores["p"], dtype=bool))
    out: dict[str, Any] = {
        "offdemo_spearman": everything["spearman"],
        "offdemo_spearman_distance": everything["spearman_distance"],
        "offdemo_far_high": everything["far_high"],
        "offdemo_far_high_distance": everything["far_high_distance"],
        "offdemo_n_states": everything["n_states"],
        "offdemo_n_far": everything["n_far"],
        **{
            f"offdemo_{key}": everything[key]
            for key in ("spearman_raw", "spearman_raw_distance", "away_rewarded", "away_rewarded_distance", "n_away")
            if key in everything
        },
        "offdemo_per_policy": {
            name: block(scores["policy"] == k)
            for k, name in enumerate(OFFDEMO_POLICIES)
            if (scores["policy"] == k).any()
        },
    }
    far = scores["progress_gt"] < FAR_PROGRESS
    near = scores["progress_gt"] > 1.0 - FAR_PROGRESS
    units = float(scale) if scale else 1.0
    for name, mask in (("far", far), ("near", near)):
        if mask.any():
            out[f"offdemo_{name}_latent"] = {
                "d_goal": float(np.median(scores["d_goal"][mask]) / units),
                "d_start": float(np.median(scores["d_start"][mask]) / units),
                "norm": float(np.median(scores["norm"][mask]) / units),
                "recon_error": float(np.median(scores["recon_error"][mask])),
            }
    return out


def plot_reward_landscape(scores: dict[str, np.ndarray], path, title: str = "", discounts: str | None = None) -> None:
    """``reward_landscape.png``: the learned reward against ``progress_gt`` (one colour per policy): Eq. (1), the
    discounted reward as used when the reward has discounts (``discounts`` names them, e.g. ``"2 * novelty"``), and
    the normalised distance reward beside them."""
    panels = [("p_eq1", "learned progress p, Eq. (1) alone")]
    if discounts:
        panels.append(("p", f"p - {discounts} (the reward used)"))
    panels.append(("distance_reward", "1 - ||x - x_g|| / ||x_0 - x_g||"))
    fig = new_figure(4.0 * len(panels))
    axes = fig.subplots(1, len(panels), sharex=True, sharey=True, squeeze=False)[0]
    colours = {"random": "tab:red", "noisy_expert": "tab:blue", "away_back": "tab:green", "drift": "tab:purple"}
    raw = scores.get("progress_raw")
    x = np.clip(raw if raw is not None else scores["progress_gt"], -1.5, 1.05)
    for ax, (column, label) in zip(axes, panels, strict=True):
        for k, name in enumerate(OFFDEMO_POLICIES):
            mask = scores["policy"] == k
            if mask.any():
                ax.scatter(
                    x[mask],
                    np.clip(scores[column][mask], -2.0, 1.5),
                    s=4,
                    alpha=0.35,
                    color=colours[name],
                    label=name,
                    rasterized=True,
                )
        ax.axhline(HIGH_P, color="0.6", lw=0.8, ls=":")
        ax.axvline(FAR_PROGRESS, color="0.6", lw=0.8, ls=":")
        ax.axvline(0.0, color="0.6", lw=0.8)
        rho = spearman(scores[column], scores["progress_gt"])
        rho_raw = f", unclipped {spearman(scores[column], raw):+.2f}" if raw is not None else ""
        ax.set_title(f"{label}\nSpearman with ground truth {rho:+.2f}{rho_raw}", fontsize=9)
        ax.set_xlabel(
            "ground-truth progress, unclipped (< 0: farther than at the start)"
            if raw is not None
            else "ground-truth progress (simulator)",
            fontsize=8,
        )
    axes[0].set_ylim(-2.1, 1.6)
    axes[0].set_ylabel("reward (clipped to [-2, 1.5] for display)")
    axes[0].legend(fontsize=7, loc="lower right", markerscale=3)
    if title:
        fig.suptitle(title, fontsize=9)
    save_png(fig, path)
