"""tvr_rl.logging: scalars only, headered append-only CSVs, truncation on resume, run directories."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from tvr_rl.logging import CSVSink, MetricLogger, run_directory, to_scalar, write_meta


def test_to_scalar_accepts_one_element_and_refuses_more():
    assert to_scalar(torch.tensor([0.25])) == 0.25 and to_scalar(np.float32(2.0)) == 2.0 and to_scalar(3) == 3
    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        to_scalar(torch.tensor([1.0, 2.0]))


def test_csv_sink_appends_truncates_and_checks_header(tmp_path):
    path = tmp_path / "m" / "eval.csv"
    sink = CSVSink(path, ["env_steps", "success_rate"])
    for step in (0, 100, 200, 300):
        sink.write({"env_steps": step, "success_rate": torch.tensor(step / 300)})
    with pytest.raises(KeyError, match="no column"):
        sink.write({"env_steps": 400, "nope": 1})
    assert sink.truncate_after("env_steps", 150) == 2
    sink.write({"env_steps": 200})
    sink.close()
    reopened = CSVSink(path, ["env_steps", "success_rate"])
    assert [r["env_steps"] for r in reopened.rows()] == ["0", "100", "200"]
    reopened.close()
    with pytest.raises(ValueError, match="has columns"):
        CSVSink(path, ["env_steps", "other"])


def test_a_csv_replaced_or_deleted_under_a_running_sink_gets_the_sinks_rows_back(tmp_path):
    path = tmp_path / "m" / "eval.csv"
    sink = CSVSink(path, ["env_steps", "success_rate"])
    sink.write({"env_steps": 0, "success_rate": 0.0})
    stale = path.read_text()  # what a `git stash` puts back: the committed, older version
    sink.write({"env_steps": 100, "success_rate": 0.5})
    path.unlink()
    path.write_text(stale)  # a new file at the path; the sink's file is now unlinked
    with pytest.warns(UserWarning, match="was replaced or deleted while this run wrote it"):
        sink.write({"env_steps": 200, "success_rate": 1.0})
    assert [r["env_steps"] for r in sink.rows()] == ["0", "100", "200"]
    path.unlink()  # deleted outright
    with pytest.warns(UserWarning, match="replaced or deleted"):
        sink.write({"env_steps": 300, "success_rate": 1.0})
    sink.write({"env_steps": 400, "success_rate": 1.0})  # nothing to restore: no warning needed
    sink.close()
    assert [r["env_steps"] for r in CSVSink(path, ["env_steps", "success_rate"]).rows()] == [
        "0",
        "100",
        "200",
        "300",
        "400",
    ]


def test_metric_logger_and_meta(tmp_path):
    run_dir = run_directory(tmp_path, "exp", "lap_joint", "dense", 2)
    assert run_dir == tmp_path / "exp" / "lap_joint" / "dense" / "seed_2"
    with pytest.raises(ValueError, match="plain folder name"):
        run_directory(tmp_path, "a/b", "lap_joint", "dense", 0)
    logger = MetricLogger(run_dir, {"train": ["env_steps", "loss"], "eval": ["env_steps", "success_rate"]})
    logger.log("eval", {"env_steps": 0, "success_rate": 0.0})
    logger.log("train", {"env_steps": 10, "loss": torch.tensor(1.5)})
    assert logger.truncate(5) == {"train": 1, "eval": 0}
    logger.close()
    meta = write_meta(run_dir, command=["sac.py", "seed=2"])
    assert json.loads((run_dir / "meta.json").read_text())["command"] == ["sac.py", "seed=2"]
    assert "torchrl" in meta["packages"]
    launch = meta["launches"][-1]
    assert launch["cpu"] and launch["cpu_count"] == os.cpu_count()  # a seed's curve is per kind of CPU
    assert launch["cpu_capability"] == torch.backends.cpu.get_cpu_capability()  # and per instruction set
    if Path("/proc/cpuinfo").is_file():
        assert launch["cpu_family"].isdigit() and launch["cpu_model_number"].isdigit()


def test_wandb_mirror_offline_without_a_key(tmp_path, monkeypatch):
    pytest.importorskip("wandb", reason='needs the [wandb] extra: pip install -e ".[dev,wandb]"')
    monkeypatch.delenv("WANDB_API_KEY", raising=False)
    monkeypatch.delenv("WANDB_MODE", raising=False)
    logger = MetricLogger(
        tmp_path,
        {"eval": ["env_steps", "success_rate"]},
        backend="wandb",
        wandb_options={"project": "tvr_rl_test", "name": "t", "config": {"seed": 0}},
    )
    assert logger.mirror.run.settings.mode == "offline"
    logger.log("eval", {"env_steps": 0, "success_rate": torch.tensor([0.5])})
    logger.log("eval", {"env_steps": 5, "success_rate": 0.75})
    summary = dict(logger.mirror.run.summary)  # wandb commits a step's row when the next step comes: step 0's
    logger.close()
    assert (tmp_path / "metrics" / "eval.csv").read_text().splitlines()[1:] == ["0,0.5", "5,0.75"]
    assert summary["eval/success_rate"] == 0.5 and summary["eval/env_steps"] == 0
    assert list((tmp_path / "wandb").glob("offline-run-*"))


def test_wandb_missing_is_a_one_line_error(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "wandb", None)  # as if not installed
    with pytest.raises(
        ImportError,
        match=r'^logger=wandb needs wandb, which is not installed; pip install -e "\.\[wandb\]" \(or use logger=csv\)$',
    ):
        MetricLogger(
            tmp_path,
            {"eval": ["env_steps"]},
            backend="wandb",
            wandb_options={"project": "p", "name": "n", "config": {}},
        )


def test_tensorboard_missing_is_a_clear_error(tmp_path):
    try:
        import tensorboard  # noqa: F401
    except ImportError:
        with pytest.raises(ImportError, match="pip install tensorboard"):
            MetricLogger(tmp_path, {"eval": ["env_steps"]}, backend="tensorboard")
    else:
        logger = MetricLogger(tmp_path, {"eval": ["env_steps", "x"]}, backend="tensorboard")
        logger.log("eval", {"env_steps": 1, "x": 2.0})
        logger.close()
        assert list((tmp_path / "tensorboard").iterdir())
