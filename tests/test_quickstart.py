"""``recipes/quickstart.py``'s refusals: a bad flag or an older quickstart's output is a one-line error, before any
stage runs, and nothing already written is touched. (The whole quickstart takes minutes: run by hand, its report
is committed under docs/results/quickstart/.)"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from tvr_rl.demos.collect import record_demos

QUICKSTART = Path(__file__).resolve().parents[1] / "recipes" / "quickstart.py"


def _quickstart(*argv: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(QUICKSTART), *argv], capture_output=True, text=True, timeout=120, check=False
    )


def test_bad_flags_are_refused_before_anything_is_written(tmp_path):
    out = tmp_path / "qs"
    for argv, names in (
        (["--sac-reward-model", str(tmp_path / "nowhere")], ["--sac-reward-model", "nowhere", "committed"]),
        (["--sac-frames", "2500"], ["--sac-frames 2500", "multiple of 1000"]),
        (["--sac-frames", "3000"], ["--sac-frames 3000", "at least 5000"]),
    ):
        result = _quickstart("--out", str(out), *argv)
        assert result.returncode != 0
        error = result.stderr.strip().splitlines()[-1]
        assert all(name in error for name in names), error
        assert not out.exists()


def test_an_older_quickstarts_demos_are_refused_and_kept(tmp_path):
    out = tmp_path / "qs"
    train = out / "demos" / "train"
    record_demos("lap_joint", "expert", train, episodes=1, env_options={"image_size": 16}, progress=False)
    before = {p: p.read_bytes() for p in sorted(train.rglob("*")) if p.is_file()}
    assert json.loads((train / "summary.json").read_text())["settle_steps"] == 0
    result = _quickstart("--out", str(out))
    assert result.returncode != 0
    error = result.stderr.strip().splitlines()[-1]
    assert str(train) in error and "settle_steps" in error and "--out" in error, error
    assert {p: p.read_bytes() for p in sorted(train.rglob("*")) if p.is_file()} == before
    assert sorted(p.name for p in out.iterdir()) == ["demos"]
