"""The docs check: everything README.md, CONTRIBUTING.md and the docs cite exists, and no page reads as a log.

For every page (README.md, CONTRIBUTING.md, ``docs/**/*.md`` except ``docs/notes/``, the record of how results were
reached, and ``docs/results/*/runs/``, run data), one test per check, so that a failure names the page and each
line it lists is ``page:line: what is cited: why it fails``:

- **commands**: every ``tvr-rl <verb>`` and each ``--flag`` given with it is a verb / an option of that verb in
  ``tvr_rl/cli.py``'s parser (read in-process, no subprocess); every ``python <script>`` exists, each ``--flag``
  given to a repository script is a string in that script's source, and each override of
  ``python recipes/sac/sac.py`` (and each override written alone in inline code, ``collector.backend=ray``)
  names a key of ``SACConfig`` (``tvr_rl/rl/config.py``; ``reward.<field>``: ``RewardSpec``,
  ``diagnostic.<field>``: ``DiagnosticSpec``) or an option of a config group (``recipes/sac/<group>/*.yaml``,
  ``hydra/launcher=...``); every ``pip install -e ".[extra]"`` names an extra of ``pyproject.toml``.
- **paths**: every repository path in inline code, a code block or a link (``tvr_rl/...``, ``tests/...``,
  ``docs/...``, ``recipes/...``, ``benchmarks/...``, ``tools/...``, ``.ci/...``; a link relative to its page)
  exists, and a ``#anchor`` after a page names one of that page's headings (README.md and CONTRIBUTING.md too,
  and anchors written in inline code, which ``mkdocs build --strict`` does not see).
- **tests**: every test id (``tests/x.py::test_name``, a bare ``test_name`` or ``test_x.py``) exists.
- **names**: every dotted ``tvr_rl.x.y`` (mkdocstrings' ``::: tvr_rl.x`` included) and every name imported
  ``from tvr_rl.x import y`` resolves: looked up in tvr_rl's sources as ``import`` would find it, and imported
  where the sources cannot tell (see ``static_problem``).
- **log**: no heading (or bold lead-in) is a dated or ordinal log entry, and the word "session" appears nowhere.

The checks read Markdown the way a reader does: a citation is in inline code, a fenced code block or a link;
prose is not parsed. Each exemption is commented where it is made. A citation that is wrong on purpose (an
example of what an error message refuses) is exempted in its page with ``<!-- docs-check: ignore TEXT -->``, TEXT
a piece of the failure line.

Run it alone with ``python -m pytest -q -n 0 tests/test_docs_check.py`` (a few seconds; no simulator, no
subprocess).
"""

from __future__ import annotations

import ast
import dataclasses
import functools
import importlib
import re
import shlex
import unicodedata
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"


def _pages() -> list[str]:
    pages = ["README.md", "CONTRIBUTING.md"]
    for path in sorted(DOCS.rglob("*.md")):
        rel = path.relative_to(ROOT).as_posix()
        # docs/notes/ is the record (measurement logs, history), outside the site's nav: it may be a log and may
        # cite what has changed since. docs/results/<page>/runs/ holds run data, not pages (mkdocs.yml excludes it).
        if rel.startswith("docs/notes/") or re.match(r"docs/results/[^/]+/runs/", rel):
            continue
        pages.append(rel)
    return [p for p in pages if (ROOT / p).is_file()]


PAGES = _pages()

# ---------------------------------------------------------------------------------------------------------------
# Reading a page: fenced code blocks, inline code spans, links, headings, each with its line number.
# ---------------------------------------------------------------------------------------------------------------

FENCE = re.compile(r"^(\s*)(`{3,}|~{3,})\s*([\w+-]*)")


@dataclasses.dataclass
class Page:
    path: str
    text: str
    prose: str  # the text with every fenced block blanked (line numbers kept)
    blocks: list[tuple[int, str, str]]  # (first line, language, code)
    spans: list[tuple[int, str]]  # inline code: (line, code)
    links: list[tuple[int, str]]  # (line, target)


@functools.cache
def read_page(path: str) -> Page:
    text = (ROOT / path).read_text(encoding="utf-8")
    return parse_page(path, text)


def parse_page(path: str, text: str) -> Page:
    lines = text.split("\n")
    prose_lines, blocks = [], []
    fence, lang, start, code = None, "", 0, []
    for number, line in enumerate(lines, 1):
        if fence is None:
            match = FENCE.match(line)
            if match:
                fence, lang, start, code = match.group(2), match.group(3).lower(), number + 1, []
                prose_lines.append("")
            else:
                prose_lines.append(line)
        else:
            if line.strip().startswith(fence[0] * len(fence)) and not line.strip().strip(fence[0]):
                blocks.append((start, lang, "\n".join(code)))
                fence = None
            else:
                code.append(line)
            prose_lines.append("")
    prose = "\n".join(prose_lines)
    # HTML comments are not shown, so they cite nothing (blanked with their line breaks kept).
    prose = re.sub(r"<!--.*?-->", lambda m: re.sub(r"[^\n]", " ", m.group(0)), prose, flags=re.S)

    def line_of(offset: int) -> int:
        return prose.count("\n", 0, offset) + 1

    spans = []
    # An inline code span may wrap to the next line of its paragraph, never past a blank line.
    for match in re.finditer(r"(?<!`)(`+)(?!`)((?:(?!\n\s*\n).)+?)(?<!`)\1(?!`)", prose, flags=re.S):
        spans.append((line_of(match.start()), " ".join(match.group(2).split())))
    no_code = re.sub(
        r"(?<!`)(`+)(?!`)((?:(?!\n\s*\n).)+?)(?<!`)\1(?!`)",
        lambda m: re.sub(r"[^\n]", " ", m.group(0)),
        prose,
        flags=re.S,
    )
    links = []
    for match in re.finditer(r"\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)", no_code):
        links.append((line_of(match.start()), match.group(1)))
    for match in re.finditer(r"^[ \t]{0,3}\[[^\]]+\]:[ \t]+(\S+)", no_code, flags=re.M):  # reference-style links
        links.append((line_of(match.start()), match.group(1)))
    for match in re.finditer(r"<(?:img|a)\b[^>]*\b(?:src|href)=\"([^\"]+)\"", no_code):
        links.append((line_of(match.start()), match.group(1)))
    return Page(path, text, prose, blocks, spans, links)


