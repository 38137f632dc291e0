"""Registry of scripted demonstrators per task: ``make_policy(task, name, env, seed)``."""

from __future__ import annotations

import importlib

# task -> module with a ``POLICIES`` dict of factories ``(env, seed) -> policy``
POLICY_MODULES = {
    "lap_joint": "tvr_rl.demos.lap_joint_policies",
    "door": "tvr_rl.demos.door_policies",
}


def policy_names(task: str) -> list[str]:
    """The scripted demonstrators available for ``task``."""
    if task not in POLICY_MODULES:
        raise ValueError(f"no scripted demonstrators for task {task!r}; tasks with some: {sorted(POLICY_MODULES)}")
    return sorted(importlib.import_module(POLICY_MODULES[task]).POLICIES)


def make_policy(task: str, name: str, env, seed: int = 0):
    """The scripted demonstrator ``name`` of ``task`` (a callable on tensordicts with ``reset()``)."""
    names = policy_names(task)
    if name not in names:
        raise ValueError(f"unknown policy {name!r} for task {task!r}; valid policies: {names}")
    return importlib.import_module(POLICY_MODULES[task]).POLICIES[name](env, seed)
