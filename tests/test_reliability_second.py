"""The second reliability pass: the task checked wherever a model meets demos or data, one ``tvr-rl train`` per
folder, the logger checked before a restart clears anything. One line each, nothing lost."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from tvr_rl.cli import main
from tvr_rl.evaluation.evaluate import evaluate
from tvr_rl.training import train

DOOR_MODEL = Path(__file__).resolve().parents[1] / "docs" / "results" / "models" / "door"


def test_a_door_model_on_lap_joint_demos_is_refused(lap_joint_demos, tmp_path):
    with pytest.raises(ValueError, match=r"trained on task 'door', the trajectories are of \['lap_joint'\]"):
        evaluate(DOOR_MODEL, lap_joint_demos["expert"], tmp_path / "r", failures=lap_joint_demos["failing"])
    assert not (tmp_path / "r").exists()
    argv = [
        "evaluate",
        "--model",
        str(DOOR_MODEL),
        "--demos",
        str(lap_joint_demos["expert"]),
        "--out",
        str(tmp_path / "c"),
    ]
    assert main(argv) == 2 and not (tmp_path / "c").exists()


def test_lap_joint_pairs_with_door_demos_are_refused(lap_joint_pairs, lap_joint_demos, tmp_path):
    door_demos = tmp_path / "door_demos"  # the recorded lap-joint demos, labelled as another task's
    shutil.copytree(lap_joint_demos["expert"], door_demos)
    for meta in door_demos.rglob("meta.json"):
        data = json.loads(meta.read_text())
        if "task" in data:
            meta.write_text(json.dumps({**data, "task": "door"}))
    with pytest.raises(ValueError, match=r"pairs .* are of task 'lap_joint', the demos .* of \['door'\]"):
        train(lap_joint_pairs, door_demos, tmp_path / "m", preset="smoke", iterations=2, progress=False)
    assert not (tmp_path / "m" / "checkpoint.pt").exists()


def _train_argv(pairs, demos, out) -> list[str]:
    return ["train", "--data", str(pairs), "--demos", str(demos), "--out", str(out), "--preset", "smoke", "--quiet"]


def test_a_second_train_into_one_folder_is_refused_naming_the_first(lap_joint_pairs, lap_joint_demos, tmp_path, capsys):
    import subprocess
    import sys
    import time

    out = tmp_path / "model"
    argv = _train_argv(lap_joint_pairs, lap_joint_demos["expert"], out)
    first = subprocess.Popen([sys.executable, "-m", "tvr_rl.cli", *argv, "--iterations", "2000"])
    try:
        deadline = time.time() + 120
        while not ((out / ".lock").exists() and (out / ".lock").read_text()):
            assert time.time() < deadline and first.poll() is None
            time.sleep(0.2)
        assert main([*argv, "--iterations", "4", "--seed", "1"]) == 2
        error = capsys.readouterr().err.strip().splitlines()[-1]
        assert f"is in use by pid {first.pid}" in error and "pass another --out" in error
    finally:
        first.kill()
        first.wait()


def test_a_restart_with_a_missing_logger_clears_nothing(lap_joint_pairs, lap_joint_demos, tmp_path):
    pytest.importorskip("torch")
    try:
        import torch.utils.tensorboard  # noqa: F401

        pytest.skip("tensorboard is installed here: its absence cannot be shown")
    except ImportError:
        pass
    out = tmp_path / "model"
    argv = _train_argv(lap_joint_pairs, lap_joint_demos["expert"], out)
    assert main([*argv, "--iterations", "4"]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file() and p.name != ".lock"}
    assert main([*argv, "--iterations", "4", "--restart", "--logger", "tensorboard"]) == 2
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file() and p.name != ".lock"} == before


def _runs(root: Path, rows: dict[int, list[str]]) -> Path:
    """An experiment of real eval.csv files: seed -> its success_rate cells (env_steps 0, 1000, ...)."""
    for seed, cells in rows.items():
        metrics = root / "lap_joint" / "dense" / f"seed_{seed}" / "metrics"
        metrics.mkdir(parents=True)
        lines = ["env_steps,success_rate"] + [f"{1000 * i},{cell}" for i, cell in enumerate(cells)]
        (metrics / "eval.csv").write_text("\n".join(lines) + "\n")
    return root


def test_plot_names_the_file_and_column_of_a_nan_and_of_an_undecodable_csv(tmp_path, capsys):
    good = _runs(tmp_path / "good", {0: ["0.0", "0.5"], 1: ["0.0", "1.0"]})
    assert main(["plot", str(good), "--out", str(tmp_path / "p_good")]) == 0
    nan = _runs(tmp_path / "nan", {0: ["0.0", "0.5"], 1: ["0.0", "nan"]})
    assert main(["plot", str(nan), "--out", str(tmp_path / "p_nan")]) == 2
    error = capsys.readouterr().err.strip().splitlines()[-1]
    assert "seed_1/metrics/eval.csv: success_rate=nan at env_steps=1000" in error and not (tmp_path / "p_nan").exists()
    binary = _runs(tmp_path / "bin", {0: ["0.0", "0.5"]})
    (binary / "lap_joint" / "dense" / "seed_0" / "metrics" / "eval.csv").write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe")
    assert main(["plot", str(binary), "--out", str(tmp_path / "p_bin")]) == 2
    error = capsys.readouterr().err.strip().splitlines()[-1]
    assert "seed_0/metrics/eval.csv is not a text CSV" in error


@pytest.fixture
def full_disk(tmp_path):
    """A 2 MiB tmpfs (root only: skipped where mount is not allowed), unmounted after."""
    import subprocess

    mount = tmp_path / "tiny"
    mount.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2M", "tmpfs", str(mount)], capture_output=True)
    if done.returncode:
        pytest.skip(f"cannot mount a small tmpfs here: {done.stderr.decode().strip()}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=False)


def test_a_full_disk_is_one_line_naming_the_path_and_leaves_no_temporary_files(
    lap_joint_pairs, lap_joint_demos, full_disk, capsys
):
    """train's checkpoint, sample's pairs and the SAC recipe's checkpoint on a full filesystem: one line naming the
    path, exit 2, no temporary file left (the recipe refuses before a memory-mapped write would end in SIGBUS)."""
    import subprocess
    import sys

    assert main(_train_argv(lap_joint_pairs, lap_joint_demos["expert"], full_disk / "model")) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and f"{full_disk / 'model' / 'checkpoint.pt'}" in err and "no space left on device" in err
    assert not list((full_disk / "model").glob(".checkpoint.pt.tmp-*"))
    shutil.rmtree(full_disk / "model")

    argv = ["sample", "--demos", str(lap_joint_demos["expert"]), "--out", str(full_disk / "data"), "--quiet"]
    assert main([*argv, "--interval", "20", "--branches", "2", "--steps", "5"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and str(full_disk / "data") in err and "no space left on device" in err
    shutil.rmtree(full_disk / "data")

    recipe = Path(__file__).resolve().parents[1] / "recipes" / "sac" / "sac.py"
    run = subprocess.run(
        [sys.executable, str(recipe), "preset=smoke", f"logger.runs_dir={full_disk}", "logger.progress_bar=false"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 2, run.stderr[-2000:]
    last = run.stderr.strip().splitlines()[-1]
    assert last.startswith("sac.py: error: ") and "checkpoints" in last and "no space left on device" in last
    assert "Traceback" not in run.stderr
    assert not list(full_disk.glob("**/.tmp-*"))


def test_what_a_killed_run_left_is_removed_by_the_next_one(tmp_path):
    """Temporary files and folders named after a process that is gone are removed by the next write of the same
    kind; a live process's are kept."""
    import os
    import subprocess
    import sys

    from tvr_rl.io import staging_dir
    from tvr_rl.training.checkpoint import save_checkpoint

    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    dead = int(gone.stdout)
    (tmp_path / f".checkpoint.pt.tmp-{dead}").write_bytes(b"half a checkpoint")
    (tmp_path / f".demos.tmp-{dead}-abc").mkdir()
    (tmp_path / f".demos.tmp-{os.getppid()}-live").mkdir()  # a live process's: kept
    save_checkpoint(tmp_path / "checkpoint.pt", {"step": 1})
    assert not (tmp_path / f".checkpoint.pt.tmp-{dead}").exists() and (tmp_path / "checkpoint.pt").is_file()
    staging = staging_dir(tmp_path, "demos")
    assert staging.name.startswith(f".demos.tmp-{os.getpid()}-")
    assert (
        not (tmp_path / f".demos.tmp-{dead}-abc").exists() and (tmp_path / f".demos.tmp-{os.getppid()}-live").exists()
    )


