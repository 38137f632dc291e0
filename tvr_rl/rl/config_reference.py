"""The SAC recipe's config reference, ``docs/reference/config.md``, generated from :mod:`tvr_rl.rl.config`.

:func:`config_reference` reads each key's type and default from the dataclasses (:class:`~tvr_rl.rl.config.SACConfig`
and its sections, :class:`~tvr_rl.rewards.RewardSpec`, :class:`~tvr_rl.diagnostics.DiagnosticSpec`) and its meaning
from their docstrings' ``Attributes:`` / ``Args:``, so the page says what the code declares.
``python tools/config_reference.py`` writes the page; ``tests/rl/test_config_reference.py`` fails when it is stale.
"""

from __future__ import annotations

import dataclasses
import inspect
import os
import re
import sys
import typing
from pathlib import Path
from typing import Any

from tvr_rl.diagnostics import DiagnosticSpec
from tvr_rl.rewards import RewardSpec
from tvr_rl.rewards.spec import LEARNED_FIELDS
from tvr_rl.rl.config import SACConfig

REFERENCE_PAGE = "docs/reference/config.md"
"""Where :func:`config_reference` is committed (``python tools/config_reference.py`` writes it)."""
GROUPS_PAGE = "docs/reference/config-groups.md"
"""Where :func:`config_groups_reference` is committed (the same script writes it)."""


def _field_docs(cls: type) -> dict[str, str]:
    """The meaning of each field a dataclass's docstring lists under ``Attributes:`` or ``Args:`` (one entry may
    name several fields, ``a, b: ...``; deeper-indented lines continue an entry)."""
    lines = inspect.cleandoc(cls.__doc__ or "").splitlines()
    start = next((i for i, line in enumerate(lines) if re.search(r"\b(Attributes|Args):$", line)), None)
    if start is None:
        return {}
    docs: dict[str, str] = {}
    names: list[str] = []
    base = None
    for line in lines[start + 1 :]:
        if not line.strip():
            break
        indent = len(line) - len(line.lstrip())
        entry = re.match(r"\s*([A-Za-z_][\w]*(?:, [A-Za-z_][\w]*)*): (.*)", line)
        if entry and (base is None or indent == base):
            base = indent
            names = entry.group(1).split(", ")
            for name in names:
                docs[name] = entry.group(2)
        elif base is not None and indent > base:
            for name in names:
                docs[name] += " " + line.strip()
        else:
            break
    return docs


def _markdown(text: str, namespace: dict[str, Any]) -> str:
    """A docstring's reST as Markdown for a table cell: roles to code, ``:data:`` tuples to their values."""

    def data(match: re.Match) -> str:
        value = namespace.get(match.group(1).lstrip("~").split(".")[-1])
        if isinstance(value, tuple):
            return "one of " + ", ".join(f"`{v}`" for v in value)
        return f"`{match.group(1).lstrip('~').split('.')[-1]}`"

    text = re.sub(r":data:`([^`]+)`", data, text)
    # reST's `~a.b.C` shows C only
    text = re.sub(
        r":(?:class|func|meth|attr|mod):`(~?)([^`]+)`", lambda m: f"`{m[2].split('.')[-1] if m[1] else m[2]}`", text
    )
    text = re.sub(r"``([^`]+)``", r"`\1`", text)
    # outside code spans: "<name>" is not an HTML tag, "|" not a column
    parts = re.split(r"(`[^`]*`)", text)
    parts = [part if part.startswith("`") else part.replace("<", "&lt;").replace(">", "&gt;") for part in parts]
    return "".join(parts).replace("|", "\\|").strip()


def _sentence(text: str) -> str:
    """A docstring entry as a sentence of the page: Markdown, capitalised."""
    text = _markdown(text, {})
    return text[0].upper() + text[1:]


def _first_sentence(text: str) -> str:
    return re.split(r"(?<!\bSec)(?<!e\.g)(?<!i\.e)\.\s+(?=[A-Z])", text, maxsplit=1)[0].rstrip(".") + "."


def _type_name(hint: Any) -> str:
    name = "any" if hint is Any else getattr(hint, "__name__", None) if isinstance(hint, type) else None
    return name or re.sub(r"(?:[A-Za-z_]\w*\.)+(\w+)", r"\1", str(hint)).replace("typing.Any", "any")


