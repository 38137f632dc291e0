"""Checkpoints load with ``torch.load(weights_only=True)``: fresh ones as they are, older ones (a numpy RNG key) too;
serving copies (no optimizer or RNG state) load, score and refuse to resume."""

from __future__ import annotations

import pathlib
import random
from pathlib import Path

import numpy as np
import pytest
import torch

from tvr_rl.cli import main
from tvr_rl.training.checkpoint import (
    RESUME_KEYS,
    load_checkpoint,
    load_model,
    resume_state,
    rng_state,
    save_checkpoint,
    save_serving_checkpoint,
    set_rng_state,
)

COMMITTED = Path(__file__).parents[2] / "docs" / "results" / "models" / "lap_joint" / "checkpoint.pt"


def test_a_fresh_tvr_rl_train_checkpoint_loads_with_plain_weights_only(lap_joint_pairs, lap_joint_demos, tmp_path):
    out = tmp_path / "model"
    assert (
        main(
            [
                "train",
                "--data",
                str(lap_joint_pairs),
                "--demos",
                str(lap_joint_demos["expert"]),
                "--out",
                str(out),
                "--preset",
                "smoke",
                "--iterations",
                "2",
                "--batch-size",
                "4",
                "--quiet",
            ]
        )
        == 0
    )
    ckpt = torch.load(out / "checkpoint.pt", weights_only=True)  # no allowlist: tensors, numbers, strings, lists, dicts
    assert ckpt["step"] == 2 and set(ckpt["anchors"]) >= {"h_0", "h_g", "recon_ref"}
    name, key, *_ = ckpt["rng"]["numpy"]
    assert name == "MT19937" and len(key) == 624


def test_the_rng_state_round_trips_through_a_weights_only_file(tmp_path):
    np.random.seed(7)
    random.seed(7)
    np.random.standard_normal()  # a cached gaussian in numpy's state
    save_checkpoint(tmp_path / "rng.pt", {"rng": rng_state()})
    expected = (np.random.rand(5), random.random(), torch.rand(3))
    set_rng_state(torch.load(tmp_path / "rng.pt", weights_only=True)["rng"])
    again = (np.random.rand(5), random.random(), torch.rand(3))
    assert np.array_equal(expected[0], again[0]) and expected[1] == again[1] and torch.equal(expected[2], again[2])


def test_a_checkpoint_of_the_older_layout_loads_with_the_same_anchors(tmp_path):
    """Checkpoints written when the numpy RNG key was a numpy array (``np.random.get_state()`` as it is, what
    docs/results/models held before they became serving copies) load weights-only (that array allowlisted) and give
    the anchors and RNG state the unrestricted torch.load gives."""
    older = {**load_checkpoint(COMMITTED), "rng": {**rng_state(), "numpy": np.random.get_state()}}
    path = tmp_path / "checkpoint.pt"
    torch.save(older, path)
    with pytest.raises(Exception, match="numpy"):
        torch.load(path, weights_only=True)  # the layout this test is about: plain weights-only refuses it
    unrestricted = torch.load(path, weights_only=False)
    assert isinstance(unrestricted["rng"]["numpy"][1], np.ndarray)
    _, anchors = load_model(path)
    assert anchors.keys() == unrestricted["anchors"].keys()
    for key, value in unrestricted["anchors"].items():
        assert torch.equal(anchors[key], value), key
    set_rng_state(load_checkpoint(path)["rng"])
    ours = np.random.rand(4)
    np.random.set_state(unrestricted["rng"]["numpy"])
    assert np.array_equal(ours, np.random.rand(4))


def test_a_serving_copy_keeps_weights_and_anchors_and_refuses_to_resume(
    smoke_checkpoint, lap_joint_pairs, lap_joint_demos, tmp_path, capsys
):
    full = load_checkpoint(smoke_checkpoint)
    out = tmp_path / "model"
    out.mkdir()
    written = save_serving_checkpoint(smoke_checkpoint, out)
    assert written == out / "checkpoint.pt"
    assert written.stat().st_size < 0.7 * Path(smoke_checkpoint).stat().st_size  # Adam's two moments are gone
    serving = torch.load(written, weights_only=True)
    assert not set(RESUME_KEYS) & set(serving) and set(serving) == set(full) - set(RESUME_KEYS)
    for part in ("model", "anchors"):
        assert serving[part].keys() == full[part].keys()
        for key, value in full[part].items():
            assert torch.equal(serving[part][key], value), (part, key)
    model, anchors = load_model(out)
    for key, value in model.state_dict().items():
        assert torch.equal(value, full["model"][key]), key
    assert torch.equal(anchors["h_g"], full["anchors"]["h_g"])
    assert resume_state(full, smoke_checkpoint)[0] is full["optimizer"]
    with pytest.raises(
        ValueError, match=r"is a serving checkpoint .*no optimizer or rng state.*another out_dir"
    ) as err:
        resume_state(serving, written)
    assert "\n" not in str(err.value) and str(written) in str(err.value)
    # `tvr-rl train` into that folder resumes by default: a one-line error naming what is missing, nothing trained
    argv = ["train", "--data", str(lap_joint_pairs), "--demos", str(lap_joint_demos["expert"]), "--out", str(out)]
    capsys.readouterr()
    assert main([*argv, "--preset", "smoke", "--iterations", "4", "--batch-size", "4", "--quiet"]) == 2
    stderr = capsys.readouterr().err.strip()
    assert stderr.startswith("tvr-rl train: error: ") and "\n" not in stderr and "optimizer" in stderr
    assert torch.load(written, weights_only=True)["step"] == full["step"]  # the serving copy is left as it was


def test_a_checkpoint_with_other_objects_is_a_one_line_error(tmp_path):
    path = save_checkpoint(tmp_path / "checkpoint.pt", {"format_version": 1, "config": {"data_dir": pathlib.Path("d")}})
    with pytest.raises(
        ValueError, match=r"refuses \(GLOBAL pathlib.PosixPath\); a tvr_rl checkpoint holds tensors"
    ) as err:
        load_checkpoint(path)
    assert "\n" not in str(err.value)
