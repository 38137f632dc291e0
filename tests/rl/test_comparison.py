"""The pre-registered comparison: its committed plan, bad plans, the report over real committed runs, the guard's
row comparison."""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from sac_recipe_utils import compose_config, recipe_module

from tvr_rl.analysis.comparison import all_runs, block_runs, compare_rows, load_plan

ROOT = Path(__file__).resolve().parents[2]
PLAN = ROOT / "benchmarks" / "comparison" / "lap_joint.yaml"
REP2 = ROOT / "docs/results/lap_joint_sac/runs/cpu_rep2/lap_joint"


def test_the_lap_joint_plan_asks_for_fresh_seeds_and_episodes_on_one_committed_commit():
    plan = load_plan(PLAN)
    assert len(plan.rows) == 10 and len(plan.seeds) >= 10 and min(plan.seeds) >= 100
    assert plan.eval["episodes"] >= 30 and plan.eval["seed_offset"] >= 20000 and plan.total_frames == 50000
    assert len(all_runs(plan)) == len(plan.rows) * len(plan.seeds)
    assert [run.row for run in block_runs(plan, 0)] == [row.name for row in plan.rows]
    ancestor = subprocess.run(["git", "merge-base", "--is-ancestor", plan.commit, "HEAD"], cwd=ROOT)
    assert ancestor.returncode == 0, f"the plan's commit {plan.commit} is not in this history"


PLANS = sorted((ROOT / "benchmarks" / "comparison").glob("*.yaml"))


@pytest.mark.parametrize("path", PLANS, ids=[p.stem for p in PLANS])
def test_every_row_of_every_plan_is_a_valid_recipe_config_under_its_own_name(path):
    plan = load_plan(path)
    assert min(plan.seeds) >= 100 and plan.eval["episodes"] >= 30 and plan.eval["seed_offset"] >= 20000
    assert subprocess.run(["git", "cat-file", "-e", f"{plan.commit}^{{commit}}"], cwd=ROOT).returncode == 0
    recipe = recipe_module()
    for run in block_runs(plan, 0):
        cfg = compose_config(*run.overrides)
        reward, diagnostic = recipe.validate(cfg)
        assert reward.name == run.row and cfg.eval.seed_offset == plan.eval["seed_offset"]
        assert cfg.task == plan.task and cfg.collector.total_frames == plan.total_frames
        assert (diagnostic is not None) == (run.row == "pose_error")
        if run.row.endswith("_paper"):  # the paper's reward: Eq. (1) alone
            assert reward.novelty_weight == 0 and reward.demo_weight == 0 and not reward.views


@pytest.mark.parametrize(
    "edit, message",
    [
        (("commit", "abc"), "must be the 40-hex commit"),
        (("baseline", "shaped"), "baseline='shaped' is not a row"),
        (("seeds", [1, 1]), "must be distinct"),
        (("extra", 1), "unknown keys ['extra']"),
    ],
)
def test_a_bad_plan_is_a_one_line_error(tmp_path, edit, message):
    import yaml

    raw = yaml.safe_load(PLAN.read_text())
    raw[edit[0]] = edit[1]
    path = tmp_path / "plan.yaml"
    path.write_text(yaml.safe_dump(raw))
    with pytest.raises(ValueError) as error:
        load_plan(path)
    assert message in str(error.value) and "\n" not in str(error.value)


