"""Starting and resuming a SAC run directory, and the loop's bookkeeping (tvr_rl.rl.resume, tvr_rl.rl.statistics)."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import asdict

import pytest
import torch
from tensordict import TensorDict

from tvr_rl.logging import MetricLogger
from tvr_rl.rl import (
    LoopCounters,
    PhaseTimers,
    TrainingWindow,
    config_changes,
    open_run,
    restore_run,
    save_training_state,
    training_env_seed,
)

CONFIG = {"seed": 0, "optim": {"lr": 3e-4, "tau": 0.005}, "collector": {"total_frames": 400}, "logger": "csv"}
RESUMABLE = {"collector.total_frames", "logger"}


def test_config_changes_names_dotted_keys_and_ignores_new_null_keys():
    new = {**CONFIG, "optim": {"lr": 1e-3, "tau": 0.005}, "novelty": None}
    assert config_changes(CONFIG, new) == ["optim.lr"]  # novelty: added since, at its neutral default
    assert config_changes(CONFIG, {**CONFIG, "novelty": "demo"}) == ["novelty"]


def test_open_run_writes_the_config_and_refuses_a_changed_one(tmp_path):
    run = tmp_path / "run"
    start = open_run(run, CONFIG, resume=True, resumable=RESUMABLE, total_frames=400)
    assert start.checkpoint is None and not start.complete
    assert (run / "config.yaml").is_file() and json.loads((run / "meta.json").read_text())["launches"][0][
        "resumed_from"
    ] is None
    # extending the run and switching the logger are allowed; another learning rate is not
    extended = {**CONFIG, "collector": {"total_frames": 800}, "logger": "wandb"}
    assert open_run(run, extended, resume=True, resumable=RESUMABLE, total_frames=800).checkpoint is None
    with pytest.raises(ValueError, match=r"other values of \['optim.lr'\]; rerun with the same values"):
        open_run(
            run, {**CONFIG, "optim": {"lr": 1.0, "tau": 0.005}}, resume=True, resumable=RESUMABLE, total_frames=400
        )
    with pytest.raises(FileExistsError, match="pass checkpoint.resume=true"):
        open_run(run, CONFIG, resume=False, resumable=RESUMABLE, total_frames=400)


def test_a_run_directory_takes_one_launch_at_a_time_and_a_killed_one_leaves_no_lock(tmp_path):
    run = tmp_path / "run"
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time; from tvr_rl.rl import open_run; "
            f"open_run({str(run)!r}, {CONFIG!r}, resume=True, resumable=[], total_frames=400); "
            "print('open', flush=True); time.sleep(60)",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "open"
        config_before = (run / "config.yaml").read_text()
        with pytest.raises(RuntimeError, match=rf"is in use by pid {holder.pid} .*another seed= or logger.experiment="):
            open_run(run, CONFIG, resume=True, resumable=RESUMABLE, total_frames=400)
        assert (run / "config.yaml").read_text() == config_before  # refused before writing anything
    finally:
        holder.kill()
        holder.wait()
    assert open_run(run, CONFIG, resume=True, resumable=RESUMABLE, total_frames=400).checkpoint is None  # killed: free
    assert open_run(run, CONFIG, resume=True, resumable=RESUMABLE, total_frames=400).checkpoint is None  # this process


def test_open_run_keeps_a_finished_run_without_checkpoints(tmp_path):
    run = tmp_path / "run"
    open_run(run, CONFIG, resume=True, resumable=RESUMABLE, total_frames=400)
    (run / "metrics").mkdir()
    (run / "metrics" / "timing.json").write_text(json.dumps({"env_steps": 400}))
    meta = (run / "meta.json").read_text()
    start = open_run(run, CONFIG, resume=True, resumable=RESUMABLE, total_frames=400)
    assert start.complete and start.reached == 400 and (run / "meta.json").read_text() == meta  # nothing written
    assert not open_run(run, CONFIG, resume=True, resumable=RESUMABLE, total_frames=800).complete


def test_counters_round_trip_through_a_checkpoint_and_the_log_is_cut(tmp_path, capsys):
    # the dict a checkpoint holds has the keys and order the recipe always wrote
    assert list(asdict(LoopCounters())) == [
        "env_steps", "updates", "episodes", "last_eval", "last_log", "last_checkpoint", "utd_debt", "elapsed_s",
    ]  # fmt: skip
    run = tmp_path / "run"
    start = open_run(run, CONFIG, resume=True, resumable=RESUMABLE, total_frames=400)
    net = torch.nn.Linear(2, 2)
    logger = MetricLogger(run, {"eval": ["env_steps", "success_rate"]})
    assert (
        restore_run(start.checkpoint, logger, modules={"loss": net}, optimizers={}, replay_buffer=None)
        == LoopCounters()
    )
    for steps in (100, 200, 300):
        logger.log("eval", {"env_steps": steps, "success_rate": 0.5})
    counters = LoopCounters(env_steps=200, updates=150, episodes=4, last_eval=200, last_log=200, last_checkpoint=200,
                            utd_debt=0.25, elapsed_s=3.5)  # fmt: skip
    save_training_state(run / "checkpoints", counters=asdict(counters), modules={"loss": net}, optimizers={},
                        replay_buffer=None)  # fmt: skip
    logger.close()
    start = open_run(run, CONFIG, resume=True, resumable=RESUMABLE, total_frames=400)
    assert start.checkpoint.name == "frames_000000000200"
    logger = MetricLogger(run, {"eval": ["env_steps", "success_rate"]})
    restored = restore_run(start.checkpoint, logger, modules={"loss": net}, optimizers={}, replay_buffer=None)
    assert restored == counters
    assert [r["env_steps"] for r in logger.csv["eval"].rows()] == ["100", "200"]  # the row after the checkpoint went
    assert f"resuming {run} at env step 200 (frames_000000000200); dropped rows newer than it: {{'eval': 1}}" in (
        capsys.readouterr().out
    )
    logger.close()
    seed = training_env_seed(0, 200, 10_000)
    assert seed >= 10_000 + 2**20 and seed == training_env_seed(0, 200, 10_000) != training_env_seed(0, 400, 10_000)


def test_updates_due_carries_the_fraction_and_due_crosses_multiples():
    counters = LoopCounters()
    assert [counters.updates_due(50, 0.25) for _ in range(4)] == [12, 13, 12, 13]  # 12.5 per batch
    assert counters.utd_debt == 0.0
    counters.env_steps = 250
    assert counters.due(200, 100) is False and counters.due(150, 100) is True
    assert counters.row(100) == {"env_steps": 250, "epoch": 2.5, "updates": 0, "episodes": 0}


def test_training_window_means_over_updates_and_env_steps():
    window = TrainingWindow()
    assert window.row()["reward_mean"] is None and "loss_actor" not in window.row()
    for value in (1.0, 3.0):
        window.add_update(
            {k: torch.tensor(value) for k in ("loss_actor", "loss_qvalue", "loss_alpha", "alpha", "entropy")}
        )
    done = torch.tensor([[False], [True], [False], [True]])
    batch = TensorDict(
        {
            "next": {
                "done": done,
                "episode_reward": torch.tensor([[0.0], [2.0], [0.0], [4.0]]),
                "reward": torch.tensor([[1.0], [0.0], [1.0], [0.0]]),
                "env_reward": torch.zeros(4, 1),
                "success": torch.tensor([[False], [True], [False], [False]]),
            }
        },
        batch_size=[4],
    )
    assert window.add_batch(batch) == 2
    row = window.row()
    assert row["loss_actor"] == 2.0 and row["alpha"] == 2.0
    assert row["reward_mean"] == 0.5 and row["env_reward_mean"] == 0.0 and row["success_frac"] == 0.25
    assert row["episode_return"] == 3.0 and row["fps"] > 0 and row["updates_per_s"] > 0
    window.reset()
    assert window.frames == 0 and window.returns == []


def test_phase_timers_sum_each_phase_and_the_loop():
    timers = PhaseTimers("collect", "train", elapsed_s=10.0)
    with timers.time("train"):
        sum(range(10_000))
    once = timers.columns()["time_train_s"]
    with timers.time("train"):  # a second time adds to the first
        sum(range(10_000))
    timers.start("collect")
    timers.stop("collect")
    columns = timers.columns()
    assert set(columns) == {"time_collect_s", "time_train_s"} and columns["time_train_s"] > once > 0
    assert set(timers.columns("{}_s")) == {"collect_s", "train_s"}
    # the loop's time is this launch's on top of the earlier launches' 10 s, and holds every phase's
    assert timers.elapsed() - 10.0 >= columns["time_train_s"] + columns["time_collect_s"]
