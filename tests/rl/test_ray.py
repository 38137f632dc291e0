"""SAC past one machine, on a real local Ray cluster: ``collector.backend=ray`` and ``hydra/launcher=ray``.

One Ray head (2 CPUs) is started for the module with ``ray start --head --block`` (what docs/scale-out.md tells a
user to run), in a temporary directory of its own and with a token of its own, and stopped at the end; the recipe
runs in subprocesses that join it through ``RAY_ADDRESS``, as a user's commands do.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from sac_recipe_utils import RECIPE, read_rows, recipe_env

RAY_SKIP_REASON = 'needs the [ray] extra (ray, hydra-ray-launcher): pip install -e ".[dev,ray]"'
ray = pytest.importorskip("ray", reason=RAY_SKIP_REASON)

pytestmark = pytest.mark.slow


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def ray_cluster():
    """The environment of a process that joins a fresh 2-CPU Ray head on this machine (``RAY_ADDRESS`` etc.)."""
    root = Path(tempfile.mkdtemp(prefix="tvr_ray_", dir="/tmp"))  # short: Ray's socket paths must fit 107 bytes
    token = root / "auth_token"
    token.write_text(secrets.token_hex(32))  # Ray 2.5x+ starts clusters with token authentication
    port = _free_port()
    env = dict(recipe_env(), RAY_AUTH_TOKEN_PATH=str(token), RAY_ADDRESS=f"127.0.0.1:{port}")
    env.pop("RAY_AUTH_MODE", None)
    ray_cli = [sys.executable, "-c", "from ray.scripts.scripts import main; main()"]
    head = subprocess.Popen(
        [*ray_cli, "start", "--head", "--block", f"--port={port}", "--num-cpus=2", "--num-gpus=0",
         f"--temp-dir={root / 'tmp'}", "--include-dashboard=false", "--disable-usage-stats"],
        cwd=root, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True,
    )  # fmt: skip
    lines = []
    try:
        for line in head.stdout:  # --block: prints its banner, then waits until it is stopped
            lines.append(line)
            if "Ray runtime started" in line:
                break
        else:
            pytest.fail("ray start --head exited:\n" + "".join(lines[-30:]))
        yield env
    finally:
        # The head and every Ray process it started share its process group (its own session). SIGTERM ends
        # them; `ray start --block` itself then waits ~30 s on a graceful stop that this throwaway cluster does
        # not need, so whatever is left after a few seconds is killed.
        os.killpg(head.pid, signal.SIGTERM)
        try:
            head.wait(timeout=5)
        except subprocess.TimeoutExpired:
            pass
        try:
            os.killpg(head.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        head.wait()
        shutil.rmtree(root, ignore_errors=True)


def _recipe(*overrides: str, cwd: Path, env: dict, timeout: float = 240) -> subprocess.CompletedProcess:
    result = subprocess.run(
        [sys.executable, str(RECIPE), *overrides], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout
    )
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-4000:]
    return result


def _latest_steps(run_dir: Path) -> int:
    try:
        return json.loads((run_dir / "checkpoints" / "latest.json").read_text())["counters"]["env_steps"]
    except (FileNotFoundError, json.JSONDecodeError):
        return -1


def _numbers(rows: list[dict], key: str) -> list[float]:
    return [float(r[key]) for r in rows]


def test_ray_actors_act_with_the_learners_current_weights(ray_cluster, monkeypatch):
    """After ``update_policy_weights_()`` the two actors act with the learner's new weights (here: actions at +1)."""
    import torch

    from tvr_rl.rl import environment_factory, make_collector, make_sac_agent

    for key in ("RAY_ADDRESS", "RAY_AUTH_TOKEN_PATH"):
        monkeypatch.setenv(key, ray_cluster[key])
    env_fn = environment_factory("lap_joint", "sparse", horizon=10)
    env = env_fn()
    actor, _ = make_sac_agent(env.observation_spec["observation"].shape[-1], env.action_spec, hidden_sizes=(16, 16))
    env.close()
    with pytest.raises(ValueError, match="frames_per_batch=25 must be a multiple of collector.num_workers=2"):
        make_collector(env_fn, actor, frames_per_batch=25, total_frames=50, backend="ray", num_workers=2)
    collector = make_collector(
        env_fn, actor, frames_per_batch=20, total_frames=40, backend="ray", num_workers=2, seed=0
    )
    try:
        batches = iter(collector)
        first = next(batches)
        assert first.shape == (2, 10)  # [actor, step]: 10 steps from each of the 2 actors
        assert first["action"].min() < 0.9  # the fresh policy's spread: not every action at +1 (a few may reach it)
        head = actor.module[0].module[0][-1]  # the last Linear: loc, then the scale's pre-activation
        with torch.no_grad():
            head.weight.zero_()
            head.bias.fill_(-20.0)  # the smallest scale
            head.bias[: env.action_spec.shape[-1]] = 10.0  # loc = 10: tanh squashes every action to ~+1
        collector.update_policy_weights_()
        second = next(batches)
        assert second["action"].min() > 0.999
        # the two actors' envs start from different seeds (seed, seed + 2**24), as multisync's workers do
        assert not torch.equal(first["observation"][0, 0], first["observation"][1, 0])
    finally:
        collector.shutdown()
        ray.shutdown()


