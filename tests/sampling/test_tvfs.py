"""The TVFS collector on the real lap-joint env: counts, cones, determinism, resume, bad input (Sec. III-A)."""

from __future__ import annotations

import json
import math
import shutil
import signal
import subprocess
import sys

import pytest
import torch
from tensordict import TensorDict

from tvr_rl.demos import load_demo, record_demo, save_demo
from tvr_rl.demos.lap_joint_policies import POLICIES
from tvr_rl.envs import make_env
from tvr_rl.sampling import (
    TemporalVariance,
    load_pairs,
    load_pairs_meta,
    num_pairs,
    pair_loader,
    sample,
    seed_state_steps,
)
from tvr_rl.sampling import dataset as ds

# Small but real: camera off (or 32 px), 30- and 23-step expert demos, interval 8, N = 2, K = 4.
OPTS = {"interval": 8, "branches": 2, "steps_per_branch": 4, "progress": False}


def _record(directory, lengths, **env_options):
    for i, length in enumerate(lengths):
        env = make_env("lap_joint", horizon=length, **env_options)
        env.set_seed(i)
        demo = record_demo(env, POLICIES["expert"](env, i))
        save_demo(
            demo,
            directory / f"demo_{i:04d}",
            metadata={"task": "lap_joint", "env_options": env.options, "seed": i, "policy": "expert"},
        )
        env.close()
    return directory


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    return _record(tmp_path_factory.mktemp("demos"), [30, 23], camera=False)


@pytest.fixture(scope="module")
def camera_demos(tmp_path_factory):
    return _record(tmp_path_factory.mktemp("camera_demos"), [20], image_size=32, camera=True)


@pytest.fixture(scope="module")
def dataset(demos, tmp_path_factory):
    out = tmp_path_factory.mktemp("data") / "tvfs"
    summary = sample(demos, out, **OPTS)
    return out, summary


@pytest.mark.parametrize(
    ("length", "interval", "k", "seeds"),
    [(30, 8, 4, 4), (23, 8, 4, 3), (10, 50, 10, 1), (200, 50, 10, 4), (11, 5, 1, 3)],
)
def test_seed_formula(length, interval, k, seeds):
    starts = seed_state_steps(length, interval, k)
    assert len(starts) == (length - k) // interval + 1 == seeds
    assert starts[-1] + k <= length and starts == list(range(0, interval * seeds, interval))
    assert num_pairs(length, interval, 5, k) == length + seeds * 5 * k


def test_pair_count_and_layout(dataset, demos):
    out, summary = dataset
    want = num_pairs(30, 8, 2, 4) + num_pairs(23, 8, 2, 4)
    pairs = load_pairs(out)
    assert summary["pairs"] == pairs.shape[0] == want == 30 + 23 + (4 + 3) * 2 * 4
    assert summary["seeds"] == 7 and summary["demos"] == 2
    assert int(pairs["is_demo"].sum()) == 53
    for key in ("force_torque", "velocity", "observation", "position", "goal_position", "progress_gt", "success"):
        assert key in pairs.keys() and ("next", key) in pairs.keys(True)
    assert "sim_state" not in pairs.keys() and ("next", "sim_state") not in pairs.keys(True)
    assert isinstance(TensorDict.load_memmap(out / "pairs"), TensorDict)
    meta = load_pairs_meta(out)
    assert meta["format_version"] == 2 and meta["counts"]["pairs"] == want and "torch" in meta["versions"]
    assert [d["name"] for d in meta["config"]["demos"]] == ["demo_0000", "demo_0001"]
    assert json.loads((out / "summary.json").read_text())["pairs"] == want
    assert not (out / "chunks").exists() and not (out / "pairs.partial").exists()
    assert [u[0] for u in meta["units"]][:2] == ["demo_0000_demo", "demo_0000_seed_0000"]
    assert sum(rows for _, _, rows in meta["units"]) == want
    assert ds.dataset_checksum(out) == meta["checksum"] == summary["checksum"]


