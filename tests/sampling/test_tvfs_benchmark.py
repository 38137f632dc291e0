"""``benchmarks/tvfs.py`` runs (a tiny size of it), prints every line the speed issues read, and its datasets from
two worker processes and from two Ray actors (when ray is installed) are the one-worker dataset.

Speed is not asserted here (benchmarks measure it as ratios); this keeps the script from rotting.
"""

from __future__ import annotations

import os
import secrets
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.slow


def test_the_tvfs_benchmark_runs_and_its_datasets_match():
    tiny = ["--demos", "1", "--horizon", "30", "--interval", "10", "--branches", "2", "--steps", "3"]
    ray_root = Path(tempfile.mkdtemp(prefix="tvr_ray_", dir="/tmp"))  # short: Ray's socket paths must fit 107 bytes
    token = ray_root / "auth_token"
    token.write_text(secrets.token_hex(32))  # a throwaway local instance's token, not the user's ~/.ray one
    env = dict(os.environ, OMP_NUM_THREADS="1", RAY_TMPDIR=str(ray_root / "tmp"), RAY_AUTH_TOKEN_PATH=str(token))
    env.pop("RAY_ADDRESS", None)
    try:
        result = subprocess.run(
            [sys.executable, "benchmarks/tvfs.py", *tiny],
            cwd=ROOT,
            env=env,
            capture_output=True,
            text=True,
            timeout=600,
        )
    finally:
        shutil.rmtree(ray_root, ignore_errors=True)
    assert result.returncode == 0, result.stderr[-3000:]
    out = result.stdout
    for line in ("TVFS, 1 worker (end to end)", "TVFS, 2 workers (end to end)", "TVFS, 2 Ray actors"):
        assert line in out, out
    identical = [line for line in out.splitlines() if "identical to the 1-worker dataset" in line]
    try:
        import ray  # noqa: F401

        assert len(identical) == 2, out  # the process pool's and the Ray actors'
    except ModuleNotFoundError:
        assert len(identical) == 1 and "skipped, ray is not installed" in out, out
    assert all(line.rstrip().endswith("True") for line in identical), out
