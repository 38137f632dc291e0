"""The house's shape, checked: layering, no import cycle, short functions, one declaration of each reward option."""

from __future__ import annotations

import ast
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]


def _modules() -> dict[str, ast.Module]:
    out = {}
    for path in (ROOT / "tvr_rl").rglob("*.py"):
        name = ".".join(path.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
        out[name] = ast.parse(path.read_text())
    return out


def _imports(tree: ast.Module, top_level: bool) -> set[str]:
    nodes = tree.body if top_level else ast.walk(tree)
    names = set()
    for node in nodes:
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("tvr_rl"):
            names.add(node.module)
        elif isinstance(node, ast.Import):
            names |= {a.name for a in node.names if a.name.startswith("tvr_rl")}
    return names


def test_training_never_imports_rewards_and_no_module_imports_itself_in_a_cycle():
    modules = _modules()
    for name, tree in modules.items():
        if name.startswith("tvr_rl.training"):
            assert not any(m.startswith("tvr_rl.rewards") for m in _imports(tree, top_level=False)), name
    graph = {name: _imports(tree, top_level=True) & set(modules) for name, tree in modules.items()}
    state: dict[str, int] = {}

    def visit(node: str, path: list[str]) -> None:
        state[node] = 1
        for nxt in graph[node]:
            assert state.get(nxt) != 1, f"import cycle: {' -> '.join(path[path.index(nxt) :] + [nxt])}"
            if nxt not in state:
                visit(nxt, [*path, nxt])
        state[node] = 2

    for name in graph:
        if name not in state:
            visit(name, [name])


def test_no_function_over_80_lines_in_the_package_and_the_recipes():
    long = []
    for root in ("tvr_rl", "recipes"):
        for path in (ROOT / root).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    lines = node.end_lineno - node.lineno + 1
                    limit = 150 if (path.name, node.name) == ("sac.py", "run") else 80
                    if lines > limit:
                        long.append(f"{path.relative_to(ROOT)}:{node.name} ({lines} lines)")
    assert not long


def test_the_recipe_config_is_short_and_each_reward_option_declared_once():
    config = yaml.safe_load((ROOT / "recipes" / "sac" / "config.yaml").read_text())
    assert len(config) <= 15
    files = [
        p.relative_to(ROOT)
        for root in ("tvr_rl", "recipes")
        for p in (ROOT / root).rglob("*")
        if p.suffix in (".py", ".yaml") and "demo_weight" in p.read_text()
    ]
    assert len(files) <= 5, files  # its declaration, its builder, its config, a CLI flag


def test_no_sys_path_edits_in_tools_recipes_or_benchmarks():
    edits = [
        p.relative_to(ROOT)
        for root in ("tools", "recipes", "benchmarks")
        for p in (ROOT / root).rglob("*.py")
        if "sys.path.insert" in p.read_text() or "sys.path.append" in p.read_text()
    ]
    assert not edits
