"""The diagnostics (not methods): oracle terms and the pose-error ceiling, added to a reward through one hook."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from tensordict.nn import TensorDictModule

from tvr_rl.demos import load_demos
from tvr_rl.diagnostics import ORACLE_LATERAL_CAP, DiagnosticSpec, apply_diagnostic
from tvr_rl.envs.lap_joint import PROGRESS_ROT_WEIGHT
from tvr_rl.rewards import RewardSpec, make_reward_transform
from tvr_rl.rl import make_batched_reward, make_environment

HORIZON = 5
SEATED = Path(__file__).parents[2] / "docs" / "results" / "models" / "lap_joint_seated"


def _policy():
    torch.manual_seed(0)
    return TensorDictModule(torch.nn.Sequential(torch.nn.Linear(18, 6), torch.nn.Tanh()), ["observation"], ["action"])


def _labelled(model, data, diagnostic=None, **options):
    spec = RewardSpec(kind="dense", model=str(model), **options)
    hook = None if diagnostic is None else (lambda t: apply_diagnostic(t, diagnostic, "lap_joint"))
    return make_batched_reward("lap_joint", spec, hook=hook)(data.clone())


@pytest.fixture(scope="module")
def rollout(smoke_checkpoint):
    spec = RewardSpec(kind="dense", model=str(smoke_checkpoint))
    env = make_environment("lap_joint", spec, reward_mode="batched", horizon=HORIZON, seed=7)
    return env.rollout(2 * HORIZON, _policy(), break_when_any_done=False)


def test_the_oracle_terms_subtract_the_capped_lateral_offset_the_rotation_and_the_pose_error(smoke_checkpoint, rollout):
    data = rollout
    plain = _labelled(smoke_checkpoint, data)
    oracle = _labelled(smoke_checkpoint, data, DiagnosticSpec("oracle_lateral", 10.0))
    offset = data["next", "observation"][..., :2].norm(dim=-1, keepdim=True)  # B's lateral offset from the seat
    assert (offset > ORACLE_LATERAL_CAP).any()  # the cap is exercised by the rollout
    torch.testing.assert_close(
        oracle["next", "reward"], plain["next", "reward"] - 10.0 * offset.clamp(max=ORACLE_LATERAL_CAP)
    )
    torch.testing.assert_close(oracle["next", "progress"], plain["next", "progress"])  # the learned p unchanged
    rotated = _labelled(smoke_checkpoint, data, DiagnosticSpec("oracle_rotation", 0.5))
    rotation = data["next", "observation"][..., 3:6].norm(dim=-1, keepdim=True)
    assert (rotation > 0.01).any()
    torch.testing.assert_close(rotated["next", "reward"], plain["next", "reward"] - 0.5 * rotation)
    posed = _labelled(smoke_checkpoint, data, DiagnosticSpec("oracle_pose_error", 10.0))
    ceiling = make_environment(
        "lap_joint",
        RewardSpec(name="pose_error", kind="distance"),
        horizon=HORIZON,
        seed=7,
        hook=lambda t: apply_diagnostic(t, DiagnosticSpec("pose_error"), "lap_joint"),
    )
    ceiling_data = ceiling.rollout(2 * HORIZON, _policy(), break_when_any_done=False)
    torch.testing.assert_close(ceiling_data["next", "observation"], data["next", "observation"])
    torch.testing.assert_close(posed["next", "reward"], plain["next", "reward"] + ceiling_data["next", "reward"])


def test_the_pose_error_ceiling_is_what_progress_gt_is_made_of(lap_joint_demos):
    demo = load_demos(lap_joint_demos["expert"])[0].clone()
    distance = make_reward_transform(RewardSpec(kind="distance"), task="lap_joint")
    truth = apply_diagnostic(distance, DiagnosticSpec("pose_error"), "lap_joint")(demo.clone())
    error = -truth["next", "reward"] / 10.0
    pose, goal = demo["pose"][0], demo["goal_position"][0]
    initial = (pose[:3] - goal).norm() + PROGRESS_ROT_WEIGHT * pose[3:].norm()  # the reset's error
    expected = (1.0 - error / initial).clamp(0.0, 1.0)
    torch.testing.assert_close(expected, demo["next", "progress_gt"], atol=1e-4, rtol=0)


def test_oracle_progress_puts_the_ground_truth_progress_under_the_learned_discounts(smoke_checkpoint, rollout):
    data = rollout
    oracle = DiagnosticSpec("oracle_progress")
    bare = _labelled(smoke_checkpoint, data, oracle, novelty_weight=0)
    # with no discount the reward is the ground-truth progress 1 - 10 * pose error, affine in progress_gt within an
    # episode (progress_gt = 1 - error / the episode's initial error)
    gt = data["next", "progress_gt"]
    inside = (gt > 0) & (gt < 1)
    assert inside.sum() >= 4
    ratio = ((1 - bare["next", "reward"]) / (1 - gt))[inside]  # = 10 * the episode's initial error
    episode = data["next", "observation"].new_zeros(gt.shape, dtype=torch.long)
    episode[HORIZON:] = 1
    for k in (0, 1):
        r = ratio[episode[inside] == k]
        assert r.numel() and r.min() > 0.3 and torch.allclose(r, r[0].expand_as(r), rtol=1e-4)
    # the learned novelty discount still applies, to the new base (the committed model: its novelty is active here)
    runs = {
        "eq1": _labelled(SEATED, data, novelty_weight=0),
        "plain": _labelled(SEATED, data, novelty_weight=2),
        "oracle": _labelled(SEATED, data, oracle, novelty_weight=2),
        "bare": _labelled(SEATED, data, oracle, novelty_weight=0),
    }
    discount = runs["plain"]["next", "reward"] - runs["eq1"]["next", "reward"]
    assert (discount < -0.01).any()
    torch.testing.assert_close(runs["oracle"]["next", "reward"] - runs["bare"]["next", "reward"], discount)
    torch.testing.assert_close(runs["bare"]["next", "reward"], bare["next", "reward"])  # no learned part left
    torch.testing.assert_close(runs["oracle"]["progress"][1:HORIZON], runs["oracle"]["next", "progress"][: HORIZON - 1])


def test_bad_diagnostics_are_one_line_errors(smoke_checkpoint):
    with pytest.raises(ValueError, match=r"diagnostic name='oracle_height' is not one of \['oracle_lateral'"):
        DiagnosticSpec("oracle_height")
    for weight in (-1, 0, float("nan"), True):
        with pytest.raises(
            ValueError, match=rf"diagnostic oracle_lateral weight={weight!r} must be a finite number > 0"
        ):
            DiagnosticSpec("oracle_lateral", weight)
    distance = make_reward_transform(RewardSpec(kind="distance"), task="lap_joint")
    with pytest.raises(ValueError, match="acts on the learned reward"):
        apply_diagnostic(distance, DiagnosticSpec("oracle_progress"), "lap_joint")
    with pytest.raises(ValueError, match="reads the lap joint's privileged state; task='door' has none"):
        apply_diagnostic(distance, DiagnosticSpec("pose_error"), "door")
