"""The representation trainer: logging, checkpoints with anchors, exact resume after a kill."""

from __future__ import annotations

import csv
import json
import signal
import subprocess
import sys

import pytest
import torch

import tvr_rl.demos
from tvr_rl.training import (
    CSV_COLUMNS,
    batch_indices,
    compute_anchors,
    load_checkpoint,
    load_model,
    resolve_config,
    train,
)
from tvr_rl.training.synthetic import square_demos, write_square_pairs

torch.set_num_threads(1)

FAST = {"preset": "smoke", "batch_size": 8, "log_every": 5, "eval_every": 10, "checkpoint_every": 5, "progress": False}


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    return write_square_pairs(tmp_path_factory.mktemp("square") / "data", episodes=4, length=8, image_size=64)


@pytest.fixture(scope="module")
def demos():
    return square_demos(num=2, length=8, image_size=64)


KILL_AT_17 = """
import ast, os, signal, sys
import torch
from tvr_rl.training import train
from tvr_rl.training.synthetic import square_demos

torch.set_num_threads(1)


def kill_at_17(step, _metrics):
    if step == 17:
        os.kill(os.getpid(), signal.SIGKILL)  # no finally, no flush, no lock given back: the kernel's kill


train(sys.argv[1], square_demos(num=2, length=8, image_size=64), sys.argv[2], iterations=20, on_step=kill_at_17,
      **{**ast.literal_eval(sys.argv[3]), "checkpoint_every": 10})
"""


