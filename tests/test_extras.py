"""The core install serves the lap joint; a feature of a missing extra is a one-line error naming its pip install."""

from __future__ import annotations

import importlib
import subprocess
import sys
from pathlib import Path

import pytest

from tvr_rl.cli import main
from tvr_rl.extras import MissingExtraError

ROOT = Path(__file__).parents[1]


def _uninstall(monkeypatch, *modules: str, reimport: tuple[str, ...] = ()) -> None:
    """Make ``modules`` look uninstalled (``import`` raises ModuleNotFoundError) and drop ``reimport`` from the
    module cache so that the next import runs their top level again; both are put back after the test."""
    for name in modules:
        monkeypatch.setitem(sys.modules, name, None)
    for name in reimport:
        monkeypatch.delitem(sys.modules, name, raising=False)


def test_the_core_dependencies_hold_nothing_of_the_door_or_the_mirrors():
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    core = " ".join(project["dependencies"])
    for name in ("robosuite", "mujoco", "h5py", "wandb", "tensorboard", "ray"):
        assert name not in core
    extras = project["optional-dependencies"]
    assert {"dev", "door", "wandb", "tensorboard", "ray", "sweeps"} <= set(extras)
    assert [d.split("=")[0].split(">")[0].split("<")[0] for d in extras["door"]] == ["robosuite", "mujoco", "h5py"]


@pytest.mark.parametrize(
    ("module", "missing"),
    [("tvr_rl.envs.door", "robosuite"), ("tvr_rl.envs.door_state", "mujoco"), ("tvr_rl.demos.robosuite_hdf5", "h5py")],
)
def test_door_code_without_its_simulator_is_a_one_line_error(monkeypatch, module, missing):
    _uninstall(monkeypatch, missing, reimport=(module,))
    # ``missing`` when the rest of the extra is installed, else the first of it the module imports.
    with pytest.raises(
        MissingExtraError, match=r'needs (robosuite|mujoco|h5py), which is not installed; pip install -e "\.\[door\]"$'
    ):
        importlib.import_module(module)


def test_the_door_task_without_robosuite_is_a_one_line_cli_error(monkeypatch, tmp_path, capsys):
    _uninstall(monkeypatch, "robosuite", reimport=("tvr_rl.envs.door",))
    assert main(["demo", "--task", "door", "--episodes", "1", "--out", str(tmp_path / "demos"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "the door task (tvr_rl.envs.door) needs " in err and err.endswith(
        ', which is not installed; pip install -e ".[door]"'
    )
    assert "\n" not in err


def test_the_lap_joint_imports_nothing_of_the_door():
    """In a fresh process (this one may have imported the door already): a lap-joint rollout, with the door's
    packages made unimportable, loads none of them nor tvr_rl's door modules."""
    code = """
import sys
for name in ("robosuite", "mujoco", "h5py", "wandb"):
    sys.modules[name] = None  # an import of any of them fails
from tvr_rl.envs import make_env
env = make_env("lap_joint", camera=False)
assert env.rollout(2)["observation"].shape[0] == 2
env.close()
loaded = sorted(m for m in sys.modules if m.startswith(("tvr_rl.envs.door", "tvr_rl.demos.door", "tvr_rl.demos.robosuite")))
print("door modules:", loaded)
"""
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "door modules: []" in done.stdout, done.stdout


def test_the_readme_test_command_is_what_ci_runs():
    """.ci/run runs the README's test command (it says to keep the two in step), extras included."""
    readme = [line for line in (ROOT / "README.md").read_text().splitlines() if line.endswith("python -m pytest -q")]
    ci = [line for line in (ROOT / ".ci" / "run").read_text().splitlines() if line.endswith("python -m pytest -q")]
    assert len(readme) == len(ci) == 1
    assert ci[0].replace("python -m pip install -q", "pip install") == readme[0]
    assert '".[dev,door,' in readme[0]  # the door's tests run in CI