def _value(value: Any) -> str:
    if value is None or isinstance(value, bool):
        return {None: "null", True: "true", False: "false"}[value]
    if isinstance(value, list):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    return f"{value}" if value != "" else '""'


def _table(cls: type, prefix: str, docs: dict[str, str] | None = None, sections: bool = True) -> list[str]:
    """One row per field of ``cls``: key, type, default, meaning (the class that declares a field documents it);
    ``sections=False`` leaves out the fields that are sections with a heading of their own."""
    hints = typing.get_type_hints(cls)
    own = [f for f in dataclasses.fields(cls) if f.name in cls.__dict__.get("__annotations__", {})]
    inherited = [f for f in dataclasses.fields(cls) if f not in own]
    rows = ["| key | type | default | meaning |", "|---|---|---|---|"]
    for f in own + inherited:
        owner = next(c for c in cls.__mro__ if f.name in c.__dict__.get("__annotations__", {}))
        meaning = (docs or {}).get(f.name) or _field_docs(owner).get(f.name)
        if not meaning:
            raise ValueError(f"{owner.__name__}.{f.name} has no meaning: document it in {owner.__name__}'s docstring")
        section = [a for a in (hints[f.name], *typing.get_args(hints[f.name])) if dataclasses.is_dataclass(a)]
        if section and not sections and f.default_factory is not dataclasses.MISSING:
            continue  # a section of its own, under its own heading
        if section:
            anchor = f"{prefix}{f.name}".replace(".", "")
            default = f"[below](#{anchor})" if f.default is not None else "`null`"
        elif f.default is not dataclasses.MISSING:
            default = f"`{_value(f.default)}`"
        elif f.default_factory is not dataclasses.MISSING:
            default = f"`{_value(f.default_factory())}`"
        else:
            default = "required"
        namespace = vars(sys.modules[owner.__module__])
        type_name = _type_name(hints[f.name]).replace("|", "\\|")
        rule = f.metadata.get("allowed")
        meaning = _markdown(meaning, namespace) + (f" Allowed: {_markdown(rule.describe(), {})}." if rule else "")
        rows.append(f"| `{prefix}{f.name}` | {type_name} | {default} | {meaning} |")
    return rows


def _groups(recipes: Path) -> list[str]:
    """Each config group's files with what they set (a diagnostic's opening comment too); the presets side by side."""
    import yaml

    def read(path: Path) -> tuple[str, dict]:
        text = path.read_text()
        comment = " ".join(
            line.lstrip("# ").strip() for line in text.splitlines() if line.startswith("#") and "@package" not in line
        )
        return _markdown(_first_sentence(comment), {}), yaml.safe_load(text) or {}

    out: list[str] = []
    for group, what, about in (
        ("reward", "reward=<name>", "[Reward options](reward-options.md) says what each is, the paper's or ours."),
        ("diagnostic", "+diagnostic=<name>", "Lap joint only; privileged state, never part of a method."),
    ):
        described = group == "diagnostic"
        out += ["", f"### `{what}`", "", about, ""]
        out += ["| name | what it is | sets |", "|---|---|---|"] if described else ["| name | sets |", "|---|---|"]
        for path in sorted((recipes / group).glob("*.yaml")):
            comment, values = read(path)
            if isinstance(values.get(group), dict):  # a `@package _global_` file: its keys from the top
                flat = {k: v for k, v in _flatten(values).items() if k != f"{group}.name"}
            else:
                flat = _flatten({k: v for k, v in values.items() if k != "name"})
            sets = ", ".join(f"`{k}={_value(v)}`" for k, v in flat.items()).replace("|", "\\|") or "—"
            out.append(f"| `{path.stem}` | {comment} | {sets} |" if described else f"| `{path.stem}` | {sets} |")
    presets = {path.stem: read(path)[1] for path in sorted((recipes / "preset").glob("*.yaml"))}
    flat = {name: _flatten({k: v for k, v in values.items() if k != "preset"}) for name, values in presets.items()}
    order = [f.name for f in dataclasses.fields(SACConfig)]
    keys = sorted(
        dict.fromkeys(key for values in flat.values() for key in values), key=lambda k: order.index(k.split(".")[0])
    )
    out += ["", "### `preset=<name>`", "", "What each preset sets (a blank: the schema's default):", ""]
    out += ["| key | " + " | ".join(f"`{name}`" for name in presets) + " |", "|---" * (len(presets) + 1) + "|"]
    for key in keys:
        cells = [f"`{_value(flat[name][key])}`" if key in flat[name] else "" for name in presets]
        out.append(f"| `{key}` | " + " | ".join(cells) + " |")
    return out