ONE_LINE_CASES = [  # (argv, what the line says); each a bad value the sweep found taking a second line or none
    (["demo", "--task", "lap_joint", "--episodes", "0"], "--episodes must be >= 1 demos, got 0"),
    (["demo", "--task", "lap_joint", "--seed", "-1"], "--seed must be >= 0"),
    (["demo", "--task", "lap_joint", "--policy", "nope"], "unknown policy 'nope' for task 'lap_joint'"),
    (["train", "--data", "D", "--demos", "D", "--modalities", "rgbx"], "argument --modalities: invalid choice: 'rgbx'"),
    (["train", "--data", "D"], "the following arguments are required: --demos, --out"),
]


@pytest.mark.parametrize(("argv", "says"), ONE_LINE_CASES, ids=[" ".join(a[:3]) for a, _ in ONE_LINE_CASES])
def test_a_bad_value_is_one_line_in_a_fresh_process(argv, says, tmp_path):
    """In a fresh process, as a user sees it: one line on stderr (no usage block, no pybullet banner), exit 2, and
    no --out."""
    import subprocess
    import sys

    out = tmp_path / "out"
    argv = [a if a != "D" else str(tmp_path) for a in argv]
    argv += ["--out", str(out)] if argv[0] == "demo" or "--modalities" in argv else []
    result = subprocess.run(
        [sys.executable, "-m", "tvr_rl.cli", *argv], capture_output=True, text=True, timeout=300, cwd=tmp_path
    )
    lines = [line for line in result.stderr.splitlines() if line.strip() and "robosuite WARNING" not in line]
    assert result.returncode == 2 and len(lines) == 1 and says in lines[0], result.stderr
    assert lines[0].startswith(f"tvr-rl {argv[0]}: error: ") and not out.exists()


