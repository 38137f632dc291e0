"""Every reward model committed under docs/results/models is a serving checkpoint: weights and anchors, no optimizer
or RNG state, at most 10 MB, and it loads with ``load_model``."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from tvr_rl.models.assembly import TemporalVariantModel
from tvr_rl.training.checkpoint import RESUME_KEYS, load_model, resume_state

MODELS = Path(__file__).parents[2] / "docs" / "results" / "models"
CHECKPOINTS = sorted(MODELS.glob("*/checkpoint.pt"))
MAX_BYTES = 10_000_000


def test_the_docs_commit_models():
    assert len(CHECKPOINTS) >= 3, f"expected the committed reward models under {MODELS}, found {CHECKPOINTS}"
    for folder in MODELS.iterdir():
        assert (folder / "checkpoint.pt").is_file() and (folder / "config.json").is_file(), folder


@pytest.mark.parametrize("path", CHECKPOINTS, ids=lambda p: p.parent.name)
def test_a_committed_model_is_a_small_serving_checkpoint_that_loads(path):
    size = path.stat().st_size
    assert size <= MAX_BYTES, f"{path} is {size:,} bytes; strip it with save_serving_checkpoint"
    ckpt = torch.load(path, map_location="cpu", weights_only=True)  # plain weights-only: no numpy allowlist
    assert not set(RESUME_KEYS) & set(ckpt), f"{path} carries {set(RESUME_KEYS) & set(ckpt)}"
    model, anchors = load_model(path)
    assert isinstance(model, TemporalVariantModel) and not model.training
    for key, value in model.state_dict().items():
        assert torch.equal(value, ckpt["model"][key]), key
    assert anchors.keys() == ckpt["anchors"].keys() and anchors["h_0"].shape == (model.config["latent_dim"],)
    with pytest.raises(ValueError, match="is a serving checkpoint"):
        resume_state(ckpt, path)