def code_lines(page: Page) -> list[tuple[int, str, str]]:
    """Every cited line of code: (line, kind, text) for each inline span (kind "span") and each line of a fenced
    block (kind = the block's language), a shell line continued with a backslash joined to the next."""
    out = [(line, "span", code) for line, code in page.spans]
    for start, lang, code in page.blocks:
        pending, first = "", start
        for offset, text in enumerate(code.split("\n")):
            if not pending:
                first = start + offset
            if text.rstrip().endswith("\\") and lang not in ("python", "py"):
                pending += text.rstrip()[:-1] + " "
                continue
            out.append((first, lang or "text", pending + text))
            pending = ""
        if pending:
            out.append((first, lang or "text", pending))
    return out


# ---------------------------------------------------------------------------------------------------------------
# What exists: the CLI's parser, the SAC config, the config groups, the tests, the extras.
# ---------------------------------------------------------------------------------------------------------------


@functools.cache
def cli_options() -> dict[str, set[str]]:
    """{verb: its option strings}, and "" for the top level, read from tvr_rl/cli.py's own parser (in-process;
    building it imports no torch: the registries behind its choices are read when argparse needs them)."""
    import argparse

    from tvr_rl.cli import build_parser

    parser = build_parser()
    out = {"": {s for a in parser._actions for s in a.option_strings}}
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for verb, sub in action.choices.items():
                out[verb] = {s for a in sub._actions for s in a.option_strings}
    return out


def group_options(group: str) -> set[str]:
    return {p.stem for p in (ROOT / "recipes" / "sac" / group).glob("*.yaml")}


CONFIG_GROUPS = ("reward", "preset", "diagnostic", "hydra/launcher")

# ---------------------------------------------------------------------------------------------------------------
# tvr_rl's names, read from its sources the way `import` finds them: a module's top-level definitions, what it
# imports (followed into the module it imports from), its submodules. Importing tvr_rl.rl or tvr_rl.rewards
# imports torch and TorchRL (10-20 s on a loaded 2-core machine, most of this test's time budget), so a name is
# looked up in the sources first, and imported only where the sources cannot tell (a module's lazy
# `__getattr__`, an attribute inherited from a class outside tvr_rl, an attribute of a value).
# ---------------------------------------------------------------------------------------------------------------

UNKNOWN = object()  # the sources cannot tell: import it


@functools.cache
def module_file(modname: str) -> Path | None:
    base = ROOT.joinpath(*modname.split("."))
    for path in (base / "__init__.py", base.with_suffix(".py")):
        if path.is_file():
            return path
    return None


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


@functools.cache
def namespace(modname: str) -> dict[str, tuple]:
    """A module's top-level names: ("def", node) | ("value",) | ("import", module, name) | ("module", module).
    Names imported under ``if TYPE_CHECKING:`` do not exist at run time and are left out."""
    path = module_file(modname)
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = modname if path.name == "__init__.py" else modname.rpartition(".")[0]
    out: dict[str, tuple] = {}

    def visit(body):
        for node in body:
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                out[node.name] = ("def", node)
            elif isinstance(node, (ast.Assign, ast.AnnAssign, ast.AugAssign)):
                for target in node.targets if isinstance(node, ast.Assign) else [node.target]:
                    for name in ast.walk(target):
                        if isinstance(name, ast.Name):
                            out.setdefault(name.id, ("value",))
            elif isinstance(node, ast.ImportFrom):
                source = node.module or ""
                if node.level:
                    base = package.split(".")[: len(package.split(".")) - node.level + 1]
                    source = ".".join(base + ([node.module] if node.module else []))
                for alias in node.names:
                    out[alias.asname or alias.name] = ("import", source, alias.name)
            elif isinstance(node, ast.Import):
                for alias in node.names:
                    out[alias.asname or alias.name.split(".")[0]] = (
                        "module",
                        alias.name if alias.asname else alias.name.split(".")[0],
                    )
            elif isinstance(node, ast.If) and _is_type_checking(node.test):
                # Imported for type checkers only; a module's lazy `__getattr__` may provide them (below).
                for item in node.body:
                    if isinstance(item, ast.ImportFrom) and item.module:
                        for alias in item.names:
                            out.setdefault(f"lazy:{alias.asname or alias.name}", ("lazy", item.module, alias.name))
            elif isinstance(node, ast.If):
                visit(node.body)
                visit(node.orelse)
            elif isinstance(node, ast.Try):
                visit(node.body)
                for handler in node.handlers:
                    visit(handler.body)
                visit(node.orelse)
                visit(node.finalbody)

    visit(tree.body)
    return out


