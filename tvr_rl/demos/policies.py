"""Scripted demonstrators per task: ``make_policy(task, name, env, seed)``.

A task names the module of its demonstrators in the registry (:attr:`tvr_rl.envs.TaskInfo.policies`); that
module has a ``POLICIES`` dict of factories ``(env, seed) -> policy``.
"""

from __future__ import annotations

import importlib

from tvr_rl.envs import TASKS, task_info


def policy_names(task: str) -> list[str]:
    """The scripted demonstrators available for ``task``."""
    module = task_info(task).policies
    if module is None:
        with_some = sorted(name for name, info in TASKS.items() if info.policies is not None)
        raise ValueError(
            f"no scripted demonstrators for task {task!r}; tasks with some: {with_some} "
            "(register the task with policies='<module with a POLICIES dict>')"
        )
    return sorted(importlib.import_module(module).POLICIES)


def make_policy(task: str, name: str, env, seed: int = 0):
    """The scripted demonstrator ``name`` of ``task`` (a callable on tensordicts with ``reset()``)."""
    names = policy_names(task)
    if name not in names:
        raise ValueError(f"unknown policy {name!r} for task {task!r}; valid policies: {names}")
    return importlib.import_module(task_info(task).policies).POLICIES[name](env, seed)