def _flatten(values: dict, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in values.items():
        if isinstance(value, dict) and not (prefix == "" and key == "views"):
            out.update(_flatten(value, f"{prefix}{key}."))
        elif isinstance(value, list) and value and isinstance(value[0], dict):
            out[f"{prefix}{key}"] = (
                "[" + ", ".join("{" + ", ".join(f"{k}: {v}" for k, v in item.items()) + "}" for item in value) + "]"
            )
        else:
            out[f"{prefix}{key}"] = value
    return out


def reference_pages(recipes: str | os.PathLike | None = None) -> dict[str, str]:
    """Every generated page, ``{path in the repository: text}``: :data:`REFERENCE_PAGE` and :data:`GROUPS_PAGE`."""
    return {REFERENCE_PAGE: config_reference(), GROUPS_PAGE: config_groups_reference(recipes)}


def config_groups_reference(recipes: str | os.PathLike | None = None) -> str:
    """The config groups of ``recipes/sac`` (``recipes``): what each reward, diagnostic and preset file sets."""
    recipes = Path(recipes) if recipes is not None else Path(__file__).resolve().parents[2] / "recipes" / "sac"
    lines = [
        "<!-- Generated from recipes/sac/ by `python tools/config_reference.py`: do not edit by hand. -->",
        "# Config groups",
        "",
        "The files of `recipes/sac/<group>/`, and the keys each sets ([the keys](config.md)).",
        *_groups(recipes),
    ]
    return "\n".join(lines) + "\n"


def config_reference(recipes: str | os.PathLike | None = None) -> str:
    """The SAC recipe's config reference (``docs/reference/config.md``): a table per section of :class:`SACConfig`
    (key, type, default, meaning, read from the docstrings), the reward's and the diagnostic's fields. ``recipes``
    is not read (the groups are :func:`config_groups_reference`).

    Examples:
        >>> page = config_reference()
        >>> "| `optim.lr` | float | `0.0003` |" in page
        True
    """
    about = _field_docs(SACConfig)
    lines = [
        "<!-- Generated from tvr_rl/rl/config.py by `python tools/config_reference.py`: do not edit by hand. -->",
        "# Config reference",
        "",
        "The SAC recipe (`recipes/sac/sac.py`) reads one typed config, `SACConfig`. Set a key on the command line:",
        "`optim.lr=1e-4`, `reward.mode=delta`, `env.num_envs=4`. An unknown key or a value of the wrong type stops",
        "the run before it starts. Precedence: the schema, then the reward group, then the preset, then the command",
        'line. A `null` default means "unset": the meaning says what is used then.',
        "",
        "## Top level",
        "",
        *_table(SACConfig, "", sections=False),
        "",
        "## `reward`",
        "",
        _sentence(about["reward"]),
        "`reward=<name>` picks a [group](config-groups.md); `reward.<field>=...` changes one field. Options of `kind=dense` are",
        "refused on the other kinds. [Reward options](reward-options.md) marks which options are the paper's.",
        "",
        *_table(RewardSpec, "reward."),
        "",
        "## `reward.views`",
        "",
        "Each item of `reward.views` is one more learned view (`ViewSpec`), another camera's model and its discounts:",
        ", ".join(f"`{name}`" for name in LEARNED_FIELDS) + ", each as above.",
        "Example: `reward.views=[{model: docs/results/models/door_masked, novelty_weight: 0}]`.",
        "",
        "## `diagnostic`",
        "",
        "Not a method: privileged simulator state of the lap joint. Added with `+diagnostic=<name>`.",
        "",
        *_table(DiagnosticSpec, "diagnostic."),
    ]
    for f in dataclasses.fields(SACConfig):
        if f.name in ("reward", "diagnostic") or not dataclasses.is_dataclass(f.default_factory):
            continue
        lines += ["", f"## `{f.name}`", "", _sentence(about[f.name]), "", *_table(f.default_factory, f"{f.name}.")]
        for sub in dataclasses.fields(f.default_factory):
            if dataclasses.is_dataclass(sub.default_factory):
                lines += ["", f"## `{f.name}.{sub.name}`", "", *_table(sub.default_factory, f"{f.name}.{sub.name}.")]
    return "\n".join(lines) + "\n"
