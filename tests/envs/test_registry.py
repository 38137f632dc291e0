"""The task registry: a real task registered under a new name gets make_env, the distance reward's gamma, TVFS's
action groups and the CLI from its entry; bad registrations fail with one line naming the value and the fix."""

from __future__ import annotations

import json
import math
import os
import re
import runpy
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import pytest
import torch
from torchrl.envs import TransformedEnv

from tvr_rl.cli import main
from tvr_rl.envs import TASK_MODULES_VAR, TASKS, SimEnv, make_env, register_task, task_info, task_options
from tvr_rl.envs.lap_joint import LapJointEnv, LapJointSim
from tvr_rl.rewards import make_reward_transform
from tvr_rl.sampling import default_action_groups, load_pairs
from tvr_rl.sampling.collect import resolve_start_method

NAME = "rotation_free_lap_joint"
DOCS_PAGE = Path(__file__).parents[2] / "docs" / "bring-your-own-env.md"


class RotationFreeLapJointSim(LapJointSim):
    """The lap joint under another name: TVFS perturbs only its translation (one group), rotation follows the demo."""

    task = NAME


class RotationFreeLapJointEnv(SimEnv):
    """The same simulation behind a SimEnv subclass of its own (its action size is known only once built)."""

    def __init__(self, *, camera: bool = False, seed: int | None = None):
        super().__init__(RotationFreeLapJointSim(camera=camera), seed=seed)


def _register(**overrides):
    options = {
        "distance_gamma": 4.0,
        "action_groups": [[0, 1, 2]],
        "gym_id": "tvr_rl_test/RotationFreeLapJoint-v0",
        "policies": "tvr_rl.demos.lap_joint_policies",
        **overrides,
    }
    return register_task(NAME, RotationFreeLapJointSim, **options)


def test_builtin_tasks_carry_their_facts():
    lap, door = TASKS["lap_joint"], TASKS["door"]
    assert (lap.distance_gamma, door.distance_gamma) == (10.0, 2.0)
    assert lap.action_groups == door.action_groups == ((0, 1, 2), (3, 4, 5))  # the door's gripper (6) in none
    assert lap.fork_safe and not door.fork_safe
    assert (lap.gym_id, door.gym_id) == ("tvr_rl/LapJoint-v0", "tvr_rl/Door-v0")
    assert default_action_groups("door", 7) == [[0, 1, 2], [3, 4, 5]]
    assert make_reward_transform("distance", task="door")[0].gamma == 2.0
    assert make_reward_transform("distance")[0].gamma == 10.0  # no task: the transform's own default
    with pytest.raises(TypeError):
        TASKS["mine"] = lap  # a read-only view: register_task is the only way in


def test_registered_task_gets_env_reward_groups_and_gym(task_registry):
    info = _register()
    assert task_info(NAME) is TASKS[NAME] is info and info.action_groups == ((0, 1, 2),)
    assert {"clearance", "camera", "horizon", "seed", "device"} <= set(task_options(NAME))

    env = make_env(NAME, camera=False, horizon=5, seed=0)
    assert type(env) is SimEnv and isinstance(env.sim, RotationFreeLapJointSim) and env.task == NAME
    reward = make_reward_transform("distance", task=NAME)
    assert reward[0].gamma == 4.0
    td = TransformedEnv(env, reward).rollout(3)
    distance = (td["next", "position"] - td["next", "goal_position"]).norm(dim=-1, keepdim=True)
    torch.testing.assert_close(td["next", "reward"], -4.0 * distance)
    env.close()

    assert default_action_groups(NAME, 6) == [[0, 1, 2]]
    assert resolve_start_method(NAME) == "spawn"  # fork_safe defaults to False
    gym_env = gym.make("tvr_rl_test/RotationFreeLapJoint-v0", camera=False)
    obs, _ = gym_env.reset(seed=0)
    assert gym_env.unwrapped.sim.task == NAME and obs["observation"].shape == (18,) and "position" not in obs
    gym_env.close()


def test_cli_demo_and_sample_take_a_registered_task(task_registry, tmp_path):
    """``tvr-rl demo`` and ``tvr-rl sample`` on it: the rotation (dims 3..5, in no group) is the demo's own."""
    _register()
    demos, data = tmp_path / "demos", tmp_path / "data"
    demo = ["demo", "--task", NAME, "--episodes", "1", "--no-camera", "--horizon", "30", "--out", str(demos), "--quiet"]
    assert main(demo) == 0
    assert json.loads((demos / "demo_0000" / "meta.json").read_text())["task"] == NAME
    sample = [
        "sample",
        "--demos",
        str(demos),
        "--out",
        str(data),
        "--interval",
        "10",
        "--branches",
        "2",
        "--steps",
        "4",
    ]
    assert main([*sample, "--task", NAME, "--quiet"]) == 0
    config = json.loads((data / "config.json").read_text())
    assert config["task"] == NAME and config["action_groups"] == [[0, 1, 2]]
    pairs = load_pairs(data)
    branch = pairs[~pairs["is_demo"].squeeze(-1)]
    assert branch.shape[0] == 3 * 2 * 4
    assert torch.equal(branch["action"][:, 3:], branch["demo_action"][:, 3:])
    assert not torch.equal(branch["action"][:, :3], branch["demo_action"][:, :3])


