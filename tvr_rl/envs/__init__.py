"""The tasks as TorchRL envs, and the registry that holds what tvr_rl knows about each task.

A task is a :class:`TaskSim` (or a :class:`SimEnv` over one) plus the facts the other stages read from its
:class:`TaskInfo`: the distance baseline's ``gamma``, TVFS's action groups, whether its workers may fork,
its gymnasium id and its scripted demonstrators. :func:`register_task` adds a task
(``docs/bring-your-own-env.md``); ``make_env``, ``tvr-rl demo/sample``, the reward transforms and the SAC
recipe then take it by name.

Importing this package is cheap (no torch, no simulator): task modules import on first use, so the lap
joint never imports robosuite (and MuJoCo's GL set-up) and vice versa. Modules named in the environment
variable ``TVR_RL_TASK_MODULES`` (comma-separated) are imported at the end, so that a ``tvr-rl`` command and
spawned worker processes see the tasks they register.

Examples:
    >>> from tvr_rl.envs import TASKS, make_env
    >>> TASKS["lap_joint"].distance_gamma
    10.0
    >>> env = make_env("lap_joint", image_size=64)
    >>> td = env.reset()
    >>> td["pixels"].shape
    torch.Size([64, 64, 3])
"""

from __future__ import annotations

import importlib
import inspect
import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from tvr_rl.envs.base import KeySpec, SimEnv, SimGymEnv, StepResult, TaskSim

TASK_MODULES_VAR = "TVR_RL_TASK_MODULES"
IMAGE_SIZE_RANGE = (16, 512)
"""The camera sides in pixels both tasks' envs, the commands and the SAC recipe accept (the models read 64, 128 or
256 and resize others)."""
_NAME = re.compile(r"[A-Za-z0-9_-]+")
_MODULE = r"[A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*"
_MODULE_PATH = re.compile(_MODULE)
_CLASS_PATH = re.compile(rf"{_MODULE}[:.][A-Za-z_]\w*")


@dataclass(frozen=True)
class TaskInfo:
    """What tvr_rl knows about one task: an entry of :data:`TASKS`, built (and checked) by :func:`register_task`."""

    name: str
    """``make_env(name)``, ``--task name``, and the ``task`` recorded with its demos, datasets and models."""
    env: str | type
    """``"module:Class"`` (imported on first use) or the class itself: a :class:`SimEnv` subclass, whose
    keyword-only ``__init__`` arguments are the task's options, or a :class:`TaskSim` subclass, wrapped in a
    ``SimEnv`` (options: its keyword-only arguments plus ``seed`` and ``device``)."""
    distance_gamma: float = 10.0
    """gamma of the distance baseline ``-gamma * ||x_t - x_g||`` (Sec. IV-B): about 1 / the distance from
    ``position`` to ``goal_position`` at the start, so that the reward starts near -1."""
    action_groups: tuple[tuple[int, ...], ...] | None = None
    """Action dimensions that TVFS perturbs with a cone of their own (Sec. III-A); a dimension in no group is
    copied from the demo. ``None``: one group of every dimension."""
    fork_safe: bool = False
    """Whether a forked process can use the simulator (it holds no GPU, GL or thread state): TVFS forks its
    workers on Linux then (``start_method="auto"``), else spawns them."""
    gym_id: str | None = None
    """The gymnasium id of the task (``gymnasium.make(gym_id)``), or ``None``: not registered with gymnasium."""
    policies: str | None = None
    """The module whose ``POLICIES`` dict maps a demonstrator's name to ``(env, seed) -> policy``
    (``tvr-rl demo --policy``), or ``None``: no scripted demonstrators."""


_TASKS: dict[str, TaskInfo] = {}
TASKS: Mapping[str, TaskInfo] = MappingProxyType(_TASKS)
"""Every registered task by name (a read-only view; add one with :func:`register_task`)."""


