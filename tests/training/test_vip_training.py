"""``tvr-rl train --objective vip``: VIP's objective on the demos, through the same trainer, checkpoint and reward."""

from __future__ import annotations

import csv

import pytest
import torch

from tvr_rl.cli import main
from tvr_rl.rewards import DemoDiscount, NoveltyDiscount, RewardSpec, make_reward_transform
from tvr_rl.training import load_checkpoint, train
from tvr_rl.training.trainer import csv_columns


@pytest.fixture(scope="module")
def vip_model(tmp_path_factory, lap_joint_pairs, lap_joint_demos):
    out = tmp_path_factory.mktemp("vip") / "model"
    result = train(
        lap_joint_pairs, lap_joint_demos["expert"], out, preset="smoke", iterations=20, objective="vip", progress=False
    )
    return result, out


def test_vip_trains_logs_its_terms_and_checkpoints_what_a_reward_needs(vip_model):
    result, out = vip_model
    assert result.step == 20 and set(result.metrics) >= {"loss", "vip_initial", "vip_log_mean_exp", "embedding_l2"}
    with open(out / "train.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == csv_columns("vip") and rows[-1]["step"] == "20" and rows[-1]["eval_spearman"]
    ckpt = load_checkpoint(out)
    assert ckpt["config"]["objective"] == "vip"
    assert {"h_0", "h_g", "demo_ref", "demo_pixels"} <= set(ckpt["anchors"]) and "recon_ref" not in ckpt["anchors"]


def test_the_reward_of_a_vip_checkpoint(vip_model, lap_joint_demos):
    _, out = vip_model
    eq1 = make_reward_transform(RewardSpec(kind="dense", model=str(out)), task="lap_joint")
    assert eq1.part(NoveltyDiscount) is None  # no decoder trained: Eq. (1) on VIP's embedding
    near = make_reward_transform(RewardSpec(kind="dense", model=str(out), demo_weight=2.0), task="lap_joint")
    assert near.part(DemoDiscount).weight == 2.0
    with pytest.raises(ValueError, match=r"has no anchors\['recon_ref'\]"):
        make_reward_transform(RewardSpec(kind="dense", model=str(out), novelty_weight=1.0))
    from tvr_rl.demos import load_demos
    from tvr_rl.evaluation.metrics import progress_along_demo

    p = progress_along_demo(eq1, load_demos(lap_joint_demos["expert"])[0])
    assert torch.isfinite(p).all()
    # the anchors are this (training) demo's first and last frames: Eq. (1) is 0 at its start and 1 at its end
    assert p[0].item() == pytest.approx(0.0, abs=1e-3) and p[-1].item() == pytest.approx(1.0, abs=1e-3)


def test_the_objective_is_checked_and_fixed_for_a_resume(vip_model, lap_joint_pairs, lap_joint_demos, tmp_path):
    _, out = vip_model
    with pytest.raises(ValueError, match=r"objective='ppo' is not one of \['temporal', 'vip'\]"):
        train(lap_joint_pairs, lap_joint_demos["expert"], tmp_path / "m", preset="smoke", objective="ppo")
    argv = ["train", "--data", str(lap_joint_pairs), "--demos", str(lap_joint_demos["expert"]), "--out", str(out)]
    assert main([*argv, "--preset", "smoke", "--iterations", "30", "--objective", "temporal", "--quiet"]) == 2


def test_the_tvfs_pairs_as_extra_trajectories(lap_joint_pairs, lap_joint_demos, tmp_path, capsys):
    """--vip-tvfs-share: a share of each batch is the TVFS pairs, each a 2-observation trajectory (s, s, s', s')
    with reward -1; the run trains, records the share, and a resume with another share is refused."""
    from tvr_rl.objectives.vip import vip_pair_batch
    from tvr_rl.sampling import load_pairs

    pairs = load_pairs(lap_joint_pairs)[:3]
    batch = vip_pair_batch(pairs, keys=("pixels", "depth"))
    assert torch.equal(batch["pixels"], pairs["pixels"]) and torch.equal(batch["initial", "pixels"], pairs["pixels"])
    assert torch.equal(batch["next", "depth"], pairs["next", "depth"]) and torch.equal(
        batch["goal", "depth"], pairs["next", "depth"]
    )
    assert batch["reward"].tolist() == [-1.0] * 3 and batch["demo_index"].tolist() == [-1] * 3
    with pytest.raises(KeyError, match="the TVFS pairs lack tactile; pass keys"):
        vip_pair_batch(pairs, keys=("tactile",))

    out = tmp_path / "model"
    argv = ["train", "--data", str(lap_joint_pairs), "--demos", str(lap_joint_demos["expert"]), "--out", str(out)]
    assert (
        main(
            [
                *argv,
                "--preset",
                "smoke",
                "--iterations",
                "10",
                "--objective",
                "vip",
                "--vip-tvfs-share",
                "0.5",
                "--quiet",
            ]
        )
        == 0
    )
    assert load_checkpoint(out)["config"]["vip_tvfs_share"] == 0.5
    capsys.readouterr()
    assert main([*argv, "--preset", "smoke", "--iterations", "12", "--objective", "vip", "--quiet"]) == 2  # share 0 now
    assert "vip_tvfs_share" in capsys.readouterr().err
    # the same run without the pairs ends elsewhere: the share reaches the loss, not only the config
    plain = [*argv[:-1], str(tmp_path / "plain"), "--preset", "smoke", "--iterations", "10", "--objective", "vip"]
    assert main([*plain, "--quiet"]) == 0
    with_pairs, without = load_checkpoint(out)["model"], load_checkpoint(tmp_path / "plain")["model"]
    assert with_pairs.keys() == without.keys() and any(not torch.equal(with_pairs[k], without[k]) for k in without)
    with pytest.raises(
        ValueError, match=r"vip_tvfs_share=0.5 must be in \[0, 1\) and is an option of objective=vip only"
    ):
        train(lap_joint_pairs, lap_joint_demos["expert"], tmp_path / "t", preset="smoke", vip_tvfs_share=0.5)
    with pytest.raises(ValueError, match="vip_tvfs_share=1.0 must be in"):
        train(
            lap_joint_pairs,
            lap_joint_demos["expert"],
            tmp_path / "t",
            preset="smoke",
            objective="vip",
            vip_tvfs_share=1.0,
        )
