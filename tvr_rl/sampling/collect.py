"""Where TVFS runs: this process and ``workers - 1`` worker processes, each with its own env (Sec. III-A).

The dataset is made of parts with fixed row ranges (:mod:`tvr_rl.sampling.dataset`): a demo's own
transitions, or one seed state's ``N`` branches. Every process runs whole parts with a
:class:`PartSampler` (its env, the demos it has mapped, the dataset memmap) and writes their rows
itself; :func:`sample_parts` hands the parts out, one queue for all processes.
"""

from __future__ import annotations

import collections
import json
import multiprocessing as mp
import os
import sys
import threading
import time
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDict

from tvr_rl.sampling import dataset as ds
from tvr_rl.sampling.branches import (
    SeedState,
    branch_generator,
    replay_demo,
    rollout_buffer,
    sample_seed_state,
    tvfs_env,
)
from tvr_rl.sampling.variance import TemporalVariance

START_METHODS = ("auto", "fork", "forkserver", "spawn")


def resolve_start_method(task: str, start_method: str = "auto") -> str:
    """How worker processes start: ``"auto"`` forks on Linux for tasks that survive a fork, else spawns.

    A forked worker starts in milliseconds with everything this process imported; a spawned one first
    imports torch, TorchRL and the simulator (~3 s each, measured on the lap joint), which a short run
    feels. A task may fork when its registry entry says so (:attr:`tvr_rl.envs.TaskInfo.fork_safe`: the lap
    joint, not the door: EGL).
    """
    from tvr_rl.envs import TASKS

    fork_safe = task in TASKS and TASKS[task].fork_safe
    if start_method not in START_METHODS:
        raise ValueError(f"start_method must be one of {list(START_METHODS)}, got {start_method!r}")
    if start_method == "auto":
        fork = fork_safe and sys.platform.startswith("linux")
        return "fork" if fork else "spawn"
    if start_method not in mp.get_all_start_methods():
        raise ValueError(
            f"start_method {start_method!r} is not available on {sys.platform}; "
            f"available: {mp.get_all_start_methods()} (or 'auto')"
        )
    if start_method == "fork" and not fork_safe:
        raise ValueError(
            f"start_method 'fork' is unsafe for task {task!r} (its renderer's GL state does not survive a fork); "
            "use 'spawn' or 'auto'"
        )
    return start_method


@dataclass(frozen=True)
class DemoInfo:
    """One demo to sample from: its id (position in the directory), name, data and env options.

    Pickled without ``td`` (a worker maps the demo from ``path``).
    """

    demo_id: int
    name: str
    td: TensorDict | None
    env_options: dict[str, Any]
    replay: bool  # re-render the demo's own transitions (image_size differs from the recording)
    path: str = ""

    @property
    def length(self) -> int:
        return int(self.td.shape[0])

    def __getstate__(self) -> dict[str, Any]:
        return {**self.__dict__, "td": None}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)


@dataclass(frozen=True)
class Part:
    """A part of the dataset: demo ``demo``'s own transitions (``seed_index=None``) or the branches of its
    seed state ``seed_index`` at demo step ``step``; it owns rows ``[offset, offset + rows)``."""

    name: str
    demo: DemoInfo
    seed_index: int | None
    step: int
    rows: int
    offset: int = 0


@dataclass(frozen=True)
class SamplingOptions:
    """What every part of one run shares (picklable: sent to the worker processes).

    ``variance`` holds the arguments of :class:`TemporalVariance` (``kernel``, ``theta_min``, ``theta_max``,
    ``points``), which each process builds from them; ``rng_seed`` is the root of every branch's generator
    (the ``seed`` of :func:`~tvr_rl.sampling.sample`), ``interval`` the demo steps between seed states.
    """

    task: str
    variance: dict[str, Any]
    groups: list[list[int]]
    norm: Any
    interval: int
    branches: int
    steps_per_branch: int
    rng_seed: int
    workers: int = 1
    start_method: str = "spawn"


class PartSampler:
    """Runs parts in one process and writes their rows: an env per env options, each demo mapped once.

    A part whose demo comes without its data (pickled to a worker process) maps it from the demo's path.

    Args:
        options: the run's options.
        writer: the dataset being written.
        action_dim: the demos' action size (an env of another is refused).
    """

    def __init__(self, options: SamplingOptions, writer: ds.PairWriter, action_dim: int):
        self.options = options
        self.writer = writer
        self.action_dim = action_dim
        self.demos: dict[str, TensorDict] = {}  # mapped here, by path
        self.variance = TemporalVariance(**options.variance)
        self._env, self._env_key = None, None
        self._buffer = None  # where the env's branches roll out, reused part after part (its pages stay mapped)

    def env(self, env_options: dict[str, Any]):
        """The TVFS env (:func:`~tvr_rl.sampling.branches.tvfs_env`) for ``env_options``, built on first use."""
        key = json.dumps(env_options, sort_keys=True)
        if self._env_key != key:
            self.close()
            o = self.options
            self._env = tvfs_env(o.task, env_options, self.variance, o.groups, o.norm)
            self._env_key = key
            self._buffer = rollout_buffer(self._env, o.branches, o.steps_per_branch)
            env_dim = int(self._env.base_env.action_spec.shape[-1])
            if env_dim != self.action_dim:
                raise ValueError(f"demos have {self.action_dim}-D actions, the {o.task} env {env_dim}-D")
        return self._env

    def pairs(self, part: Part) -> TensorDict:
        """The pairs of ``part``, computed on this process's env."""
        demo = self.demos.get(part.demo.path) if part.demo.td is None else part.demo.td
        if demo is None:
            from tvr_rl.demos.storage import load_demo

            demo = self.demos[part.demo.path] = load_demo(part.demo.path)
        env = self.env(part.demo.env_options)
        demo_id = part.demo.demo_id
        if part.seed_index is None:
            return replay_demo(env, demo, demo_id)
        o = self.options
        seed_state = SeedState.of_demo(demo, demo_id, part.seed_index, part.step, o.steps_per_branch)
        generators = [branch_generator(o.rng_seed, demo_id, part.seed_index, b) for b in range(o.branches)]
        return sample_seed_state(env, seed_state, generators, out=self._buffer)

    def run(self, part: Part) -> int:
        """Compute ``part`` and write it with its marker; return its rows (before the next part reuses the buffer)."""
        pairs = self.pairs(part)
        ds.write_part(self.writer, part.name, pairs, part.offset)
        return int(pairs.shape[0])

    def close(self) -> None:
        if self._env is not None:
            self._env.close()
        self._env, self._env_key, self._buffer = None, None, None


