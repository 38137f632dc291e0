"""Record a set of scripted demonstrations to a directory (what ``tvr-rl demo`` runs)."""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from tvr_rl.demos.policies import make_policy
from tvr_rl.demos.storage import demo_success, record_demo, save_demo
from tvr_rl.envs import make_env
from tvr_rl.io import write_json_atomic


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
) -> dict[str, Any]:
    """Record ``episodes`` demos of ``policy`` on ``task`` into ``out`` (one ``demo_XXXX/`` each).

    Episode ``i`` is seeded with ``seed + i`` (env reset distribution and the policy's own noise), so
    each demo can be reproduced alone from its metadata. Episodes end at the first success (the
    goal state is the demo's last observation) or at the horizon. The whole set is written beside
    ``out`` and moved into place at the end: a killed run leaves ``out`` as it was.

    Returns:
        the summary also written to ``out/summary.json``:
        ``task, policy, episodes, seed, success_rate, mean_length, env_options, seconds``.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{out} is a file; pass a folder (or a new path) for the demos")
    if out.exists() and any(out.iterdir()) and not overwrite:
        raise FileExistsError(f"{out} already exists and is not empty; pass --overwrite to replace it")
    options = {"terminate_on_success": True, **(env_options or {})}
    env = make_env(task, **options)
    make_policy(task, policy, env, seed)  # fail on a bad name before any work
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent))
    start = time.perf_counter()
    successes, lengths = [], []
    try:
        bar = tqdm(range(episodes), desc=f"{task}/{policy}", unit="demo", disable=not progress)
        for i in bar:
            env.set_seed(seed + i)
            demo = record_demo(env, make_policy(task, policy, env, seed + i))
            save_demo(
                demo,
                staging / f"demo_{i:04d}",
                metadata={"task": task, "env_options": env.options, "seed": seed + i, "policy": policy},
            )
            successes.append(demo_success(demo))
            lengths.append(demo.shape[0])
            bar.set_postfix(success=f"{sum(successes)}/{len(successes)}", length=lengths[-1])
        summary = {
            "task": task,
            "policy": policy,
            "episodes": episodes,
            "seed": seed,
            "success_rate": sum(successes) / episodes,
            "mean_length": sum(lengths) / episodes,
            "env_options": env.options,
            "seconds": round(time.perf_counter() - start, 2),
        }
        write_json_atomic(staging / "summary.json", summary)
        if out.exists():
            old = out.with_name(f".{out.name}.old-{os.getpid()}")
            os.rename(out, old)
            os.rename(staging, out)
            shutil.rmtree(old)
        else:
            os.rename(staging, out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    finally:
        env.close()
    return summary
