"""How good is a learned dense reward? Metrics on the progress p of Eq. (1) along trajectories (Section IV-A).

The rank metrics of :mod:`tvr_rl.analysis.ranks` (pure functions on 1-D sequences), and
:func:`progress_along_demo`, which runs a learned reward over a demo to get those sequences:

- :func:`value_order_correlation` (VOC): Spearman correlation of p with time; 1 = p rises at every step.
- :func:`correlation_with_ground_truth`: Spearman and Pearson correlation of p with the env's ``progress_gt``.
- :func:`auroc`: how well the final p separates successful from failed trajectories (0.5 = chance, 1 = perfect).
- :func:`monotonicity_rate`: fraction of steps where p does not decrease.

Undefined values are ``nan`` (examples: :mod:`tvr_rl.analysis.ranks`).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDict, TensorDictBase

from tvr_rl.analysis.ranks import (  # noqa: F401  (this module's metrics, with those below)
    ArrayLike,
    auroc,
    correlation_with_ground_truth,
    monotonicity_rate,
    spearman,
    value_order_correlation,
)


def demo_observations(demo: TensorDictBase, keys: Sequence[str]) -> TensorDict:
    """The ``T + 1`` observations of a demo ``[T]``: ``demo[key][0..T-1]`` then ``demo["next", key][T-1]``.

    Without ``("next", key)`` entries only the ``T`` stored observations are returned.
    """
    if demo.ndim != 1 or demo.shape[0] < 1:
        raise ValueError(f"a demo must be a TensorDict of batch size [T] with T >= 1, got {tuple(demo.shape)}")
    missing = [key for key in keys if key not in demo.keys()]
    if missing:
        raise KeyError(f"demo lacks {missing} (has {sorted(map(str, demo.keys()))})")
    obs = demo.select(*keys).to_tensordict()
    nxt = demo.get("next", None)
    if nxt is not None and all(key in nxt.keys() for key in keys):
        obs = torch.cat([obs, nxt[-1:].select(*keys).to_tensordict()])
    return obs


@torch.no_grad()
def label_states(reward, states: TensorDictBase) -> TensorDictBase:
    """The learned reward's keys of every state in ``states`` ``[N]`` (``progress``, ``embedding``, the errors):
    the reward's own transforms (:meth:`~tvr_rl.rewards.LearnedReward.label_states`), on a copy of what it reads."""
    return reward.label_states(states.select(*reward.input_keys).to_tensordict())


def progress_along_demo(reward, demo: TensorDictBase) -> torch.Tensor:
    """The learned reward's progress p of every observation of a demo: ``[T + 1]`` on the CPU.

    Args:
        reward: a :class:`~tvr_rl.rewards.LearnedReward` (:func:`tvr_rl.rewards.make_reward_transform` of a ``dense``
            spec): Eq. (1), and whichever discounts it holds.
        demo: TensorDict ``[T]`` with the keys the reward reads and ``("next", key)``; p is computed for
            ``demo[key][0..T-1]`` and the final ``demo["next", key][T-1]``.
    """
    frames = demo_observations(demo, reward.input_keys)
    return label_states(reward, frames)["progress"][:, 0].cpu()