def test_sac_on_ray_resumes_and_tracks_single(tmp_path, ray_cluster):
    """The smoke preset on 2 Ray actors: killed after a checkpoint and rerun, it completes every row once; its
    numbers track ``collector.backend=single`` of the same seed."""
    common = ("preset=smoke", "reward=distance", "eval.every=100", f"logger.runs_dir={tmp_path / 'runs'}")
    single = _recipe(*common, "logger.experiment=single", cwd=tmp_path, env=ray_cluster)
    assert "done:" in single.stdout

    args = (*common, "logger.experiment=ray", "collector.backend=ray", "collector.num_workers=2")
    run_dir = tmp_path / "runs" / "ray" / "lap_joint" / "distance" / "seed_0"
    proc = subprocess.Popen([sys.executable, str(RECIPE), *args], cwd=tmp_path, env=ray_cluster,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)  # fmt: skip
    deadline = time.monotonic() + 600  # a hang guard only: the process's exit is the failure signal
    try:
        while _latest_steps(run_dir) < 200:
            assert proc.poll() is None, proc.stdout.read()[-4000:]
            assert time.monotonic() < deadline, "no checkpoint at 200 env steps within 600 s (hung?)"
            time.sleep(0.02)
        proc.send_signal(signal.SIGKILL)  # the learner dies; Ray ends its actors with it (they share its fate)
    finally:
        proc.wait(timeout=30)
    killed_at = _latest_steps(run_dir)
    assert 200 <= killed_at < 400, "the run finished before it could be killed"

    # The rerun needs both of the cluster's CPUs for its actors: it would wait forever if the dead run's held them.
    result = _recipe(*args, cwd=tmp_path, env=ray_cluster)
    assert f"resuming {run_dir} at env step {killed_at}" in result.stdout
    assert "RayCollector iteration started before weight synchronization" not in result.stderr

    runs = {}
    for name in ("single", "ray"):
        metrics = tmp_path / "runs" / name / "lap_joint" / "distance" / "seed_0" / "metrics"
        runs[name] = {f: read_rows(metrics / f"{f}.csv") for f in ("train", "eval")}
    ray_run, single_run = runs["ray"], runs["single"]
    for key in ("env_steps", "updates", "episodes"):  # the same schedule: rows, updates, whole episodes
        assert _numbers(ray_run["train"], key) == _numbers(single_run["train"], key)
        assert _numbers(ray_run["eval"], key) == _numbers(single_run["eval"], key)
    assert _numbers(ray_run["eval"], "env_steps") == [0, 100, 200, 300, 400]
    # The same seed: the same initial policy, so the same deterministic evaluation before any update.
    assert ray_run["eval"][0] == {**single_run["eval"][0], "time_s": ray_run["eval"][0]["time_s"]}
    # Later, the two actors' episodes differ from the single env's (seeds seed and seed + 2**24; the resumed run
    # draws fresh ones), so the curves agree within the smoke preset's seed-to-seed noise. Measured on this
    # project's 2-core machine, seeds 0-5 of both backends: the evaluation return (fixed eval seeds) spreads by
    # 8-14 (std over seeds of `single`) and ray - single for the same seed stayed within 9.1; the training reward
    # per step spreads by 0.10-0.17 per row and ray - single stayed within 0.30.
    for a, b in zip(_numbers(ray_run["eval"], "return"), _numbers(single_run["eval"], "return"), strict=True):
        assert abs(a - b) < 20, (a, b)
    for a, b in zip(
        _numbers(ray_run["train"], "reward_mean"), _numbers(single_run["train"], "reward_mean"), strict=True
    ):
        assert abs(a - b) < 0.45, (a, b)
    for row in ray_run["eval"]:
        assert 0.0 <= float(row["progress_gt_final"]) <= 1.0 and float(row["episode_length"]) == 50.0


def test_a_sweep_on_ray_writes_its_runs_as_joblib_does(tmp_path, ray_cluster):
    """``-m hydra/launcher=ray`` runs 2 jobs as Ray tasks; each writes the run dir a local (joblib) sweep writes."""
    pytest.importorskip("hydra_plugins.hydra_ray_launcher", reason=RAY_SKIP_REASON)
    runs = tmp_path / "runs"  # absolute: the Ray workers' cwd is where `ray start` ran, not here
    result = _recipe("-m", "hydra/launcher=ray", "preset=smoke", "reward=distance,sparse", "collector.total_frames=100",
                     "eval.every=100", f"logger.runs_dir={runs}", cwd=tmp_path, env=ray_cluster)  # fmt: skip
    assert "Ray Launcher is launching 2 jobs" in result.stdout + result.stderr
    assert (runs / "smoke" / "multirun.yaml").is_file()  # Hydra's sweep record, as with any launcher
    for reward in ("distance", "sparse"):
        run_dir = runs / "smoke" / "lap_joint" / reward / "seed_0"
        assert sorted(p.name for p in run_dir.iterdir()) == [
            ".lock",  # the launch's lock (tvr_rl.rl.resume.lock_run), free once it ended
            "checkpoints",
            "config.yaml",
            "hydra",
            "meta.json",
            "metrics",
        ]
        assert sorted(p.name for p in (run_dir / "hydra").iterdir()) == [".hydra", "sac.log"]  # Hydra's job dir
        assert f"reward={reward}" in (run_dir / "hydra" / ".hydra" / "overrides.yaml").read_text()
        assert _numbers(read_rows(run_dir / "metrics" / "eval.csv"), "env_steps") == [0, 100]
        assert json.loads((run_dir / "metrics" / "timing.json").read_text())["env_steps"] == 100
