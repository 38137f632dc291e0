"""collect_runs and `tvr-rl collect` on the SAC runs committed under docs/results (real eval.csv files), and on
copies of them cut short, half written or missing."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import pytest

from tvr_rl.analysis import RunGroup, collect_runs, load_curves
from tvr_rl.cli import main

RUNS = Path(__file__).parents[2] / "docs" / "results" / "lap_joint_sac" / "runs"
DENSE = RUNS / "cpu_50k_seated_neargoal" / "lap_joint" / "dense"
DISTANCE = RUNS / "cpu_50k_rerun" / "lap_joint" / "distance"


def _rows(path: Path) -> list[list[str]]:
    with open(path, newline="") as f:
        return list(csv.reader(f))


def _steps(path: Path) -> list[int]:
    return [int(row[0]) for row in _rows(path)[1:]]


def test_the_committed_runs_cut_at_a_budget(tmp_path):
    out = tmp_path / "a20"
    result = collect_runs(
        RUNS, ["dense=cpu_50k_seated_neargoal/dense:0,1", "distance=cpu_50k_rerun/distance:3"], out, budget=20000
    )
    assert [(r.name, r.kept, r.short, r.missing, r.seed_offset) for r in result] == [
        ("dense", 2, 0, 0, 0),
        ("distance", 1, 0, 0, 0),
    ]
    written = sorted(str(p.relative_to(out)) for p in out.rglob("eval.csv"))
    assert written == [
        "lap_joint/dense/seed_0/metrics/eval.csv",
        "lap_joint/dense/seed_1/metrics/eval.csv",
        "lap_joint/distance/seed_3/metrics/eval.csv",
    ]
    for source, copy in (
        (DENSE / "seed_1", out / "lap_joint/dense/seed_1"),
        (DISTANCE / "seed_3", out / "lap_joint/distance/seed_3"),
    ):
        full = _rows(source / "metrics" / "eval.csv")
        assert int(full[-1][0]) > 20000  # the committed run went further: the copy is a real cut
        assert _rows(copy / "metrics" / "eval.csv") == [
            row for row in full if row[0] == "env_steps" or int(row[0]) <= 20000
        ]
    assert _steps(out / "lap_joint/dense/seed_0/metrics/eval.csv") == [0, 5000, 10000, 15000, 20000]
    curves = load_curves(out)  # what tvr-rl plot reads
    assert sorted((c.reward, c.seed, int(c.env_steps[-1])) for c in curves) == [
        ("dense", 0, 20000),
        ("dense", 1, 20000),
        ("distance", 3, 20000),
    ]


def test_a_repeated_name_pools_its_groups_with_seeds_shifted_by_100(tmp_path):
    groups = ["dense=cpu_50k_seated_neargoal/dense:0,2", "dense=cpu_50k_seated_neargoal/dense:1"]
    result = collect_runs(RUNS, groups, tmp_path / "pooled", budget=10000)
    assert [(r.kept, r.seed_offset) for r in result] == [(2, 0), (1, 100)]
    assert sorted(p.name for p in (tmp_path / "pooled" / "lap_joint" / "dense").iterdir()) == [
        "seed_0",
        "seed_101",
        "seed_2",
    ]
    pooled = tmp_path / "pooled" / "lap_joint" / "dense" / "seed_101" / "metrics" / "eval.csv"
    assert _rows(pooled)[1:] == _rows(DENSE / "seed_1" / "metrics" / "eval.csv")[1:4]


def test_short_half_written_and_missing_runs(tmp_path):
    """A run that stopped before the budget is left out and counted, a last line still being written is not a row,
    a listed seed without an eval.csv is counted as missing."""
    runs = tmp_path / "runs"
    reward = runs / "exp" / "lap_joint" / "dense"
    for seed in (0, 1, 2):
        shutil.copytree(DENSE / f"seed_{seed}" / "metrics", reward / f"seed_{seed}" / "metrics")
    seed1 = reward / "seed_1" / "metrics" / "eval.csv"
    lines = seed1.read_text().splitlines(keepends=True)
    seed1.write_text("".join(lines[:4]))  # header + 0, 5000, 10000: stopped before 15000
    seed2 = reward / "seed_2" / "metrics" / "eval.csv"
    lines = seed2.read_text().splitlines(keepends=True)
    seed2.write_text("".join(lines[:4]) + lines[4][:7])  # the 15000 row half written
    (reward / "seed_3").mkdir()  # a run that never evaluated

    result = collect_runs(runs, ["dense=exp/dense"], tmp_path / "all", budget=15000)
    assert (result[0].kept, result[0].short, result[0].missing) == (1, 2, 1)
    assert [p.name for p in (tmp_path / "all" / "lap_joint" / "dense").iterdir()] == ["seed_0"]
    result = collect_runs(runs, ["dense=exp/dense:1,2,7"], tmp_path / "ten", budget=10000)
    assert (result[0].kept, result[0].short, result[0].missing) == (2, 0, 1)
    assert _steps(tmp_path / "ten" / "lap_joint" / "dense" / "seed_2" / "metrics" / "eval.csv") == [0, 5000, 10000]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("dense", r"'dense' is not name=<experiment>/<reward>; write name="),
        ("dense=cpu_50k", r"'dense=cpu_50k' is not name=<experiment>/<reward>"),
        ("=a/b", r"'=a/b' is not name="),
        ("dense=a/b:0,x", r"seeds '0,x' are not comma-separated integers"),
        ("dense=a/b:-1", r"seeds must be >= 0, got '-1'"),
    ],
)
def test_a_bad_group_is_a_one_line_error(text, message):
    with pytest.raises(ValueError, match=message) as err:
        RunGroup.parse(text)
    assert "\n" not in str(err.value)


def test_bad_inputs_are_one_line_errors(tmp_path):
    with pytest.raises(ValueError, match=r"budget must be a positive number of env steps, got 0"):
        collect_runs(RUNS, ["dense=cpu_50k_seated_neargoal/dense"], tmp_path / "o", budget=0)
    with pytest.raises(FileNotFoundError, match=r"dense=no_such_experiment/dense: .* is not a folder; name an"):
        collect_runs(RUNS, ["dense=no_such_experiment/dense"], tmp_path / "o", budget=5000)
    with pytest.raises(FileNotFoundError, match=r"with task 'door'"):
        collect_runs(RUNS, ["dense=cpu_50k_seated_neargoal/dense"], tmp_path / "o", budget=5000, task="door")
    assert not (tmp_path / "o").exists()  # nothing written before the groups are checked
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("")
    with pytest.raises(FileExistsError, match=r"exists and is not an empty folder"):
        collect_runs(RUNS, ["dense=cpu_50k_seated_neargoal/dense"], tmp_path / "full", budget=5000)
    bad = tmp_path / "runs" / "e" / "lap_joint" / "r" / "seed_0" / "metrics"
    bad.mkdir(parents=True)
    (bad / "eval.csv").write_text("step,success_rate\n0,0.0\n")
    with pytest.raises(KeyError, match=r"has no 'env_steps' column"):
        collect_runs(tmp_path / "runs", ["r=e/r"], tmp_path / "o2", budget=5000)


def test_the_collect_command_then_plot(tmp_path, capsys):
    out = tmp_path / "scratch"
    argv = ["collect", "dense=cpu_50k_seated_neargoal/dense:0,1", "distance=cpu_50k_rerun/distance:0,1"]
    argv += ["--runs", str(RUNS), "--budget", "25000", "--out", str(out)]
    assert main(argv) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["budget"] == 25000 and [(g["name"], g["kept"]) for g in printed["groups"]] == [
        ("dense", 2),
        ("distance", 2),
    ]
    assert main(["plot", str(out), "--out", str(tmp_path / "report"), "--aggregate", "mean"]) == 0
    assert (tmp_path / "report" / "summary.csv").is_file()
    capsys.readouterr()
    assert main(argv) == 2  # an existing --out is kept ...
    assert "already exists and is not empty; pass --overwrite" in capsys.readouterr().err
    assert main([*argv[:-4], "--budget", "10000", "--out", str(out), "--overwrite"]) == 0  # ... unless replaced
    assert _steps(out / "lap_joint" / "dense" / "seed_0" / "metrics" / "eval.csv") == [0, 5000, 10000]
    capsys.readouterr()
    assert main(["collect", "dense", "--runs", str(RUNS), "--budget", "5000", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("tvr-rl collect: error: run group 'dense' is not") and err.count("\n") == 1
    assert not (tmp_path / "x").exists()