def register_task(
    name: str,
    env: str | type,
    *,
    distance_gamma: float = 10.0,
    action_groups: Sequence[Sequence[int]] | None = None,
    fork_safe: bool = False,
    gym_id: str | None = None,
    policies: str | None = None,
) -> TaskInfo:
    """Add a task to :data:`TASKS` (the arguments are the fields of :class:`TaskInfo`) and return its entry.

    Call it at the top level of a module (not under ``if __name__ == "__main__":``) so that spawned worker
    processes, which re-import that module, know the task too; list the module in ``TVR_RL_TASK_MODULES`` for
    the ``tvr-rl`` command. Registering the same entry again is a no-op.

    Raises:
        ValueError: a bad or taken name or gym id, a ``gamma`` that is not > 0, action groups that are empty,
            overlap or fall outside the action, or an ``env`` that is neither a path nor a task class.

    Examples:
        >>> from tvr_rl.envs import make_env, register_task
        >>> from tvr_rl.envs.lap_joint import LapJointSim
        >>> class LooseLapJointSim(LapJointSim):
        ...     task = "loose_lap_joint"
        >>> info = register_task("loose_lap_joint", LooseLapJointSim, distance_gamma=5.0, action_groups=[[0, 1, 2]])
        >>> make_env("loose_lap_joint", camera=False, clearance=0.006).task
        'loose_lap_joint'
    """
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise ValueError(f"task name must be letters, digits, '_' or '-', got {name!r}; pass e.g. 'my_task'")
    if isinstance(env, str):
        if not _CLASS_PATH.fullmatch(env):
            raise ValueError(f"env of task {name!r} must be 'module:Class' or a class, got {env!r}")
    else:
        _check_class(name, env)
    if (
        isinstance(distance_gamma, bool)
        or not isinstance(distance_gamma, int | float)
        or not (math.isfinite(distance_gamma) and distance_gamma > 0)
    ):
        raise ValueError(
            f"distance_gamma of task {name!r} must be a finite number > 0, got {distance_gamma!r}; "
            "pass about 1 / the start's distance to the goal"
        )
    groups = _check_groups(name, action_groups, _declared_action_dim(env))
    if gym_id is not None and not (isinstance(gym_id, str) and gym_id):
        raise ValueError(
            f"gym_id of task {name!r} must be a gymnasium id such as 'my_pkg/MyTask-v0' or None, got {gym_id!r}"
        )
    if policies is not None and not (isinstance(policies, str) and _MODULE_PATH.fullmatch(policies)):
        raise ValueError(
            f"policies of task {name!r} must be a module name such as 'my_pkg.policies' or None, got {policies!r}"
        )
    info = TaskInfo(name, env, float(distance_gamma), groups, bool(fork_safe), gym_id, policies)
    if name in _TASKS:
        if _TASKS[name] == info:
            return info
        raise ValueError(f"task {name!r} is already registered ({_TASKS[name].env!r}); choose another name")
    taken = [other.name for other in _TASKS.values() if gym_id is not None and other.gym_id == gym_id]
    if taken:
        raise ValueError(f"gym_id {gym_id!r} of task {name!r} is task {taken[0]!r}'s already; choose another id")
    if gym_id is not None:
        _register_gym(info)
    _TASKS[name] = info
    return info


def _declared_action_dim(env: str | type) -> int | None:
    """The action dimension a task class declares without being built (a ``TaskSim``'s ``action_dim``)."""
    dim = getattr(env, "action_dim", None) if isinstance(env, type) else None
    return dim if isinstance(dim, int) and not isinstance(dim, bool) else None


def _check_groups(
    name: str, groups: Sequence[Sequence[int]] | None, action_dim: int | None
) -> tuple[tuple[int, ...], ...] | None:
    """``groups`` as tuples, checked: non-empty groups of distinct dimensions ``>= 0`` (``< action_dim`` if known)."""
    if groups is None:
        return None
    fix = "pass e.g. action_groups=[[0, 1, 2], [3, 4, 5]] (translation and rotation), or None for one group"
    try:
        out = tuple(tuple(int(i) for i in group) for group in groups)
        exact = all(not isinstance(i, bool) and i == int(i) for group in groups for i in group)
    except (TypeError, ValueError):
        raise ValueError(
            f"action_groups of task {name!r} must be lists of action dimensions, got {groups!r}; {fix}"
        ) from None
    flat = [i for group in out for i in group]
    if not out or not exact or any(not group for group in out) or any(i < 0 for i in flat):
        raise ValueError(
            f"action_groups of task {name!r} must be non-empty lists of dimensions >= 0, got {groups!r}; {fix}"
        )
    if len(set(flat)) != len(flat):
        raise ValueError(f"action_groups of task {name!r} overlap: {groups!r}; list each action dimension at most once")
    if action_dim is not None:
        _check_groups_fit(name, out, action_dim)
    return out


def _check_groups_fit(name: str, groups: tuple[tuple[int, ...], ...] | None, action_dim: int) -> None:
    outside = sorted(i for group in groups or () for i in group if i >= action_dim)
    if outside:
        raise ValueError(
            f"action_groups of task {name!r} name dimensions {outside} of its {action_dim}-D action; "
            f"use dimensions 0..{action_dim - 1}"
        )


