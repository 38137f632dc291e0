"""Every benchmark script runs at a tiny size and prints the line its speed target is read from.

Speed is not asserted here (benchmarks measure it as ratios in one run); this keeps the scripts from rotting, as
``benchmarks/reward.py`` once did (tests/rewards/test_reward_benchmark.py and
tests/sampling/test_tvfs_benchmark.py cover those two).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.slow

CASES = {
    "envs.py": (["--steps", "20", "--sizes", "64", "--repeats", "1"], r"camera 64 px\s+\d"),
    "envs_door.py": (
        ["--image-size", "64", "--camera-steps", "2", "--steps", "5", "--rounds", "1"],
        r"camera 64px\s+[\d.]+\s+[\d.]+\s+[\d.]+",
    ),
    "sac.py": (
        ["--frames", "400", "--init-random-frames", "200", "--frames-per-batch", "200", "--repeats", "1"],
        r"recipe / bare frames/s: [\d.]+x",
    ),
    "collectors.py": (
        ["--backends", "single", "multisync", "--frames", "400", "--frames-per-batch", "200"],
        r"multisync\s+2\s+[\d.]+",
    ),
    "sac_rewards.py": (["--frames", "1000", "--rows", "dense"], r"lap_joint sac dense / distance wall time=[\d.]+x"),
    "train.py": (["--image-size", "64", "--batch-size", "4", "--iterations", "2"], r"iterations/s\s+: [\d.]+"),
}


@pytest.mark.parametrize("script", sorted(CASES))
def test_the_benchmark_runs(script):
    if script == "envs_door.py":
        pytest.importorskip("robosuite", reason='the door needs the [door] extra: pip install -e ".[door]"')
    args, expected = CASES[script]
    result = subprocess.run(
        [sys.executable, f"benchmarks/{script}", *args],
        cwd=ROOT,
        env=dict(os.environ, OMP_NUM_THREADS="1", MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl")),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert re.search(expected, result.stdout), result.stdout[-3000:]