def test_a_rollout_horizon_without_rollouts_is_refused_before_anything_is_written(lap_joint_demos, tmp_path, capsys):
    model = Path(__file__).resolve().parents[1] / "docs" / "results" / "models" / "lap_joint"
    out = tmp_path / "report"
    argv = ["evaluate", "--model", str(model), "--demos", str(lap_joint_demos["expert"]), "--out", str(out)]
    assert main([*argv, "--rollout-horizon", "0", "--quiet"]) == 2
    assert "pass --rollouts N with it, or drop --rollout-horizon" in capsys.readouterr().err and not out.exists()


def test_a_sample_into_a_folder_another_launch_writes_is_refused_and_the_lock_is_given_back(lap_joint_demos, tmp_path):
    """`sample` takes the folder lock of `train` and the SAC recipe for its whole call, and gives it back at the end:
    a second process may then resume or overwrite the dataset."""
    import subprocess
    import sys
    import time

    from tvr_rl.io import FolderInUseError
    from tvr_rl.sampling import sample

    out = tmp_path / "pairs"
    out.mkdir()
    holder = subprocess.Popen(
        [sys.executable, "-c", f"from tvr_rl.io import lock_folder; lock_folder({str(out)!r}, ''); input()"],
        stdin=subprocess.PIPE,
    )
    try:
        deadline = time.time() + 60
        while not ((out / ".lock").exists() and (out / ".lock").read_text()):
            assert time.time() < deadline and holder.poll() is None
            time.sleep(0.1)
        with pytest.raises(FolderInUseError, match=f"is in use by pid {holder.pid}.*pass another --out"):
            sample(lap_joint_demos["expert"], out, interval=40, branches=1, steps_per_branch=2, progress=False)
        assert sorted(p.name for p in out.iterdir()) == [".lock"]  # nothing written
    finally:
        holder.communicate(b"\n", timeout=30)
    sample(lap_joint_demos["expert"], out, interval=40, branches=1, steps_per_branch=2, progress=False)
    other = subprocess.run(  # this process gave the lock back: another one may resume (here: finds it complete)
        [sys.executable, "-m", "tvr_rl.cli", "sample", "--demos", str(lap_joint_demos["expert"]), "--out", str(out),
         "--interval", "40", "--branches", "1", "--steps", "2", "--quiet"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert other.returncode == 2 and "already holds a complete TVFS dataset" in other.stderr, other.stderr


@pytest.mark.parametrize(
    ("flags", "says"),
    [
        (["--seed", "-1"], "seed must be an integer >= 0"),  # was numpy's "expected non-negative integer", --out made
        (["--latent-dim", "100000000"], "latent_dim must be in [1, 4096]"),  # was a raw allocation error
    ],
)
def test_train_checks_its_seed_and_embedding_size_first(
    flags, says, lap_joint_pairs, lap_joint_demos, tmp_path, capsys
):
    out = tmp_path / "model"
    assert main([*_train_argv(lap_joint_pairs, lap_joint_demos["expert"], out), *flags]) == 2
    assert says in capsys.readouterr().err and not out.exists()
