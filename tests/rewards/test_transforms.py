"""The rewards as small TorchRL transforms, composed the way a user would, on the real lap-joint env."""

from __future__ import annotations

import math
from functools import partial

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.envs import Compose, ParallelEnv, RewardSum, SerialEnv, StepCounter, TransformedEnv
from torchrl.envs.utils import check_env_specs

from tvr_rl.demos import load_demos
from tvr_rl.envs import make_env
from tvr_rl.models import TemporalVariantModel, make_embedding_module
from tvr_rl.rewards import (
    DemoDiscount,
    LatentEmbedding,
    LearnedReward,
    MultiViewProgress,
    NoveltyDiscount,
    ProgressRewardTransform,
    RewardShaping,
    RewardSpec,
    make_reward_transform,
    progress,
)

lap_joint_64 = partial(make_env, "lap_joint", image_size=64)


def dense(model, **options) -> LearnedReward:
    return make_reward_transform(RewardSpec(kind="dense", model=str(model), **options), task="lap_joint")


def test_dense_reward_in_single_serial_and_parallel_envs(smoke_checkpoint):
    for env in (lap_joint_64(), SerialEnv(2, lap_joint_64), ParallelEnv(2, lap_joint_64)):
        tenv = TransformedEnv(env, Compose(dense(smoke_checkpoint), StepCounter(), RewardSum()))
        check_env_specs(tenv, seed=0)
        td = tenv.rollout(3)
        assert td["next", "reward"].shape == (*env.batch_size, 3, 1)
        for key in ("env_reward", "progress_gt", "success", "episode_reward", "step_count", "embedding"):
            assert key in td["next"].keys()
        torch.testing.assert_close(td["next", "reward"], td["next", "progress"])
        tenv.close()


def test_the_learned_reward_is_the_composition_of_the_method():
    """Eq. (1), then the novelty discount, then the demo discount weighted by Eq. (1), then the shaping step."""
    h_0, h_g = torch.tensor([0.0, 0.0]), torch.tensor([2.0, 0.0])
    td = TensorDict(
        embedding=torch.tensor([[2.0, 0.0], [1.0, 0.0], [0.0, 0.0]]),  # Eq. (1): 1, 0.5, 0
        recon_error=torch.tensor([[1.0], [math.e], [math.e**2]]),  # novelty ln(e / 1): 0, 1, 2
        demo_error=torch.full((3, 1), math.e),  # novelty 1 everywhere
        batch_size=[3],
    )
    chain = Compose(
        ProgressRewardTransform(h_0, h_g, out_key="progress_eq1"),
        NoveltyDiscount(2.0, 1.0, in_key="progress_eq1"),
        DemoDiscount(0.5, 1.0),
    )
    out = chain(td.clone())
    eq1 = torch.tensor([[1.0], [0.5], [0.0]])
    torch.testing.assert_close(out["progress_eq1"], eq1)
    torch.testing.assert_close(out["progress"], eq1 - 2.0 * torch.tensor([[0.0], [1.0], [2.0]]) - 0.5 * eq1)
    scaled = Compose(
        ProgressRewardTransform(h_0, h_g, out_key="progress_eq1"),
        DemoDiscount(1.0, 1.0, mode="scale", in_key="progress_eq1"),
    )
    torch.testing.assert_close(scaled(td.clone())["progress"], eq1 * math.exp(-1.0))
    torch.testing.assert_close(progress(td["embedding"], h_0, h_g), eq1[:, 0])  # the functional form agrees


def test_views_combine_by_minimum_or_weighted_mean():
    td = TensorDict(a=torch.tensor([[0.2], [0.9]]), b=torch.tensor([[0.6], [0.1]]), batch_size=[2])
    torch.testing.assert_close(MultiViewProgress(["a", "b"])(td.clone())["progress"], torch.tensor([[0.2], [0.1]]))
    mean = MultiViewProgress(["a", "b"], reduce="mean", weights=[0.1, 0.9])(td.clone())["progress"]
    torch.testing.assert_close(mean, torch.tensor([[0.56], [0.18]]))
    with pytest.raises(ValueError, match=r"combines >= 2 views"):
        MultiViewProgress(["a"])
    with pytest.raises(ValueError, match=r"weights one per view"):
        MultiViewProgress(["a", "b"], weights=[1.0, 1.0])


