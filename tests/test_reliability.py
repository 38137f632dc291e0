"""Nothing lost, nothing silently wrong: bad inputs and damaged files through the real commands (issue 16).

Every test drives the real code on real files (the session's demos, TVFS pairs and smoke model, copied
before they are damaged); each one fails without the fix it covers. The table in CONTRIBUTING.md
("Reliability") lists the inputs tried here and what each gets.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from tvr_rl.cli import main
from tvr_rl.demos.storage import load_demo
from tvr_rl.sampling import dataset as ds

SMALL = ["--interval", "20", "--branches", "2", "--steps", "5", "--quiet"]


def _err(capsys) -> str:
    """stderr of the last command; a one-line error (no traceback)."""
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    return err


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def _demo_copy(lap_joint_demos, tmp_path) -> Path:
    return _copy(lap_joint_demos["expert"], tmp_path / "demos")


# ----------------------------------------------------------------------------- item 1: validate before touching disk
def test_sample_overwrite_with_a_bad_option_keeps_the_old_dataset(lap_joint_demos, lap_joint_pairs, tmp_path, capsys):
    data = _copy(lap_joint_pairs, tmp_path / "data")
    before = json.loads((data / "meta.json").read_text())["checksum"]
    argv = ["sample", "--demos", str(lap_joint_demos["expert"]), "--out", str(data), *SMALL]
    assert main([*argv, "--overwrite", "--image-size", "100000"]) == 2
    assert "image_size must be in [16, 512]" in _err(capsys)
    assert (data / "summary.json").is_file() and (data / "pairs").is_dir()
    assert ds.dataset_checksum(data) == before  # the old dataset is whole


def test_sample_bad_option_leaves_nothing_that_blocks_a_corrected_rerun(lap_joint_demos, tmp_path, capsys):
    out = tmp_path / "new"
    argv = ["sample", "--demos", str(lap_joint_demos["expert"]), "--out", str(out), *SMALL]
    assert main([*argv, "--image-size", "100000"]) == 2
    _err(capsys)
    assert not (out / "config.json").exists()
    assert main(argv) == 0  # the corrected command runs (it would be refused as "another unfinished run")
    assert (out / "meta.json").is_file()


def test_sample_overwrite_failing_late_gives_the_old_dataset_back(lap_joint_demos, lap_joint_pairs, tmp_path, capsys):
    data = _copy(lap_joint_pairs, tmp_path / "data")
    before = json.loads((data / "meta.json").read_text())["checksum"]
    demos = _demo_copy(lap_joint_demos, tmp_path)
    meta_file = demos / "demo_0000" / "meta.json"
    meta = json.loads(meta_file.read_text())
    meta["env_options"]["clearance"] = 0.5  # refused only when the env is built, after sampling started
    meta_file.write_text(json.dumps(meta))
    assert main(["sample", "--demos", str(demos), "--out", str(data), *SMALL, "--overwrite"]) == 2
    assert "clearance must be in [0, 0.01]" in _err(capsys)
    assert ds.dataset_checksum(data) == before
    assert sorted(p.name for p in data.iterdir() if p.name != ".lock") == [
        "config.json",
        "meta.json",
        "pairs",
        "summary.json",
    ]


def test_sample_overwrite_replaces_and_cleans_up(lap_joint_demos, lap_joint_pairs, tmp_path):
    data = _copy(lap_joint_pairs, tmp_path / "data")
    assert (
        main(
            [
                "sample",
                "--demos",
                str(lap_joint_demos["expert"]),
                "--out",
                str(data),
                *SMALL[:4],
                "--steps",
                "4",
                "--quiet",
                "--overwrite",
            ]
        )
        == 0
    )
    meta = json.loads((data / "meta.json").read_text())
    assert meta["config"]["steps_per_branch"] == 4 and ds.dataset_checksum(data) == meta["checksum"]
    assert sorted(p.name for p in data.iterdir() if p.name != ".lock") == [
        "config.json",
        "meta.json",
        "pairs",
        "summary.json",
    ]


def test_demo_horizon_zero_is_an_error_not_the_default(tmp_path, capsys):
    out = tmp_path / "demos"
    assert (
        main(
            [
                "demo",
                "--task",
                "lap_joint",
                "--episodes",
                "1",
                "--no-camera",
                "--horizon",
                "0",
                "--out",
                str(out),
                "--quiet",
            ]
        )
        == 2
    )
    assert "--horizon must be >= 1" in _err(capsys)
    assert not out.exists()


# ----------------------------------------------------------------------------- item 2: damaged memmaps
def test_truncated_demo_memmap_is_rejected_and_not_grown(lap_joint_demos, tmp_path, capsys):
    demos = _demo_copy(lap_joint_demos, tmp_path)
    pixels = demos / "demo_0000" / "td" / "pixels.memmap"
    size = pixels.stat().st_size
    os.truncate(pixels, size // 3)
    with pytest.raises(ValueError, match=r"pixels\.memmap is truncated"):
        load_demo(demos / "demo_0000")
    assert main(["sample", "--demos", str(demos), "--out", str(tmp_path / "d"), *SMALL]) == 2
    assert "pixels.memmap is truncated" in _err(capsys)
    assert pixels.stat().st_size == size // 3  # a read used to grow it back, zero-filled


def test_truncated_dataset_memmap_stops_train(lap_joint_demos, lap_joint_pairs, tmp_path, capsys):
    data = _copy(lap_joint_pairs, tmp_path / "data")
    depth = data / "pairs" / "next" / "depth.memmap"
    os.truncate(depth, 1000)
    with pytest.raises(ValueError, match=r"depth\.memmap is truncated"):
        ds.load_pairs(data)
    argv = [
        "train",
        "--data",
        str(data),
        "--demos",
        str(lap_joint_demos["expert"]),
        "--out",
        str(tmp_path / "m"),
        "--preset",
        "smoke",
        "--iterations",
        "2",
        "--batch-size",
        "4",
        "--quiet",
    ]
    assert main(argv) == 2
    assert "next/depth.memmap is truncated" in _err(capsys)
    assert depth.stat().st_size == 1000 and not (tmp_path / "m").exists()


def test_garbled_dataset_fails_the_checksum_in_train(lap_joint_demos, lap_joint_pairs, tmp_path, capsys):
    argv = [
        "--demos",
        str(lap_joint_demos["expert"]),
        "--preset",
        "smoke",
        "--iterations",
        "2",
        "--batch-size",
        "4",
        "--quiet",
    ]
    data = _copy(lap_joint_pairs, tmp_path / "data")
    with open(data / "pairs" / "pixels.memmap", "r+b") as f:  # same size, other bytes: only the checksum sees it
        f.seek(5000)
        f.write(b"\x07" * 64)
    assert main(["train", "--data", str(data), "--out", str(tmp_path / "m"), *argv]) == 2
    assert "does not match the checksum" in _err(capsys)
    nan = _copy(lap_joint_pairs, tmp_path / "nan")
    with open(nan / "pairs" / "depth.memmap", "r+b") as f:
        f.write(b"\xff" * 16)  # NaN as float32
    assert main(["train", "--data", str(nan), "--out", str(tmp_path / "m"), *argv]) == 2
    err = _err(capsys)
    assert "pairs/depth.memmap holds non-finite values" in err and "first at row 0" in err


# ----------------------------------------------------------------------------- item 3: evaluate / plot --out
def _runs(root: Path) -> Path:
    for reward, values in (("dense", (0.0, 0.5, 1.0)), ("distance", (0.0, 0.2, 0.4))):
        for seed in (0, 1):
            metrics = root / "lap_joint" / reward / f"seed_{seed}" / "metrics"
            metrics.mkdir(parents=True)
            rows = "".join(f"{1000 * (i + 1)},{v}\n" for i, v in enumerate(values))
            (metrics / "eval.csv").write_text("env_steps,success_rate\n" + rows)
    return root


def test_plot_refuses_an_existing_out_and_names_a_misspelt_metric(tmp_path, capsys):
    runs, out = _runs(tmp_path / "exp"), tmp_path / "figs"
    out.mkdir()
    (out / "notes.md").write_text("mine")
    assert main(["plot", str(runs), "--out", str(out)]) == 2
    assert "pass --overwrite" in _err(capsys)
    assert (out / "notes.md").read_text() == "mine"
    assert main(["plot", str(runs), "--out", str(out), "--metric", "succes_rate", "--overwrite"]) == 2
    assert "no 'succes_rate'" in _err(capsys)
    assert (out / "notes.md").is_file()  # a failed --overwrite leaves the old output
    (out / "runs").mkdir()  # e.g. the committed run folders a report sits beside
    (out / "runs" / "eval.csv").write_text("kept")
    (out / "summary.md").write_text("old")
    assert main(["plot", str(runs), "--out", str(out), "--overwrite"]) == 0
    # --overwrite replaces what plot writes, and only that: nothing else in --out is lost
    assert sorted(p.name for p in out.iterdir()) == ["curves.png", "notes.md", "runs", "summary.csv", "summary.md"]
    assert (out / "runs" / "eval.csv").read_text() == "kept" and (out / "summary.md").read_text() != "old"
    assert str(out / "summary.md") in capsys.readouterr().out


def test_evaluate_refuses_an_existing_out(lap_joint_demos, smoke_checkpoint, tmp_path, capsys):
    out = tmp_path / "report"
    out.mkdir()
    (out / "metrics.json").write_text("{}")
    argv = ["evaluate", "--model", str(smoke_checkpoint), "--demos", str(lap_joint_demos["expert"]), "--out", str(out)]
    assert main(argv) == 2
    assert "pass --overwrite" in _err(capsys)
    assert (out / "metrics.json").read_text() == "{}"
    assert main([*argv, "--overwrite"]) == 0
    assert json.loads((out / "metrics.json").read_text())["n_demos"] == 1


# ----------------------------------------------------------------------------- item 6: non-finite demo actions
def test_non_finite_demo_actions_are_rejected_with_the_file(lap_joint_demos, tmp_path):
    demos = _demo_copy(lap_joint_demos, tmp_path)
    action = demos / "demo_0000" / "td" / "action.memmap"
    values = np.memmap(action, dtype=np.float32, mode="r+")
    values[7] = np.nan
    values.flush()
    del values
    with pytest.raises(ValueError, match=r"action\.memmap holds non-finite values \(NaN or inf, first at row 1\)"):
        load_demo(demos / "demo_0000")
    # `sample` used to spin forever in cone._unit_orthogonal: a subprocess, so that the old code fails by timeout.
    cmd = [sys.executable, "-m", "tvr_rl.cli", "sample", "--demos", str(demos), "--out", str(tmp_path / "d"), *SMALL]
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and "action.memmap holds non-finite values" in result.stderr


def test_cone_rejects_nan_actions_instead_of_looping():
    code = (
        "import torch\n"
        "from tvr_rl.sampling.cone import cone_perturb\n"
        "action = torch.tensor([[0.1, float('nan'), 0.2, 0.0, 0.0, 0.1]])\n"
        "cone_perturb(action, 0.3, torch.Generator().manual_seed(0), dims=[[0, 1, 2], [3, 4, 5]])\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)  # looped forever
    assert result.returncode != 0 and "ValueError: demo actions must be finite" in result.stderr


# ----------------------------------------------------------------------------- item 7: workers die with their parent
def _children(pid: int) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(entry.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_sample_workers_exit_when_the_parent_is_killed(lap_joint_demos, tmp_path):
    out = tmp_path / "d"
    cmd = [
        sys.executable,
        "-m",
        "tvr_rl.cli",
        "sample",
        "--demos",
        str(lap_joint_demos["expert"]),
        "--out",
        str(out),
        "--interval",
        "1",
        "--branches",
        "30",
        "--steps",
        "5",
        "--workers",
        "2",
        "--start-method",
        "fork",
        "--quiet",
    ]
    parent = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    children: list[int] = []
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and parent.poll() is None:
            children = _children(parent.pid)
            marked = list((out / "chunks").glob("*_seed_*.json")) if (out / "chunks").is_dir() else []
            if children and len(marked) >= 2:  # the worker is up and sampling
                break
            time.sleep(0.2)
        assert parent.poll() is None and children, "the run ended before its worker could be observed"
        children = _children(parent.pid)
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait()
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and any(_alive(pid) for pid in children):
            time.sleep(0.2)
        left = [pid for pid in children if _alive(pid)]
        assert not left, f"processes of the killed run still alive: {left}"
    finally:
        for pid in [parent.pid, *children]:
            try:
                os.kill(pid, signal.SIGKILL)
            except OSError:
                pass


# ----------------------------------------------------------------------------- item 8: damaged checkpoints
def test_corrupted_model_checkpoint_is_a_one_line_error(
    lap_joint_demos, lap_joint_pairs, smoke_checkpoint, tmp_path, capsys
):
    model = _copy(Path(smoke_checkpoint).parent, tmp_path / "model")
    ckpt = model / "checkpoint.pt"
    os.truncate(ckpt, ckpt.stat().st_size // 2)
    demos = str(lap_joint_demos["expert"])
    assert main(["evaluate", "--model", str(model), "--demos", demos, "--out", str(tmp_path / "r")]) == 2
    assert f"{ckpt} is corrupted, torch.load failed" in _err(capsys)
    assert not (tmp_path / "r").exists()
    assert (
        main(
            [
                "train",
                "--data",
                str(lap_joint_pairs),
                "--demos",
                demos,
                "--out",
                str(model),
                "--preset",
                "smoke",
                "--iterations",
                "4",
                "--batch-size",
                "4",
                "--quiet",
            ]
        )
        == 2
    )
    assert "--restart" in _err(capsys)


def _sac_state(tmp_path):
    from tvr_rl.rl.checkpoint import save_training_state

    net = torch.nn.Linear(3, 2)
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    for steps in (100, 200):
        with torch.no_grad():
            net.weight.fill_(steps)
        save_training_state(
            tmp_path,
            counters={"env_steps": steps},
            modules={"net": net},
            optimizers={"opt": opt},
            replay_buffer=None,
            keep=2,
        )
    return net, opt


def test_corrupted_sac_state_falls_back_to_the_older_checkpoint(tmp_path, capsys):
    from tvr_rl.rl.checkpoint import latest_checkpoint, load_training_state

    net, opt = _sac_state(tmp_path)
    newest = tmp_path / "frames_000000000200"
    assert latest_checkpoint(tmp_path) == newest
    state = newest / "state.pt"
    os.truncate(state, state.stat().st_size // 2)
    assert latest_checkpoint(tmp_path) == tmp_path / "frames_000000000100"
    assert "resuming from the older kept checkpoint" in capsys.readouterr().out
    payload = load_training_state(newest, modules={"net": net}, optimizers={"opt": opt}, replay_buffer=None)
    assert payload["counters"]["env_steps"] == 100 and payload["path"].endswith("frames_000000000100")
    assert float(net.weight.detach()[0, 0]) == 100.0
    assert f"{state} is unreadable" in capsys.readouterr().out


def _buffered_state(tmp_path):
    """Two checkpoints (100 and 200 env steps) with a real replay buffer of 10 and 20 transitions."""
    from tensordict import TensorDict

    from tvr_rl.rl.checkpoint import save_training_state
    from tvr_rl.rl.replay import make_replay_buffer

    net = torch.nn.Linear(3, 2)
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    buffer = make_replay_buffer(buffer_size=64, batch_size=4)
    for steps in (100, 200):
        buffer.extend(TensorDict({"observation": torch.full((10, 3), float(steps))}, [10]))
        save_training_state(
            tmp_path, counters={"env_steps": steps}, modules={"net": net}, optimizers={"opt": opt}, replay_buffer=buffer
        )
    return net, opt


@pytest.mark.parametrize("damage", ["cut", "changed", "missing", "metadata"])
def test_a_damaged_replay_buffer_falls_back_to_the_older_checkpoint(tmp_path, capsys, damage):
    """A dump cut short or changed loads without an error in TorchRL (the storage reads zeros or other values); the
    file list written beside it catches it, and the older checkpoint is resumed, its buffer whole."""
    from tvr_rl.rl.checkpoint import load_training_state
    from tvr_rl.rl.replay import make_replay_buffer

    net, opt = _buffered_state(tmp_path)
    newest = tmp_path / "frames_000000000200"
    storage = newest / "replay_buffer" / "storage" / "observation.memmap"
    if damage == "cut":
        os.truncate(storage, storage.stat().st_size // 2)
    elif damage == "changed":
        data = bytearray(storage.read_bytes())
        data[0] ^= 0xFF
        storage.write_bytes(bytes(data))
    elif damage == "missing":
        storage.unlink()
    else:  # no file list to check against (a checkpoint of older code): TorchRL's own error is the signal
        (newest / "replay_buffer.json").unlink()
        (newest / "replay_buffer" / "writer" / "metadata.json").write_text("{")
    buffer = make_replay_buffer(buffer_size=64, batch_size=4)
    payload = load_training_state(newest, modules={"net": net}, optimizers={"opt": opt}, replay_buffer=buffer)
    assert payload["counters"]["env_steps"] == 100 and payload["path"].endswith("frames_000000000100")
    assert len(buffer) == 10 and bool((buffer[:]["observation"] == 100.0).all())
    out = capsys.readouterr().out
    assert f"{newest / 'replay_buffer'} is damaged (" in out and "resuming from the older kept checkpoint" in out


def test_a_whole_replay_buffer_loads_and_a_damaged_one_without_an_older_is_one_line(tmp_path):
    from tvr_rl.rl.checkpoint import load_training_state
    from tvr_rl.rl.replay import make_replay_buffer

    net, opt = _buffered_state(tmp_path)
    newest = tmp_path / "frames_000000000200"
    buffer = make_replay_buffer(buffer_size=64, batch_size=4)
    payload = load_training_state(newest, modules={"net": net}, optimizers={"opt": opt}, replay_buffer=buffer)
    assert payload["counters"]["env_steps"] == 200 and len(buffer) == 20
    shutil.rmtree(tmp_path / "frames_000000000100")
    os.truncate(newest / "replay_buffer" / "storage" / "observation.memmap", 8)
    with pytest.raises(ValueError, match=r"observation.memmap has 8 bytes, \d+ were written\), and .* holds no older"):
        load_training_state(newest, modules={"net": net}, optimizers={"opt": opt}, replay_buffer=buffer)


def test_corrupted_latest_json_falls_back(tmp_path, capsys):
    from tvr_rl.rl.checkpoint import latest_checkpoint

    _sac_state(tmp_path)
    (tmp_path / "latest.json").write_text('{"name": "frames_0000')  # cut mid-write by a full disk
    assert latest_checkpoint(tmp_path) == tmp_path / "frames_000000000200"
    assert "latest.json is unreadable" in capsys.readouterr().out
    for old in tmp_path.glob("frames_*"):
        shutil.rmtree(old)
    with pytest.raises(ValueError, match="no older readable checkpoint"):
        latest_checkpoint(tmp_path)


# ----------------------------------------------------------------------------- item 9: lines instead of tracebacks
def test_out_that_is_a_file_or_not_writable(lap_joint_demos, tmp_path, capsys):
    demos = str(lap_joint_demos["expert"])
    file = tmp_path / "file"
    file.write_text("x")
    assert main(["sample", "--demos", demos, "--out", str(file), *SMALL]) == 2
    assert "is a file" in _err(capsys)
    assert main(["demo", "--task", "lap_joint", "--no-camera", "--out", str(file / "sub"), "--quiet"]) == 2
    assert "is a file, not a folder" in _err(capsys)
    locked = tmp_path / "locked"
    locked.mkdir()
    if subprocess.run(["chattr", "+i", str(locked)], capture_output=True).returncode != 0:
        pytest.skip("chattr +i is not available here (needs a filesystem and the capability for it)")
    try:
        assert main(["sample", "--demos", demos, "--out", str(locked / "d"), *SMALL]) == 2
        assert "cannot write in" in _err(capsys)
        assert main(["demo", "--task", "lap_joint", "--no-camera", "--out", str(locked / "d"), "--quiet"]) == 2
        assert "cannot write in" in _err(capsys)
    finally:
        subprocess.run(["chattr", "-i", str(locked)], check=True)


def test_dataset_missing_a_key(lap_joint_demos, lap_joint_pairs, tmp_path, capsys):
    argv = [
        "--demos",
        str(lap_joint_demos["expert"]),
        "--out",
        str(tmp_path / "m"),
        "--preset",
        "smoke",
        "--iterations",
        "2",
        "--batch-size",
        "4",
        "--quiet",
    ]
    broken = _copy(lap_joint_pairs, tmp_path / "broken")
    meta = json.loads((broken / "meta.json").read_text())
    del meta["counts"]
    (broken / "meta.json").write_text(json.dumps(meta))
    assert main(["train", "--data", str(broken), *argv]) == 2
    assert "lacks ['counts']" in _err(capsys)
    # A consistent dataset without depth (its checksum recomputed): the rgbd model's keys are missing.
    rgb = tmp_path / "rgb"
    rgb.mkdir()
    ds.load_pairs(lap_joint_pairs).exclude("depth", ("next", "depth")).memmap(rgb / "pairs", copy_existing=True)
    meta = json.loads((lap_joint_pairs / "meta.json").read_text())
    (rgb / "meta.json").write_text(json.dumps(meta))
    meta["checksum"] = ds.dataset_checksum(rgb)
    (rgb / "meta.json").write_text(json.dumps(meta))
    assert main(["train", "--data", str(rgb), *argv]) == 2
    assert "pairs lacks ['depth', ('next', 'depth')]" in _err(capsys)


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the machine without CUDA")
def test_device_cuda_without_cuda(lap_joint_demos, lap_joint_pairs, smoke_checkpoint, tmp_path, capsys):
    demos = str(lap_joint_demos["expert"])
    assert (
        main(
            [
                "train",
                "--data",
                str(lap_joint_pairs),
                "--demos",
                demos,
                "--out",
                str(tmp_path / "m"),
                "--device",
                "cuda",
                "--quiet",
            ]
        )
        == 2
    )
    assert "needs CUDA" in _err(capsys)
    assert (
        main(
            [
                "evaluate",
                "--model",
                str(smoke_checkpoint),
                "--demos",
                demos,
                "--out",
                str(tmp_path / "r"),
                "--device",
                "cuda",
            ]
        )
        == 2
    )
    assert "needs CUDA" in _err(capsys)
    assert not (tmp_path / "m").exists() and not (tmp_path / "r").exists()


def test_train_batch_larger_than_the_dataset(lap_joint_demos, lap_joint_pairs, tmp_path, capsys):
    out = tmp_path / "m"
    assert (
        main(
            [
                "train",
                "--data",
                str(lap_joint_pairs),
                "--demos",
                str(lap_joint_demos["expert"]),
                "--out",
                str(out),
                "--preset",
                "smoke",
                "--batch-size",
                "1000000000",
                "--quiet",
            ]
        )
        == 2
    )
    assert "is larger than the dataset" in _err(capsys)
    assert not out.exists()
