"""``benchmarks/reward.py`` runs (a tiny size of it) and ends with the lines the speed issue reads.

Speed is not asserted here (benchmarks measure it as ratios); this only keeps the script from rotting, as it did
once when ``load_checkpoint`` began to require a ``step``.
"""

from __future__ import annotations

import math
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize(
    "reward",
    [[], ["--novelty-weight", "0", "--demo-weight", "2"]],
    ids=["recon novelty (default)", "demo discount, no decoder"],
)
def test_the_reward_benchmark_runs_and_prints_its_ratio_lines(reward):
    result = subprocess.run(
        [
            sys.executable,
            "benchmarks/reward.py",
            "--tasks",
            "lap_joint",
            "--sizes",
            "64",
            "--frames",
            "100",
            "--batch",
            "50",
            "--repeats",
            "1",
            *reward,
        ],
        cwd=ROOT,
        env=dict(os.environ, OMP_NUM_THREADS="1"),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    row = next(line for line in result.stdout.splitlines() if line.startswith("lap_joint    64"))
    ratios = [float(x) for x in row.split()[-3:]]
    assert all(math.isfinite(r) and r > 0 for r in ratios), row  # ratios of rates: no speed is asserted
    assert re.search(r"64 px \+decoder\s+batch   1:\s+\d", result.stdout)
    assert f"demo_weight={reward[-1] if reward else 0}" in result.stdout