def test_task_modules_variable_registers_for_the_cli(tmp_path):
    """A module named in TVR_RL_TASK_MODULES registers its task in any process: ``tvr-rl`` lists it."""
    (tmp_path / "my_tasks.py").write_text(
        "from tvr_rl.envs import register_task\n"
        "register_task('my_lap_joint', 'tvr_rl.envs.lap_joint:LapJointEnv', distance_gamma=3.0)\n"
    )
    path = os.pathsep.join(filter(None, [str(tmp_path), os.environ.get("PYTHONPATH")]))
    env = {**os.environ, "PYTHONPATH": path, TASK_MODULES_VAR: "my_tasks"}
    out = subprocess.run(
        [sys.executable, "-m", "tvr_rl.cli", "demo", "--help"], env=env, capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    assert "my_lap_joint" in out.stdout and "lap_joint" in out.stdout


@pytest.mark.parametrize(
    ("name", "env", "options", "match"),
    [
        (
            "lap_joint",
            LapJointEnv,
            {"distance_gamma": 5.0},
            r"task 'lap_joint' is already registered .*choose another name",
        ),
        ("my task", LapJointEnv, {}, r"task name must be letters, digits, '_' or '-', got 'my task'"),
        (NAME, RotationFreeLapJointSim, {"distance_gamma": 0}, r"distance_gamma of task .* > 0, got 0; pass about 1 /"),
        (NAME, RotationFreeLapJointSim, {"distance_gamma": -1.0}, r"> 0, got -1.0"),
        (NAME, RotationFreeLapJointSim, {"distance_gamma": math.nan}, r"> 0, got nan"),
        (NAME, RotationFreeLapJointSim, {"distance_gamma": "10"}, r"> 0, got '10'"),
        (
            NAME,
            RotationFreeLapJointSim,
            {"action_groups": [[0, 1], [1, 2]]},
            r"overlap: \[\[0, 1\], \[1, 2\]\]; list each",
        ),
        (
            NAME,
            RotationFreeLapJointSim,
            {"action_groups": [[0, 1, 2], [6]]},
            r"dimensions \[6\] of its 6-D action; use dimensions 0..5",
        ),
        (NAME, RotationFreeLapJointSim, {"action_groups": [[0], []]}, r"non-empty lists of dimensions >= 0"),
        (NAME, RotationFreeLapJointSim, {"action_groups": [[-1]]}, r"non-empty lists of dimensions >= 0"),
        (
            NAME,
            RotationFreeLapJointSim,
            {"action_groups": [0, 1, 2]},
            r"must be lists of action dimensions, got \[0, 1, 2\]",
        ),
        (NAME, RotationFreeLapJointSim, {"action_groups": [[0.5]]}, r"non-empty lists of dimensions"),
        (NAME, LapJointSim, {}, r"LapJointSim.task is 'lap_joint' but it is registered as .*; set task = "),
        (NAME, dict, {}, r"must be a SimEnv or TaskSim subclass or 'module:Class', got <class 'dict'>"),
        (NAME, "not a path", {}, r"must be 'module:Class' or a class, got 'not a path'"),
        (
            NAME,
            RotationFreeLapJointSim,
            {"gym_id": "tvr_rl/LapJoint-v0"},
            r"gym_id 'tvr_rl/LapJoint-v0' .* is task 'lap_joint'",
        ),
        (NAME, RotationFreeLapJointSim, {"policies": "no such module"}, r"policies of task .* must be a module name"),
    ],
)
def test_bad_registrations_fail_in_one_line(task_registry, name, env, options, match):
    before = dict(TASKS)
    with pytest.raises(ValueError, match=match) as err:
        register_task(name, env, **options)
    assert "\n" not in str(err.value)
    assert dict(TASKS) == before  # nothing half-registered


def test_mismatches_found_when_the_class_is_built(task_registry):
    """A path is imported on first use: its class's task name and action size are checked then."""
    register_task("renamed_lap_joint", "tvr_rl.envs.lap_joint:LapJointEnv")
    with pytest.raises(ValueError, match=r"simulation says task 'lap_joint'; set task = 'renamed_lap_joint'"):
        make_env("renamed_lap_joint", camera=False)
    register_task(NAME, RotationFreeLapJointEnv, action_groups=[[0, 1, 2], [6]])
    with pytest.raises(ValueError, match=r"dimensions \[6\] of its 6-D action; use dimensions 0..5"):
        make_env(NAME)
    register_task("missing_module", "tests_registry_missing.module:Sim")
    with pytest.raises(ModuleNotFoundError):
        make_env("missing_module")
    with pytest.raises(ValueError, match=r"unknown task 'nope'; valid tasks: .*lap_joint.*register_task"):
        make_env("nope")


def test_registering_the_same_entry_again_is_a_no_op(task_registry):
    assert _register() == _register()
    assert list(TASKS).count(NAME) == 1


def test_the_docs_worked_example_runs(task_registry, tmp_path, monkeypatch, capsys):
    """docs/bring-your-own-env.md: its slide.py and run.py, as written there (a TaskSim from scratch)."""
    blocks = {
        m.group(1): m.group(0)
        for m in re.finditer(r"(?<=```python\n)# (\w+\.py)\n.*?(?=```)", DOCS_PAGE.read_text(), re.S)
    }
    assert set(blocks) == {"slide.py", "run.py"}
    for name, code in blocks.items():
        (tmp_path / name).write_text(code)
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    try:
        runpy.run_path(str(tmp_path / "run.py"), run_name="__main__")
    finally:
        sys.modules.pop(
            "slide", None
        )  # the task_registry fixture drops its task: a later import must register it again
    printed = capsys.readouterr().out
    assert "pairs, (" in printed and "distance reward:" in printed
    assert TASKS["slide"].distance_gamma == 10.0 and TASKS["slide"].fork_safe
    assert json.loads((tmp_path / "data" / "slide" / "config.json").read_text())["action_groups"] == [[0, 1, 2]]