def _auc(path: Path) -> float:
    with open(path / "metrics" / "eval.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f) if 5000 <= float(r["env_steps"]) <= 50000]
    return float(np.mean([float(r["success_rate"]) for r in rows]))


def test_the_report_computes_the_plan_metrics_from_committed_runs_and_flags_their_provenance(tmp_path):
    """A plan over the committed cpu_rep2 runs: the AUC means are the hand-computed ones; those runs were made on
    another commit and the plan is not committed, so the report says so and exits 1."""
    raw = {
        "name": "lap_joint",  # the name the lap joint's goal is registered under (GOALS)
        "task": "lap_joint",
        "commit": "774e1d316c97e6ab17fab681a3c9e7aa0038e808",
        "preset": "cpu",
        "total_frames": 50000,
        "eval": {"every": 5000, "episodes": 10, "seed_offset": 10000},
        "seeds": [0, 1, 2],
        "block_size": 1,
        "experiment": "cpu_rep2",
        "runs_dir": "docs/results/lap_joint_sac/runs",
        "baseline": "distance",
        "reference": "dense",
        "auc_from": 5000,
        "thresholds": [0.5],
        "rows": [{"name": "dense", "overrides": ["reward=dense"]}, {"name": "distance", "overrides": []}],
    }
    plan = tmp_path / "plan.yaml"
    plan.write_text(json.dumps(raw))
    out = tmp_path / "out"
    done = subprocess.run(
        [sys.executable, "benchmarks/comparison.py", "report", str(plan), "--out", str(out), "--n-boot", "200"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 1, done.stderr
    summary = json.loads((out / "summary.json").read_text())
    table = {row["row"]: row for row in summary["table"]}
    for name in ("dense", "distance"):
        hand = np.mean([_auc(REP2 / name / f"seed_{s}") for s in (0, 1, 2)])
        assert table[name]["runs"] == 3 and table[name]["auc_mean"] == pytest.approx(hand)
    low, high = table["dense"]["auc_iqm_ci"]
    assert low <= table["dense"]["auc_iqm"] <= high
    assert any("ran on" in p and "not 774e1d316c97" in p for p in summary["problems"])
    assert any("not a committed plan" in p for p in summary["problems"])
    assert (out / "curves.png").stat().st_size > 0 and (out / "profiles.png").stat().st_size > 0
    ratio, p = summary["goal"][0], summary["goal"][1]  # the reference is the documented row itself: no criterion
    assert len(summary["goal"]) == 2 and ratio["criterion"] == "AUC IQM of dense >= 1.5x distance's"
    expected = table["dense"]["auc_iqm"] / table["distance"]["auc_iqm"]
    assert ratio["value"].startswith(f"{expected:.2f}x") and ratio["met"] == (expected >= 1.5)
    p_auc, low, _ = table["dense"]["p_auc_over_distance"]
    assert p["met"] == (p_auc >= 0.75 and low > 0.5)
    assert "## The goal" in (out / "summary.md").read_text()
    assert summary["simpler_row"] is None  # the stand-in plan has no rows of the lap joint's ladder
    every = (out / "summary.md").read_text().split("## Every run: AUC / final success")[1]
    dense_line = next(line for line in every.splitlines() if line.startswith("| dense |"))
    assert f"{_auc(REP2 / 'dense' / 'seed_1'):.2f} / " in dense_line and dense_line.count(" / ") == 3


def _row(name, auc, p=None, final=0.5):
    row = {"row": name, "runs": 5, "auc_iqm": auc, "final_iqm": final}
    return row | ({"p_auc_over_distance": p} if p else {})


def test_a_simpler_row_that_does_as_well_on_both_metrics_becomes_the_documented_method():
    from tvr_rl.analysis.comparison import Goal, simpler_row

    goal = Goal(documented="dense", simpler=("paper", "paper_novelty"))
    mine = _row("dense", 0.4, final=0.6)
    assert simpler_row([mine, _row("paper", 0.4, final=0.5), _row("paper_novelty", 0.5, final=0.5)], goal) is None
    assert simpler_row([mine, _row("paper", 0.39, final=0.9), _row("paper_novelty", 0.4, final=0.6)], goal) == (
        "paper_novelty"
    )
    assert simpler_row([mine, _row("paper", 0.5, final=0.7), _row("paper_novelty", 0.6, final=0.8)], goal) == "paper"
    assert simpler_row([{"row": "dense", "runs": 0}, _row("paper", 0.5)], goal) is None


@pytest.mark.parametrize(
    ("table", "met"),
    [
        (
            [_row("dense", 0.45, (0.8, 0.6, 0.95)), _row("distance", 0.3), _row("paper", 0.4), _row("env", 0.4)],
            [True, True, True, True],
        ),
        (
            [_row("dense", 0.44, (0.8, 0.6, 0.95)), _row("distance", 0.3), _row("paper", 0.5), _row("env", 0.4)],
            [False, False, True, True],
        ),
        (
            [_row("dense", 0.45, (0.8, 0.45, 0.95)), _row("distance", 0.3), _row("paper", 0.4), _row("env", 0.4)],
            [True, True, True, False],
        ),
        ([_row("dense", 0.1, (0.6, 0.55, 0.7)), _row("distance", 0.0), _row("paper", 0.0)], [True, True, None, False]),
        (
            [_row("dense", 0.5), {"row": "distance", "runs": 0}, _row("paper", 0.4), _row("env", 0.6)],
            [None, True, False, None],
        ),
    ],
)
def test_the_goal_criteria_read_the_table(tmp_path, table, met):
    """The documented row's AUC IQM against 1.5x the baseline's, the reference's and each floor row's, and
    P(AUC > baseline) with its CI's lower bound; a row without runs is 'not measured' (None), never met."""
    from tvr_rl.analysis.comparison import Goal, goal_check

    plan = SimpleNamespace(baseline="distance", reference="paper")
    checks = goal_check(plan, table, Goal(documented="dense", at_least=("env",)))
    assert [c["met"] for c in checks] == met
    assert [c["criterion"] for c in checks] == [
        "AUC IQM of dense >= 1.5x distance's",
        "AUC IQM of dense >= paper's",
        "AUC IQM of dense >= env's",
        "P(AUC of dense > distance) >= 0.75, its 95% CI above 0.5",
    ]


def test_the_guard_compares_rows_value_for_value_without_the_clock():
    run = REP2 / "dense" / "seed_{}" / "metrics" / "eval.csv"
    assert compare_rows(str(run).format(0), str(run).format(0)) == ([], 11)
    differences, rows = compare_rows(str(run).format(0), str(run).format(1))
    assert rows == 11 and differences and differences[0].startswith("env_steps=0 ")
    assert not any("time_s" in d for d in differences)


def test_files_lists_what_to_commit_of_complete_runs_git_does_not_track(tmp_path):
    """A complete run copied under a new experiment name is untracked: ``files`` prints its config, meta and metrics
    (never its checkpoints); the committed cpu_rep2 run of the same seed prints nothing."""
    experiment = f"zz_files_test_{os.getpid()}"
    copy = ROOT / "docs/results/lap_joint_sac/runs" / experiment / "lap_joint" / "dense" / "seed_0"
    shutil.copytree(REP2 / "dense" / "seed_0", copy)
    (copy / "checkpoints").mkdir()
    (copy / "checkpoints" / "latest.json").write_text("{}")
    raw = {
        "name": "zz",
        "task": "lap_joint",
        "commit": "774e1d316c97e6ab17fab681a3c9e7aa0038e808",
        "preset": "cpu",
        "total_frames": 50000,
        "eval": {"every": 5000, "episodes": 10, "seed_offset": 10000},
        "seeds": [0],
        "block_size": 1,
        "runs_dir": "docs/results/lap_joint_sac/runs",
        "baseline": "dense",
        "reference": "dense",
        "auc_from": 5000,
        "thresholds": [0.5],
        "rows": [{"name": "dense", "overrides": ["reward=dense"]}],
    }
    try:
        printed = {}
        for name in (experiment, "cpu_rep2"):
            plan = tmp_path / f"{name}.yaml"
            plan.write_text(json.dumps(raw | {"experiment": name}))
            done = subprocess.run(
                [sys.executable, "benchmarks/comparison.py", "files", str(plan)],
                cwd=ROOT,
                capture_output=True,
                text=True,
                timeout=120,
            )
            assert done.returncode == 0, done.stderr
            printed[name] = done.stdout.split()
    finally:
        shutil.rmtree(ROOT / "docs/results/lap_joint_sac/runs" / experiment)
    folder = f"docs/results/lap_joint_sac/runs/{experiment}/lap_joint/dense/seed_0"
    assert printed[experiment] == [
        f"{folder}/{name}"
        for name in ("config.yaml", "meta.json", "metrics/eval.csv", "metrics/timing.json", "metrics/train.csv")
    ]
    assert printed["cpu_rep2"] == []


def test_run_takes_several_blocks_and_skips_their_complete_runs():
    """Blocks 0 and 1 of the lap-joint plan are committed whole: ``run`` over both launches nothing and says so
    block by block; a block the plan does not have is one line, exit 2, before any checkout."""
    command = [sys.executable, "benchmarks/comparison.py", "run", str(PLAN), "--block"]
    done = subprocess.run([*command, "0", "1"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "lap_joint block 0 (seeds (100,)): 0 runs to go" in done.stdout
    assert "lap_joint block 1 (seeds (101,)): 0 runs to go" in done.stdout
    assert "start " not in done.stdout
    bad = subprocess.run([*command, "1", "10"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2
    assert bad.stderr.strip().splitlines() == [f"error: block=10 is not a block of {PLAN}; the blocks are 0..9"]
    assert bad.stdout == ""
