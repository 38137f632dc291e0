"""``reward.compile``: the reward model through ``torch.compile``, opt-in, the same rewards within float32 round-off."""

from __future__ import annotations

import copy
import dataclasses
import pickle
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from torch._dynamo.utils import counters

from tvr_rl.rewards import RewardSpec
from tvr_rl.rewards.builder import make_learned_reward
from tvr_rl.rewards.transforms import LatentEmbedding

MODEL = Path(__file__).resolve().parents[2] / "docs" / "results" / "models" / "lap_joint_seated"


def _states(n: int, size: int = 64) -> TensorDict:
    g = torch.Generator().manual_seed(0)
    return TensorDict(
        {
            "pixels": torch.randint(0, 256, (n, size, size, 3), dtype=torch.uint8, generator=g),
            "depth": torch.rand(n, size, size, 1, generator=g),
        },
        [n],
    )


def test_the_compiled_reward_is_the_eager_one_within_round_off():
    """The documented reward (encoder, decoder and the demo frames) on a batch of one chunk: the same progress and
    errors as the eager model; the compile time is counted once for the shape, not again on the second call."""
    spec = RewardSpec(kind="dense", model=str(MODEL), demo_weight=2.0)
    eager = make_learned_reward(spec, task="lap_joint")
    compiled = make_learned_reward(dataclasses.replace(spec, compile=True), task="lap_joint")
    embedding = compiled.part(LatentEmbedding)
    assert embedding.compile and embedding.compile_seconds == 0.0
    states = _states(16)
    embedding.chunk_size = eager.part(LatentEmbedding).chunk_size = 16  # one shape: one compilation
    want = eager.label_states(states.clone())
    counters.clear()
    got = compiled.label_states(states.clone())
    first, graphs = embedding.compile_seconds, counters["stats"]["unique_graphs"]
    assert graphs >= 1 and first > 0  # dynamo traced the model (the eager reward traced nothing)
    for key in ("embedding", "recon_error", "demo_error", "progress_eq1", "progress"):
        torch.testing.assert_close(got[key], want[key], rtol=1e-4, atol=1e-5)
    again = compiled.label_states(_states(16))
    assert embedding.compile_seconds == first and counters["stats"]["unique_graphs"] == graphs  # no recompilation
    assert again["progress"].shape == want["progress"].shape
    # the state dict is the eager module's (the compiled function is no submodule); a copy compiles again
    assert set(compiled.state_dict()) == set(eager.state_dict())
    clone = copy.deepcopy(embedding)
    assert "_compiled" not in clone.__dict__ and "_compiled" not in pickle.loads(pickle.dumps(embedding)).__dict__


def test_compile_is_an_option_of_the_learned_reward_only():
    with pytest.raises(ValueError, match="compile are options of kind=dense, not of 'distance'"):
        RewardSpec(kind="distance", compile=True)
    with pytest.raises(ValueError, match="compile='yes' must be true or false"):
        RewardSpec(kind="dense", model=str(MODEL), compile="yes")
    assert RewardSpec(kind="dense", model=str(MODEL)).compile is False  # off by default