def test_the_shaping_step_is_shared_by_every_reward():
    td = TensorDict(
        v=torch.tensor([[0.1], [0.4]]),
        next=TensorDict(
            v=torch.tensor([[0.4], [0.2]]),
            reward=torch.tensor([[7.0], [8.0]]),
            success=torch.tensor([[False], [True]]),
            batch_size=[2],
        ),
        batch_size=[2],
    )
    out = RewardShaping("v", mode="delta", clip=(-0.1, 0.2), scale=3.0, success_bonus=5.0)(td.clone())
    torch.testing.assert_close(out["next", "reward"], torch.tensor([[0.6], [-0.3 + 5.0]]))
    torch.testing.assert_close(out["next", "env_reward"], td["next", "reward"])  # the env's own, kept once
    again = RewardShaping("reward")(out.clone())  # kind=env relabelled: the env's own reward, not the last label
    torch.testing.assert_close(again["next", "reward"], td["next", "reward"])
    with pytest.raises(ValueError, match=r"success_bonus=-1 must be >= 0"):
        RewardShaping(success_bonus=-1)
    with pytest.raises(KeyError, match="success_bonus=5 reads \\['success'\\], which are missing"):
        RewardShaping("v", success_bonus=5.0)(td.exclude(("next", "success")).clone())


def test_baselines_from_the_spec(lap_joint_demos):
    blind = partial(make_env, "lap_joint", camera=False)
    for kind in ("distance", "sparse", "env"):
        transform = make_reward_transform(RewardSpec(kind=kind), task="lap_joint")
        batched = ParallelEnv(2, blind) if kind == "distance" else SerialEnv(2, blind)
        for env in (blind(), batched):
            tenv = TransformedEnv(env, transform.clone())
            check_env_specs(tenv, seed=0)
            tenv.close()
    demo = load_demos(lap_joint_demos["expert"])[0].clone()
    dist = make_reward_transform(RewardSpec(kind="distance"), task="lap_joint")(demo.clone())
    expected = -10.0 * (demo["next", "position"] - demo["next", "goal_position"]).norm(dim=-1, keepdim=True)
    torch.testing.assert_close(dist["next", "reward"], expected)
    assert make_reward_transform(RewardSpec(kind="distance", gamma=2.0))[0].gamma == 2.0
    sparse = make_reward_transform(RewardSpec(kind="sparse"))(demo.clone())
    assert torch.equal(sparse["next", "reward"], demo["next", "success"].float())
    assert sparse["next", "reward"][-1].item() == 1.0 and sparse["next", "reward"][:-1].sum() == 0
    torch.testing.assert_close(sparse["next", "env_reward"], demo["next", "reward"])


def test_success_bonus_adds_b_on_every_successful_step(lap_joint_demos, smoke_checkpoint):
    """The option of every reward (ours): + b where s_{t+1} is a success, on the recorded expert demo (it seats)."""
    demo = load_demos(lap_joint_demos["expert"])[0].clone()
    success = demo["next", "success"].float()
    assert success.sum() >= 1
    for kind in ("distance", "sparse", "dense"):
        model = str(smoke_checkpoint) if kind == "dense" else None
        plain = make_reward_transform(RewardSpec(kind=kind, model=model), task="lap_joint")(demo.clone())
        bonus = make_reward_transform(RewardSpec(kind=kind, model=model, success_bonus=5), task="lap_joint")(
            demo.clone()
        )
        torch.testing.assert_close(bonus["next", "reward"] - plain["next", "reward"], 5.0 * success)
        torch.testing.assert_close(bonus["next", "env_reward"], demo["next", "reward"])


def test_no_reward_reads_progress_gt_and_only_sparse_reads_success(smoke_checkpoint):
    rewards = {kind: make_reward_transform(RewardSpec(kind=kind), task="lap_joint") for kind in ("distance", "sparse")}
    rewards["dense"] = dense(smoke_checkpoint, demo_weight=1.0)
    for kind, reward in rewards.items():
        keys = {key for t in reward.transforms for key in t.in_keys}
        assert "progress_gt" not in keys
        assert ("success" in keys) == (kind == "sparse")


def test_offline_relabelling_matches_online_values(smoke_checkpoint):
    for mode in ("progress", "delta"):
        env = TransformedEnv(lap_joint_64(), dense(smoke_checkpoint, mode=mode, scale=2.0))
        env.set_seed(1)
        online = env.rollout(6)
        relabelled = env.transform(online.exclude(("next", "reward"), "progress", ("next", "progress")).clone())
        # Equal up to float32 round-off: a batch of T images and T single images take different conv kernels.
        torch.testing.assert_close(relabelled["next", "reward"], online["next", "reward"], atol=1e-4, rtol=1e-4)
    # delta mode is potential-based: rewards sum to p_T - p_0.
    env = TransformedEnv(lap_joint_64(), dense(smoke_checkpoint, mode="delta"))
    env.set_seed(2)
    td = env.rollout(5)
    torch.testing.assert_close(
        td["next", "reward"].sum(), td["next", "progress"][-1, 0] - td["progress"][0, 0], atol=1e-5, rtol=0
    )


