"""The GPU path, as far as a CPU-only machine can test it: every tensor a learned reward holds moves with ``.to``
(a parameter or a buffer, never a plain attribute left behind), and asking for CUDA without one is one line."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import torch

from tvr_rl.rewards import RewardSpec
from tvr_rl.rewards.builder import make_learned_reward

ROOT = Path(__file__).resolve().parents[2]
MODELS = ROOT / "docs" / "results" / "models"


def _left_behind(module: torch.nn.Module, device: str) -> list[str]:
    """Tensors reachable from ``module``'s submodules (attributes, dicts, lists) that are not on ``device``."""
    out = []
    for name, sub in module.named_modules():
        for key, value in vars(sub).items():
            items = value.items() if isinstance(value, dict) else enumerate(value) if isinstance(value, list) else []
            for inner, tensor in [(None, value), *items]:
                if isinstance(tensor, torch.Tensor) and tensor.device.type != device:
                    out.append(f"{name or '<root>'}.{key}{'' if inner is None else f'[{inner!r}]'}")
    return out


@pytest.mark.parametrize(
    "spec",
    [
        RewardSpec(kind="dense", model=str(MODELS / "lap_joint_seated"), demo_weight=2.0),  # the documented one
        RewardSpec(kind="dense", model=str(MODELS / "lap_joint_seated_pose"), demo_weight=2.0, demo_modality="pose"),
        RewardSpec(
            kind="dense",
            model=str(MODELS / "door"),
            views=[{"model": str(MODELS / "door_painted")}],
            reduce="mean",
            weights=[0.1, 0.9],
        ),
    ],
    ids=["lap_joint documented", "pose demo discount", "door two views"],
)
def test_every_tensor_of_a_learned_reward_moves_with_to(spec):
    reward = make_learned_reward(spec)
    assert _left_behind(reward, "cpu") == []
    moved = reward.to("meta")  # a device without data: what `.to` misses stays on the CPU
    assert _left_behind(moved, "meta") == []
    assert any(p.device.type == "meta" for p in moved.parameters()) and any(True for _ in moved.buffers())


@pytest.mark.skipif(torch.cuda.is_available(), reason="the error is for a machine without CUDA")
def test_the_reward_benchmark_on_cuda_without_cuda_is_one_line():
    result = subprocess.run(
        [sys.executable, "benchmarks/reward.py", "--device", "cuda"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    lines = [line for line in result.stderr.splitlines() if line.strip() and "robosuite WARNING" not in line]
    assert result.returncode == 2 and len(lines) == 1 and "needs CUDA, which this torch does not see" in lines[0], lines
