"""``evaluate`` end to end on real lap-joint demos (64 px) with a briefly trained model."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
import torch
from scipy.stats import spearmanr

from tvr_rl.demos.storage import load_demos
from tvr_rl.evaluation.evaluate import FIGURES, check_demo_matches_model, evaluate
from tvr_rl.models import TemporalVariantModel
from tvr_rl.rewards import RewardSpec
from tvr_rl.training import train
from tvr_rl.training.checkpoint import FORMAT_VERSION, compute_anchors, save_checkpoint
from tvr_rl.training.synthetic import write_square_pairs

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
KEYS = {
    "voc",
    "voc_per_demo",
    "corr_progress_gt",
    "auroc",
    "monotonicity",
    "final_p_success",
    "final_p_failure",
    "n_demos",
    "n_failures",
    "model",
    "step",
}


@pytest.fixture(scope="module")
def trained(lap_joint_demos, tmp_path_factory):
    """A model trained for a few steps (synthetic pairs; anchors from the real expert demo)."""
    root = tmp_path_factory.mktemp("evaluate_model")
    data = write_square_pairs(root / "pairs", episodes=2, length=8, image_size=64)
    result = train(data, lap_joint_demos["expert"], root / "model", preset="smoke", iterations=4, batch_size=8,
                   latent_dim=16, progress=False)  # fmt: skip
    return result


def test_evaluate_writes_metrics_figures_and_csv(trained, lap_joint_demos, tmp_path):
    out = tmp_path / "report"
    # Eq. (1) alone: the model was trained on synthetic squares, so the lap joint's images are novel to it.
    eq1 = RewardSpec(kind="dense", model=str(trained.checkpoint.parent), novelty_weight=0)
    metrics = evaluate(eq1, lap_joint_demos["expert"], out, failures=lap_joint_demos["failing"])

    on_disk = json.loads((out / "metrics.json").read_text())
    assert on_disk == metrics
    assert KEYS <= set(on_disk)
    assert on_disk["n_demos"] == 1 and on_disk["n_failures"] == 1
    assert on_disk["step"] == 4 and on_disk["model"] == str(trained.checkpoint)  # outside the working directory
    assert -1.0 <= on_disk["voc"] <= 1.0 and len(on_disk["voc_per_demo"]) == 1
    assert -1.0 <= on_disk["corr_progress_gt"] <= 1.0
    assert 0.0 <= on_disk["monotonicity"] <= 1.0
    assert 0.0 <= on_disk["auroc"] <= 1.0
    assert len(on_disk["final_p_success"]) == 1 and len(on_disk["final_p_failure"]) == 1
    # the anchors come from this very expert demo, so p runs from 0 to 1 along it (Eq. (1))
    assert on_disk["final_p_success"][0] == pytest.approx(1.0, abs=1e-4)
    assert all(math.isfinite(v) for v in on_disk["final_p_failure"])

    for name in FIGURES:
        data = (out / name).read_bytes()
        assert data.startswith(PNG_MAGIC) and len(data) > 1000

    with open(out / "progress.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    lengths = {t["name"]: t["length"] for t in on_disk["trajectories"]}
    assert {r["trajectory"] for r in rows} == set(lengths)
    for name, length in lengths.items():  # T + 1 rows: the demo's observations and the final next one
        assert sum(r["trajectory"] == name for r in rows) == length
    assert rows[0]["t"] == "0" and rows[0]["env_reward"] == "" and rows[1]["env_reward"] != ""
    assert not any(p.name.startswith(".") for p in out.iterdir())  # no temporaries left behind

    # the scores, recomputed from progress.csv with scipy (p is written to 6 significant digits)
    by = {name: [r for r in rows if r["trajectory"] == name] for name in lengths}
    p = {name: np.array([float(r["p"]) for r in traj]) for name, traj in by.items()}
    gt = {name: np.array([float(r["progress_gt"]) for r in traj]) for name, traj in by.items()}
    (expert,) = [name for name, traj in by.items() if traj[0]["source"] == "demos"]
    (failed,) = [name for name, traj in by.items() if traj[0]["source"] == "failures"]
    assert on_disk["voc"] == pytest.approx(spearmanr(p[expert], np.arange(len(p[expert]))).statistic, abs=1e-3)
    drops = np.diff(p[expert]) < 0
    assert on_disk["monotonicity"] == pytest.approx(1 - drops.mean(), abs=1.5 / len(drops))
    scores = {t["name"]: t for t in on_disk["trajectories"]}
    corr = spearmanr(p[expert], gt[expert]).statistic  # the failure's p is near flat: rounding makes ties there
    assert scores[expert]["corr_progress_gt"] == pytest.approx(corr, abs=1e-3)
    assert on_disk["corr_progress_gt"] == pytest.approx(np.mean([t["corr_progress_gt"] for t in scores.values()]))
    assert on_disk["final_p_success"][0] == pytest.approx(p[expert][-1], rel=1e-5)
    assert on_disk["final_p_failure"][0] == pytest.approx(p[failed][-1], rel=1e-5, abs=1e-6)
    s_final, f_final = on_disk["final_p_success"][0], on_disk["final_p_failure"][0]
    assert on_disk["auroc"] == (s_final > f_final) + 0.5 * (s_final == f_final)


def test_auroc_is_null_with_a_reason_without_failures(trained, lap_joint_demos, tmp_path):
    metrics = evaluate(trained.checkpoint, lap_joint_demos["expert"], tmp_path / "r")
    assert metrics["auroc"] is None and "failures=" in metrics["auroc_reason"]
    assert metrics["n_failures"] == 0 and metrics["final_p_failure"] == []
    assert all((tmp_path / "r" / name).is_file() for name in FIGURES)


def test_missing_model_says_how_to_make_one(lap_joint_demos, tmp_path):
    with pytest.raises(FileNotFoundError, match=r"nowhere.*tvr-rl train"):
        evaluate(tmp_path / "nowhere", lap_joint_demos["expert"], tmp_path / "r")


def test_bad_distance(trained, lap_joint_demos, tmp_path):
    with pytest.raises(ValueError, match="distance='manhattan' is not one of"):
        evaluate(RewardSpec(kind="dense", model=str(trained.checkpoint), distance="manhattan"), "d", tmp_path / "r")
    with pytest.raises(ValueError, match="evaluate scores one learned model"):
        evaluate(RewardSpec(kind="distance"), lap_joint_demos["expert"], tmp_path / "r")


def test_model_of_another_image_size_is_refused(lap_joint_demos, tmp_path):
    demos = load_demos(lap_joint_demos["expert"])
    model = TemporalVariantModel("rgbd", latent_dim=8, image_size=128)
    save_checkpoint(
        tmp_path / "checkpoint.pt",
        {"format_version": FORMAT_VERSION, "step": 0, "config": {}, "model_config": model.config,
         "model": model.state_dict(), "anchors": compute_anchors(model, demos)},
    )  # fmt: skip
    with pytest.raises(ValueError, match=r"128x128.*64x64"):
        evaluate(tmp_path, lap_joint_demos["expert"], tmp_path / "r")
    metrics = evaluate(tmp_path, lap_joint_demos["expert"], tmp_path / "r", allow_resize=True)
    assert metrics["n_demos"] == 1
    # the images are resized as the anchors' were: Eq. (1) along the anchors' own demo still ends at 1
    assert metrics["final_p_success"][0] == pytest.approx(1.0, abs=1e-4)


def test_model_of_other_modalities_is_refused(lap_joint_demos):
    demo = load_demos(lap_joint_demos["expert"])[0].exclude("depth")
    with pytest.raises(ValueError, match=r"'rgbd'.*only \['pixels'\]"):
        check_demo_matches_model(TemporalVariantModel("rgbd", latent_dim=8, image_size=64), demo, "d0", False)
    torch.manual_seed(0)
    check_demo_matches_model(TemporalVariantModel("rgb", latent_dim=8, image_size=64), demo, "d0", False)


def test_the_near_goal_demo_discount_is_the_transforms(smoke_checkpoint, lap_joint_demos, tmp_path):
    """The evaluator scores with the reward's own transforms (the near-goal demo discount included, ours); on
    the training demo itself (every frame a demo frame) it changes nothing; metrics.json records it."""
    from tensordict import TensorDict

    from tvr_rl.evaluation.metrics import demo_observations, progress_along_demo
    from tvr_rl.rewards import make_reward_transform
    from tvr_rl.training import load_model

    model, _ = load_model(smoke_checkpoint)
    for modality in ("images", "pose"):  # pose: the demo distance on B's pose (ours)
        spec = RewardSpec(
            kind="dense", model=str(smoke_checkpoint), demo_weight=2.0, demo_tolerance=0.5, demo_modality=modality
        )
        transform = make_reward_transform(spec)
        plain_reward = make_reward_transform(RewardSpec(kind="dense", model=str(smoke_checkpoint)))
        for policy in ("expert", "failing"):
            demo = load_demos(lap_joint_demos[policy])[0]
            p = progress_along_demo(transform, demo)
            obs = demo_observations(demo, [*model.static_keys, "pose"])
            expected = transform.label_states(TensorDict(obs, batch_size=[p.shape[0]]))["progress"][:, 0]
            assert torch.equal(p, expected)  # the same transform, the same chunks
            plain = progress_along_demo(plain_reward, demo)
            if policy == "expert":  # the training demo: its frames are the demo frames, the discount is 0
                torch.testing.assert_close(p, plain, atol=1e-5, rtol=0)
            else:
                assert (p <= plain + 1e-6).all() and (p < plain - 1e-3).any()
    metrics = evaluate(spec, lap_joint_demos["expert"], tmp_path / "r", progress=False)
    assert metrics["demo_weight"] == 2.0 and metrics["demo_tolerance"] == 0.5 and metrics["demo_mode"] == "subtract"
    assert metrics["discounts"] == "2 * novelty - 2 * clip(p) * demo novelty"
    assert metrics["demo_modality"] == "pose"


def test_metrics_name_the_model_and_demos_relative_to_where_evaluate_ran(
    trained, lap_joint_demos, tmp_path, monkeypatch
):
    """A report made from a checkout names its inputs as that checkout's paths, so a committed metrics.json reads the
    same on any machine."""
    monkeypatch.chdir(trained.checkpoint.parent.parent)
    spec = RewardSpec(kind="dense", model=str(trained.checkpoint.parent), novelty_weight=0)
    metrics = evaluate(spec, lap_joint_demos["expert"], tmp_path / "report", progress=False)
    assert metrics["model"] == f"{trained.checkpoint.parent.name}/{trained.checkpoint.name}"
    assert metrics["demos"] == str(lap_joint_demos["expert"])  # outside the working directory: as given
