"""Shared fixtures: small real envs and demos recorded once per session."""

from __future__ import annotations

import os

import pytest
import torch

torch.set_num_threads(1)
os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture(scope="session")
def lap_joint_demos(tmp_path_factory):
    """One expert and one failing lap-joint demo at 64 px, recorded to disk with the CLI's code."""
    from tvr_rl.demos.collect import record_demos

    root = tmp_path_factory.mktemp("lap_joint_demos")
    out = {}
    for policy in ("expert", "failing"):
        record_demos("lap_joint", policy, root / policy, episodes=1, seed=3, env_options={"image_size": 64}, progress=False)
        out[policy] = root / policy
    return out


@pytest.fixture(scope="session")
def smoke_checkpoint(tmp_path_factory, lap_joint_demos):
    """A reward model trained for a few iterations (64 px, rgbd), anchored on a real expert demo.

    Its pair dataset is the trainer's synthetic moving square until a test needs TVFS data: the
    reward tests check plumbing (keys, specs, batching), not reward quality.
    """
    from tvr_rl.training import train
    from tvr_rl.training.synthetic import write_square_pairs

    root = tmp_path_factory.mktemp("smoke_model")
    data = write_square_pairs(root / "data", episodes=2, length=6, image_size=64)
    result = train(data, lap_joint_demos["expert"], root / "model", preset="smoke", iterations=3, batch_size=4, progress=False)
    return result.checkpoint