def test_resume_after_kill_is_bit_exact(tmp_path, data_dir, demos) -> None:
    straight = train(data_dir, demos, tmp_path / "straight", iterations=20, **FAST)
    assert straight.step == 20

    # A real SIGKILL at step 17, in a process of its own. Checkpoints every 10 steps, a CSV row every 5: the kill
    # loses steps 11-17, and the row of step 15.
    killed = {**FAST, "checkpoint_every": 10}
    args = [str(data_dir), str(tmp_path / "resumed"), repr(FAST)]
    done = subprocess.run([sys.executable, "-c", KILL_AT_17, *args], capture_output=True, text=True, timeout=300)
    assert done.returncode == -signal.SIGKILL, done.stderr[-3000:]
    assert load_checkpoint(tmp_path / "resumed")["step"] == 10  # the last checkpoint before the kill
    resumed = train(data_dir, demos, tmp_path / "resumed", iterations=20, **killed)
    assert resumed.step == 20

    a, b = load_checkpoint(straight.checkpoint), load_checkpoint(resumed.checkpoint)
    assert a["model"].keys() == b["model"].keys()
    for key in a["model"]:
        assert torch.equal(a["model"][key], b["model"][key]), key
    for key in ("h_0", "h_g"):
        assert torch.equal(a["anchors"][key], b["anchors"][key])

    # The log of the resumed run has each step once, as if it had never stopped.
    with open(tmp_path / "resumed" / "train.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["step"]) for r in rows] == [5, 10, 15, 20]
    with open(tmp_path / "straight" / "train.csv") as f:
        straight_rows = list(csv.DictReader(f))
    assert [r["loss"] for r in rows] == [r["loss"] for r in straight_rows]


def test_checkpoint_layout_and_anchors(tmp_path, data_dir, demos) -> None:
    result = train(data_dir, demos, tmp_path / "run", iterations=10, **FAST)
    ckpt = load_checkpoint(result.checkpoint)
    assert {"format_version", "step", "config", "model_config", "model", "optimizer", "rng", "anchors"} <= ckpt.keys()
    assert set(ckpt["rng"]) == {"torch", "numpy", "python", "cuda"}
    assert ckpt["config"]["iterations"] == 10 and ckpt["config"]["num_pairs"] == 32
    assert ckpt["anchors"]["h_0"].shape == (64,) and ckpt["anchors"]["h_g_per_demo"].shape == (2, 64)

    model, anchors = load_model(tmp_path / "run")
    assert not model.training
    expected = compute_anchors(model, demos)
    for key in ("h_0", "h_g"):
        torch.testing.assert_close(anchors[key], expected[key])
    # h_0 is the mean over demos of the first frame's embedding.
    h0 = torch.stack([model.embed(pixels=d["pixels"][0], depth=d["depth"][0]) for d in demos]).mean(0)
    torch.testing.assert_close(anchors["h_0"], h0.detach())

    with open(tmp_path / "run" / "train.csv") as f:
        reader = csv.DictReader(f)
        assert tuple(reader.fieldnames) == CSV_COLUMNS
        rows = list(reader)
    assert rows[-1]["eval_spearman"] != ""
    assert json.loads((tmp_path / "run" / "config.json").read_text())["batch_size"] == 8


def test_anchors_from_a_demo_directory(tmp_path, data_dir, lap_joint_demos) -> None:
    # Real lap-joint demos recorded by `tvr-rl demo`'s code (64 px): the anchors are their first and
    # last observations' embeddings.
    result = train(data_dir, lap_joint_demos["expert"], tmp_path / "run", iterations=2, **FAST)
    anchors = load_checkpoint(result.checkpoint)["anchors"]
    model, _ = load_model(tmp_path / "run")
    demo = tvr_rl.demos.load_demos(lap_joint_demos["expert"])[0]
    with torch.no_grad():
        h_g = model.embed(pixels=demo["next", "pixels"][-1:], depth=demo["next", "depth"][-1:])[0]
    torch.testing.assert_close(anchors["h_g"], h_g)


def test_resume_refuses_changed_settings(tmp_path, data_dir, demos) -> None:
    train(data_dir, demos, tmp_path / "run", iterations=5, **FAST)
    with pytest.raises(ValueError, match="lr"):
        train(data_dir, demos, tmp_path / "run", iterations=10, lr=1e-2, **FAST)
    fresh = train(data_dir, demos, tmp_path / "run", iterations=5, lr=1e-2, resume=False, **FAST)
    assert fresh.step == 5


def test_batch_order_is_a_function_of_seed_and_step() -> None:
    assert torch.equal(batch_indices(0, 7, 100, 16), batch_indices(0, 7, 100, 16))
    assert not torch.equal(batch_indices(0, 7, 100, 16), batch_indices(0, 8, 100, 16))
    assert not torch.equal(batch_indices(0, 7, 100, 16), batch_indices(1, 7, 100, 16))
    assert len(set(batch_indices(0, 0, 100, 16).tolist())) == 16  # no repeats inside a batch
    assert batch_indices(0, 0, 4, 16).shape == (16,)  # with replacement when the dataset is smaller


def test_config_errors_list_valid_options() -> None:
    with pytest.raises(ValueError, match="preset must be one of"):
        resolve_config("huge")
    with pytest.raises(ValueError, match="valid ones are"):
        resolve_config("smoke", learning_rate=1e-3)
    with pytest.raises(ValueError, match="iterations must be >= 1"):
        resolve_config("smoke", iterations=0)


def test_missing_dataset_says_how_to_make_one(tmp_path, demos) -> None:
    with pytest.raises(FileNotFoundError, match="tvr-rl sample"):
        train(tmp_path / "nothing", demos, tmp_path / "run", **FAST)


def test_loss_decreases_on_real_tvfs_pairs(tmp_path, lap_joint_pairs, lap_joint_demos) -> None:
    losses = []
    train(
        lap_joint_pairs,
        lap_joint_demos["expert"],
        tmp_path / "run",
        preset="smoke",
        iterations=40,
        batch_size=8,
        log_every=1,
        eval_every=40,
        checkpoint_every=40,
        progress=False,
        on_step=lambda step, metrics: losses.append(metrics["loss"]),
    )
    assert len(losses) == 40
    assert sum(losses[-5:]) / 5 < 0.5 * sum(losses[:5]) / 5


def test_train_refuses_mismatched_inputs(lap_joint_pairs, lap_joint_demos, tmp_path):
    """A dataset of another image size than the demos, and a resume with other demos: one-line errors."""
    import pytest

    from tvr_rl.demos.collect import record_demos
    from tvr_rl.training import train

    small = tmp_path / "demos32"
    record_demos("lap_joint", "expert", small, episodes=1, seed=3, env_options={"image_size": 32}, progress=False)
    with pytest.raises(ValueError, match=r"has 64x64 'pixels' but demo 0 of .* has 32x32"):
        train(lap_joint_pairs, small, tmp_path / "m32", preset="smoke", iterations=1, batch_size=4, progress=False)
    out = tmp_path / "model"
    train(lap_joint_pairs, lap_joint_demos["expert"], out, preset="smoke", iterations=1, batch_size=4, progress=False)
    other = tmp_path / "other_demos"
    record_demos("lap_joint", "expert", other, episodes=1, seed=4, env_options={"image_size": 64}, progress=False)
    with pytest.raises(ValueError, match="was trained with other demos"):
        train(lap_joint_pairs, other, out, preset="smoke", iterations=2, batch_size=4, progress=False)
