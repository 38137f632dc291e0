"""Off-demo reward quality (`tvr-rl evaluate --rollouts`) and the novelty-discounted progress, on the real lap joint."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import TransformedEnv

from tvr_rl.cli import main
from tvr_rl.envs import make_env
from tvr_rl.evaluation.evaluate import evaluate
from tvr_rl.evaluation.offdemo import (
    OFFDEMO_POLICIES,
    OFFDEMO_SEED_OFFSET,
    offdemo_metrics,
    offdemo_rollouts,
    offdemo_seed,
    score_rollouts,
)
from tvr_rl.models import TemporalVariantModel
from tvr_rl.rewards import NoveltyDiscount, RewardSpec, make_reward_transform
from tvr_rl.rewards.progress import DEFAULT_NOVELTY_WEIGHT, novelty, progress
from tvr_rl.training import load_model
from tvr_rl.training.checkpoint import reference_recon_error
from tvr_rl.training.trainer import load_training_pairs


def test_rollouts_cover_every_policy_from_fixed_disjoint_seeds():
    runs = offdemo_rollouts("lap_joint", 2, image_size=32, horizon=6)
    assert [r.policy for r in runs] == [name for name in OFFDEMO_POLICIES for _ in range(2)]
    seeds = [r.seed for r in runs]
    assert len(set(seeds)) == 8 and min(seeds) >= OFFDEMO_SEED_OFFSET > 2**30
    assert offdemo_seed("away_back", 1, "tune") - offdemo_seed("away_back", 1) == 100_000
    for r in runs:
        assert r.obs["pixels"].shape == (7, 32, 32, 3) and r.obs["progress_gt"].shape == (7, 1)
    # The same seeds give the same states; the policies differ from one another.
    again = offdemo_rollouts("lap_joint", 2, image_size=32, horizon=6)
    assert all(np.array_equal(a.obs["pixels"], b.obs["pixels"]) for a, b in zip(runs, again, strict=True))
    random_moves = np.linalg.norm(runs[0].obs["position"][-1] - runs[0].obs["position"][0])
    assert random_moves > 1e-3
    # away_back starts by moving away from the seat: the distance grows over its first steps.
    away = runs[4].obs
    dist = np.linalg.norm(away["position"] - away["goal_position"], axis=-1)
    assert dist[-1] > dist[0]


def test_drift_goes_to_the_workspace_edge_and_raw_progress_goes_below_zero():
    from tvr_rl.envs.lap_joint import SEAT, WORKSPACE_HIGH, WORKSPACE_LOW

    (run,) = offdemo_rollouts("lap_joint", 1, image_size=16, horizon=60, policies=["drift"])
    offset = run.obs["position"].astype(np.float64) - SEAT
    assert (offset >= WORKSPACE_LOW - 0.006).all() and (offset <= WORKSPACE_HIGH + 0.006).all()  # B stays in view
    assert np.isclose(np.abs(offset[-1] - np.clip(offset[-1], WORKSPACE_LOW, WORKSPACE_HIGH)), 0, atol=0.006).all()
    raw, gt = run.obs["progress_raw"][:, 0], run.obs["progress_gt"][:, 0]
    assert raw[0] == pytest.approx(0.0, abs=1e-6) and raw.min() < -0.5  # farther from the seat than the start
    np.testing.assert_allclose(gt, np.clip(raw, 0.0, 1.0), atol=1e-6)  # progress_gt is the clipped raw progress


def test_metrics_on_known_columns():
    gt = np.array([0.0, 0.1, 0.2, 0.5, 0.9, 1.0])
    scores = {
        "policy": np.array([0, 0, 1, 1, 2, 2]),
        "rollout": np.array([0, 0, 1, 1, 2, 2]),
        "t": np.array([0, 1, 0, 1, 0, 1]),
        "progress_gt": gt,
        "progress_raw": np.array([0.0, -0.2, 0.2, 0.5, 0.9, 1.0]),
        "p": np.array([0.9, -0.5, 0.0, 0.4, 0.8, 1.0]),  # one far state (gt 0) with p 0.9
        "distance_reward": gt * 0.5,
        "d_goal": np.ones(6),
        "d_start": np.ones(6),
        "norm": np.ones(6),
        "recon_error": np.ones(6),
    }
    m = offdemo_metrics(scores)
    assert m["offdemo_far_high"] == pytest.approx(1 / 3)  # far = gt < 0.3: three states, one with p > 0.5
    assert m["offdemo_far_high_distance"] == 0.0
    assert m["offdemo_spearman_distance"] == pytest.approx(1.0)
    assert m["offdemo_spearman"] == pytest.approx(3 / 7)  # 1 - 6 * 20 / (6 * 35): one rank off by 4, four by 1
    assert m["offdemo_n_states"] == 6 and m["offdemo_n_far"] == 3
    assert set(m["offdemo_per_policy"]) == set(OFFDEMO_POLICIES[:3])
    # one state farther than its start (rollout 0, t=1: raw -0.2), rewarded -0.5 against the start's 0.9: not paid
    assert m["offdemo_n_away"] == 1 and m["offdemo_away_rewarded"] == 0.0


def test_novelty_discount_formula():
    h_0, h_g = torch.zeros(2), torch.tensor([2.0, 0.0])
    h = torch.tensor([[1.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    err = torch.tensor([0.5, 5.0, 0.1])
    torch.testing.assert_close(novelty(err, 1.0), torch.tensor([0.0, math.log(5.0), 0.0]))
    td = TensorDict(progress=progress(h, h_0, h_g)[:, None], recon_error=err[:, None], batch_size=[3])
    p = NoveltyDiscount(2.0, 1.0)(td)["progress"][:, 0]
    torch.testing.assert_close(p, torch.tensor([0.5, 0.5 - 2 * math.log(5.0), 1.0]))
    torch.testing.assert_close(progress(h, h_0, h_g), torch.tensor([0.5, 0.5, 1.0]))
    with pytest.raises(ValueError, match="weight=0 must be > 0"):
        NoveltyDiscount(0, 1.0)


def test_checkpoint_carries_the_reference_error_of_its_training_pairs(smoke_checkpoint, lap_joint_pairs):
    model, anchors = load_model(smoke_checkpoint)
    pairs, _ = load_training_pairs(lap_joint_pairs, model.in_keys)
    assert float(anchors["recon_ref"]) > 0
    torch.testing.assert_close(anchors["recon_ref"], reference_recon_error(model, pairs))
    # The reconstruction error is the decoder's MSE on one observation, as in the loss (Eq. (6)).
    obs = pairs[:3]
    h, err = model.embed_with_recon_error(pixels=obs["pixels"], depth=obs["depth"])
    torch.testing.assert_close(h, model.embed(pixels=obs["pixels"], depth=obs["depth"]))
    x, _ = model.static_encoder.preprocess(pixels=obs["pixels"], depth=obs["depth"])
    recon = model.static_decoder(h)
    one = sum(((recon[k][1] - x[k][1]) ** 2).sum() for k in model.static_keys) / (4 * 64 * 64)
    torch.testing.assert_close(err[1], one)


def test_transform_applies_the_novelty_discount(smoke_checkpoint):
    model, anchors = load_model(smoke_checkpoint)
    env = TransformedEnv(
        make_env("lap_joint", image_size=64),
        make_reward_transform(RewardSpec(kind="dense", model=str(smoke_checkpoint))),
    )
    discount = next(t for t in env.transform.transforms if isinstance(t, NoveltyDiscount))
    assert discount.weight == DEFAULT_NOVELTY_WEIGHT == 2.0  # the default for checkpoints with recon_ref
    assert env.transform.task == "lap_joint"  # read from the TVFS dataset's record in a real checkpoint
    td = env.rollout(4)
    h, err = model.embed_with_recon_error(pixels=td["next", "pixels"], depth=td["next", "depth"])
    expected = progress(h, anchors["h_0"], anchors["h_g"]) - 2.0 * novelty(err, anchors["recon_ref"])
    torch.testing.assert_close(td["next", "reward"][:, 0], expected, rtol=1e-4, atol=1e-5)
    plain = TransformedEnv(
        make_env("lap_joint", image_size=64),
        make_reward_transform(RewardSpec(kind="dense", model=str(smoke_checkpoint), novelty_weight=0)),
    )
    plain.set_seed(0)
    td0 = plain.rollout(4)
    torch.testing.assert_close(
        td0["next", "reward"][:, 0],
        progress(model.embed(pixels=td0["next", "pixels"], depth=td0["next", "depth"]), anchors["h_0"], anchors["h_g"]),
        rtol=1e-4,
        atol=1e-5,
    )
    with pytest.raises(ValueError, match="novelty_weight=-1.0 must be a finite number >= 0"):
        RewardSpec(kind="dense", model=str(smoke_checkpoint), novelty_weight=-1.0)


def test_a_checkpoint_without_reference_refuses_the_discount(smoke_checkpoint, tmp_path):
    ckpt = torch.load(smoke_checkpoint, weights_only=True)
    del ckpt["anchors"]["recon_ref"]
    old = tmp_path / "old.pt"
    torch.save(ckpt, old)
    plain = make_reward_transform(RewardSpec(kind="dense", model=str(old)))
    assert not any(isinstance(t, NoveltyDiscount) for t in plain.transforms)  # default: Eq. (1) alone
    with pytest.raises(ValueError, match="has no anchors\\['recon_ref'\\]"):
        make_reward_transform(RewardSpec(kind="dense", model=str(old), novelty_weight=1.0))


def test_evaluate_with_rollouts_writes_offdemo_metrics_and_landscape(smoke_checkpoint, lap_joint_demos, tmp_path):
    metrics = evaluate(smoke_checkpoint, lap_joint_demos["expert"], tmp_path / "r", rollouts=1, rollout_horizon=8)
    for key in ("offdemo_spearman", "offdemo_spearman_distance", "offdemo_far_high"):
        assert key in metrics
    assert metrics["offdemo_n_states"] == 4 * 9 and metrics["offdemo_task"] == "lap_joint"
    assert metrics["offdemo_away_rewarded"] is None or 0.0 <= metrics["offdemo_away_rewarded"] <= 1.0
    assert metrics["novelty_weight"] == DEFAULT_NOVELTY_WEIGHT
    assert 0.0 <= metrics["offdemo_far_high"] <= 1.0
    assert (tmp_path / "r" / "reward_landscape.png").stat().st_size > 10_000
    rows = (tmp_path / "r" / "offdemo.csv").read_text().splitlines()
    assert len(rows) == 1 + 36 and rows[0].startswith("policy_name,rollout,policy,t,p,p_eq1,progress_gt,progress_raw")
    on_disk = json.loads((tmp_path / "r" / "metrics.json").read_text())
    assert on_disk["offdemo_seeds"] == metrics["offdemo_seeds"]
    # The scores are those of the model on the same rollouts.
    runs = offdemo_rollouts("lap_joint", 1, image_size=64, horizon=8, env_options={"clearance": 0.002})
    scores = score_rollouts(make_reward_transform(RewardSpec(kind="dense", model=str(smoke_checkpoint))), runs)
    want = offdemo_metrics(scores)
    numbers = [key for key, value in want.items() if isinstance(value, (int, float)) or value is None]
    assert {"offdemo_spearman", "offdemo_far_high", "offdemo_away_rewarded", "offdemo_spearman_raw"} <= set(numbers)
    for key in numbers:  # every number of the report, as the same rollouts score (NaN is written as null)
        expected = None if isinstance(want[key], float) and math.isnan(want[key]) else want[key]
        assert metrics[key] == (expected if expected is None else pytest.approx(expected)), key


def test_bad_rollout_inputs_give_one_line_errors(smoke_checkpoint, lap_joint_demos, tmp_path, capsys):
    for bad in (0, -3):
        with pytest.raises(ValueError, match="rollouts must be an integer >= 1"):
            evaluate(smoke_checkpoint, lap_joint_demos["expert"], tmp_path / "r", rollouts=bad)
    with pytest.raises(ValueError, match="rollout horizon must be an integer >= 1.*got 0"):
        evaluate(smoke_checkpoint, lap_joint_demos["expert"], tmp_path / "r", rollouts=1, rollout_horizon=0)
    assert not (tmp_path / "r").exists()
    with pytest.raises(ValueError, match="need a task with a reset distribution.*got task 'synthetic'"):
        offdemo_rollouts("synthetic", 1, image_size=64)
    code = main(
        [
            "evaluate",
            "--model",
            str(smoke_checkpoint),
            "--demos",
            str(lap_joint_demos["expert"]),
            "--out",
            str(tmp_path / "c"),
            "--rollouts",
            "0",
        ]
    )
    err = capsys.readouterr().err.strip()
    assert code == 2 and "rollouts must be an integer >= 1" in err and "\n" not in err
    assert not (tmp_path / "c").exists()  # nothing written before the check


def test_model_of_a_task_without_reset_distribution_is_refused(lap_joint_demos, tmp_path):
    from tvr_rl.demos import load_demos
    from tvr_rl.training.checkpoint import compute_anchors, save_checkpoint

    model = TemporalVariantModel("rgbd", image_size=64)
    (tmp_path / "m").mkdir()
    anchors = compute_anchors(model, load_demos(lap_joint_demos["expert"]))
    save_checkpoint(
        tmp_path / "m" / "checkpoint.pt",
        {
            "format_version": 1,
            "step": 0,
            "config": {"data_meta": {"task": "synthetic"}},
            "model_config": model.config,
            "model": model.state_dict(),
            "anchors": anchors,
        },
    )
    import shutil

    demo_dir = tmp_path / "demos"  # the recorded demos, labelled with the model's task (a task mismatch is refused)
    shutil.copytree(lap_joint_demos["expert"], demo_dir)
    for meta in demo_dir.glob("demo_*/meta.json"):
        meta.write_text(json.dumps({**json.loads(meta.read_text()), "task": "synthetic"}))
    with pytest.raises(ValueError, match="trained on task 'synthetic', the trajectories are of \\['lap_joint'\\]"):
        evaluate(tmp_path / "m", lap_joint_demos["expert"], tmp_path / "r", rollouts=1)
    with pytest.raises(ValueError, match="reset distribution.*got task 'synthetic'"):
        evaluate(tmp_path / "m", demo_dir, tmp_path / "r", rollouts=1)


@pytest.mark.door
def test_door_rollouts_leave_the_handle_and_report_the_hinge():
    runs = offdemo_rollouts("door", 1, image_size=32, horizon=12)
    assert [r.policy for r in runs] == list(OFFDEMO_POLICIES)
    for r in runs:
        assert r.obs["pixels"].shape == (13, 32, 32, 3)
        assert ((r.obs["progress_gt"] >= 0) & (r.obs["progress_gt"] <= 1)).all()  # the hinge angle, normalised
    # away_back backs the gripper off the handle first (goal_position is the handle on the door).
    away = runs[2].obs
    dist = np.linalg.norm(away["position"] - away["goal_position"], axis=-1)
    assert dist[-1] > dist[0] + 0.02
    # noisy_expert still approaches the handle on average.
    noisy = runs[1].obs
    d = np.linalg.norm(noisy["position"] - noisy["goal_position"], axis=-1)
    assert d[-1] < d[0]