def test_branches_start_on_the_demo_and_stay_in_their_cones(dataset, demos):
    out, _ = dataset
    pairs = load_pairs(out)
    variance = TemporalVariance()
    for demo_id, name in enumerate(["demo_0000", "demo_0001"]):
        demo = load_demo(demos / name)
        mine = pairs[pairs["demo_id"].squeeze(-1) == demo_id]
        own, branch = mine[mine["is_demo"].squeeze(-1)], mine[~mine["is_demo"].squeeze(-1)]
        assert torch.equal(own["observation"], demo["observation"]) and torch.equal(own["action"], demo["action"])
        t = branch["demo_step"].squeeze(-1)
        assert torch.equal(branch["demo_action"], demo["action"][t])
        tau = t.double() / (demo.shape[0] - 1)  # tau of the demo step the branch step replaces
        torch.testing.assert_close(branch["tau"].squeeze(-1).double(), tau, atol=1e-6, rtol=0)
        torch.testing.assert_close(branch["theta"].squeeze(-1).double(), variance(tau), atol=1e-6, rtol=0)
        for group in ([0, 1, 2], [3, 4, 5]):
            a, d = branch["action"][:, group].double(), branch["demo_action"][:, group].double()
            cos = (a * d).sum(-1) / (a.norm(dim=-1) * d.norm(dim=-1)).clamp(min=1e-300)
            nonzero = d.norm(dim=-1) > 1e-9
            assert bool((cos[nonzero] >= torch.cos(branch["theta"].squeeze(-1).double()[nonzero]) - 1e-5).all())
        assert bool((branch["action"].abs() <= 1).all())
        assert not torch.equal(branch["action"], branch["demo_action"])
        # The first step of every branch starts from the restored seed state.
        first = branch[branch["step_in_branch"].squeeze(-1) == 0]
        assert torch.equal(first["observation"], demo["observation"][first["demo_step"].squeeze(-1)])
        # Within a branch, s_{t+1} of step k is s_t of step k + 1.
        torch.testing.assert_close(
            branch["next", "observation"][:-1][branch["step_in_branch"].squeeze(-1)[1:] > 0],
            branch["observation"][1:][branch["step_in_branch"].squeeze(-1)[1:] > 0],
        )


def test_same_dataset_whatever_the_worker_count(camera_demos, tmp_path):
    one = sample(camera_demos, tmp_path / "w1", **OPTS, workers=1)
    two = sample(camera_demos, tmp_path / "w2", **OPTS, workers=2)  # forked workers (the lap joint's "auto")
    spawned = sample(camera_demos, tmp_path / "sp", **OPTS, workers=2, start_method="spawn")
    assert one["checksum"] == two["checksum"] == spawned["checksum"]
    assert one["checksum"] == ds.dataset_checksum(tmp_path / "w2")
    pairs = load_pairs(tmp_path / "w2")
    assert pairs["pixels"].shape[1:] == (32, 32, 3) and pairs["next", "depth"].shape[1:] == (32, 32, 1)
    other = sample(camera_demos, tmp_path / "s1", **OPTS, seed=1)
    assert other["checksum"] != one["checksum"]


KILLED_AT_PART = """
import ast, os, signal, sys
from tvr_rl.sampling import dataset as ds, sample

real_write, calls = ds.write_part, {"n": 0}
KILL_AT, TORN = int(sys.argv[4]), sys.argv[5] == "torn"  # the part at which to die, and whether mid-write


def dying_write(writer, name, td, offset):
    if calls["n"] == KILL_AT:
        if TORN:
            writer.open(td)[offset : offset + 3] = td[:3]  # some rows of the part written, no marker
            (writer.markers_dir / f".{name}.json.torn").write_text("{")
        os.kill(os.getpid(), signal.SIGKILL)  # the kernel's kill: no cleanup runs
    calls["n"] += 1
    return real_write(writer, name, td, offset)


ds.write_part = dying_write
sample(sys.argv[1], sys.argv[2], **ast.literal_eval(sys.argv[3]))
"""


def test_resume_after_a_kill(demos, dataset, tmp_path):
    """A real SIGKILL in the middle of a part's write (in a process of its own); the rerun resumes the parts
    written whole and ends at the uninterrupted dataset's checksum."""
    full = dataset[1]
    args = [str(demos), str(tmp_path / "run"), repr(OPTS), "4", "torn"]
    done = subprocess.run([sys.executable, "-c", KILLED_AT_PART, *args], capture_output=True, text=True, timeout=300)
    assert done.returncode == -signal.SIGKILL, done.stderr[-3000:]
    assert len(ds.written_parts(tmp_path / "run" / "chunks")) == 4
    with pytest.raises(FileNotFoundError, match="sampling unfinished"):
        load_pairs(tmp_path / "run")
    with pytest.raises(ValueError, match="unfinished TVFS run with different \\['seed'\\]"):
        sample(demos, tmp_path / "run", **OPTS, seed=3)
    resumed = sample(demos, tmp_path / "run", **OPTS)
    assert resumed["resumed_chunks"] == 4 and resumed["computed_chunks"] == 9 - 4
    assert resumed["checksum"] == full["checksum"] and resumed["pairs"] == full["pairs"]


