"""The `tvr-rl` pipeline end to end on the lap joint: demo -> sample -> train -> evaluate."""

from __future__ import annotations

import json

from tvr_rl.cli import main
from tvr_rl.sampling import load_pairs


def test_pipeline_through_the_cli(tmp_path, lap_joint_demos, capsys):
    demos, failures = str(lap_joint_demos["expert"]), str(lap_joint_demos["failing"])
    data, model, report = tmp_path / "data", tmp_path / "model", tmp_path / "report"
    assert main(["sample", "--demos", demos, "--out", str(data), "--interval", "20", "--branches", "2", "--steps", "5", "--workers", "2", "--start-method", "fork", "--quiet"]) == 0
    T = json.loads((lap_joint_demos["expert"] / "demo_0000" / "meta.json").read_text())["length"]
    seeds = (T - 5) // 20 + 1
    assert load_pairs(data).shape[0] == T + seeds * 2 * 5
    capsys.readouterr()
    assert main(["sample", "--demos", demos, "--out", str(data), "--quiet"]) == 2  # complete: needs --overwrite
    assert "overwrite" in capsys.readouterr().err
    assert main(["train", "--data", str(data), "--demos", demos, "--out", str(model), "--preset", "smoke", "--iterations", "6", "--batch-size", "4", "--quiet"]) == 0
    assert (model / "checkpoint.pt").is_file() and (model / "train.csv").is_file()
    assert main(["evaluate", "--model", str(model), "--demos", demos, "--failures", failures, "--out", str(report)]) == 0
    metrics = json.loads((report / "metrics.json").read_text())
    assert -1.0 <= metrics["voc"] <= 1.0 and 0.0 <= metrics["auroc"] <= 1.0
    assert (report / "progress_success_vs_failure.png").stat().st_size > 1000


def test_bad_input_exits_2_with_a_message(tmp_path, capsys):
    assert main(["sample", "--demos", str(tmp_path / "none"), "--out", str(tmp_path / "d")]) == 2
    assert "tvr-rl sample: error:" in capsys.readouterr().err
    assert main(["sample", "--demos", str(tmp_path), "--out", str(tmp_path / "d"), "--interval", "0"]) == 2
    assert "interval" in capsys.readouterr().err