def test_outside_a_parallel_env_the_batch_is_encoded_in_one_pass(smoke_checkpoint):
    transform = dense(smoke_checkpoint)
    batches = []
    embedding = next(t for t in transform.transforms if isinstance(t, LatentEmbedding))
    embedding.module.register_forward_hook(lambda mod, args, out: batches.append(out["embedding"].shape[:-1]))
    env = TransformedEnv(ParallelEnv(2, lap_joint_64), transform)
    env.rollout(3)
    env.close()
    assert batches == [torch.Size([2])] * 4  # reset + 3 steps, both envs at once


def test_device_moves_the_anchors_and_encoder(smoke_checkpoint):
    transform = dense(smoke_checkpoint)
    eq1 = next(t for t in transform.transforms if isinstance(t, ProgressRewardTransform))
    assert {"h_0", "h_g"} <= {name for name, _ in eq1.named_buffers()}
    transform.to(torch.float64)
    assert eq1.h_0.dtype == eq1.h_g.dtype == torch.float64
    embedding = next(t for t in transform.transforms if isinstance(t, LatentEmbedding))
    assert all(p.dtype == torch.float64 for p in embedding.module.parameters())
    transform.train()
    assert not embedding.module.training and not any(p.requires_grad for p in embedding.module.parameters())


def test_collectors_run_with_each_reward(smoke_checkpoint):
    def env_with(kind):
        spec = RewardSpec(kind=kind, model=str(smoke_checkpoint) if kind == "dense" else None)
        return TransformedEnv(lap_joint_64(), make_reward_transform(spec, task="lap_joint"))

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
    blind = TransformedEnv(make_env("lap_joint", camera=False), dense(smoke_checkpoint))
    with pytest.raises(ValueError, match=r"reads \['pixels', 'depth'\].*observation keys are .*force_torque"):
        blind.observation_spec  # noqa: B018 - building the spec runs the check
    same = torch.ones(64)
    with pytest.raises(ValueError, match="anchors coincide"):
        ProgressRewardTransform(same, same)
    model = TemporalVariantModel("rgb", image_size=64)
    with pytest.raises(ValueError, match="trained on task 'door'"):
        TransformedEnv(lap_joint_64(), LatentEmbedding(make_embedding_module(model), task="door"))
    with pytest.raises(ValueError, match="trained on task 'lap_joint', not 'door'"):
        make_reward_transform(RewardSpec(kind="dense", model=str(smoke_checkpoint)), task="door")
    with pytest.raises(FileNotFoundError, match="tvr-rl train"):
        make_reward_transform(RewardSpec(kind="dense", model=str(tmp_path / "nothing")))
    with pytest.raises(ValueError, match=r"kind='shaped' is not one of"):
        RewardSpec(kind="shaped")


def test_embedding_keys_are_used_as_declared():
    """LatentEmbedding reads its module's in_keys whole (nested ones too) and writes its out_keys."""
    torch.manual_seed(0)
    model = TemporalVariantModel("rgb", image_size=64)
    module = TensorDictModule(model, in_keys={"pixels": ("obs", "pixels")}, out_keys=["h"], method="embed")
    nested = LatentEmbedding(module, chunk_size=2)
    flat = LatentEmbedding(make_embedding_module(model))
    assert nested.in_keys == [("obs", "pixels")] and nested.out_keys == ["h"]
    pixels = torch.randint(0, 256, (3, 64, 64, 3), dtype=torch.uint8)
    expected = flat(TensorDict({"pixels": pixels}, [3]))["embedding"]
    torch.testing.assert_close(nested(TensorDict({"obs": {"pixels": pixels}}, [3]))["h"], expected)
    with pytest.raises(KeyError, match=r"reads \[\('obs', 'pixels'\)\], which are missing"):
        nested(TensorDict({"pixels": pixels}, [3]))


def test_progress_is_eq_1():
    h_0, h_g = torch.tensor([0.0, 0.0]), torch.tensor([2.0, 0.0])
    p = progress(torch.tensor([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [-1.0, 0.0]]), h_0, h_g)
    torch.testing.assert_close(p, torch.tensor([0.0, 0.5, 1.0, -0.5]))
    td = TensorDict(embedding=torch.tensor([[0.0, 0.0], [-1.0, 0.0]]), batch_size=[2])
    torch.testing.assert_close(ProgressRewardTransform(h_0, h_g)(td)["progress"], torch.tensor([[0.0], [-0.5]]))