def test_same_dataset_after_any_history_in_contact(tmp_path):
    """The issue's reproduction: two full expert demos (seed 0), I = 5. Branches touch A, and PyBullet kept B's
    contact caches across a restore, so a branch depended on the branch its env ran before: 2 workers and a resume
    after the first seed state differed from 1 worker (10 rows, F/T off by up to 54 N). Restores now clear them."""
    from tvr_rl.demos.collect import record_demos

    record_demos(
        "lap_joint", "expert", tmp_path / "demos", episodes=2, seed=0, env_options={"camera": False}, progress=False
    )
    opts = {"interval": 5, "progress": False}
    one = sample(tmp_path / "demos", tmp_path / "w1", **opts, workers=1)
    two = sample(tmp_path / "demos", tmp_path / "w2", **opts, workers=2)
    assert one["checksum"] == two["checksum"]
    # SIGKILLed right after the first seed state's parts, in a process of its own
    args = [str(tmp_path / "demos"), str(tmp_path / "killed"), repr({**opts, "workers": 1}), "3", "whole"]
    done = subprocess.run([sys.executable, "-c", KILLED_AT_PART, *args], capture_output=True, text=True, timeout=300)
    assert done.returncode == -signal.SIGKILL, done.stderr[-3000:]
    resumed = sample(tmp_path / "demos", tmp_path / "killed", **opts, workers=1)
    assert resumed["resumed_chunks"] == 3 and resumed["checksum"] == one["checksum"]


def test_complete_dataset_needs_overwrite(demos, tmp_path):
    small = {**OPTS, "interval": 20, "branches": 1, "steps_per_branch": 2}
    first = sample(demos, tmp_path / "d", **small)
    with pytest.raises(FileExistsError, match="overwrite=True"):
        sample(demos, tmp_path / "d", **small)
    again = sample(demos, tmp_path / "d", **{**small, "branches": 2}, overwrite=True)
    assert first["pairs"] == num_pairs(30, 20, 1, 2) + num_pairs(23, 20, 1, 2)
    assert again["pairs"] == num_pairs(30, 20, 2, 2) + num_pairs(23, 20, 2, 2)


def test_image_size_rerenders_the_demo(demos, tmp_path):
    opts = {**OPTS, "interval": 20, "branches": 1, "steps_per_branch": 2}
    summary = sample(demos, tmp_path / "px", **opts, image_size=16)
    pairs = load_pairs(tmp_path / "px")
    assert (
        pairs["pixels"].shape[1:] == (16, 16, 3)
        and summary["pairs"] == num_pairs(30, 20, 1, 2) + num_pairs(23, 20, 1, 2) == 30 + 23 + 4 * 2
    )
    own = pairs[pairs["is_demo"].squeeze(-1) & (pairs["demo_id"].squeeze(-1) == 0)]
    assert torch.equal(own["observation"], load_demo(demos / "demo_0000")["observation"])


def test_loader_shuffles_batches_from_the_memmap(dataset):
    pairs = load_pairs(dataset[0])
    loader = pair_loader(
        pairs,
        batch_size=16,
        seed=0,
        keys=["pixels", "force_torque", ("next", "force_torque")]
        if "pixels" in pairs.keys()
        else ["force_torque", ("next", "force_torque")],
    )
    seen = torch.cat([batch["index"] for batch in loader])
    assert sorted(seen.tolist()) == list(range(pairs.shape[0]))  # one epoch visits every pair once
    assert seen.tolist() != list(range(pairs.shape[0]))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"interval": 0}, "interval must be an integer >= 1, got 0"),
        ({"branches": 0}, "branches must be an integer >= 1, got 0"),
        ({"steps_per_branch": -2}, "steps_per_branch must be an integer >= 1, got -2"),
        ({"workers": 0}, "workers must be an integer >= 1, got 0"),
        ({"theta_min": 0.9, "theta_max": 0.3}, "theta_min \\(0.9\\) must be <= theta_max \\(0.3\\)"),
        ({"theta_max": 4.0}, "theta_max must be an angle in radians in \\(0, pi\\], got 4.0"),
        ({"theta_min": 0.0}, "theta_min must be an angle in radians in \\(0, pi\\], got 0.0"),
        ({"kernel": "cubic"}, "unknown kernel 'cubic'"),
        (
            {"start_method": "thread"},
            "start_method must be one of \\['auto', 'fork', 'forkserver', 'spawn'\\], got 'thread'",
        ),
        ({"backend": "dask"}, "backend must be one of \\['process', 'ray'\\], got 'dask'; pass e.g. --backend ray"),
        ({"address": "10.0.0.1:6379"}, "address='10.0.0.1:6379' is a Ray cluster's, but backend='process'; pass"),
        ({"backend": "ray", "start_method": "spawn"}, "start_method='spawn' is for backend='process'"),
        ({"task": "door"}, "holds 'lap_joint' demos but task='door'"),
        ({"steps_per_branch": 25}, "demo_0001.*shorter than steps_per_branch=25"),
    ],
)
def test_bad_input_fails_before_any_work(demos, tmp_path, kwargs, match):
    with pytest.raises(ValueError, match=match):
        sample(demos, tmp_path / "never", **{**OPTS, **kwargs})
    assert not (tmp_path / "never").exists()


