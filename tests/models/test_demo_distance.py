"""The demo-distance novelty (ours): image distance to the nearest demo frame, in the checkpoint and the reward."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import TransformedEnv

from tvr_rl.demos import load_demos
from tvr_rl.envs import make_env
from tvr_rl.models.demo_distance import DemoDistance, PoseDistance, demo_anchors, demo_frames, frames_from_anchors
from tvr_rl.rewards import DemoDiscount, LatentEmbedding, NoveltyDiscount, RewardSpec, make_reward_transform, progress
from tvr_rl.sampling import load_pairs
from tvr_rl.training import load_checkpoint, load_model
from tvr_rl.training.checkpoint import save_checkpoint

ROUND_OFF = 1e-3
"""The demo distance is cdist's matrix-product form: its round-off depends on the CPU's kernels and the batch size
(one image per env step against four at once here), up to ~5e-4 in the reward on an AMD EPYC (AVX2)."""


def learned(checkpoint, **options):
    """The learned reward of a checkpoint, built as every caller builds it: a spec and the builder."""
    return make_reward_transform(RewardSpec(kind="dense", model=str(checkpoint), **options), task="lap_joint")


def part(reward, kind):
    return next((t for t in reward.transforms if isinstance(t, kind)), None)


def progress_of(reward, td):
    return reward.label_states(td.clone())["progress"]


@pytest.fixture(scope="module")
def demo_checkpoint(smoke_checkpoint, lap_joint_demos, lap_joint_pairs):
    """A `tvr-rl train` checkpoint: it carries the demo-distance anchors, the same as demo_anchors computes."""
    ckpt = load_checkpoint(smoke_checkpoint)
    model, _ = load_model(smoke_checkpoint)
    again = demo_anchors(model, load_demos(lap_joint_demos["expert"]), load_pairs(lap_joint_pairs))
    for key, value in again.items():
        assert torch.equal(ckpt["anchors"][key], value), key
    return smoke_checkpoint


@pytest.fixture(scope="module")
def checkpoint_without_demo_anchors(smoke_checkpoint, tmp_path_factory):
    """A checkpoint from before the demo-distance novelty (its anchors lack the frames and demo_ref)."""
    ckpt = load_checkpoint(smoke_checkpoint)
    for key in ("demo_pixels", "demo_depth", "demo_ref", "demo_pose", "demo_pose_ref"):
        ckpt["anchors"].pop(key)
    path = tmp_path_factory.mktemp("old_model") / "checkpoint.pt"
    save_checkpoint(path, ckpt)
    return path


def test_the_distance_is_zero_on_demo_frames_and_grows_off_them(smoke_checkpoint, lap_joint_demos):
    model, _ = load_model(smoke_checkpoint)
    demo = load_demos(lap_joint_demos["expert"])[0]
    frames = demo_frames([demo], model.static_keys)
    assert frames["pixels"].shape[0] == demo.shape[0] + 1  # s_0 and every s_{t+1}
    distance = DemoDistance(model.static_encoder, frames)
    on = distance(pixels=demo["next", "pixels"], depth=demo["next", "depth"])
    assert on.shape == demo.shape and on.abs().max() < 1e-6  # 0 up to round-off (cdist's kernel is the CPU's)
    shifted = torch.roll(demo["next", "pixels"][-1], shifts=3, dims=1)  # the seated image moved by 3 pixels
    off = distance(pixels=shifted, depth=demo["next", "depth"][-1])
    assert off.shape == () and off > 1e-4


def test_anchors_and_the_reward_they_give(demo_checkpoint, lap_joint_pairs):
    anchors = load_checkpoint(demo_checkpoint)["anchors"]
    assert {"demo_pixels", "demo_depth", "demo_ref"} <= set(anchors) and anchors["demo_ref"] > 0
    assert set(frames_from_anchors(anchors)) == {"pixels", "depth"}
    reward = learned(demo_checkpoint, novelty="demo")
    novelty = part(reward, NoveltyDiscount)
    assert novelty.weight == 1.0 and novelty.in_keys[1] == "demo_error" and part(reward, DemoDiscount) is None
    env = TransformedEnv(make_env("lap_joint", image_size=64), reward)
    env.set_seed(0)
    td = env.rollout(4)
    # p = Eq. (1) - w * max(0, ln(e / e_ref)), recomputed by hand from the model and the frames
    model, _ = load_model(demo_checkpoint)
    nxt = td["next"]
    with torch.no_grad():
        h = model.embed(pixels=nxt["pixels"], depth=nxt["depth"])
    e = DemoDistance(model.static_encoder, frames_from_anchors(anchors))(pixels=nxt["pixels"], depth=nxt["depth"])
    expected = progress(h, anchors["h_0"], anchors["h_g"]) - torch.log(e / anchors["demo_ref"]).clamp_min(0)
    torch.testing.assert_close(nxt["reward"].squeeze(-1), expected, atol=ROUND_OFF, rtol=ROUND_OFF)


def test_a_checkpoint_without_demo_anchors_is_explained(checkpoint_without_demo_anchors):
    old = checkpoint_without_demo_anchors
    with pytest.raises(ValueError, match=r"no anchors\['demo_ref'\].*demo_anchors"):
        learned(old, novelty="demo")
    with pytest.raises(ValueError, match="novelty='pixels' is not one of"):
        learned(old, novelty="pixels")
    plain = learned(old, novelty="demo", novelty_weight=0)
    assert part(plain, NoveltyDiscount) is None  # the paper's Eq. (1): no frames needed


def test_the_near_goal_demo_discount_is_weighted_by_eq1(demo_checkpoint):
    """demo_weight v (ours): p - w * recon novelty - v * clip(Eq. (1), 0, 1) * demo novelty, on real rendered states."""
    anchors = load_checkpoint(demo_checkpoint)["anchors"]
    reward = learned(demo_checkpoint, demo_weight=2.0)
    novelty, demo = part(reward, NoveltyDiscount), part(reward, DemoDiscount)
    assert demo.weight == 2.0 and novelty.weight == 2.0 and novelty.in_keys[1] == "recon_error"
    env = TransformedEnv(make_env("lap_joint", image_size=64), reward)
    env.set_seed(1)
    nxt = env.rollout(4)["next"]
    model, _ = load_model(demo_checkpoint)
    with torch.no_grad():
        h, recon = model.embed_with_recon_error(pixels=nxt["pixels"], depth=nxt["depth"])
    e = DemoDistance(model.static_encoder, frames_from_anchors(anchors))(pixels=nxt["pixels"], depth=nxt["depth"])
    eq1 = progress(h, anchors["h_0"], anchors["h_g"])
    expected = (
        eq1
        - 2.0 * torch.log(recon / anchors["recon_ref"]).clamp_min(0)
        - 2.0 * eq1.clamp(0, 1) * torch.log(e / anchors["demo_ref"]).clamp_min(0)
    )
    torch.testing.assert_close(nxt["reward"].squeeze(-1), expected, atol=ROUND_OFF, rtol=ROUND_OFF)
    # at p <= 0 the discount is silent, at p = 1 it is the full demo novelty
    err, ref = torch.tensor([4.0, 4.0]), torch.tensor(1.0)
    h_0, h_g = torch.zeros(2), torch.tensor([1.0, 0.0])
    eq1 = progress(torch.stack([h_0, h_g]), h_0, h_g)[:, None]
    td = TensorDict(progress_eq1=eq1, progress=eq1, demo_error=err[:, None], batch_size=[2])
    at = DemoDiscount(1.0, ref)(td)["progress"][:, 0]
    torch.testing.assert_close(at, torch.tensor([0.0, 1.0 - float(torch.log(torch.tensor(4.0)))]))


def test_the_near_goal_demo_discount_refuses_what_it_cannot_do(checkpoint_without_demo_anchors, demo_checkpoint):
    with pytest.raises(ValueError, match=r"no anchors\['demo_ref'\], so demo_weight=1 cannot be applied"):
        learned(checkpoint_without_demo_anchors, demo_weight=1)
    with pytest.raises(ValueError, match="demo_weight=1 goes with novelty='recon'"):
        learned(demo_checkpoint, novelty="demo", demo_weight=1)
    with pytest.raises(ValueError, match="demo_weight=-1 must be a finite number >= 0"):
        learned(demo_checkpoint, demo_weight=-1)
    alone = learned(demo_checkpoint, novelty_weight=0, demo_weight=1)
    assert part(alone, NoveltyDiscount) is None and part(alone, DemoDiscount).weight == 1.0  # Eq. (1) + near-goal


def test_the_demo_tolerance_tightens_the_near_goal_discount(demo_checkpoint):
    """demo_tolerance kappa (ours): the demo distance is free up to kappa * demo_ref; smaller kappa, earlier discount."""
    anchors = load_checkpoint(demo_checkpoint)["anchors"]
    loose = learned(demo_checkpoint, demo_weight=2.0)
    tight = learned(demo_checkpoint, demo_weight=2.0, demo_tolerance=0.2)
    torch.testing.assert_close(part(loose, DemoDiscount).ref, anchors["demo_ref"].float())
    torch.testing.assert_close(part(tight, DemoDiscount).ref, 0.2 * anchors["demo_ref"].float())
    # the demo's own seated frame (distance 0) pays the same; a state beside the demos' frames pays less
    demo_pixels, demo_depth = anchors["demo_pixels"], anchors["demo_depth"]
    shifted = torch.roll(demo_pixels[-1], shifts=2, dims=1)  # the goal image moved by 2 pixels
    td = TensorDict(
        {"pixels": torch.stack([demo_pixels[-1], shifted]), "depth": demo_depth[-1].expand(2, *demo_depth.shape[1:])},
        [2],
    )
    p_loose, p_tight = progress_of(loose, td).squeeze(-1), progress_of(tight, td).squeeze(-1)
    torch.testing.assert_close(p_tight[0], p_loose[0])
    assert p_tight[1] < p_loose[1]
    with pytest.raises(ValueError, match="demo_tolerance=0 must be a finite number > 0"):
        learned(demo_checkpoint, demo_weight=2.0, demo_tolerance=0)


def test_the_scaled_demo_discount_multiplies_eq1(demo_checkpoint):
    """demo_mode="scale" (ours): clip(Eq. (1), 0) * exp(-v * demo novelty) - w * recon novelty; below 0, Eq. (1) as is."""
    err, ref = torch.tensor([4.0, 4.0, 4.0]), torch.tensor(1.0)
    h_0, h_g = torch.zeros(2), torch.tensor([1.0, 0.0])
    h = torch.stack([torch.tensor([-0.5, 0.0]), torch.tensor([0.5, 0.0]), h_g])  # p = -0.5, 0.5, 1
    eq1 = progress(h, h_0, h_g)[:, None]
    td = TensorDict(progress_eq1=eq1, progress=eq1, demo_error=err[:, None], batch_size=[3])
    scaled = DemoDiscount(1.0, ref, mode="scale")(td)["progress"][:, 0]
    torch.testing.assert_close(scaled, torch.tensor([-0.5, 0.5 / 4.0, 1.0 / 4.0]))  # exp(-ln 4) = 1/4
    reward = learned(demo_checkpoint, demo_weight=1.0, demo_mode="scale")
    assert part(reward, DemoDiscount).mode == "scale"
    with pytest.raises(ValueError, match="demo_mode='times' is not one of"):
        learned(demo_checkpoint, demo_weight=1.0, demo_mode="times")


def test_the_pose_demo_discount_sees_a_twist_the_images_do_not(demo_checkpoint, checkpoint_without_demo_anchors):
    """demo_modality="pose" (ours): the near-goal demo discount on B's pose, on a rollout and on a twisted goal pose."""
    anchors = load_checkpoint(demo_checkpoint)["anchors"]
    poses = anchors["demo_pose"]
    assert poses.shape == (anchors["demo_pixels"].shape[0], 6) and anchors["demo_pose_ref"] > 0
    reward = learned(demo_checkpoint, demo_weight=2.0, demo_modality="pose")
    embedding = part(reward, LatentEmbedding)
    assert "pose" in embedding.in_keys and isinstance(embedding.module.module.distance, PoseDistance)
    env = TransformedEnv(make_env("lap_joint", image_size=64), reward)
    env.set_seed(2)
    nxt = env.rollout(4)["next"]
    model, _ = load_model(demo_checkpoint)
    with torch.no_grad():
        h, recon = model.embed_with_recon_error(pixels=nxt["pixels"], depth=nxt["depth"])
    units = torch.tensor([1e3] * 3 + [180 / math.pi] * 3)  # 1 mm and 1 degree are one unit
    e = (nxt["pose"][:, None] * units - poses[None] * units).pow(2).sum(-1).min(1).values / 6
    eq1 = progress(h, anchors["h_0"], anchors["h_g"])
    expected = (
        eq1
        - 2.0 * torch.log(recon / anchors["recon_ref"]).clamp_min(0)
        - 2.0 * eq1.clamp(0, 1) * torch.log(e / anchors["demo_pose_ref"]).clamp_min(0)
    )
    torch.testing.assert_close(nxt["reward"].squeeze(-1), expected, atol=ROUND_OFF, rtol=ROUND_OFF)
    # the goal frame, its pose as in the demos and twisted by 10 degrees: the same images, the twist costs
    goal = TensorDict(
        {
            "pixels": anchors["demo_pixels"][-1:].expand(2, -1, -1, -1),
            "depth": anchors["demo_depth"][-1:].expand(2, -1, -1, -1),
            "pose": torch.stack([poses[-1], poses[-1] + torch.tensor([0, 0, 0, 0, math.radians(10), 0])]),
        },
        [2],
    )
    by_images = progress_of(learned(demo_checkpoint, demo_weight=2.0), goal)
    by_pose = progress_of(reward, goal)
    torch.testing.assert_close(by_images[0], by_images[1])  # the images' discount cannot see it
    torch.testing.assert_close(by_pose[0], by_images[0])  # on the demos' own pose: no discount
    assert by_pose[1] < by_pose[0] - 0.1
    with pytest.raises(ValueError, match=r"no anchors\['demo_pose'\].*retrain"):
        learned(checkpoint_without_demo_anchors, demo_weight=2, demo_modality="pose")
    with pytest.raises(ValueError, match="demo_modality='force' is not one of"):
        learned(demo_checkpoint, demo_weight=2.0, demo_modality="force")


