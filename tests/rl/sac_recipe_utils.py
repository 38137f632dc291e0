"""Run ``recipes/sac/sac.py`` as a script, the way users do."""

from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path

RECIPE = Path(__file__).resolve().parents[2] / "recipes" / "sac" / "sac.py"


def recipe_env() -> dict[str, str]:
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", HYDRA_FULL_ERROR="1")
    env.pop("WANDB_API_KEY", None)
    return env


def run_recipe(*overrides: str, cwd: Path, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(RECIPE), *overrides],
        cwd=cwd,
        env=recipe_env(),
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def start_recipe(*overrides: str, cwd: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, str(RECIPE), *overrides],
        cwd=cwd,
        env=recipe_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def read_rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))