def test_bad_backend_options_are_one_line_cli_errors(demos, tmp_path, capsys, monkeypatch):
    from tvr_rl.cli import main

    args = ["sample", "--demos", str(demos), "--out", str(tmp_path / "never"), "--quiet"]
    assert main([*args, "--address", "10.0.0.1:6379"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("tvr-rl sample: error: address='10.0.0.1:6379'") and "--backend ray" in err
    monkeypatch.setitem(sys.modules, "ray", None)  # as if not installed
    assert main([*args, "--backend", "ray"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith("""needs ray, which is not installed; pip install -e ".[ray]" (or pip install ray, or use \
backend='process')""")
    assert "\n" not in err and not (tmp_path / "never").exists()


def test_worker_start_method():
    from tvr_rl.sampling.collect import resolve_start_method

    assert resolve_start_method("lap_joint") == ("fork" if sys.platform.startswith("linux") else "spawn")
    assert resolve_start_method("door") == "spawn"  # robosuite's EGL contexts do not survive a fork
    assert resolve_start_method("lap_joint", "spawn") == "spawn"
    with pytest.raises(ValueError, match="'fork' is unsafe for task 'door'.*use 'spawn' or 'auto'"):
        resolve_start_method("door", "fork")


def test_bad_demo_directories(demos, tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="holds no demos"):
        sample(tmp_path / "empty", tmp_path / "never", **OPTS)
    mixed = tmp_path / "mixed"
    shutil.copytree(demos, mixed)
    meta_file = mixed / "demo_0001" / "meta.json"
    meta = json.loads(meta_file.read_text())
    meta["task"] = "door"
    meta_file.write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="mixes demos of several tasks"):
        sample(mixed, tmp_path / "never", **OPTS)
    assert not (tmp_path / "never").exists()


def test_theta_range_is_sec_iv_by_default():
    import inspect

    params = inspect.signature(sample).parameters
    assert params["theta_min"].default == pytest.approx(math.pi / 12) and params["theta_max"].default == pytest.approx(
        math.pi / 4
    )
    assert (params["interval"].default, params["branches"].default, params["steps_per_branch"].default) == (50, 5, 10)


@pytest.mark.door
@pytest.mark.slow
def test_door_demo_branches_keep_the_gripper_and_the_cone(tmp_path):
    from tvr_rl.demos.collect import record_demos
    from tvr_rl.sampling import load_pairs, num_pairs, sample

    demos = tmp_path / "demos"
    record_demos("door", "expert", demos, episodes=1, seed=0, env_options={"image_size": 64}, progress=False)
    summary = sample(demos, tmp_path / "data", interval=40, branches=1, steps_per_branch=3, progress=False)
    pairs = load_pairs(tmp_path / "data")
    T = json.loads((demos / "demo_0000" / "meta.json").read_text())["length"]
    assert summary["pairs"] == pairs.shape[0] == num_pairs(T, 40, 1, 3)
    branch = pairs[~pairs["is_demo"].squeeze(-1)]
    assert torch.equal(branch["action"][:, 6], branch["demo_action"][:, 6])  # the gripper follows the demo
    assert (branch["cos_sim"] >= torch.cos(branch["theta"]) - 1e-5).all()
    assert branch["pixels"].shape[1:] == (64, 64, 3) and branch["next", "force_torque"].shape[1:] == (32, 6)
