"""The three rewards as TorchRL transforms, composed the way a user would, on the real lap-joint env."""

from __future__ import annotations

import math
import re
from functools import partial
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.envs import Compose, ParallelEnv, RewardSum, SerialEnv, StepCounter, TransformedEnv
from torchrl.envs.utils import check_env_specs

from tvr_rl.demos import load_demos
from tvr_rl.envs import make_env
from tvr_rl.envs.lap_joint import PROGRESS_ROT_WEIGHT
from tvr_rl.models import TemporalVariantModel, make_embedding_module
from tvr_rl.rewards import (
    DistanceRewardTransform,
    PoseErrorRewardTransform,
    ProgressRewardTransform,
    SparseRewardTransform,
    make_reward_transform,
    progress,
)

lap_joint_64 = partial(make_env, "lap_joint", image_size=64)


def test_dense_reward_in_single_serial_and_parallel_envs(smoke_checkpoint):
    for env in (
        lap_joint_64(),
        SerialEnv(2, lap_joint_64),
        ParallelEnv(2, lap_joint_64),
    ):
        tenv = TransformedEnv(
            env, Compose(ProgressRewardTransform.from_checkpoint(smoke_checkpoint), StepCounter(), RewardSum())
        )
        check_env_specs(tenv, seed=0)
        td = tenv.rollout(3)
        assert td["next", "reward"].shape == (*env.batch_size, 3, 1)
        # The env's own reward, progress_gt and success stay under their keys.
        for key in ("env_reward", "progress_gt", "success", "episode_reward", "step_count"):
            assert key in td["next"].keys()
        torch.testing.assert_close(td["next", "reward"], td["next", "progress"])
        tenv.close()


def test_baselines_need_no_arguments(lap_joint_demos):
    blind = partial(make_env, "lap_joint", camera=False)
    for transform in (DistanceRewardTransform, SparseRewardTransform):  # worker processes: one ParallelEnv suffices
        batched = ParallelEnv(2, blind) if transform is DistanceRewardTransform else SerialEnv(2, blind)
        for env in (blind(), batched):
            tenv = TransformedEnv(env, transform())
            check_env_specs(tenv, seed=0)
            tenv.close()
    # Offline on a recorded expert demo: the values are what the definitions say.
    demo = load_demos(lap_joint_demos["expert"])[0].clone()
    dist = DistanceRewardTransform()(demo.clone())
    expected = -10.0 * (demo["next", "position"] - demo["next", "goal_position"]).norm(dim=-1, keepdim=True)
    torch.testing.assert_close(dist["next", "reward"], expected)
    sparse = SparseRewardTransform()(demo.clone())
    assert torch.equal(sparse["next", "reward"], demo["next", "success"].float())
    assert sparse["next", "reward"][-1].item() == 1.0 and sparse["next", "reward"][:-1].sum() == 0
    torch.testing.assert_close(sparse["next", "env_reward"], demo["next", "reward"])

    # the diagnostic ceiling: -10 x the pose error progress_gt is made of (1 - error / the initial error)
    truth = make_reward_transform("pose_error", task="lap_joint")(demo.clone())
    error = -truth["next", "reward"] / 10.0
    pose, goal = demo["pose"][0], demo["goal_position"][0]
    initial = (pose[:3] - goal).norm() + PROGRESS_ROT_WEIGHT * pose[3:].norm()  # the reset's error
    expected = (1.0 - error / initial).clamp(0.0, 1.0)
    torch.testing.assert_close(expected, demo["next", "progress_gt"], atol=1e-4, rtol=0)
    assert PoseErrorRewardTransform().rot_weight == PROGRESS_ROT_WEIGHT


def test_success_bonus_adds_b_on_every_successful_step(lap_joint_demos, smoke_checkpoint):
    """The option of every reward (ours): + b where s_{t+1} is a success, on the recorded expert demo (it seats)."""
    demo = load_demos(lap_joint_demos["expert"])[0].clone()
    success = demo["next", "success"].float()
    assert success.sum() >= 1
    for kind in ("distance", "sparse", "dense"):
        options = {"task": "lap_joint", "reward_model": smoke_checkpoint if kind == "dense" else None}
        plain = make_reward_transform(kind, **options)(demo.clone())
        bonus = make_reward_transform(kind, success_bonus=5.0, **options)(demo.clone())
        torch.testing.assert_close(bonus["next", "reward"] - plain["next", "reward"], 5.0 * success)
        torch.testing.assert_close(bonus["next", "env_reward"], demo["next", "reward"])  # the env's own, untouched
    with pytest.raises(ValueError, match=r"success_bonus must be >= 0 .* got -1"):
        DistanceRewardTransform(success_bonus=-1)
    with pytest.raises(KeyError, match="success_bonus=5 reads 'success', which is missing"):
        DistanceRewardTransform(success_bonus=5.0)(demo.exclude(("next", "success")).clone())