def _class_members(node: ast.ClassDef) -> dict[str, ast.AST]:
    out = {}
    for item in node.body:
        if isinstance(item, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            out[item.name] = item
        elif isinstance(item, ast.AnnAssign) and isinstance(item.target, ast.Name):
            out[item.target.id] = item
        elif isinstance(item, ast.Assign):
            for target in item.targets:
                if isinstance(target, ast.Name):
                    out[target.id] = item
    return out


def find_definition(modname: str, name: str, depth: int = 0) -> tuple[str, ast.AST] | object | None:
    """(module, node) where ``modname.name`` is defined in tvr_rl, UNKNOWN, or None when it is not."""
    if depth > 20:
        return UNKNOWN
    entry = namespace(modname).get(name)
    if entry is None:
        if module_file(f"{modname}.{name}"):
            return (f"{modname}.{name}", None)  # a submodule
        getattr_ = namespace(modname).get("__getattr__")
        if getattr_ is None:
            return None
        # A lazy `__getattr__` (tvr_rl.envs': `if name in ("TaskSim", ...): return getattr(importlib.import_module(
        # "tvr_rl.envs.base"), name)`): the name must be one it lists, defined in a module it names.
        strings = {n.value for n in ast.walk(getattr_[1]) if isinstance(n, ast.Constant) and isinstance(n.value, str)}
        if name in strings:
            lazy = namespace(modname).get(f"lazy:{name}")
            candidates = [(lazy[1], lazy[2])] if lazy else []
            candidates += [(m, name) for m in strings if m.startswith("tvr_rl") and module_file(m)]
            for source, original in candidates:
                found = find_definition(source, original, depth + 1)
                if isinstance(found, tuple):
                    return found
        return UNKNOWN
    if entry[0] == "def":
        return (modname, entry[1])
    if entry[0] == "import":
        source, original = entry[1], entry[2]
        if source.split(".")[0] != "tvr_rl":
            return (modname, ast.Pass())  # bound by the import of another package: that package's to keep
        if module_file(f"{source}.{original}"):
            return (f"{source}.{original}", None)
        return find_definition(source, original, depth + 1) if module_file(source) else None
    if entry[0] == "module":
        return (entry[1], None) if module_file(entry[1]) else UNKNOWN
    return (modname, ast.Pass())  # a value: it exists, what is below it is not in the sources


def static_problem(name: str) -> str | None | object:
    """Why the dotted ``tvr_rl.x.y`` does not resolve in the sources, None when it does, or UNKNOWN."""
    parts = name.split(".")
    i = len(parts)
    while i > 0 and module_file(".".join(parts[:i])) is None:
        i -= 1
    if i == 0:
        return f"no module {parts[0]}"
    where: tuple[str, ast.AST | None] = (".".join(parts[:i]), None)
    for attr in parts[i:]:
        modname, node = where
        if node is None:  # a module
            found = find_definition(modname, attr)
            if found is None:
                return f"{modname} has no attribute {attr!r}"
        elif isinstance(node, ast.ClassDef):
            found = _class_member(modname, node, attr)
            if found is None:
                return f"{node.name} ({modname}) has no attribute {attr!r}"
        else:
            found = UNKNOWN  # an attribute of a function or a value
        if found is UNKNOWN:
            return UNKNOWN
        where = found
    return None


def _class_member(modname: str, node: ast.ClassDef, attr: str, depth: int = 0):
    members = _class_members(node)
    if attr in members:
        member = members[attr]
        return (modname, member) if isinstance(member, ast.ClassDef) else (modname, ast.Pass())
    for base in node.bases:
        if not isinstance(base, ast.Name) or depth > 10:
            return UNKNOWN
        found = find_definition(modname, base.id)
        if found is UNKNOWN or found is None or not isinstance(found[1], ast.ClassDef):
            return UNKNOWN  # a base outside tvr_rl (nn.Module, Transform): it may define the attribute
        member = _class_member(found[0], found[1], attr, depth + 1)
        if member is not None:
            return member
    return None


def dataclass_fields(modname: str, node: ast.ClassDef) -> dict[str, list[tuple[str, ast.ClassDef]]]:
    """A dataclass's fields, its bases' first, each with the tvr_rl dataclasses its annotation names."""
    out = {}
    for base in node.bases:
        if isinstance(base, ast.Name):
            found = find_definition(modname, base.id)
            if isinstance(found, tuple) and isinstance(found[1], ast.ClassDef):
                out.update(dataclass_fields(*found))
    for item in node.body:
        if isinstance(item, ast.AnnAssign) and isinstance(item.target, ast.Name):
            kinds = []
            for name in ast.walk(item.annotation):
                if isinstance(name, ast.Name):
                    found = find_definition(modname, name.id)
                    if isinstance(found, tuple) and isinstance(found[1], ast.ClassDef):
                        kinds.append(found)
            if isinstance(item.annotation, ast.Subscript) and getattr(item.annotation.value, "id", "") == "list":
                kinds = []  # a list of views (reward.views): its entries are not dotted keys
            out[item.target.id] = kinds
    return out


def config_key_problem(key: str) -> str | None:
    """Why ``key`` (``optim.lr``, ``reward.demo_weight``) is not a key of the SAC recipe's config, or None."""
    found = find_definition("tvr_rl.rl.config", "SACConfig")
    schema, walked = [found], []
    for part in key.split("."):
        if not schema:
            return f"{'.'.join(walked)} has no keys below it"
        fields = dataclass_fields(*schema[0])
        if part not in fields:
            where = ".".join(walked) or "SACConfig"
            return f"{part!r} is not a key of {where} (its keys: {', '.join(sorted(fields))})"
        walked.append(part)
        schema = fields[part]
    return None


def override_problem(token: str) -> str | None:
    """Why a Hydra override of recipes/sac/sac.py names nothing, or None."""
    token = token.strip(",;.")
    key, sep, value = token.lstrip("+~").partition("=")
    if not sep and not token.startswith("~"):
        return None
    if "<" in key or "PLACEHOLDER" in key or not key:
        return None  # a placeholder: nothing to check
    if key.startswith("hydra.") or (key.startswith("hydra/") and key != "hydra/launcher"):
        return None  # Hydra's own config (hydra.launcher.ray.remote.num_gpus, ...): Hydra checks it, not our schema
    if key in CONFIG_GROUPS:
        options = group_options(key) | ({"basic"} if key == "hydra/launcher" else set())  # basic: Hydra's own
        bad = []
        for option in value.split(","):
            option = option.strip().strip("'\"")
            if not option or "<" in option or "PLACEHOLDER" in option or option in ("null", "...", "…"):
                continue
            if option not in options:
                bad.append(option)
        if bad:
            return f"{', '.join(bad)}: not an option of the config group {key} (options: {', '.join(sorted(options))})"
        return None
    return config_key_problem(key)


@functools.cache
def script_flags(path: str) -> tuple[set[str], tuple[re.Pattern, ...]]:
    """The options a script can take, read from its source: every string constant, and every f-string as a
    pattern (``f"--{prefix}model"`` takes ``--model`` and ``--view-model``)."""
    tree = ast.parse((ROOT / path).read_text(encoding="utf-8"))
    strings = {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)}
    patterns = []
    for node in ast.walk(tree):
        if isinstance(node, ast.JoinedStr):
            parts = [re.escape(v.value) if isinstance(v, ast.Constant) else r"[\w-]*" for v in node.values]
            patterns.append(re.compile("".join(parts)))
    return strings, tuple(patterns)


