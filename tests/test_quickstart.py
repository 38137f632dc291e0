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
    assert result.returncode == 2
    error = result.stderr.strip().splitlines()[-1]
    assert str(train) in error and "settle_steps" in error and "--out" in error, error
    assert {p: p.read_bytes() for p in sorted(train.rglob("*")) if p.is_file()} == before
    assert sorted(p.name for p in out.iterdir()) == ["demos"]


def test_the_counts_are_checked_first(tmp_path):
    out = tmp_path / "qs"
    for flag, value in (("--seeds", "0"), ("--jobs", "0"), ("--workers", "-3")):
        result = _quickstart("--out", str(out), flag, value)
        lines = [line for line in result.stderr.splitlines() if line.strip() and "robosuite WARNING" not in line]
        assert result.returncode == 2 and not out.exists()
        assert lines == [f"quickstart.py: error: {flag} {value}: pass a whole number >= 1, e.g. {flag} 1"], lines
    for argv, says in (  # argparse's own errors and a bad --out: one line too
        (["--sac-frames", "abc"], "quickstart.py: error: argument --sac-frames: invalid int value: 'abc'; see "),
        (["--out", str(tmp_path / "file" / "qs")], "quickstart.py: error: --out "),
    ):
        (tmp_path / "file").write_text("")
        result = _quickstart("--out", str(out), *argv)
        lines = [line for line in result.stderr.splitlines() if line.strip() and "robosuite WARNING" not in line]
        assert result.returncode == 2 and len(lines) == 1 and lines[0].startswith(says), lines
        assert "is a file, not a folder" in lines[0] or "invalid int" in lines[0]


def test_the_sac_children_end_with_the_quickstart(tmp_path):
    """A ``kill -9`` of the quickstart during its SAC stage leaves no child running (they would hold run locks)."""
    import os
    import signal
    import time

    pid_file = tmp_path / "child.pid"
    child = f"import os, time; open({str(pid_file)!r}, 'w').write(str(os.getpid())); time.sleep(60)"
    parent = (
        "import sys, importlib.util; from pathlib import Path\n"
        f"spec = importlib.util.spec_from_file_location('qs', {str(QUICKSTART)!r}); qs = importlib.util.module_from_spec(spec)\n"
        "spec.loader.exec_module(qs)\n"
        f"qs.run_parallel([([sys.executable, '-c', {child!r}], Path({str(tmp_path)!r}) / 'a' / 'b' / 'c' / 'd')], 1)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", parent])
    deadline = time.time() + 60
    while not pid_file.exists() or not pid_file.read_text():
        assert time.time() < deadline and proc.poll() is None
        time.sleep(0.2)
    child_pid = int(pid_file.read_text())
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    for _ in range(50):  # the kernel's SIGTERM reaches the child at once; allow it a moment to exit
        try:
            os.kill(child_pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.1)
    else:
        os.kill(child_pid, signal.SIGKILL)
        raise AssertionError("the SAC child outlived the killed quickstart")


def test_the_report_prints_paths_where_it_ran_and_what_one_seed_can_show(tmp_path, monkeypatch):
    import importlib.util

    spec = importlib.util.spec_from_file_location("quickstart", QUICKSTART)
    quickstart = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(quickstart)
    monkeypatch.chdir(tmp_path)
    assert quickstart.shown_path(tmp_path / "quickstart" / "model") == "quickstart/model"
    assert quickstart.shown_path(Path("/")) == "/"  # outside where it ran: absolute
    one = "\n".join(quickstart._sac_section(tmp_path, 15000, 1))
    assert "not which reward is better" in one and "0, 1/2 or 1" in one
    assert "a ranking needs ten or more" in "\n".join(quickstart._sac_section(tmp_path, 15000, 3))
