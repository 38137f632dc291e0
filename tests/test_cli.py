"""The `tvr-rl` pipeline end to end on the lap joint: demo -> sample -> train -> evaluate."""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

import tvr_rl
from tvr_rl.cli import build_parser, main
from tvr_rl.sampling import load_pairs

ROOT = Path(__file__).resolve().parents[1]


def test_pipeline_through_the_cli(tmp_path, lap_joint_demos, capsys):
    demos, failures = str(lap_joint_demos["expert"]), str(lap_joint_demos["failing"])
    data, model, report = tmp_path / "data", tmp_path / "model", tmp_path / "report"
    assert (
        main(
            [
                "sample",
                "--demos",
                demos,
                "--out",
                str(data),
                "--interval",
                "20",
                "--branches",
                "2",
                "--steps",
                "5",
                "--workers",
                "2",
                "--start-method",
                "fork",
                "--quiet",
            ]
        )
        == 0
    )
    T = json.loads((lap_joint_demos["expert"] / "demo_0000" / "meta.json").read_text())["length"]
    seeds = (T - 5) // 20 + 1
    assert load_pairs(data).shape[0] == T + seeds * 2 * 5
    capsys.readouterr()
    assert main(["sample", "--demos", demos, "--out", str(data), "--quiet"]) == 2  # complete: needs --overwrite
    assert "overwrite" in capsys.readouterr().err
    assert (
        main(
            [
                "train",
                "--data",
                str(data),
                "--demos",
                demos,
                "--out",
                str(model),
                "--preset",
                "smoke",
                "--iterations",
                "6",
                "--batch-size",
                "4",
                "--quiet",
            ]
        )
        == 0
    )
    assert (model / "checkpoint.pt").is_file() and (model / "train.csv").is_file()
    assert (
        main(["evaluate", "--model", str(model), "--demos", demos, "--failures", failures, "--out", str(report)]) == 0
    )
    metrics = json.loads((report / "metrics.json").read_text())
    # the command's numbers are the library's on the same model and demos (tested against scipy in test_evaluate)
    from tvr_rl.evaluation.evaluate import evaluate

    library = evaluate(model, demos, tmp_path / "library", failures=failures, progress=False)
    for key in ("voc", "auroc", "monotonicity", "corr_progress_gt", "final_p_success", "final_p_failure"):
        assert metrics[key] == library[key], key
    assert (report / "progress_success_vs_failure.png").stat().st_size > 1000


def test_bad_input_exits_2_with_a_message(tmp_path, capsys):
    assert main(["sample", "--demos", str(tmp_path / "none"), "--out", str(tmp_path / "d")]) == 2
    assert "tvr-rl sample: error:" in capsys.readouterr().err
    assert main(["sample", "--demos", str(tmp_path), "--out", str(tmp_path / "d"), "--interval", "0"]) == 2
    assert "interval" in capsys.readouterr().err
    demo = ["demo", "--task", "lap_joint", "--out", str(tmp_path / "demos"), "--quiet"]
    for option, message in (
        ("horizon", "must be KEY=VALUE"),
        ("colour=red", "'colour' is not an option of the lap_joint env; its options: ["),
        ("horizon=1.5", "--env-option horizon='1.5': horizon takes an int (default"),
        ("camera=maybe", "camera takes a bool"),
    ):
        assert main([*demo, "--env-option", option]) == 2
        assert message in capsys.readouterr().err
    assert not (tmp_path / "demos").exists()  # refused before anything is written