def script_takes(path: str, flag: str) -> bool:
    strings, patterns = script_flags(path)
    return flag in strings or any(p.fullmatch(flag) for p in patterns)


@functools.cache
def defined_tests() -> tuple[dict[str, set[str]], set[str], set[str]]:
    """({tests/x.py: the functions and classes it defines}, every such name, the test files' names)."""
    per_file, names = {}, set()
    for path in sorted((ROOT / "tests").rglob("*.py")):
        text = path.read_text(encoding="utf-8")
        defined = set(re.findall(r"^[ \t]*(?:async[ \t]+)?(?:def|class)[ \t]+(\w+)", text, flags=re.M))
        per_file[path.relative_to(ROOT).as_posix()] = defined
        names |= defined
    return per_file, names, {Path(p).name for p in per_file}


@functools.cache
def extras() -> set[str]:
    import tomllib

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    return set(project.get("optional-dependencies", {}))


@functools.cache
def gym_ids() -> set[str]:
    from tvr_rl.envs import TASKS

    return {info.gym_id for info in TASKS.values() if info.gym_id}


# ---------------------------------------------------------------------------------------------------------------
# The checks. Each returns the page's problems as "line: citation: why".
# ---------------------------------------------------------------------------------------------------------------

SEPARATORS = {"|", "||", "&&", ";", "&", ">", ">>", "<", "2>", "2>&1", "(", ")"}
HYDRA_FLAGS = {
    "-m", "--multirun", "--cfg", "-c", "--info", "-i", "--help", "-h", "--hydra-help", "--resolve", "--package",
    "-p", "--run", "-r", "--shell-completion", "-sc", "--config-path", "-cp", "--config-name", "-cn",
    "--config-dir", "-cd", "--experimental-rerun",
}  # fmt: skip
PLACEHOLDER = re.compile(r"<[^<>\s]*>")


def _tokens(text: str) -> list[str]:
    """Shell words of one line of code, a `<placeholder>` kept as one word, a `# comment` dropped."""
    text = PLACEHOLDER.sub("PLACEHOLDER", text)
    lexer = shlex.shlex(text, posix=True, punctuation_chars=";&|<>()")
    lexer.whitespace_split = True
    lexer.commenters = "#"
    try:
        return list(lexer)
    except ValueError:  # an unbalanced quote in prose-like code: words are enough
        return re.sub(r"\s#.*", "", text).split()


def _commands(tokens: list[str]) -> list[list[str]]:
    out, current = [], []
    for token in tokens:
        if token in SEPARATORS or set(token) <= set(";&|<>()"):
            out.append(current)
            current = []
        else:
            current.append(token)
    out.append(current)
    return [c for c in out if c]


def _flags(words: list[str]) -> list[str]:
    """The long options among ``words`` (``--flag``, ``--flag=v``, ``[--flag``, ``--a/--b``) and ``-h``."""
    found = []
    for word in words:
        if word == "-h":
            found.append(word)
        found += re.findall(r"(?:^|(?<=[\[/(|]))(--[A-Za-z][\w-]*)", word)
    return found


def check_commands(page: Page) -> list[str]:
    problems = []
    for line, kind, text in code_lines(page):
        if kind in ("python", "py", "yaml", "toml", "json", "csv"):
            # Python and data: a string there may mention `tvr-rl` as a name, not as a command line.
            continue
        for words in _commands(_tokens(text)):
            problems += [f"{line}: {p}" for p in _check_command(words)]
        if kind == "span":
            problems += [f"{line}: {p}" for p in _check_override_span(text)]
            flag = re.fullmatch(r"(--[A-Za-z][\w-]*)(?:[ =]\S+)?", text)
            if flag and not _known_anywhere(flag.group(1)):
                problems.append(f"{line}: `{flag.group(1)}`: an option of no `tvr-rl` verb and of no script here")
    return problems


