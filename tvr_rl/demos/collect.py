"""Record a set of scripted demonstrations to a directory (what ``tvr-rl demo`` runs)."""

from __future__ import annotations

import os
import shutil
import time
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from tvr_rl.demos.policies import make_policy
from tvr_rl.demos.storage import demo_success, record_demo, save_demo
from tvr_rl.envs import make_env
from tvr_rl.io import staging_dir, write_json_atomic


def settle(demo, settle_steps: int):
    """``demo`` cut ``settle_steps`` steps after its first success (whole if it never succeeds), its last step
    marked ``terminated``: the demonstrator finished the task and stopped."""
    success = demo.get(("next", "success")).reshape(-1)
    if not bool(success.any()):
        return demo
    end = min(int(success.int().argmax()) + settle_steps + 1, demo.shape[0])
    demo = demo[:end].clone()
    for key in ("terminated", "done"):
        if ("next", key) in demo.keys(True):
            demo["next", key][-1] = True
    if ("next", "truncated") in demo.keys(True):
        demo["next", "truncated"][-1] = False
    return demo


def record_demos(
    task: str,
    policy: str,
    out: str | os.PathLike,
    *,
    episodes: int = 2,
    seed: int = 0,
    env_options: dict[str, Any] | None = None,
    overwrite: bool = False,
    progress: bool = True,
    settle_steps: int = 0,
) -> dict[str, Any]:
    """Record ``episodes`` demos of ``policy`` on ``task`` into ``out`` (one ``demo_XXXX/`` each).

    Episode ``i`` is seeded with ``seed + i`` (env reset distribution and the policy's own noise), so
    each demo can be reproduced alone from its metadata. Episodes end at the first success (the
    goal state is the demo's last observation) or at the horizon; with ``settle_steps`` N > 0 (ours),
    the demonstrator goes on for N steps after its first success, so that the last observation is the
    finished task rather than the edge of the success region (the lap joint's expert is seated 1.5-1.7 mm
    above the seat at its first success, and seats fully 4 steps later). The whole set is written beside
    ``out`` and moved into place at the end: a killed run leaves ``out`` as it was.

    Returns:
        the summary also written to ``out/summary.json``:
        ``task, policy, settle_steps, episodes, seed, success_rate, mean_length, env_options, seconds``.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0 (numpy seeds are non-negative), got {seed!r}")
    if not (isinstance(settle_steps, int) and settle_steps >= 0):
        raise ValueError(
            f"settle_steps must be an integer >= 0 (steps recorded after the first success), got {settle_steps!r}"
        )
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{out} is a file; pass a folder (or a new path) for the demos")
    if out.exists() and any(out.iterdir()) and not overwrite:
        raise FileExistsError(f"{out} already exists and is not empty; pass --overwrite to replace it")
    options = {"terminate_on_success": settle_steps == 0, **(env_options or {})}
    env = make_env(task, **options)
    make_policy(task, policy, env, seed)  # fail on a bad name before any work
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = staging_dir(out.parent, out.name)
    start = time.perf_counter()
    successes, lengths = [], []
    try:
        bar = tqdm(range(episodes), desc=f"{task}/{policy}", unit="demo", disable=not progress)
        for i in bar:
            env.set_seed(seed + i)
            demo = record_demo(env, make_policy(task, policy, env, seed + i))
            if settle_steps:
                demo = settle(demo, settle_steps)
            metadata = {"task": task, "env_options": env.options, "seed": seed + i, "policy": policy}
            if settle_steps:
                metadata["settle_steps"] = settle_steps
            save_demo(demo, staging / f"demo_{i:04d}", metadata=metadata)
            successes.append(demo_success(demo))
            lengths.append(demo.shape[0])
            bar.set_postfix(success=f"{sum(successes)}/{len(successes)}", length=lengths[-1])
        summary = {
            "task": task,
            "policy": policy,
            "settle_steps": settle_steps,
            "episodes": episodes,
            "seed": seed,
            "success_rate": sum(successes) / episodes,
            "mean_length": sum(lengths) / episodes,
            "env_options": env.options,
            "seconds": round(time.perf_counter() - start, 2),
        }
        write_json_atomic(staging / "summary.json", summary)
        _move_into_place(staging, out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    finally:
        env.close()
    return summary


def _move_into_place(staging: Path, out: Path) -> None:
    """Rename the finished ``staging`` directory to ``out``; an ``out`` already there is first moved aside
    (``.<name>.old-<pid>`` beside it) and removed once ``staging`` has taken its place."""
    if out.exists():
        old = out.with_name(f".{out.name}.old-{os.getpid()}")
        os.rename(out, old)
        os.rename(staging, out)
        shutil.rmtree(old)
    else:
        os.rename(staging, out)
