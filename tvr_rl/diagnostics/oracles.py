"""The oracle terms and the pose-error ceiling as transforms, and the one hook that adds them to a reward."""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from torchrl.envs import Compose
from torchrl.envs.transforms import Transform

from tvr_rl.envs.lap_joint import PROGRESS_ROT_WEIGHT
from tvr_rl.rewards.transforms import ProgressRewardTransform, RewardShaping, StateTransform

DIAGNOSTICS = ("oracle_lateral", "oracle_rotation", "oracle_pose_error", "oracle_progress", "pose_error")
ORACLE_LATERAL_CAP = 0.02
"""Metres: the ``oracle_lateral`` term saturates here (the stalled dense policies rest 6-14 mm off)."""
LAP_JOINT_GAMMA = 10.0
"""The lap joint's ``distance_gamma``: the ground-truth progress is ``1 - gamma * pose error``."""


@dataclass
class DiagnosticSpec:
    """A diagnostic of a run: its ``name`` and the weight of an ``oracle_*`` term.

    Args:
        name: which diagnostic: :data:`DIAGNOSTICS` (:mod:`tvr_rl.diagnostics` says what each adds).
        weight: w of an ``oracle_*`` term: > 0 for oracle_lateral, oracle_rotation, oracle_pose_error.
    """

    name: str
    weight: float = 0.0

    def __post_init__(self) -> None:
        if self.name not in DIAGNOSTICS:
            raise ValueError(f"diagnostic name={self.name!r} is not one of {list(DIAGNOSTICS)}")
        weight = float(self.weight) if not isinstance(self.weight, bool) else math.nan
        needs = self.name in ("oracle_lateral", "oracle_rotation", "oracle_pose_error")
        if not (math.isfinite(weight) and (weight > 0 if needs else weight >= 0)):
            raise ValueError(f"diagnostic {self.name} weight={self.weight!r} must be a finite number > 0")
        self.weight = weight


def pose_error(observation: torch.Tensor) -> torch.Tensor:
    """The lap joint's ground-truth pose error ``||x - x_g|| + 0.05 m/rad * ||theta||`` (metres), ``[..., 1]``, from
    its policy observation."""
    position = observation[..., :3].norm(dim=-1, keepdim=True)
    return position + PROGRESS_ROT_WEIGHT * observation[..., 3:6].norm(dim=-1, keepdim=True)


class OracleTerm(Transform):
    """``reward - weight * term(observation of s_{t+1})``, ``term`` one of ``lateral``, ``rotation``, ``pose_error``."""

    TERMS = ("lateral", "rotation", "pose_error")

    def __init__(self, term: str, weight: float):
        if term not in self.TERMS:
            raise ValueError(f"term={term!r} is not one of {list(self.TERMS)}")
        super().__init__(in_keys=["observation"], out_keys=["reward"])
        self.term, self.weight = term, float(weight)

    def value(self, observation: torch.Tensor) -> torch.Tensor:
        if self.term == "lateral":
            return observation[..., :2].norm(dim=-1, keepdim=True).clamp(max=ORACLE_LATERAL_CAP)
        if self.term == "rotation":
            return observation[..., 3:6].norm(dim=-1, keepdim=True)
        return pose_error(observation)

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        reward = next_tensordict.get("reward")
        next_tensordict.set("reward", reward - self.weight * self.value(next_tensordict.get("observation")))
        return next_tensordict

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        self._step(tensordict, tensordict.get("next"))
        return tensordict


class OracleProgress(StateTransform):
    """The ground-truth progress ``1 - gamma * pose_error(observation)`` where Eq. (1)'s p would be."""

    def __init__(self, out_key="progress", gamma: float = LAP_JOINT_GAMMA):
        super().__init__(in_keys=["observation"], out_keys=[out_key])
        self.gamma = float(gamma)

    def compute(self, td):
        return {self.out_keys[0]: 1.0 - self.gamma * pose_error(td.get("observation"))}


class PoseErrorValue(StateTransform):
    """``-gamma * (||x - x_g|| + rot_weight * ||theta||)`` from ``pose`` (position, rotation vector) and the goal: the
    distance baseline completed with the rotation, the error ``progress_gt`` is made of; dense and right everywhere."""

    def __init__(self, gamma: float = LAP_JOINT_GAMMA, rot_weight: float = PROGRESS_ROT_WEIGHT):
        super().__init__(in_keys=["pose", "goal_position"], out_keys=["pose_error_reward"])
        self.gamma, self.rot_weight = float(gamma), float(rot_weight)

    def compute(self, td):
        pose, goal = td.get("pose"), td.get("goal_position")
        error = (pose[..., :3] - goal).norm(dim=-1, keepdim=True) + self.rot_weight * pose[..., 3:6].norm(
            dim=-1, keepdim=True
        )
        return {"pose_error_reward": -self.gamma * error}


def apply_diagnostic(reward: Transform, spec: DiagnosticSpec | None, task: str | None = None) -> Transform:
    """``reward`` with the diagnostic ``spec`` added (``None``: ``reward`` itself). The lap joint only."""
    if spec is None:
        return reward
    if task not in (None, "lap_joint"):
        raise ValueError(f"diagnostic {spec.name} reads the lap joint's privileged state; task={task!r} has none")
    if spec.name == "pose_error":
        bonus = next((t.success_bonus for t in _flat(reward) if isinstance(t, RewardShaping)), 0.0)
        return Compose(PoseErrorValue(), RewardShaping("pose_error_reward", success_bonus=bonus))
    from tvr_rl.rewards.builder import LearnedReward

    if not isinstance(reward, LearnedReward):
        raise ValueError(f"diagnostic {spec.name} acts on the learned reward (reward kind=dense)")
    if spec.name == "oracle_progress":
        eq1 = [i for i, t in enumerate(reward.transforms) if isinstance(t, ProgressRewardTransform)]
        if len(eq1) != 1:
            raise ValueError("diagnostic oracle_progress replaces Eq. (1) of one view; use a reward without views")
        old = reward.transforms[eq1[0]]
        new = OracleProgress(out_key=old.out_keys[0])
        reward.transforms[eq1[0]] = new
        new.set_container(reward)
        return reward
    reward.append(OracleTerm(spec.name.removeprefix("oracle_"), spec.weight))
    return reward


def _flat(transform: Transform) -> list[Transform]:
    return list(transform.transforms) if isinstance(transform, Compose) else [transform]
