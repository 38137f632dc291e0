"""The tasks as TorchRL envs, and a registry to build them by name.

Examples:
    >>> from tvr_rl.envs import make_env
    >>> env = make_env("lap_joint", image_size=64)
    >>> td = env.reset()
    >>> td["pixels"].shape
    torch.Size([64, 64, 3])
"""

from __future__ import annotations

import importlib
import inspect
from typing import Any

from tvr_rl.envs.base import PRIVILEGED_KEYS, KeySpec, SimEnv, SimGymEnv, StepResult, TaskSim

# task name -> (module, TorchRL env class, gymnasium id). Modules import lazily so that using the
# lap joint never imports robosuite (and MuJoCo's GL setup) and vice versa.
TASKS: dict[str, tuple[str, str, str]] = {
    "lap_joint": ("tvr_rl.envs.lap_joint", "LapJointEnv", "tvr_rl/LapJoint-v0"),
    "door": ("tvr_rl.envs.door", "DoorEnv", "tvr_rl/Door-v0"),
}

# Tasks whose simulator a forked worker process can use: PyBullet in DIRECT mode renders with its CPU
# TinyRenderer and holds no GPU, GL or thread state. robosuite's EGL contexts (with Mesa, llvmpipe's
# rasteriser threads) do not survive a fork, so door workers are spawned.
FORK_SAFE_TASKS: frozenset[str] = frozenset({"lap_joint"})


def env_class(task: str) -> type[SimEnv]:
    """The TorchRL env class registered for ``task``."""
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; valid tasks: {sorted(TASKS)}")
    module, cls, _ = TASKS[task]
    return getattr(importlib.import_module(module), cls)


def task_options(task: str) -> list[str]:
    """The option names ``make_env(task, ...)`` accepts."""
    params = inspect.signature(env_class(task).__init__).parameters
    return [name for name in params if name != "self" and params[name].kind == inspect.Parameter.KEYWORD_ONLY]


def recorded_render_options(task: str, env_options: dict[str, Any]) -> dict[str, Any]:
    """The rendering options a recording was made with (``camera_quality``, ``reflections``), from its
    ``env_options``; door recordings from before ``camera_quality`` existed were rendered ``"full"``."""
    out = {key: env_options[key] for key in ("camera_quality", "reflections") if key in env_options}
    if task == "door" and env_options.get("camera", True):
        out.setdefault("camera_quality", "full")
    return out


def make_env(task: str, **options: Any) -> SimEnv:
    """Build the TorchRL env of ``task`` with ``options`` (see ``task_options(task)``).

    Raises:
        ValueError: for an unknown task or option, listing the valid ones.
    """
    cls = env_class(task)
    valid = task_options(task)
    unknown = sorted(set(options) - set(valid))
    if unknown:
        raise ValueError(f"unknown option(s) {unknown} for task {task!r}; valid options: {valid}")
    return cls(**options)


def _make_gym(task: str, *, render_mode: str | None = None, privileged: bool = False, **options: Any) -> SimGymEnv:
    if render_mode is not None and render_mode not in SimGymEnv.metadata["render_modes"]:
        # Before building the simulation, which would otherwise open (and leak) a simulator first.
        raise ValueError(f"render_mode must be None or one of {SimGymEnv.metadata['render_modes']}, got {render_mode!r}")
    env = make_env(task, **options)
    return SimGymEnv(env.sim, render_mode=render_mode, privileged=privileged)


# gymnasium.make reads the creator's render modes (to wrap "human" and "rgb_array_list" requests).
_make_gym.metadata = SimGymEnv.metadata  # type: ignore[attr-defined]


def register_gym_envs() -> None:
    """Register every task with gymnasium (``gymnasium.make("tvr_rl/LapJoint-v0", render_mode="rgb_array")``).

    ``gymnasium.make`` takes the task's ``make_env`` options, ``render_mode`` (``None`` or ``"rgb_array"``) and
    ``privileged`` (see :class:`SimGymEnv`).
    """
    import gymnasium as gym

    for task, (_, _, gym_id) in TASKS.items():
        if gym_id not in gym.registry:
            gym.register(id=gym_id, entry_point=_make_gym, kwargs={"task": task})


register_gym_envs()

__all__ = ["FORK_SAFE_TASKS", "PRIVILEGED_KEYS", "TASKS", "KeySpec", "SimEnv", "SimGymEnv", "StepResult", "TaskSim", "env_class", "make_env", "task_options"]