@functools.cache
def _scripts() -> tuple[str, ...]:
    return tuple(
        p.relative_to(ROOT).as_posix()
        for d in ("benchmarks", "recipes", "tools")
        for p in sorted((ROOT / d).rglob("*.py"))
    )


def _known_anywhere(flag: str) -> bool:
    """A `--flag` cited alone, with no command: it must be an option of some `tvr-rl` verb, of a repository script,
    of Hydra, or of the few other tools the pages run (pytest, mkdocs, pip)."""
    if any(flag in options for options in cli_options().values()) or flag in HYDRA_FLAGS or flag in OTHER_TOOLS:
        return True
    return any(script_takes(script, flag) for script in _scripts())


OTHER_TOOLS = {"--strict", "--dist", "--upgrade", "--no-deps", "--editable", "--extra-index-url", "--index-url"}


def _check_command(words: list[str]) -> list[str]:
    """The problems of one command line: the first `tvr-rl`, `python` or `pip install` in it."""
    for i, word in enumerate(words):
        if word == "tvr-rl" or word.endswith("/tvr-rl"):
            return _check_tvr_rl(words[i + 1 :])
        if re.fullmatch(r"python(3(\.\d+)?)?", word):
            return _check_python(words[i + 1 :])
        if word == "pip" and words[i + 1 : i + 2] == ["install"]:
            return _check_pip(words[i + 2 :])
    return []


def _check_tvr_rl(rest: list[str]) -> list[str]:
    verbs = cli_options()
    if not rest:
        return []
    verb = rest[0].rstrip(":,.;'`")
    if verb.startswith("-"):
        verb, args = "", rest  # `tvr-rl --version`
    elif "PLACEHOLDER" in verb or verb in ("...", "COMMAND", "CMD"):
        return []  # `tvr-rl <command> --help`: any verb
    elif not re.fullmatch(r"[a-z][a-z-]*", verb):
        return []  # `tvr-rl`'s, `tvr-rl` followed by prose: no verb given
    elif verb not in verbs:
        return [f"`tvr-rl {verb}`: not a verb of tvr_rl/cli.py (verbs: {', '.join(sorted(v for v in verbs if v))})"]
    else:
        args = rest[1:]
    known = verbs[verb] | verbs[""]
    command = f"tvr-rl {verb}".strip()
    return [f"`{command} {flag}`: {flag} is not an option of `{command}`" for flag in _flags(args) if flag not in known]


HYDRA_VALUED = {"--cfg", "-c", "--package", "-p", "--config-path", "-cp", "--config-name", "-cn", "--config-dir", "-cd"}


def _check_python(rest: list[str]) -> list[str]:
    while rest and rest[0] in ("-u", "-O", "-B"):
        rest = rest[1:]
    if not rest or rest[0] in ("-c", "-X", "-W"):
        return []
    if rest[0] == "-m":
        return []  # `python -m pytest`: another tool; `python -m tvr_rl.cli`: the names check reads tvr_rl.cli
    script, args = rest[0], rest[1:]
    if not script.endswith(".py") or "PLACEHOLDER" in script or script.startswith(("/", "~", "$")):
        return []
    if "/" not in script and not (ROOT / script).exists():
        return []  # `python run.py`: a script the page asks the reader to write, not one of the repository's
    if not (ROOT / script).is_file():
        # A path under tvr_rl/, tests/, tools/, ...: the paths check reports it (once).
        return [] if PATH.fullmatch(script) else [f"`python {script}`: no such script"]
    if script != "recipes/sac/sac.py":
        return [
            f"`python {script} {flag}`: {flag} is not an option of {script}"
            for flag in _flags(args)
            if flag not in ("-h", "--help") and not script_takes(script, flag)
        ]
    problems, skip = [], False
    for arg in args:
        if skip:
            skip = False
        elif re.fullmatch(r"-+>?", arg):
            break  # `->` in a diagram: the command line ended
        elif arg.startswith("-"):
            if arg not in HYDRA_FLAGS:
                problems.append(f"`{arg}`: not a Hydra flag of recipes/sac/sac.py")
            skip = arg in HYDRA_VALUED
        elif problem := override_problem(arg):
            problems.append(f"`{arg}` (recipes/sac/sac.py): {problem}")
    return problems


def _check_pip(args: list[str]) -> list[str]:
    problems = []
    for arg in args:
        match = re.fullmatch(r"\.?\[([\w,\s-]+)\]", arg.strip("'\""))
        for extra in match.group(1).split(",") if match else ():
            if extra.strip() not in extras():
                problems.append(f"`pip install {arg}`: {extra.strip()!r} is not an extra of pyproject.toml")
    return problems


SECTIONS_PATTERN = r"(?:reward|diagnostic|collector|replay_buffer|network|optim|eval|checkpoint|logger|env)"
OVERRIDE = re.compile(rf"\+{{0,2}}{SECTIONS_PATTERN}(?:\.\w+)+=\S*")
GROUP_OVERRIDE = re.compile(r"\+{0,2}(?:reward|preset|diagnostic|hydra/launcher)=[\w,<>-]+")
DOTTED_KEY = re.compile(rf"{SECTIONS_PATTERN}(?:\.\w+)+")
FILE_SUFFIX = re.compile(r"\.(?:csv|json|ya?ml|py|md|png|pt|txt|toml|hdf5|npz|html)$")


