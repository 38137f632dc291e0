"""Checkpoints load with ``torch.load(weights_only=True)``: fresh ones as they are, older ones (a numpy RNG key) too."""

from __future__ import annotations

import pathlib
import random
from pathlib import Path

import numpy as np
import pytest
import torch

from tvr_rl.cli import main
from tvr_rl.training.checkpoint import load_checkpoint, load_model, rng_state, save_checkpoint, set_rng_state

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


def test_the_committed_model_of_the_older_layout_loads_with_the_same_anchors():
    """docs/results/models/lap_joint was written when the numpy RNG key was a numpy array: it loads weights-only (that
    array allowlisted) and gives the anchors and RNG state the unrestricted torch.load gives."""
    unrestricted = torch.load(COMMITTED, weights_only=False)
    assert isinstance(unrestricted["rng"]["numpy"][1], np.ndarray)  # the older layout, still what this file holds
    _, anchors = load_model(COMMITTED)
    assert anchors.keys() == unrestricted["anchors"].keys()
    for key, value in unrestricted["anchors"].items():
        assert torch.equal(anchors[key], value), key
    set_rng_state(load_checkpoint(COMMITTED)["rng"])
    ours = np.random.rand(4)
    np.random.set_state(unrestricted["rng"]["numpy"])
    assert np.array_equal(ours, np.random.rand(4))


def test_a_checkpoint_with_other_objects_is_a_one_line_error(tmp_path):
    path = save_checkpoint(tmp_path / "checkpoint.pt", {"format_version": 1, "config": {"data_dir": pathlib.Path("d")}})
    with pytest.raises(
        ValueError, match=r"refuses \(GLOBAL pathlib.PosixPath\); a tvr_rl checkpoint holds tensors"
    ) as err:
        load_checkpoint(path)
    assert "\n" not in str(err.value)
