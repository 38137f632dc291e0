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