def _check_override_span(text: str) -> list[str]:
    """An inline span written as recipe overrides alone (``collector.backend=ray``, ``reward=dense
    reward.model=...``, ``+diagnostic=oracle_lateral``) or as a config key (``reward.model``)."""
    words = PLACEHOLDER.sub("PLACEHOLDER", text).split()
    if not words or any(w in ("tvr-rl", "python", "pip") for w in words):
        return []
    if all(OVERRIDE.fullmatch(w) or GROUP_OVERRIDE.fullmatch(w) for w in words):
        return [f"`{w}`: {p}" for w in words if (p := override_problem(w))]
    single = len(words) == 1 and "PLACEHOLDER" not in words[0]  # `reward.<field>`: a placeholder
    if single and DOTTED_KEY.fullmatch(words[0]) and not FILE_SUFFIX.search(words[0]):
        # `reward.model`, `collector.reward_mode`: a config key cited alone. `env.` is left out: `env.step`,
        # `env.reset`, `env.rollout` are the TorchRL env's methods far more often than the env section's keys.
        if words[0].startswith("env."):
            return []
        problem = config_key_problem(words[0])
        return [f"`{words[0]}`: {problem}"] if problem else []
    return []


PATH = re.compile(
    r"(?<![\w./~$-])((?:tvr_rl|tests|docs|recipes|benchmarks|tools|\.ci)(?:/[\w.*?<>{}\[\]@+-]*)*)(::[\w\[\]:.-]+)?(#[\w-]+)?"
)


