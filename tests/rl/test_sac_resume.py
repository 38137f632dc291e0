"""Kill the SAC recipe with SIGKILL after a checkpoint, rerun the same command, and check the metrics are whole."""

from __future__ import annotations

import json
import signal
import time

import pytest
from sac_recipe_utils import read_rows, run_recipe, start_recipe

pytestmark = pytest.mark.slow


def _latest_steps(run_dir) -> int:
    try:
        return json.loads((run_dir / "checkpoints" / "latest.json").read_text())["counters"]["env_steps"]
    except (FileNotFoundError, json.JSONDecodeError):
        return -1


def test_kill_and_resume(tmp_path):
    args = (
        "preset=smoke",
        "reward=distance",
        "collector.total_frames=1000",
        "eval.every=200",
        f"logger.runs_dir={tmp_path / 'runs'}",
    )
    run_dir = tmp_path / "runs" / "smoke" / "lap_joint" / "distance" / "seed_0"
    proc = start_recipe(*args, cwd=tmp_path)
    deadline = time.monotonic() + 600  # a hang guard only: the process's exit is the failure signal
    try:
        while _latest_steps(run_dir) < 400:
            assert proc.poll() is None, proc.stdout.read()[-3000:]
            assert time.monotonic() < deadline, "no checkpoint at 400 env steps within 600 s (hung?)"
            time.sleep(0.02)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    killed_at = _latest_steps(run_dir)
    assert 400 <= killed_at < 1000, "the run finished before it could be killed"

    result = run_recipe(*args, cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    assert f"resuming {run_dir} at env step {killed_at}" in result.stdout

    steps = [int(r["env_steps"]) for r in read_rows(run_dir / "metrics" / "eval.csv")]
    assert steps == list(range(0, 1001, 200))  # strictly increasing, none lost, none twice
    train_steps = [int(r["env_steps"]) for r in read_rows(run_dir / "metrics" / "train.csv")]
    assert train_steps == list(range(100, 1001, 100))
    assert _latest_steps(run_dir) == 1000
    meta = json.loads((run_dir / "meta.json").read_text())
    assert len(meta["launches"]) == 2 and meta["launches"][1]["resumed_from"] == f"checkpoints/frames_{killed_at:012d}"

    # rerunning a finished run does nothing; extending total_frames continues it
    again = run_recipe(*args, cwd=tmp_path)
    assert again.returncode == 0 and "nothing to do" in again.stdout
    longer = run_recipe(*args[:-3], "collector.total_frames=1200", "eval.every=200", args[-1], cwd=tmp_path)
    assert longer.returncode == 0, longer.stderr[-3000:]
    steps = [int(r["env_steps"]) for r in read_rows(run_dir / "metrics" / "eval.csv")]
    assert steps == list(range(0, 1201, 200))


def test_changed_config_refuses_to_resume_and_a_finished_run_without_checkpoints_is_kept(tmp_path):
    import shutil

    args = (
        "preset=smoke",
        "reward=sparse",
        "collector.total_frames=200",
        "eval.every=100",
        f"logger.runs_dir={tmp_path}",
    )
    assert run_recipe(*args, cwd=tmp_path).returncode == 0
    result = run_recipe(*args, "optim.lr=1e-3", cwd=tmp_path)
    assert result.returncode != 0 and "optim.lr" in result.stderr
    result = run_recipe(*args, "checkpoint.resume=false", cwd=tmp_path)
    assert result.returncode != 0 and "checkpoint.resume=true" in result.stderr

    # committed run metrics in a fresh clone (no checkpoints): rerunning the sweep's command keeps them
    (run_dir,) = list(tmp_path.glob("*/*/sparse/seed_0"))
    before = (run_dir / "metrics" / "eval.csv").read_text()
    shutil.rmtree(run_dir / "checkpoints")
    again = run_recipe(*args, cwd=tmp_path)
    assert again.returncode == 0 and "complete:" in again.stdout
    assert (run_dir / "metrics" / "eval.csv").read_text() == before
