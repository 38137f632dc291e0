"""docs/reference/config.md is what tvr_rl.rl.config_reference generates from the config's dataclasses, and the
reward-options page names every reward option."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
import typing
from pathlib import Path

import pytest

from tvr_rl.rewards import RewardSpec
from tvr_rl.rl.config import SACConfig
from tvr_rl.rl.config_reference import _field_docs, _table, config_reference, reference_pages

ROOT = Path(__file__).resolve().parents[2]


def _leaf_keys(schema: type, prefix: str = "") -> list[str]:
    keys = []
    for name, hint in typing.get_type_hints(schema).items():
        inner = next((a for a in (hint, *typing.get_args(hint)) if dataclasses.is_dataclass(a)), None)
        keys += _leaf_keys(inner, f"{prefix}{name}.") if inner else [f"{prefix}{name}"]
    return keys


def test_the_committed_config_reference_is_the_generated_one():
    for rel, text in reference_pages(ROOT / "recipes" / "sac").items():
        assert (ROOT / rel).read_text() == text, (
            f"{rel} is out of date: run python tools/config_reference.py, commit it"
        )


def test_every_config_key_has_a_row_with_its_default():
    page = config_reference(ROOT / "recipes" / "sac")
    keys = _leaf_keys(SACConfig)
    assert {"optim.lr", "logger.wandb.mode", "reward.demo_weight", "diagnostic.weight"} <= set(keys)
    for key in keys:
        if key.startswith("reward.views."):
            continue  # a view's fields: one sentence below the reward's table, the same names as the main view's
        assert f"| `{key}` |" in page, key
    assert "| `optim.lr` | float | `0.0003` | Adam learning rate" in page
    assert "| `eval.every` | int | `10000` |" in page
    assert "| `reward.weights` | list[float] \\| None | `null` |" in page


def test_the_check_script_agrees_with_the_test():
    result = subprocess.run(
        [sys.executable, "tools/config_reference.py", "--check"], cwd=ROOT, capture_output=True, text=True
    )
    assert result.returncode == 0, result.stderr


def test_a_key_without_a_meaning_is_refused_naming_it():
    @dataclasses.dataclass
    class Section:
        """Attributes:
        documented: a meaning.
        """

        documented: int = 1
        forgotten: int = 2

    with pytest.raises(ValueError, match="Section.forgotten has no meaning: document it in Section's docstring"):
        _table(Section, "section.")


def test_docstring_entries_may_name_several_fields_and_continue_on_deeper_lines():
    @dataclasses.dataclass
    class Section:
        """A section.

        Args:
            a, b: shared meaning,
                continued here.
            c: its own (``code`` and :class:`~x.Y`).

        Examples:
            >>> 1
        """

        a: int = 0
        b: int = 0
        c: str | None = None

    assert _field_docs(Section) == {"a": "shared meaning, continued here.", "b": "shared meaning, continued here.",
                                    "c": "its own (``code`` and :class:`~x.Y`)."}  # fmt: skip
    assert _table(Section, "s.")[-1] == "| `s.c` | str \\| None | `null` | its own (`code` and `Y`). |"


def test_the_reward_options_page_marks_every_reward_option():
    page = (ROOT / "docs" / "reference" / "reward-options.md").read_text()
    rows = [line for line in page.splitlines() if line.startswith("| `")]
    for f in dataclasses.fields(RewardSpec):
        assert any(row.startswith((f"| `{f.name}`", f"| `{f.name}=")) for row in rows), f.name
    for row in rows:
        assert any(mark in row for mark in ("| paper", "| ours", "| a baseline", "| baseline", "| — |")), row