def test_an_unknown_option_names_the_command_it_was_given_to(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["sample", "--demos", str(tmp_path), "--out", str(tmp_path / "d"), "--tolerance", "-1"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert err == "tvr-rl sample: error: unrecognized arguments: --tolerance -1; see tvr-rl sample --help\n"
    assert not (tmp_path / "d").exists()


# ---- the command's surface: --version, help on every option, choices from the registries, one-line errors
def _run_cli(*argv: str) -> subprocess.CompletedProcess:
    """``python -m tvr_rl.cli ARGV`` in a fresh process, as a user's shell runs ``tvr-rl``."""
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run(
        [sys.executable, "-m", "tvr_rl.cli", *argv], capture_output=True, text=True, env=env, timeout=120
    )


def _subparsers() -> dict[str, argparse.ArgumentParser]:
    action = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def test_version():
    result = _run_cli("--version")
    assert result.returncode == 0 and result.stdout.strip() == f"tvr-rl {tvr_rl.__version__}"


def test_every_option_has_help_and_every_help_prints():
    commands = _subparsers()
    assert set(commands) >= {"demo", "sample", "train", "evaluate", "plot", "import-robosuite", "export-robosuite"}
    missing = [
        f"{name} {action.option_strings or action.dest}"
        for name, parser in commands.items()
        for action in parser._actions
        if not action.help or action.help == argparse.SUPPRESS
    ]
    assert not missing, f"options without help text: {missing}"
    for name, parser in commands.items():  # the text --help prints (one command's in a fresh process: below)
        text = parser.format_help()
        assert "%%" not in text and "%(" not in text and f"usage: tvr-rl {name}" in text, text


def test_plot_help_says_95_percent():
    out = _run_cli("plot", "--help").stdout
    assert "95% bootstrap CIs" in " ".join(out.split()) and "%%" not in out


def test_help_reads_the_registries_without_importing_torch():
    """Every registry the options list is a literal in its module's source, read without importing it (the test
    below checks the names equal the imported ones), so a command's ``--help`` does not import torch."""
    from tvr_rl import cli

    registries = [v for v in vars(cli).values() if isinstance(v, cli._Registry)]
    assert len(registries) == 10 and all(r.literal() is not None for r in registries)
    code = (
        "import sys; from tvr_rl.cli import build_parser\n"
        "for command in ('demo', 'sample', 'train', 'evaluate', 'plot'):\n"
        "    try:\n        build_parser().parse_args([command, '--help'])\n    except SystemExit:\n        pass\n"
        "print('torch' in sys.modules, file=sys.stderr)"
    )
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 0 and done.stderr.strip().splitlines()[-1] == "False", done.stderr
    assert "smoke" in done.stdout


def test_choices_come_from_the_registries(capsys):
    from tvr_rl.analysis.stats import AGGREGATES
    from tvr_rl.envs import TASKS
    from tvr_rl.logging import LOGGERS
    from tvr_rl.models.encoders import IMAGE_SIZES, MODALITIES
    from tvr_rl.rewards.spec import DISTANCES, NOVELTIES
    from tvr_rl.sampling.variance import KERNELS
    from tvr_rl.training.trainer import PRESETS

    commands = _subparsers()

    def choices(command: str, flag: str) -> list:
        return list(next(a for a in commands[command]._actions if flag in a.option_strings).choices)

    assert choices("demo", "--task") == sorted(TASKS)
    assert choices("train", "--preset") == list(PRESETS)
    assert choices("train", "--modalities") == list(MODALITIES)
    assert choices("train", "--image-size") == list(IMAGE_SIZES)
    assert choices("train", "--logger") == list(LOGGERS)
    assert choices("evaluate", "--distance") == list(DISTANCES)
    assert choices("evaluate", "--novelty") == list(NOVELTIES)
    assert choices("plot", "--aggregate") == list(AGGREGATES)
    assert choices("sample", "--kernel") == list(KERNELS)
    # the help lists them, and a bad value names them
    assert ", ".join(PRESETS) in " ".join(commands["train"].format_help().split())
    with pytest.raises(SystemExit) as exit_:
        build_parser().parse_args(["train", "--data", "d", "--demos", "d", "--out", "o", "--preset", "fast"])
    assert exit_.value.code == 2
    assert f"invalid choice: 'fast' (choose from {', '.join(map(repr, PRESETS))})" in capsys.readouterr().err


def test_sample_piecewise_kernel_from_the_cli(tmp_path, lap_joint_demos, capsys):
    """``--kernel piecewise --points`` gives the dataset of ``sample(points=...)``; bad points are one line."""
    from tvr_rl.sampling import sample

    demos = str(lap_joint_demos["expert"])
    cli = ["sample", "--demos", demos, "--out", str(tmp_path / "cli"), "--interval", "40", "--quiet"]
    assert main([*cli, "--kernel", "piecewise", "--points", "0:0,0.5:1,1:0.2"]) == 0
    api = sample(demos, tmp_path / "api", interval=40, points=[(0, 0), (0.5, 1), (1, 0.2)], progress=False)
    other = sample(demos, tmp_path / "quadratic", interval=40, progress=False)
    assert json.loads(capsys.readouterr().out)["checksum"] == api["checksum"] != other["checksum"]
    with pytest.raises(SystemExit, match="2"):  # argparse's own usage error
        main([*cli[:4], str(tmp_path / "bad"), "--points", "0:0,x"])
    assert "--points '0:0,x' is not a list of tau:weight pairs" in capsys.readouterr().err
    assert main([*cli[:4], str(tmp_path / "bad"), "--kernel", "gaussian", "--points", "0:0,1:1"]) == 2
    assert "--points is for --kernel piecewise" in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()


def test_a_checkpoint_of_another_kind_is_a_one_line_error(lap_joint_demos, tmp_path, capsys):
    """A SAC run's state.pt passed as --model: named as what it is, with the file to pass instead."""
    from tvr_rl.rl.checkpoint import save_training_state

    net = torch.nn.Linear(3, 2)
    path = save_training_state(tmp_path / "checkpoints", counters={"env_steps": 100}, modules={"loss": net},
                               optimizers={}, replay_buffer=None)  # fmt: skip
    argv = ["evaluate", "--model", str(path / "state.pt"), "--demos", str(lap_joint_demos["expert"])]
    assert main([*argv, "--out", str(tmp_path / "report")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert "is not a `tvr-rl train` checkpoint" in err and "checkpoint.pt that `tvr-rl train --out DIR` writes" in err


def test_a_bare_key_error_is_one_line_naming_the_key(lap_joint_demos, smoke_checkpoint, tmp_path, capsys):
    """A checkpoint whose anchors lack h_0 (written by hand, or by another version): the KeyError deep inside
    evaluate comes out as one line that names the key and where it was read."""
    ckpt = torch.load(smoke_checkpoint, weights_only=True)
    del ckpt["anchors"]["h_0"]
    (tmp_path / "model").mkdir()
    torch.save(ckpt, tmp_path / "model" / "checkpoint.pt")
    argv = ["evaluate", "--model", str(tmp_path / "model"), "--demos", str(lap_joint_demos["expert"])]
    assert main([*argv, "--out", str(tmp_path / "report"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert err.startswith("tvr-rl evaluate: error: missing key 'h_0' (KeyError in ") and "--help" in err


# ---- tvr-rl train: the SAC recipe's MetricLogger, a loss curve beside the checkpoint; progress bars
def test_train_logs_through_the_metric_logger_and_draws_its_loss_curve(
    lap_joint_pairs, lap_joint_demos, tmp_path, capsys
):
    from tvr_rl.logging import CSVSink
    from tvr_rl.training import CSV_COLUMNS

    model = tmp_path / "model"
    argv = ["train", "--data", str(lap_joint_pairs), "--demos", str(lap_joint_demos["expert"]), "--out", str(model),
            "--preset", "smoke", "--batch-size", "4", "--eval-every", "3"]  # fmt: skip
    assert main([*argv, "--iterations", "6"]) == 0
    bar = capsys.readouterr().err
    assert "train: 100%" in bar and "6/6" in bar and "loss=" in bar  # the progress bar (no --quiet)
    png = (model / "loss_curve.png").read_bytes()
    assert png.startswith(b"\x89PNG") and len(png) > 5000
    rows = CSVSink(model / "train.csv", CSV_COLUMNS).rows()  # the MetricLogger's own reader: same header
    assert [int(r["step"]) for r in rows] == [3, 6] and all(r["eval_spearman"] for r in rows)
    # resuming to 9 steps redraws the curve from the whole log
    assert main([*argv, "--iterations", "9", "--quiet"]) == 0
    assert capsys.readouterr().err == ""
    assert [int(r["step"]) for r in CSVSink(model / "train.csv", CSV_COLUMNS).rows()] == [3, 6, 9]
    assert (model / "loss_curve.png").read_bytes() != png


def test_train_mirrors_to_tensorboard_or_says_how_to_get_it(lap_joint_pairs, lap_joint_demos, tmp_path, capsys):
    argv = ["train", "--data", str(lap_joint_pairs), "--demos", str(lap_joint_demos["expert"]), "--out",
            str(tmp_path / "model"), "--preset", "smoke", "--iterations", "2", "--batch-size", "4", "--quiet",
            "--logger", "tensorboard"]  # fmt: skip
    if importlib.util.find_spec("tensorboard") is None:
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "pip install tensorboard" in err
    else:
        assert main(argv) == 0
        assert list((tmp_path / "model" / "tensorboard").glob("events.out.tfevents.*"))


def test_train_mirrors_to_wandb_offline(lap_joint_pairs, lap_joint_demos, tmp_path, monkeypatch):
    pytest.importorskip("wandb", reason='needs the [wandb] extra: pip install -e ".[dev,wandb]"')
    monkeypatch.delenv("WANDB_API_KEY", raising=False)
    monkeypatch.delenv("WANDB_MODE", raising=False)
    argv = ["train", "--data", str(lap_joint_pairs), "--demos", str(lap_joint_demos["expert"]), "--out",
            str(tmp_path / "model"), "--preset", "smoke", "--iterations", "2", "--batch-size", "4", "--quiet",
            "--logger", "wandb", "--wandb-project", "tvr_rl_test"]  # fmt: skip
    assert main(argv) == 0
    assert list((tmp_path / "model" / "wandb").glob("offline-run-*"))


def test_evaluate_shows_a_progress_bar_unless_quiet(lap_joint_demos, smoke_checkpoint, tmp_path, capsys):
    argv = ["evaluate", "--model", str(smoke_checkpoint), "--demos", str(lap_joint_demos["expert"]),
            "--failures", str(lap_joint_demos["failing"])]  # fmt: skip
    assert main([*argv, "--out", str(tmp_path / "a")]) == 0
    err = capsys.readouterr().err
    assert "evaluate: 100%" in err and "2/2" in err and "trajectory" in err
    assert main([*argv, "--out", str(tmp_path / "b"), "--quiet"]) == 0
    assert capsys.readouterr().err == ""
    a, b = (json.loads((tmp_path / d / "metrics.json").read_text()) for d in "ab")
    assert {k: v for k, v in a.items() if k != "model"} == {k: v for k, v in b.items() if k != "model"}