def _check_class(name: str, cls: Any) -> None:
    from tvr_rl.envs.base import SimEnv, TaskSim

    if not (isinstance(cls, type) and issubclass(cls, SimEnv | TaskSim)):
        raise ValueError(f"env of task {name!r} must be a SimEnv or TaskSim subclass or 'module:Class', got {cls!r}")
    if issubclass(cls, TaskSim) and getattr(cls, "task", None) != name:
        raise ValueError(
            f"{cls.__name__}.task is {getattr(cls, 'task', None)!r} but it is registered as {name!r}; "
            f"set task = {name!r} on the class"
        )


def task_info(task: str) -> TaskInfo:
    """The :class:`TaskInfo` of ``task``.

    Raises:
        ValueError: for an unknown task, listing the registered ones.
    """
    if task not in _TASKS:
        raise ValueError(
            f"unknown task {task!r}; valid tasks: {sorted(_TASKS)} (add one with tvr_rl.envs.register_task in a "
            f"module listed in {TASK_MODULES_VAR})"
        )
    return _TASKS[task]


def _task_class(info: TaskInfo) -> type:
    """The class ``info.env`` names (imported now), checked to be a ``SimEnv`` or ``TaskSim`` subclass."""
    if not isinstance(info.env, str):
        return info.env
    module, _, attr = info.env.rpartition(":") if ":" in info.env else info.env.rpartition(".")
    cls = getattr(importlib.import_module(module), attr, None)
    if cls is None:
        raise ValueError(f"task {info.name!r} is registered as {info.env!r}, but {module} has no {attr}; fix the path")
    _check_class(info.name, cls)
    return cls


def _is_sim_env(cls: type) -> bool:
    from tvr_rl.envs.base import SimEnv

    return isinstance(cls, type) and issubclass(cls, SimEnv)


def env_class(task: str) -> type[SimEnv]:
    """The TorchRL env class of ``task``: the registered ``SimEnv`` subclass, or ``SimEnv`` for a task registered
    with its ``TaskSim``."""
    from tvr_rl.envs.base import SimEnv

    cls = _task_class(task_info(task))
    return cls if issubclass(cls, SimEnv) else SimEnv


def task_options(task: str) -> list[str]:
    """The option names ``make_env(task, ...)`` accepts."""
    cls = _task_class(task_info(task))
    params = inspect.signature(cls.__init__).parameters
    names = [name for name in params if name != "self" and params[name].kind == inspect.Parameter.KEYWORD_ONLY]
    if not _is_sim_env(cls):
        names += [name for name in ("seed", "device") if name not in names]
    return names


def task_option_defaults(task: str) -> dict[str, Any]:
    """``{name: default}`` of the options ``make_env(task, ...)`` accepts that have a default (see :func:`task_options`)."""
    cls = _task_class(task_info(task))
    params = inspect.signature(cls.__init__).parameters
    return {
        name: param.default
        for name, param in params.items()
        if name in task_options(task) and param.default is not inspect.Parameter.empty
    }


def recorded_render_options(task: str, env_options: dict[str, Any]) -> dict[str, Any]:
    """The rendering options a recording was made with (``camera_quality``, ``reflections``, the door's
    ``camera_name``), from its ``env_options``; door recordings from before ``camera_quality`` existed were rendered
    ``"full"``."""
    keys = ("camera_quality", "reflections", "camera_name")
    out = {key: env_options[key] for key in keys if key in env_options}
    if task == "door" and env_options.get("camera", True):
        out.setdefault("camera_quality", "full")
    return out


def make_env(task: str, **options: Any) -> SimEnv:
    """Build the TorchRL env of ``task`` with ``options`` (see ``task_options(task)``).

    Raises:
        ValueError: for an unknown task or option, listing the valid ones; for a task class whose ``task``
            attribute or action dimension disagrees with its registry entry.
    """
    from tvr_rl.envs.base import SimEnv

    info = task_info(task)
    cls = _task_class(info)
    valid = task_options(task)
    unknown = sorted(set(options) - set(valid))
    if unknown:
        raise ValueError(f"unknown option(s) {unknown} for task {task!r}; valid options: {valid}")
    if issubclass(cls, SimEnv):
        env = cls(**options)
    else:  # a TaskSim: seed and device are the SimEnv's
        seed, device = options.pop("seed", None), options.pop("device", None)
        env = SimEnv(cls(**options), seed=seed, device=device)
    if env.task != task:
        env.close()
        raise ValueError(
            f"task {task!r} is registered as {info.env!r}, whose simulation says task {env.task!r}; "
            f"set task = {task!r} on its TaskSim class"
        )
    _check_groups_fit(task, info.action_groups, int(env.action_spec.shape[-1]))
    return env