def _slug(text: str) -> str:
    """The anchor Python-Markdown's toc gives a heading (its default slugify, on the heading's shown text)."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", text)
    text = text.replace("`", "").replace("**", "")
    text = unicodedata.normalize("NFKD", text).encode("ascii", "ignore").decode("ascii")
    text = re.sub(r"[^\w\s-]", "", text).strip().lower()
    return re.sub(r"[-\s]+", "-", text)


@functools.cache
def anchors(path: str) -> set[str]:
    page = parse_page(path, (ROOT / path).read_text(encoding="utf-8"))
    out, seen = set(), {}
    for match in re.finditer(r"^(#{1,6})[ \t]+(.+?)[ \t]*#*[ \t]*$", page.prose, flags=re.M):
        heading = match.group(2)
        custom = re.search(r"\{\s*#([\w-]+)[^}]*\}\s*$", heading)
        if custom:
            out.add(custom.group(1))
            continue
        slug = _slug(heading)
        if slug in seen:  # a repeated heading gets _1, _2, ...
            seen[slug] += 1
            slug = f"{slug}_{seen[slug]}"
        else:
            seen[slug] = 0
        out.add(slug)
    return out


def _path_problem(target: Path, shown: str, anchor: str | None, tests: str | None) -> str | None:
    if re.search(r"[*?<>{}\[\]]|PLACEHOLDER|\.\.\.", shown):
        return None  # a glob (docs/results/*.md) or a placeholder (seed_<k>): a pattern, not one file
    if not target.exists():
        stem, dot, attr = target.name.rpartition(".")
        module = target.with_name(f"{stem}.py")
        if dot and attr.isidentifier() and module.is_file():  # tests/rl/sac_recipe_utils.compose_config
            defined = re.findall(
                r"^(?:async[ \t]+)?(?:def|class)[ \t]+(\w+)|^(\w+)[ \t]*[:=]", module.read_text(), flags=re.M
            )
            return None if attr in {a or b for a, b in defined} else f"{module.name} defines no {attr!r}"
        return "no such file or folder"
    if tests:
        per_file, _, _ = defined_tests()
        rel = target.resolve().relative_to(ROOT).as_posix()
        for name in re.sub(r"\[.*?\]", "", tests).strip(":").split("::"):
            if name and name not in per_file.get(rel, set()):
                return f"{name} is not defined in {rel}"
    if anchor and target.suffix == ".md":
        rel = target.resolve().relative_to(ROOT).as_posix()
        name = anchor[1:]
        if name.startswith("tvr_rl."):
            return dotted_problem(name)  # mkdocstrings' anchor of an object: the object must exist
        if name not in anchors(rel):
            return f"#{name} is not a heading of {rel}"
    return None


def check_paths(page: Page) -> list[str]:
    problems = []
    for line, _, text in code_lines(page):
        for match in PATH.finditer(text):
            shown, tests, anchor = match.group(1), match.group(2), match.group(3)
            before = text[: match.start()]
            if re.search(r"(?:--out[= ]|\bout_dir=|\bruns_dir=|\bsite_dir=|-d )\s*$", before):
                continue  # a command's output: made by the command, need not exist before it runs
            if re.fullmatch(r"tvr_rl/\w+-v\d+", shown):
                if shown not in gym_ids():
                    problems.append(f"{line}: `{shown}`: not a gymnasium id of a registered task ({sorted(gym_ids())})")
                continue
            shown = shown.rstrip(".,")
            problem = _path_problem(ROOT / shown, shown, anchor, tests)
            if problem:
                problems.append(f"{line}: `{shown}{tests or ''}{anchor or ''}`: {problem}")
    for line, target in page.links:
        if re.match(r"[a-z][\w+.-]*:", target) or target.startswith("//"):
            continue  # a URL (https:, mailto:): outside the repository
        path, _, anchor = target.partition("#")
        path = path.split("?")[0]
        file = (ROOT / page.path).parent / path if path else ROOT / page.path
        problem = _path_problem(file, path, f"#{anchor}" if anchor else None, None)
        if problem:
            problems.append(f"{line}: link ({target}): {problem}")
    return problems


TEST_NAME = re.compile(r"(?<![\w./:-])(test_\w+)(\.py|\.\.\.|…|\*)?(?![\w/-])")


def check_tests(page: Page) -> list[str]:
    per_file, names, files = defined_tests()
    problems = []
    for line, kind, text in code_lines(page):
        if kind in ("python", "py"):
            continue  # in code a `test_` name is the example's own (a function it defines), not a citation
        for match in TEST_NAME.finditer(text):
            name, suffix = match.group(1), match.group(2)
            if suffix and suffix != ".py":  # `test_plot_refuses_...`: the tests whose names begin so
                if not any(n.startswith(name) for n in names):
                    problems.append(f"{line}: `{name}{suffix}`: no test name under tests/ begins so")
            elif suffix:
                if f"{name}.py" not in files:
                    problems.append(f"{line}: `{name}.py`: no such test file under tests/")
            elif name not in names:
                problems.append(f"{line}: `{name}`: no test of that name under tests/")
    return problems


DOTTED = re.compile(r"(?<![\w.])(tvr_rl(?:\.[A-Za-z_]\w*)+)")
FROM_IMPORT = re.compile(r"^\s*from\s+(tvr_rl(?:\.\w+)*)\s+import\s+\(?([\w\s,]+?)\)?\s*(?:#.*)?$", re.M)


@functools.cache
def dotted_problem(name: str) -> str | None:
    """Why ``tvr_rl.x.y`` does not resolve, or None: looked up in the sources, imported where they cannot tell
    (the longest importable module, then its attributes)."""
    problem = static_problem(name)
    if problem is not UNKNOWN:
        return problem
    parts = name.split(".")
    i = len(parts)
    while i > 1 and module_file(".".join(parts[:i])) is None:
        i -= 1
    modname = ".".join(parts[:i])
    try:
        obj = importlib.import_module(modname)
    except ImportError as err:  # an optional extra that is not installed (the door's robosuite): not stale
        return None if "tvr_rl" not in str(getattr(err, "name", "") or "") else f"{modname}: {err}"
    for k, attr in enumerate(parts[i:]):
        if hasattr(obj, attr):
            obj = getattr(obj, attr)
        elif dataclasses.is_dataclass(obj) and attr in {f.name for f in dataclasses.fields(obj)}:
            return None  # a dataclass field without a class-level default
        else:
            return f"{'.'.join(parts[: i + k])} has no attribute {attr!r}"
    return None


def check_names(page: Page) -> list[str]:
    problems, seen = [], set()
    cited = [(line, text) for line, _, text in code_lines(page)]
    # mkdocstrings' `::: tvr_rl.x` directives (the API pages) cite an object outside code too.
    cited += [(page.prose.count("\n", 0, m.start()) + 1, m.group(1))
              for m in re.finditer(r"^:::\s*(\S+)", page.prose, flags=re.M)]  # fmt: skip
    for line, text in cited:
        names = [m.group(1) for m in DOTTED.finditer(text)]
        for match in FROM_IMPORT.finditer(text):
            names += [f"{match.group(1)}.{n.strip()}" for n in match.group(2).split(",") if n.strip()]
        for name in names:
            if (line, name) in seen:
                continue
            seen.add((line, name))
            problem = dotted_problem(name)
            if problem:
                problems.append(f"{line}: `{name}`: {problem}")
    return problems


ORDINALS = (
    "second third fourth fifth sixth seventh eighth ninth tenth eleventh twelfth thirteenth fourteenth "
    "fifteenth sixteenth seventeenth eighteenth nineteenth twentieth thirtieth"
).split()
ORDINAL = rf"(?:first|{'|'.join(ORDINALS)}|twenty-\w+|thirty-\w+)"
DATE = re.compile(r"\b(?:19|20)\d\d-(?:0[1-9]|1[0-2])(?:-\d\d)?\b")


def check_log(page: Page) -> list[str]:
    problems = []
    heads = [(m, "heading") for m in re.finditer(r"^#{1,6}[ \t]+(.+)$", page.prose, flags=re.M)]
    # A paragraph that opens with a bold sentence is a heading in all but markup ("**Before/after (2026-12-16).**").
    heads += [(m, "bold lead-in") for m in re.finditer(r"^[ \t]{0,3}\*\*(.+?)\*\*", page.prose, flags=re.M)]
    for match, what in heads:
        text = match.group(1)
        line = page.prose.count("\n", 0, match.start()) + 1
        lead = re.sub(r"^[\W\d_]+", "", text).lower()
        if DATE.search(text):
            problems.append(f"{line}: {what} {text.strip()!r}: a dated log entry (a date belongs in the changelog)")
        elif re.match(rf"(?:{'|'.join(ORDINALS)}|twenty-\w+|thirty-\w+)\b", lead) or re.search(
            rf"\b{ORDINAL}\s+(?:sessions?|runs?|entry|entries|round)\b", text, flags=re.I
        ):
            problems.append(f"{line}: {what} {text.strip()!r}: an ordinal log entry")
    for number, text in enumerate(page.text.split("\n"), 1):
        for match in re.finditer(r"\bsessions?\b", text, flags=re.I):
            problems.append(f"{number}: the word {match.group(0)!r} (a log's word): {text.strip()[:100]!r}")
    return problems


CHECKS = {
    "commands": check_commands,
    "paths": check_paths,
    "tests": check_tests,
    "names": check_names,
    "log": check_log,
}


IGNORE = re.compile(r"<!--\s*docs-check:\s*ignore\s+(.+?)\s*-->")


def problems_of(page: str, check: str) -> list[str]:
    """The page's problems, less those a ``<!-- docs-check: ignore TEXT -->`` comment in the page names: a
    citation that is wrong on purpose (an example of an error message, `optim.learning_rate=...` fails)."""
    parsed = read_page(page)
    ignored = IGNORE.findall(parsed.text)
    return [f"{page}:{p}" for p in CHECKS[check](parsed) if not any(text in p for text in ignored)]


@pytest.mark.parametrize("check", list(CHECKS))
@pytest.mark.parametrize("page", PAGES)
def test_docs_cite_what_exists(page: str, check: str) -> None:
    problems = problems_of(page, check)
    assert not problems, f"{len(problems)} stale citation(s) in {page}:\n" + "\n".join(problems)


# ---------------------------------------------------------------------------------------------------------------
# The checker itself: what it flags and what it lets through, on small pages.
# ---------------------------------------------------------------------------------------------------------------


def _check(text: str, check: str, path: str = "docs/example.md") -> list[str]:
    return CHECKS[check](parse_page(path, text))


def test_checker_flags_a_stale_command() -> None:
    page = (
        "Run `tvr-rl sample --demos d --out o --workers 2` and `tvr-rl sampel --demos d`,\n"
        "then `tvr-rl train --data d --demos d --out m --epochs 3`.\n\n"
        "```bash\npython recipes/sac/sac.py preset=smoke reward=dense,distance optim.lr=1e-3 \\\n"
        "    optim.learning_rate=1 reward.demo_weight=2 reward=dense2 +diagnostic=oracle_lateral\n"
        "python benchmarks/tvfs.py --demos 12 --no-such-flag\npython tools/none.py\n```\n"
    )
    problems = _check(page, "commands")
    assert any("sampel" in p for p in problems)
    assert any("--epochs" in p for p in problems)
    assert any("learning_rate" in p for p in problems)
    assert any("dense2" in p for p in problems)
    assert any("--no-such-flag" in p for p in problems)
    assert len(problems) == 5, problems
    assert [p for p in _check(page, "paths") if "tools/none.py" in p]  # a missing script: the paths check's
    assert _check("`collector.backend=ray`, `reward.model`, `collector.mode`, `env.step`, `eval.csv`", "commands") == [
        "1: `collector.mode`: 'mode' is not a key of collector (its keys: backend, frames_per_batch, "
        "init_random_frames, num_workers, reward_mode, total_frames)"
    ]


def test_checker_skips_placeholders_and_outputs() -> None:
    page = (
        "`tvr-rl <command> --help`, `python recipes/sac/sac.py task=<name> reward.model=<path>`,\n"
        "`docs/results/*.md`, `docs/results/lap_joint_sac/runs/<experiment>/`, `python run.py`,\n"
        "`tvr-rl plot x --out docs/results/new_figure`, [a link](https://example.org/tests/none.py).\n"
    )
    for check in CHECKS:
        assert _check(page, check) == [], check


def test_checker_flags_stale_paths_tests_names_and_logs() -> None:
    page = (
        "## Nineteenth session (2026-12-24): a log\n\n"
        "`tvr_rl/sampling/tvfs.py`, `tvr_rl/none.py`, [x](tvfs.md#method), [y](tvfs.md#no-such-heading),\n"
        "`tests/test_cli.py::test_none`, `test_the_same_seed_gives_the_same_run`, `tvr_rl.sampling.sample`,\n"
        "`tvr_rl.sampling.no_such_name`.\n"
    )
    assert [p.split(": ")[1] for p in _check(page, "paths")] == [
        "`tvr_rl/none.py`",
        "`tests/test_cli.py::test_none`",
        "link (tvfs.md#no-such-heading)",
    ]
    assert [p.split("`")[1] for p in _check(page, "tests")] == ["test_the_same_seed_gives_the_same_run"]
    assert _check(page, "names") == [
        "5: `tvr_rl.sampling.no_such_name`: tvr_rl.sampling has no attribute 'no_such_name'"
    ]
    log = _check(page, "log")  # the dated heading, and the word
    assert len(log) == 2 and "a dated log entry" in log[0] and "the word 'session'" in log[1]


def test_checker_reads_anchors_extras_gym_ids_and_lazy_names() -> None:
    page = (
        "`docs/tvfs.md#speed`, `docs/tvfs.md#no-speed`, `tvr_rl/LapJoint-v0`, `tvr_rl/LapJoint-v9`,\n"
        '`pip install -e ".[door]"`, `pip install -e ".[doors]"`, `python -m tvr_rl.cli`, `python -m tvr_rl.clii`,\n'
        "`tests/rl/sac_recipe_utils.compose_config`, `tests/rl/sac_recipe_utils.no_helper`, `test_plot_refuses_...`,\n"
        "`test_no_test_begins_so_...`, `tvr_rl.envs.TaskSim`, `tvr_rl.envs.PRIVILEGED_KEYS`, `tvr_rl.envs.NoSim`.\n"
    )
    paths = _check(page, "paths")
    assert [p.split("`")[1] for p in paths] == [
        "docs/tvfs.md#no-speed",
        "tvr_rl/LapJoint-v9",
        "tests/rl/sac_recipe_utils.no_helper",
    ], paths
    commands = _check(page, "commands")
    assert [p.split("`")[1] for p in commands] == ["pip install .[doors]"], commands
    assert [p.split("`")[1] for p in _check(page, "tests")] == ["test_no_test_begins_so_..."]
    assert [p.split("`")[1] for p in _check(page, "names")] == ["tvr_rl.clii", "tvr_rl.envs.NoSim"]
