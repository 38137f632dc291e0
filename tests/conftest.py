"""Shared fixtures: small real envs and demos recorded once per session."""

from __future__ import annotations

import importlib.util
import os

import pytest
import torch

torch.set_num_threads(1)
os.environ.setdefault("MUJOCO_GL", "egl")

DOOR_EXTRA = ("robosuite", "mujoco", "h5py")  # pyproject.toml's [door]


def door_missing() -> list[str]:
    """The modules of the [door] extra that are not installed (none: the door tests run)."""
    return [name for name in DOOR_EXTRA if importlib.util.find_spec(name) is None]


DOOR_SKIP_REASON = 'needs the [door] extra ({}): pip install -e ".[dev,door]"'


def pytest_collection_modifyitems(config, items):
    """Tests marked ``door`` skip, with the install that runs them, where the door's simulator stack is absent."""
    missing = door_missing()
    if missing:
        skip = pytest.mark.skip(reason=DOOR_SKIP_REASON.format(", ".join(missing) + " not installed"))
        for item in items:
            if item.get_closest_marker("door") is not None:
                item.add_marker(skip)


@pytest.fixture(scope="session")
def lap_joint_demos(tmp_path_factory):
    """One expert and one failing lap-joint demo at 64 px, recorded to disk with the CLI's code."""
    from tvr_rl.demos.collect import record_demos

    root = tmp_path_factory.mktemp("lap_joint_demos")
    out = {}
    for policy in ("expert", "failing"):
        record_demos(
            "lap_joint", policy, root / policy, episodes=1, seed=3, env_options={"image_size": 64}, progress=False
        )
        out[policy] = root / policy
    return out


@pytest.fixture(scope="session")
def lap_joint_pairs(tmp_path_factory, lap_joint_demos):
    """A small real TVFS dataset grown from the expert demo (I=20, N=2, K=5)."""
    from tvr_rl.sampling import sample

    out = tmp_path_factory.mktemp("lap_joint_pairs") / "data"
    sample(lap_joint_demos["expert"], out, interval=20, branches=2, steps_per_branch=5, progress=False)
    return out


@pytest.fixture(scope="session")
def smoke_checkpoint(tmp_path_factory, lap_joint_demos, lap_joint_pairs):
    """A reward model trained for a few iterations on real TVFS pairs (64 px, rgbd), anchored on the
    expert demo: the reward tests check plumbing (keys, specs, batching), not reward quality."""
    from tvr_rl.training import train

    root = tmp_path_factory.mktemp("smoke_model")
    result = train(
        lap_joint_pairs,
        lap_joint_demos["expert"],
        root / "model",
        preset="smoke",
        iterations=3,
        batch_size=4,
        progress=False,
    )
    return result.checkpoint
