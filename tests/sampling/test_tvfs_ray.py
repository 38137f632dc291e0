"""TVFS on Ray actors (``backend="ray"``): the same dataset as one process, and a killed run resumes.

One local Ray instance (2 CPUs, no dashboard, a token and a temporary directory of its own) is started for the
module and stopped at the end; ``sample`` joins it as it would join a cluster (it is already connected, so it
leaves it running). Demos as in test_tvfs.py: two short expert demos with a 32 px camera.
"""

from __future__ import annotations

import os
import secrets
import shutil
import socket
import tempfile
import threading
from pathlib import Path

import pytest
from test_tvfs import OPTS, _record

from tvr_rl.sampling import collect, load_pairs, sample
from tvr_rl.sampling import dataset as ds

RAY_SKIP_REASON = 'needs the [ray] extra (ray): pip install -e ".[dev,ray]"'
ray = pytest.importorskip("ray", reason=RAY_SKIP_REASON)

pytestmark = pytest.mark.slow

PARTS = 2 + 4 + 3  # the two demos' own transitions, then their seed states (T = 30 and 23, I = 8, K = 4)


def _forget_ray_token() -> None:
    """Make the next ``ray.init`` of this process read its token again: Ray keeps the first one it read for the
    process, and the other Ray tests (tests/rl/test_ray.py) join their own cluster, with a token of its own."""
    try:
        from ray._raylet import AuthenticationTokenLoader
    except ImportError:  # a Ray without token authentication
        return
    AuthenticationTokenLoader.instance().reset_cache()


@pytest.fixture(scope="module")
def local_ray():
    """A fresh 2-CPU local Ray instance that this process is connected to."""
    root = Path(tempfile.mkdtemp(prefix="tvr_ray_", dir="/tmp"))  # short: Ray's socket paths must fit 107 bytes
    token = root / "auth_token"
    token.write_text(secrets.token_hex(32))  # Ray 2.5x+ authenticates with a token; not the user's ~/.ray one
    with pytest.MonkeyPatch.context() as env:
        env.setenv("RAY_AUTH_TOKEN_PATH", str(token))
        env.delenv("RAY_ADDRESS", raising=False)
        _forget_ray_token()
        ray.init(address="local", num_cpus=2, include_dashboard=False, _temp_dir=str(root / "tmp"))
        try:
            yield
        finally:
            ray.shutdown()
            _forget_ray_token()
            shutil.rmtree(root, ignore_errors=True)


@pytest.fixture(scope="module")
def camera_demos(tmp_path_factory):
    return _record(tmp_path_factory.mktemp("ray_demos"), [30, 23], image_size=32, camera=True)


@pytest.fixture(scope="module")
def one_process(camera_demos, tmp_path_factory):
    return sample(camera_demos, tmp_path_factory.mktemp("ray_w1") / "tvfs", **OPTS, workers=1)


def test_two_ray_actors_give_the_one_process_dataset(local_ray, camera_demos, one_process, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # relative paths, as on a command line (the actors work elsewhere)
    monkeypatch.setattr(collect, "RAY_DRIVER_SAMPLES", False)  # every part on an actor
    summary = sample(os.path.relpath(camera_demos), "ray", **OPTS, workers=2, backend="ray")
    assert summary["checksum"] == one_process["checksum"] == ds.dataset_checksum(tmp_path / "ray")
    assert summary["pairs"] == one_process["pairs"] and summary["computed_chunks"] == PARTS
    assert load_pairs(tmp_path / "ray")["pixels"].shape[1:] == (32, 32, 3)
    assert ray.is_initialized()  # sample() joined the running instance and left it running


def test_this_process_samples_while_the_actors_start(local_ray, camera_demos, one_process, tmp_path, monkeypatch):
    """The actors take seconds to start (a Python with torch and the simulator each): this process samples parts
    meanwhile, on a thread of its own, and the dataset is the same."""
    real_run, threads = collect.PartSampler.run, []

    def run(sampler, part):  # in this process only: the actors are processes of their own
        threads.append(threading.current_thread().name)
        return real_run(sampler, part)

    monkeypatch.setattr(collect.PartSampler, "run", run)
    summary = sample(camera_demos, tmp_path / "mixed", **OPTS, workers=2, backend="ray")
    assert summary["checksum"] == one_process["checksum"] and summary["computed_chunks"] == PARTS
    assert threads and set(threads) == {"tvfs-here"}  # here: on the sampling thread (the others are Ray's)


def test_a_killed_run_resumes_on_ray(local_ray, camera_demos, one_process, tmp_path, monkeypatch):
    """Killed in one process after 4 parts, resumed on Ray and stopped again after 2 more, resumed on Ray to the
    end: the one-process dataset (a part an actor was writing when it was killed has no marker and is redone)."""
    out = tmp_path / "run"
    real_write, calls = ds.write_part, {"n": 0}

    def dying_write(writer, name, td, offset):  # the existing resume tests' kill, in this process
        if calls["n"] == 4:
            raise KeyboardInterrupt("simulated kill")
        calls["n"] += 1
        return real_write(writer, name, td, offset)

    monkeypatch.setattr(ds, "write_part", dying_write)
    with pytest.raises(KeyboardInterrupt):
        sample(camera_demos, out, **OPTS, workers=1)
    monkeypatch.undo()
    assert len(ds.written_parts(out / ds.MARKERS_NAME)) == 4

    # On Ray, the actors write the parts: this process is stopped when it has seen 2 of them written, and the
    # actors are killed then, whatever they were writing.
    real_update, seen = collect._PartQueue.update, {"n": 0}

    def dying_update(queue, rows):
        real_update(queue, rows)
        seen["n"] += 1
        if seen["n"] == 2:
            raise KeyboardInterrupt("simulated kill")

    monkeypatch.setattr(collect._PartQueue, "update", dying_update)
    with pytest.raises(KeyboardInterrupt):
        sample(camera_demos, out, **OPTS, workers=2, backend="ray")
    monkeypatch.undo()
    with pytest.raises(FileNotFoundError, match="sampling unfinished"):
        load_pairs(out)

    resumed = sample(camera_demos, out, **OPTS, workers=2, backend="ray")
    assert resumed["checksum"] == one_process["checksum"] and resumed["pairs"] == one_process["pairs"]
    # 4 + 2 parts were marked when the run was stopped; an actor, or this process's sampling thread, may have
    # marked the part it was writing before it stopped
    assert 6 <= resumed["resumed_chunks"] <= PARTS and resumed["computed_chunks"] == PARTS - resumed["resumed_chunks"]


def test_an_address_where_nothing_listens_is_refused_at_once():
    """``ray.init`` would retry it forever; ``sample`` checks it before anything is written."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # free once closed: nothing listens there
    with pytest.raises(ConnectionError, match=f"no Ray cluster at '127.0.0.1:{port}'.*does not answer"):
        collect._check_listening(f"127.0.0.1:{port}", f"at '127.0.0.1:{port}'")