def test_only_sparse_reads_success_and_none_reads_progress_gt(smoke_checkpoint):
    dense = ProgressRewardTransform.from_checkpoint(smoke_checkpoint)
    for t in (dense, DistanceRewardTransform(), SparseRewardTransform()):
        assert "progress_gt" not in t.in_keys
    assert "success" not in dense.in_keys and "success" not in DistanceRewardTransform().in_keys
    assert SparseRewardTransform().in_keys == ["success"]


def test_offline_relabelling_matches_online_values(smoke_checkpoint):
    for mode in ("progress", "delta"):
        env = TransformedEnv(
            lap_joint_64(), ProgressRewardTransform.from_checkpoint(smoke_checkpoint, mode=mode, scale=2.0)
        )
        env.set_seed(1)
        online = env.rollout(6)
        relabelled = env.transform(online.exclude(("next", "reward"), "progress", ("next", "progress")).clone())
        # Equal up to float32 round-off: a batch of T images and T single images take different conv kernels.
        torch.testing.assert_close(relabelled["next", "reward"], online["next", "reward"], atol=1e-4, rtol=1e-4)
    # delta mode is potential-based: rewards sum to p_T - p_0.
    env = TransformedEnv(lap_joint_64(), ProgressRewardTransform.from_checkpoint(smoke_checkpoint, mode="delta"))
    env.set_seed(2)
    td = env.rollout(5)
    torch.testing.assert_close(
        td["next", "reward"].sum(), td["next", "progress"][-1, 0] - td["progress"][0, 0], atol=1e-5, rtol=0
    )


def test_outside_a_parallel_env_the_batch_is_encoded_in_one_pass(smoke_checkpoint):
    transform = ProgressRewardTransform.from_checkpoint(smoke_checkpoint)
    batches = []
    transform.embedding.register_forward_hook(lambda mod, args, out: batches.append(out["embedding"].shape[:-1]))
    env = TransformedEnv(ParallelEnv(2, lap_joint_64), transform)
    env.rollout(3)
    env.close()
    assert batches == [torch.Size([2])] * 4  # reset + 3 steps, both envs at once


def test_device_moves_the_anchors_and_encoder(smoke_checkpoint):
    transform = ProgressRewardTransform.from_checkpoint(smoke_checkpoint, device="cpu")
    assert {"h_0", "h_g"} <= {name for name, _ in transform.named_buffers()}
    moved = transform.to(torch.float64)
    assert moved.h_0.dtype == torch.float64
    assert not transform.embedding.training and not any(p.requires_grad for p in transform.embedding.parameters())
    transform.train()
    assert not transform.embedding.training


def test_collectors_run_with_each_reward(smoke_checkpoint):
    def env_with(kind):
        options = {"reward_model": smoke_checkpoint} if kind == "dense" else {}
        return TransformedEnv(lap_joint_64(), make_reward_transform(kind, task="lap_joint", **options))

    for kind in ("dense", "distance", "sparse"):
        collector = Collector(
            partial(env_with, kind), frames_per_batch=4, total_frames=8, auto_register_policy_transforms=False
        )
        batches = list(collector)
        collector.shutdown()
        assert len(batches) == 2 and batches[0]["next", "reward"].shape == (4, 1)
    multi = MultiSyncCollector(
        [partial(env_with, "distance")] * 2, frames_per_batch=8, total_frames=8, auto_register_policy_transforms=False
    )
    (batch,) = list(multi)
    multi.shutdown()
    assert batch["next", "reward"].numel() == 8 and (batch["next", "reward"] < 0).all()


