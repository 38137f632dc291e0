"""Scripted lap-joint demonstrators, the demo format on disk and the `tvr-rl demo` command."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

from tvr_rl.cli import main
from tvr_rl.demos import demo_success, load_demo_meta, load_demos, record_demo, save_demo
from tvr_rl.demos.policies import make_policy
from tvr_rl.envs import make_env


def _rollouts(policy, seeds, **options):
    env = make_env("lap_joint", camera=False, terminate_on_success=True, **options)
    demos = []
    for seed in seeds:
        env.set_seed(seed)
        demos.append(record_demo(env, make_policy("lap_joint", policy, env, seed)))
    return demos


@pytest.mark.slow
def test_expert_seats_on_at_least_95_percent_of_20_seeds():
    demos = _rollouts("expert", range(100, 120))
    assert np.mean([demo_success(d) for d in demos]) >= 0.95


@pytest.mark.slow
def test_failing_variant_jams_misaligned():
    demos = _rollouts("failing", range(200, 220))
    assert np.mean([demo_success(d) for d in demos]) <= 0.1
    for d in demos:
        final = d["next", "observation"][-1]
        assert final[:2].norm() >= 0.0015  # laterally misaligned by at least 1.5 mm
        assert final[2] > 0.02  # resting on A's shoulders, 25 mm above the seat


def test_inexpert_goes_back_and_forth_and_still_seats():
    expert, inexpert = _rollouts("expert", [5])[0], _rollouts("inexpert", [5])[0]
    assert demo_success(inexpert)
    assert inexpert.shape[0] > expert.shape[0] + 20
    dz = torch.diff(inexpert["observation"][:, 2])
    moves = torch.sign(dz[dz.abs() > 2e-4])
    reversals = int((moves[1:] != moves[:-1]).sum())
    expert_dz = torch.diff(expert["observation"][:, 2])
    expert_moves = torch.sign(expert_dz[expert_dz.abs() > 2e-4])
    assert reversals >= 6 and reversals > int((expert_moves[1:] != expert_moves[:-1]).sum()) + 4


def test_demo_round_trip_on_disk(tmp_path):
    env = make_env("lap_joint", image_size=64, terminate_on_success=True)
    env.set_seed(11)
    demo = record_demo(env, make_policy("lap_joint", "expert", env, 11))
    meta = {"task": "lap_joint", "env_options": env.options, "seed": 11, "policy": "expert"}
    save_demo(demo, tmp_path / "demo_0000", metadata=meta)
    (loaded,) = load_demos(tmp_path)
    assert loaded.shape == demo.shape
    for key in demo.keys(include_nested=True, leaves_only=True):
        assert torch.equal(loaded[key], demo[key]), key
    # sim_state at step t is the state before action t: restoring it gives observation t.
    assert torch.equal(demo["next", "sim_state"][:-1], demo["sim_state"][1:])
    saved = load_demo_meta(tmp_path / "demo_0000")
    assert saved["success"] is True and saved["length"] == demo.shape[0] and saved["format_version"] == 1
    with pytest.raises(FileExistsError):
        save_demo(demo, tmp_path / "demo_0000", metadata=meta)


def test_same_seed_same_demo():
    a, b = _rollouts("inexpert", [9]), _rollouts("inexpert", [9])
    assert torch.equal(a[0]["action"], b[0]["action"]) and torch.equal(a[0]["sim_state"], b[0]["sim_state"])


def test_cli_writes_demos_and_summary_and_refuses_to_overwrite(tmp_path, capsys):
    out = tmp_path / "demos"
    args = [
        "demo",
        "--task",
        "lap_joint",
        "--policy",
        "expert",
        "--episodes",
        "2",
        "--seed",
        "4",
        "--image-size",
        "64",
        "--out",
        str(out),
        "--quiet",
    ]
    assert main(args) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert {"task", "policy", "episodes", "success_rate", "mean_length"} <= set(summary)
    assert summary["episodes"] == 2 and summary["success_rate"] == 1.0
    assert [load_demo_meta(out / f"demo_000{i}")["seed"] for i in range(2)] == [4, 5]
    assert load_demos(out)[0]["pixels"].shape[1:] == (64, 64, 3)
    capsys.readouterr()
    assert main(args) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert main([*args[:-1], "--overwrite", "--quiet"]) == 0 and len(load_demos(out)) == 2


def test_a_tvfs_dataset_passed_as_demos_is_named_as_such(lap_joint_pairs):
    with pytest.raises(ValueError, match="is a TVFS dataset .*not a demo directory; pass the demos"):
        load_demos(lap_joint_pairs)


def test_missing_or_corrupted_demo_directories_name_the_path(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_demos(tmp_path / "nowhere")
    with pytest.raises(FileNotFoundError, match="holds no demos"):
        load_demos(tmp_path)
    (tmp_path / "demo_0000").mkdir()
    with pytest.raises(FileNotFoundError, match="demo_0000.*meta.json is missing"):
        load_demos(tmp_path)
    (tmp_path / "demo_0000" / "meta.json").write_text("{not json")
    with pytest.raises(ValueError, match="corrupted: not valid JSON"):
        load_demos(tmp_path)
    (tmp_path / "demo_0000" / "meta.json").write_text(json.dumps({"format_version": 1, "task": "lap_joint"}))
    with pytest.raises(ValueError, match="missing fields"):
        load_demos(tmp_path)
    meta = {
        "format_version": 1,
        "task": "lap_joint",
        "env_options": {},
        "seed": 0,
        "policy": "expert",
        "success": True,
        "length": 3,
    }
    (tmp_path / "demo_0000" / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(FileNotFoundError, match="td is missing"):
        load_demos(tmp_path)


def test_killed_recording_leaves_nothing_that_loads(tmp_path):
    out = tmp_path / "demos"
    cmd = [
        sys.executable,
        "-m",
        "tvr_rl.cli",
        "demo",
        "--task",
        "lap_joint",
        "--episodes",
        "200",
        "--image-size",
        "64",
        "--out",
        str(out),
        "--quiet",
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 60
    while time.time() < deadline and not any(tmp_path.glob(".demos.tmp-*/demo_0001")):
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert any(tmp_path.glob(".demos.tmp-*/demo_0001")), "the recording never got going"
    assert not out.exists()
    with pytest.raises(FileNotFoundError):
        load_demos(tmp_path)  # the staging directory is hidden: nothing here is a demo


def test_settle_steps_record_the_finished_task(tmp_path):
    """settle_steps (ours): the expert goes on after its first success, so the goal frame is the seated joint."""
    from tvr_rl.demos.collect import record_demos

    options = {"camera": False}
    plain = record_demos(
        "lap_joint", "expert", tmp_path / "plain", episodes=1, seed=0, env_options=options, progress=False
    )
    seated = record_demos(
        "lap_joint",
        "expert",
        tmp_path / "seated",
        episodes=1,
        seed=0,
        env_options=options,
        progress=False,
        settle_steps=5,
    )
    assert seated["settle_steps"] == 5 and seated["mean_length"] == plain["mean_length"] + 5
    first, last = load_demos(tmp_path / "plain")[0], load_demos(tmp_path / "seated")[0]
    assert torch.equal(last["action"][: first.shape[0]], first["action"])  # the same episode, longer
    dz_first, dz_last = first["next", "observation"][-1, 2], last["next", "observation"][-1, 2]
    assert 0.001 < dz_first < 0.002 and abs(dz_last) < 0.0005  # at the success edge vs seated
    assert bool(last["next", "success"][-6:].all()) and bool(last["next", "terminated"][-1])
    with pytest.raises(ValueError, match="settle_steps must be an integer >= 0.*got -1"):
        record_demos("lap_joint", "expert", tmp_path / "bad", episodes=1, env_options=options, settle_steps=-1)
