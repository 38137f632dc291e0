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
# modules whose examples all need a long run or a reader's files (each carries ``# doctest: +SKIP``)
ALL_SKIPPED = (
    "tvr_rl.evaluation.evaluate",
    "tvr_rl.rl.reevaluate",
    "tvr_rl.sampling",
    "tvr_rl.sampling.dataset",
    "tvr_rl.sampling.tvfs",
)


def _modules_with_examples() -> list[str]:
    """Module names whose source holds a ``>>>`` line (found without importing them)."""
    names = []
    for path in sorted(PACKAGE.rglob("*.py")):
        if ">>>" in path.read_text():
            parts = path.relative_to(ROOT).with_suffix("").parts
            names.append(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return names


MODULES = _modules_with_examples()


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
    # a module whose every example is +SKIP runs nothing: it must say so here, not pass silently
    assert result.attempted > 0 or name in ALL_SKIPPED, f"{name}: every example is skipped; add it to ALL_SKIPPED"
    assert not (result.attempted and name in ALL_SKIPPED), f"{name} runs examples now; take it out of ALL_SKIPPED"
