"""Run ``recipes/sac/sac.py`` as a script, the way users do."""

from __future__ import annotations

import csv
import importlib.util
import os
import subprocess
import sys
from functools import cache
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


@cache
def recipe_module():
    """``recipes/sac/sac.py`` imported (not run): its config checks, called in this process."""
    spec = importlib.util.spec_from_file_location("sac_recipe", RECIPE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def compose_config(*overrides: str):
    """The recipe's config for ``overrides`` as Hydra composes it for the script (no run, no files)."""
    from hydra import compose, initialize_config_dir

    from tvr_rl.rl.config import register_config

    register_config()

    with initialize_config_dir(config_dir=str(RECIPE.parent), version_base="1.3"):
        return compose(config_name="config", overrides=list(overrides))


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
