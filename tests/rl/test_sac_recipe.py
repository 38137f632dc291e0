"""The SAC recipe end to end with the smoke preset: real env, real collector, files on disk, config errors."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import yaml
from hydra.errors import ConfigCompositionException
from sac_recipe_utils import compose_config, read_rows, recipe_module, run_recipe

pytestmark = pytest.mark.slow


def _check_run(run_dir, total=400, every=200):
    assert (run_dir / "config.yaml").is_file()
    meta = json.loads((run_dir / "meta.json").read_text())
    assert meta["packages"]["torchrl"] and "preset=smoke" in " ".join(meta["command"])
    rows = read_rows(run_dir / "metrics" / "eval.csv")
    assert [int(r["env_steps"]) for r in rows] == list(range(0, total + 1, every))
    for r in rows:
        assert 0.0 <= float(r["success_rate"]) <= 1.0
        assert 0.0 <= float(r["progress_gt_final"]) <= 1.0
        assert float(r["episode_length"]) == 50.0  # whole episodes of the smoke horizon
    train = read_rows(run_dir / "metrics" / "train.csv")
    assert [int(r["env_steps"]) for r in train] == [100, 200, 300, 400]
    updated = [r for r in train if int(r["updates"]) > 0]
    assert updated and all(math.isfinite(float(r["loss_qvalue"])) for r in updated)  # finite numbers, not tensors
    latest = json.loads((run_dir / "checkpoints" / "latest.json").read_text())
    assert latest["counters"]["env_steps"] == total


def _check_baseline_run(run_dir, reward):
    _check_run(run_dir)
    config = yaml.safe_load((run_dir / "config.yaml").read_text())
    assert config["preset"] == "smoke" and config["reward"]["name"] == reward and config["env"]["horizon"] == 50


def test_smoke_sparse(tmp_path):
    result = run_recipe("preset=smoke", "reward=sparse", f"logger.runs_dir={tmp_path / 'runs'}", cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    _check_baseline_run(tmp_path / "runs" / "smoke" / "lap_joint" / "sparse" / "seed_0", "sparse")


def test_smoke_dense(tmp_path, smoke_checkpoint):
    # runs_dir relative: resolved against the directory the command ran in (no hydra.job.chdir)
    result = run_recipe(
        "preset=smoke", "reward=dense", f"reward.model={smoke_checkpoint}", "logger.runs_dir=rel_runs", cwd=tmp_path
    )
    assert result.returncode == 0, result.stderr[-3000:]
    run = tmp_path / "rel_runs" / "smoke" / "lap_joint" / "dense" / "seed_0"
    _check_run(run)
    # the default evaluation renders no images: the learned reward's return is left out, the ground truth is there
    assert all(r["return"] == "nan" for r in read_rows(run / "metrics" / "eval.csv"))


def test_unknown_key_fails(tmp_path):
    # the script, as users run it: refused before anything runs, the error on stderr
    result = run_recipe("preset=smoke", "+optim.learning_rate=0.1", f"logger.runs_dir={tmp_path}", cwd=tmp_path)
    assert result.returncode != 0 and "unknown config keys ['optim.learning_rate']" in result.stderr
    assert not (tmp_path / "smoke" / "lap_joint" / "distance" / "seed_0" / "config.yaml").exists()
    for override, says in (
        ("optim.learning_rate=1e-3", "learning_rate"),
        ("reward.demo_wieght=2", "demo_wieght"),
        ("reward.demo_weight=abc", "Value 'abc' of type 'str' could not be converted to Float"),
        ("seed=abc", "Value 'abc' of type 'str' could not be converted to Integer"),
        ("reward=shaped", "Could not find 'reward/shaped'"),
    ):
        with pytest.raises(ConfigCompositionException) as error:
            compose_config("preset=smoke", override)
        assert says in str(error.value) + str(error.value.__cause__), override


BAD_VALUES = [  # (overrides, what the one-line error says); each checked before anything runs
    (["reward=dense", "reward.model=missing/model"], "reward model "),
    (["reward=distance", "reward.views=[{model:missing/model}]"], "views=[{'model': 'missing/model'"),
    (["reward=dense", "reward.reduce=max"], "reward.reduce='max' is not one of ['min', 'mean']"),
    (["reward=dense_door", "reward.weights=[0.1]"], "reward.weights=[0.1] needs one weight per view"),
    (["reward=dense", "reward.weights=[0.1,0.9]"], "reward.weights=[0.1, 0.9] weight a mean; set reduce=mean too"),
    (["reward.kind=shaped"], "reward.kind='shaped' is not one of"),
    (["eval.every=75"], "eval.every=75 must be a positive multiple of collector.frames_per_batch=50"),
    (["reward=dense", "reward.mode=potential"], "reward.mode='potential' is not one of ['progress', 'delta']"),
    (["reward=dense", "reward.precision=float16"], "reward.precision='float16' is not one of"),
    (["reward.success_bonus=-1"], "reward.success_bonus=-1.0 must be a finite number >= 0"),
    (["reward=dense", "reward.demo_weight=-2"], "reward.demo_weight=-2.0 must be a finite number >= 0"),
    (["reward=dense", "reward.novelty=pose"], "reward.novelty='pose' is not one of ['recon', 'demo']"),
    (["reward=dense", "reward.demo_tolerance=0"], "reward.demo_tolerance=0.0 must be a finite number > 0"),
    (["reward=distance", "reward.demo_weight=2"], "reward.demo_weight=2.0 is an option of the learned reward"),
    (["reward=sparse", "reward.gamma=3"], "reward.gamma=3.0 is the distance baseline's scale"),
    (["reward=dense", "reward.scale=0"], "reward.scale=0.0 must be a finite number > 0"),
    (["+diagnostic=oracle_lateral", "diagnostic.weight=-1"], "diagnostic oracle_lateral weight=-1.0 must be"),
    (["reward=distance", "+diagnostic=oracle_lateral"], "diagnostic oracle_lateral acts on the learned reward"),
    (["reward=dense", "+diagnostic=oracle_progress", "task=door"], "reads the lap joint's privileged state"),
    (["collector.reward_mode=later"], "collector.reward_mode='later' must be one of batched, step"),
    (["logger.progress_bar=sometimes"], "logger.progress_bar='sometimes' must be auto"),
    (["task=kitchen"], "task='kitchen' is not a task"),
    (["seed=10000"], "seed=10000 must be in [0, eval.seed_offset - 1)"),
    (["+optim.learning_rate=0.1"], "unknown config keys ['optim.learning_rate']"),
    (["+reward.demo_wieght=2"], "unknown config keys ['reward.demo_wieght']"),
]


@pytest.mark.parametrize(("overrides", "message"), BAD_VALUES, ids=[" ".join(o) for o, _ in BAD_VALUES])
def test_bad_values_fail(overrides, message):
    cfg = compose_config("preset=smoke", *overrides)
    with pytest.raises((ValueError, FileNotFoundError)) as error:
        recipe_module().validate(cfg)
    assert message in str(error.value) and "\n" not in str(error.value)


def test_good_configs_pass():
    for overrides in (
        ["reward=distance", "seed=3"],
        ["reward=dense"],
        ["reward=dense_paper"],
        ["reward=dense", "reward.demo_weight=0", "+diagnostic=oracle_progress"],
        ["+diagnostic=pose_error"],
        ["reward=env", "task=door"],
    ):
        reward, diagnostic = recipe_module().validate(compose_config("preset=smoke", *overrides))
        assert reward.name == ("pose_error" if "+diagnostic=pose_error" in overrides else overrides[0][7:])


def test_reward_dense_is_the_documented_method_and_dense_paper_eq_1_alone():
    dense, _ = recipe_module().validate(compose_config("reward=dense"))
    assert dense.model.endswith("docs/results/models/lap_joint_seated") and dense.demo_weight == 2.0
    assert dense.novelty_weight is None and dense.novelty == "recon"  # the checkpoint's default: 2
    paper, _ = recipe_module().validate(compose_config("reward=dense_paper"))
    assert paper.model.endswith("docs/results/models/lap_joint")  # the paper's demos, not our seated ones
    assert paper.novelty_weight == 0 and paper.demo_weight == 0


def test_smoke_distance_and_the_same_seed_gives_the_same_run(tmp_path):
    """Run b also evaluates the stochastic policy (eval.stochastic=true): its own columns, and the run unchanged."""
    runs = []
    for name, stochastic in (("a", "false"), ("b", "true")):
        result = run_recipe(
            "preset=smoke",
            "reward=distance",
            f"eval.stochastic={stochastic}",
            f"logger.runs_dir={tmp_path / name}",
            cwd=tmp_path,
        )
        assert result.returncode == 0, result.stderr[-3000:]
        run_dir = tmp_path / name / "smoke" / "lap_joint" / "distance" / "seed_0"
        _check_baseline_run(run_dir, "distance")
        metrics = run_dir / "metrics"
        runs.append(
            {
                f: [
                    {k: v for k, v in row.items() if not k.startswith("time") and k not in ("fps", "updates_per_s")}
                    for row in read_rows(metrics / f)
                ]
                for f in ("train.csv", "eval.csv")
            }
        )
    sampled = [{k: row.pop(k) for k in list(row) if k.endswith("_stochastic")} for row in runs[1]["eval.csv"]]
    assert runs[0] == runs[1]  # every loss, reward and evaluation number, row by row
    assert all(0.0 <= float(r["progress_gt_final_stochastic"]) <= 1.0 for r in sampled) and len(sampled) == 3
    # other actions than the deterministic policy's on the same episodes
    assert [r["return_stochastic"] for r in sampled] != [r["return"] for r in runs[1]["eval.csv"]]


def test_progress_bar_shows_fps_success_and_eta(tmp_path):
    args = ("preset=smoke", "reward=sparse", "collector.total_frames=200", "eval.every=100")
    args += (f"logger.runs_dir={tmp_path}",)
    result = run_recipe(*args, "logger.progress_bar=true", cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    last = result.stderr.replace("\r", "\n").strip().splitlines()[-1]
    # e.g. "sac: 100%|██████████| 200/200 [00:02<00:00, 88.1frame/s, success=0.00, fps=82]": elapsed<ETA, rate
    assert last.startswith("sac: 100%") and "200/200" in last and "<" in last and "frame/s" in last, last
    assert "success=" in last and "fps=" in last, last
    assert "[eval] env_steps=200 success_rate=" in result.stdout  # evaluation lines stay on stdout
    # auto (the default): no bar when stderr is not a terminal, as in a sweep's log files
    result = run_recipe(*args, "logger.experiment=auto", cwd=tmp_path)
    assert result.returncode == 0 and "frame/s" not in result.stderr


SCRIPT_BAD = [  # the script as users run it: exit 2, one line naming the key, nothing written
    (
        "reward.demo_weight=abc",
        "Value 'abc' of type 'str' could not be converted to Float (full_key: reward.demo_weight)",
    ),
    ("seed=abc", "could not be converted to Integer (full_key: seed)"),
    ("optim.learning_rate=0.1", "Key 'learning_rate' not in 'OptimConfig'"),
    ("reward=shaped", "the options are dense, dense_door, dense_paper, distance, env, sparse"),
    ("reward.demo_weight=-1", "is an option of the learned reward (kind=dense), not of kind='distance'"),
    ("device=cuda:0" if not __import__("torch").cuda.is_available() else "device=tpu", "device="),
    ("eval.episodes=0", "eval.episodes=0 must be >= 1"),  # was a traceback after the run folder was made
    ("optim.gamma=1.5", "optim.gamma=1.5 must be in [0, 1]"),
    ("checkpoint.every=0", "checkpoint.every=0 must be null or >= 1"),  # was read as null
]


@pytest.mark.parametrize(("override", "says"), SCRIPT_BAD, ids=[o for o, _ in SCRIPT_BAD])
def test_a_bad_value_is_one_line_and_exit_2(override, says, tmp_path):
    result = run_recipe("preset=smoke", override, f"logger.runs_dir={tmp_path}", cwd=tmp_path)
    lines = [line for line in result.stderr.splitlines() if line.strip() and not line.startswith("pybullet build")]
    assert result.returncode == 2 and len(lines) == 1 and says in lines[0], result.stderr[-2000:]
    assert lines[0].startswith("sac.py: error: ") and not list(tmp_path.iterdir())  # nothing written


def test_a_model_of_another_task_is_refused_before_the_run_folder_exists(tmp_path):
    """The reward is built before the run folder: a door model on the lap joint is one line, and Hydra's job folder
    is removed, so nothing is left under runs_dir."""
    door = Path(__file__).resolve().parents[2] / "docs" / "results" / "models" / "door"
    result = run_recipe(
        "preset=smoke", "reward=dense", f"reward.model={door}", f"logger.runs_dir={tmp_path}", cwd=tmp_path
    )
    lines = [line for line in result.stderr.splitlines() if line.strip() and "robosuite WARNING" not in line]
    assert result.returncode == 2 and lines == [
        f"sac.py: error: reward model {door} was trained on task 'door', not 'lap_joint'"
    ], lines
    assert not list(tmp_path.iterdir())


def test_smoke_vip_in_its_own_reward_form(tmp_path):
    """reward=vip: the committed VIP model's reward, -d(h(s'), h_g) + d(h(s), h_g), through the same recipe."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]  # the reward config's model path is the repository's
    result = run_recipe(
        "preset=smoke", "reward=vip", "eval.learned_return=true", f"logger.runs_dir={tmp_path}", cwd=root
    )
    assert result.returncode == 0, result.stderr[-3000:]
    run = tmp_path / "smoke" / "lap_joint" / "vip" / "seed_0"
    _check_run(run)
    config = yaml.safe_load((run / "config.yaml").read_text())
    assert config["reward"]["mode"] == "delta" and config["reward"]["model"].endswith("lap_joint_seated_vip")
    assert all(r["return"] != "nan" for r in read_rows(run / "metrics" / "eval.csv"))