def test_bad_input_is_explained(smoke_checkpoint, tmp_path):
    blind = TransformedEnv(
        make_env("lap_joint", camera=False), ProgressRewardTransform.from_checkpoint(smoke_checkpoint)
    )
    with pytest.raises(ValueError, match=r"reads \['pixels', 'depth'\].*observation keys are .*force_torque"):
        blind.observation_spec  # noqa: B018 - building the spec runs the check
    model = TemporalVariantModel("rgb", image_size=64)
    same = torch.ones(64)
    with pytest.raises(ValueError, match="anchors coincide"):
        ProgressRewardTransform(make_embedding_module(model), same, same)
    with pytest.raises(ValueError, match="trained on task 'door'"):
        TransformedEnv(
            lap_joint_64(), ProgressRewardTransform(make_embedding_module(model), torch.zeros(64), same, task="door")
        )
    with pytest.raises(FileNotFoundError, match="tvr-rl train"):
        make_reward_transform("dense", reward_model=tmp_path / "nothing")
    with pytest.raises(ValueError, match="valid rewards"):
        make_reward_transform("shaped")


def test_embedding_module_keys_are_used_as_declared():
    """The transform reads its module's in_keys whole (nested ones too) and the embedding from its first out_key."""
    torch.manual_seed(0)
    model = TemporalVariantModel("rgb", image_size=64)
    h_0, h_g = torch.zeros(64), torch.ones(64)
    flat = ProgressRewardTransform(make_embedding_module(model), h_0, h_g)
    module = TensorDictModule(model, in_keys={"pixels": ("obs", "pixels")}, out_keys=["h"], method="embed")
    nested = ProgressRewardTransform(module, h_0, h_g)
    assert nested.in_keys == [("obs", "pixels")] and nested.embedding_key == "h" and flat.embedding_key == "embedding"
    pixels = torch.randint(0, 256, (3, 64, 64, 3), dtype=torch.uint8)
    expected = flat.progress_of(TensorDict({"pixels": pixels}, [3]))
    torch.testing.assert_close(nested.progress_of(TensorDict({"obs": {"pixels": pixels}}, [3])), expected)
    td = TensorDict({"obs": {"pixels": pixels}, "next": {"obs": {"pixels": pixels}, "reward": torch.zeros(3, 1)}}, [3])
    nested(td)  # relabelling reads ("next", "obs", "pixels")
    torch.testing.assert_close(td["next", "reward"], expected)
    with pytest.raises(KeyError, match=r"reads \('obs', 'pixels'\), which is missing"):
        nested(TensorDict({"next": {"pixels": pixels}}, [3]))


def test_progress_is_eq_1():
    h_0, h_g = torch.tensor([0.0, 0.0]), torch.tensor([2.0, 0.0])
    p = progress(torch.tensor([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [-1.0, 0.0]]), h_0, h_g)
    torch.testing.assert_close(p, torch.tensor([0.0, 0.5, 1.0, -0.5]))


def test_a_base_progress_takes_eq_1s_place_under_the_discounts():
    """``base`` (the diagnostic ``oracle_progress``) replaces Eq. (1), and the demo discount is weighted by it."""
    h_0, h_g = torch.tensor([0.0, 0.0]), torch.tensor([2.0, 0.0])
    h = torch.tensor([[2.0, 0.0], [2.0, 0.0], [0.0, 0.0]])  # Eq. (1): 1, 1, 0
    base = torch.tensor([0.5, 1.5, -0.2])
    demo_error = torch.full((3,), math.e)  # novelty ln(e / 1) = 1 everywhere
    p = progress(h, h_0, h_g, demo_error=demo_error, demo_ref=1.0, demo_weight=2.0, base=base)
    torch.testing.assert_close(p, base - 2.0 * base.clamp(0, 1))  # 0.5 - 1, 1.5 - 2, -0.2 - 0
    torch.testing.assert_close(progress(h, h_0, h_g, base=base), base)


def test_docs_example_runs(smoke_checkpoint, tmp_path, monkeypatch):
    text = (Path(__file__).parents[2] / "docs" / "rewards.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert blocks, "docs/rewards.md has no python example"
    monkeypatch.chdir(tmp_path)
    Path("models").mkdir()
    Path("models/lap_joint").symlink_to(Path(smoke_checkpoint).parent)
    Path("docs").symlink_to(Path(__file__).parents[2] / "docs")  # the committed door models
    for block in blocks:
        exec(compile(block, "docs/rewards.md", "exec"), {})