@pytest.mark.parametrize("frames_n, rows", [(133, 1), (133, 64), (133, 300), (20, 7), (20, 40), (26, 3)])
def test_the_nearest_frame_distance_is_cdists_bit_for_bit(frames_n, rows, smoke_checkpoint):
    """DemoDistance builds cdist's matrix-product form once (the frames' side), not at every call: same numbers,
    bit for bit, in float32 and under the bfloat16 autocast of ``reward_precision=bfloat16`` (cdist stays float32)."""
    model, _ = load_model(smoke_checkpoint)
    size = model.static_encoder.image_size
    g = torch.Generator().manual_seed(frames_n * 1000 + rows)
    frames = {
        "pixels": torch.randint(0, 256, (frames_n, size, size, 3), generator=g, dtype=torch.uint8),
        "depth": torch.rand(frames_n, size, size, 1, generator=g) * 2.0,
    }
    distance = DemoDistance(model.static_encoder, frames, chunk_size=128)
    obs = {
        "pixels": torch.randint(0, 256, (rows, size, size, 3), generator=g, dtype=torch.uint8),
        "depth": torch.rand(rows, size, size, 1, generator=g) * 2.0,
    }
    x = distance._flat(**obs)
    expected = torch.cat([torch.cdist(c, distance.frames).pow(2).min(1).values for c in x.split(128)])
    expected = expected / distance.frames.shape[1]
    assert torch.equal(distance(**obs), expected)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        under = distance(**obs)
    assert under.dtype == torch.float32 and torch.equal(under, expected)