# ----------------------------------------------------------------------------- worker processes
PARENT_POLL_S = 0.5

_SAMPLER: PartSampler | None = None  # a worker process's sampler (ProcessPoolExecutor runs module functions)


def _worker_init(parent: int, options: SamplingOptions, out_dir: str, total: int, action_dim: int) -> None:
    global _SAMPLER
    torch.set_num_threads(1)
    _exit_with_parent(parent)
    _SAMPLER = PartSampler(options, ds.PairWriter(out_dir, total), action_dim)


def _worker_run(part: Part) -> int:
    return _SAMPLER.run(part)


def _exit_with_parent(parent: int, every: float = PARENT_POLL_S) -> None:
    """End this worker as soon as process ``parent`` is gone (a ``kill -9`` of ``tvr-rl sample``).

    A pool worker otherwise outlives its parent, blocked on its task queue forever, with its env and the
    resource tracker it holds open. Polled with ``os.getppid()`` (the worker is re-parented when its
    parent dies), not ``PR_SET_PDEATHSIG``: that signal follows the *thread* that started the worker,
    and the executor may start one from a feeder thread that ends before the run does.
    """

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(every)
        os._exit(1)

    if os.getppid() != parent:  # the parent died before this worker got here
        os._exit(1)
    threading.Thread(target=watch, name="tvfs-parent-watch", daemon=True).start()


class _PartQueue:
    """The parts left to run, shared by this process's loop and the threads that feed the worker processes."""

    def __init__(self, parts: Iterable[Part], bar):
        self._parts = collections.deque(parts)
        self._lock = threading.Lock()
        self._bar = bar
        self.stopped = threading.Event()

    def take(self) -> Part | None:
        with self._lock:
            return self._parts.popleft() if self._parts and not self.stopped.is_set() else None

    def __iter__(self):
        return iter(self.take, None)

    def update(self, rows: int) -> None:  # the progress bar, from any thread
        with self._lock:
            self._bar.update(rows)


def sample_parts(parts: list[Part], options: SamplingOptions, writer: ds.PairWriter, bar, action_dim: int) -> None:
    """Run ``parts``: ``options.workers`` envs side by side, this process's and ``workers - 1`` worker processes'.

    Every process takes the next part from one queue as soon as it has written its last, so none waits on
    another, and the time a worker takes to start is spent sampling here. Only a part's identity goes to a
    worker (the demo is memory-mapped there from its path) and only its row count comes back.

    Args:
        parts: the parts to compute, in dataset order.
        options: the run's options (``workers``, ``start_method``).
        writer: the dataset being written.
        bar: a progress bar (``update(rows)``).
        action_dim: the demos' action size.
    """
    from concurrent.futures import Future, ProcessPoolExecutor

    here = PartSampler(options, writer, action_dim)
    queue = _PartQueue(parts, bar)
    errors: list[BaseException] = []
    pool = feeders = None

    def submit(part: Part | None) -> Future | None:
        return None if part is None else pool.submit(_worker_run, part)

    def feed(future: Future | None) -> None:  # one thread per worker process: keep it busy
        try:
            while future is not None:
                queue.update(future.result())
                future = submit(queue.take())
        except BaseException as err:  # noqa: BLE001 - re-raised by the main thread
            errors.append(err)
            queue.stopped.set()

    try:
        if options.workers > 1:
            pool = ProcessPoolExecutor(
                options.workers - 1,
                mp_context=mp.get_context(options.start_method),
                initializer=_worker_init,
                initargs=(os.getpid(), options, str(writer.out_dir), writer.total, action_dim),
            )
            # The first parts are submitted from this thread, before any other starts: a forked worker
            # then copies a process with no thread of ours running.
            first = [submit(queue.take()) for _ in range(options.workers - 1)]
            feeders = [threading.Thread(target=feed, args=(f,), name="tvfs-feed", daemon=True) for f in first]
            for thread in feeders:
                thread.start()
        for part in queue:
            queue.update(here.run(part))
    except BaseException:
        queue.stopped.set()  # workers finish (and mark) the part they run; nothing new starts
        raise
    finally:
        here.close()
        for thread in feeders or []:
            thread.join()
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)
    if errors:
        raise errors[0]
