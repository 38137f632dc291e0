"""The docstring examples of ``tvr_rl`` run: every module with an ``Examples:`` block is a doctest.

The same as ``python -m pytest --doctest-modules tvr_rl``, but inside the README's test command (so CI runs it),
from the repository root (examples may read the committed model under ``docs/results/models/``), with the
door's modules skipped like the door's tests where the ``[door]`` extra is not installed. Examples that need a
long run or files a reader does not have carry ``# doctest: +SKIP``.
"""

from __future__ import annotations

import doctest
import importlib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "tvr_rl"
DOOR_MODULES = ("tvr_rl.envs.door", "tvr_rl.demos.door_policies", "tvr_rl.demos.robosuite_hdf5")


def _modules_with_examples() -> list[str]:
    """Module names whose source holds a ``>>>`` line (found without importing them)."""
    names = []
    for path in sorted(PACKAGE.rglob("*.py")):
        if ">>>" in path.read_text():
            parts = path.relative_to(ROOT).with_suffix("").parts
            names.append(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return names


MODULES = _modules_with_examples()


@pytest.fixture
def task_registry():
    """A task an example registers (``register_task``'s) is gone afterwards, gymnasium ids included."""
    import gymnasium as gym

    from tvr_rl import envs

    tasks, gym_ids = dict(envs._TASKS), set(gym.registry)
    yield
    envs._TASKS.clear()
    envs._TASKS.update(tasks)
    for gym_id in set(gym.registry) - gym_ids:
        del gym.registry[gym_id]


def test_the_examples_are_found():
    assert {"tvr_rl.envs", "tvr_rl.sampling.cone", "tvr_rl.rewards.transforms"} <= set(MODULES)


@pytest.mark.parametrize(
    "name", [pytest.param(name, marks=pytest.mark.door) if name in DOOR_MODULES else name for name in MODULES]
)
def test_docstring_examples_run(name, monkeypatch, task_registry):
    monkeypatch.chdir(ROOT)
    module = importlib.import_module(name)
    tests = doctest.DocTestFinder().find(module, name)
    report: list[str] = []
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    for test in tests:
        if test.examples:
            runner.run(test, out=report.append)
    result = runner.summarize(verbose=False)
    assert result.failed == 0, "".join(report)