GYM_METADATA: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 20}
"""What the gymnasium front end declares (``SimGymEnv.metadata``): 20 Hz is both tasks' control rate."""


def _make_gym(task: str, *, render_mode: str | None = None, privileged: bool = False, **options: Any) -> SimGymEnv:
    from tvr_rl.envs.base import SimGymEnv

    if render_mode is not None and render_mode not in GYM_METADATA["render_modes"]:
        # Before building the simulation, which would otherwise open (and leak) a simulator first.
        raise ValueError(f"render_mode must be None or one of {GYM_METADATA['render_modes']}, got {render_mode!r}")
    env = make_env(task, **options)
    return SimGymEnv(env.sim, render_mode=render_mode, privileged=privileged)


# gymnasium.make reads the creator's render modes (to wrap "human" and "rgb_array_list" requests).
_make_gym.metadata = GYM_METADATA  # type: ignore[attr-defined]


def _register_gym(info: TaskInfo) -> None:
    import gymnasium as gym

    spec = gym.registry.get(info.gym_id)
    if spec is None:
        gym.register(id=info.gym_id, entry_point=_make_gym, kwargs={"task": info.name})
    elif spec.kwargs.get("task") != info.name:
        raise ValueError(
            f"gym_id {info.gym_id!r} of task {info.name!r} is taken in gymnasium's registry; choose another id"
        )


def register_gym_envs() -> None:
    """Register every task that has a ``gym_id`` with gymnasium (``gymnasium.make("tvr_rl/LapJoint-v0",
    render_mode="rgb_array")``); :func:`register_task` already does it for each task it adds. ``gymnasium.make``
    takes the task's ``make_env`` options, ``render_mode`` (``None`` or ``"rgb_array"``) and ``privileged``
    (see :class:`SimGymEnv`)."""
    for info in _TASKS.values():
        if info.gym_id is not None:
            _register_gym(info)


def __getattr__(name: str) -> Any:
    # The env base classes import torch and TorchRL: only on first use, so that reading the registry (the
    # CLI's --task choices) stays cheap.
    if name in ("PRIVILEGED_KEYS", "KeySpec", "SimEnv", "SimGymEnv", "StepResult", "TaskSim"):
        return getattr(importlib.import_module("tvr_rl.envs.base"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# The built-in tasks: what the paper's two tasks need besides their simulators (docs/tasks/*.md).
register_task(
    "lap_joint",
    "tvr_rl.envs.lap_joint:LapJointEnv",
    # B starts ~0.1 m from the seat: the distance reward starts near -1.
    distance_gamma=10.0,
    # Translation and rotation each keep their own cone (a 45 degree turn of a 6-D vector could otherwise
    # swap translation for rotation).
    action_groups=[[0, 1, 2], [3, 4, 5]],
    # PyBullet in DIRECT mode renders with its CPU TinyRenderer and holds no GPU, GL or thread state.
    fork_safe=True,
    gym_id="tvr_rl/LapJoint-v0",
    policies="tvr_rl.demos.lap_joint_policies",
)
register_task(
    "door",
    "tvr_rl.envs.door:DoorEnv",
    # The gripper starts ~0.26 m from the handle (the reward starts near -0.5).
    distance_gamma=2.0,
    # The same translation and rotation cones; the 7th dimension, the gripper, is in no group: copied from the demo.
    action_groups=[[0, 1, 2], [3, 4, 5]],
    # robosuite's EGL contexts (with Mesa, llvmpipe's rasteriser threads) do not survive a fork: spawned.
    fork_safe=False,
    gym_id="tvr_rl/Door-v0",
    policies="tvr_rl.demos.door_policies",
)

for _module in filter(None, (m.strip() for m in os.environ.get(TASK_MODULES_VAR, "").split(","))):
    importlib.import_module(_module)

__all__ = [
    "GYM_METADATA",
    "PRIVILEGED_KEYS",
    "TASKS",
    "TASK_MODULES_VAR",
    "KeySpec",
    "SimEnv",
    "SimGymEnv",
    "StepResult",
    "TaskInfo",
    "TaskSim",
    "env_class",
    "make_env",
    "register_task",
    "task_info",
    "task_options",
]
