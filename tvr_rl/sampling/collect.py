"""How TVFS units run: in this process, in a pool of worker processes, or in a TorchRL ``ParallelEnv``.

A unit is one chunk of the dataset with a fixed row range — a demo's own transitions or one seed's
``N`` branches. Whoever runs a unit writes its rows into the dataset memmap
(:func:`tvr_rl.sampling.dataset.write_chunk`), so the backends differ only in where the env steps run.
"""

from __future__ import annotations

import collections
import dataclasses
import itertools
import json
import multiprocessing as mp
import os
import sys
import threading
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase

from tvr_rl.sampling import dataset as ds
from tvr_rl.sampling.branches import (
    BranchJob,
    BranchRunner,
    DemoActionPolicy,
    branch_generator,
    branch_pairs,
    demo_tau,
)
from tvr_rl.sampling.cone import ConePolicy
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
    """One demo to sample from: its id (position in the directory), name, data and env options."""

    demo_id: int
    name: str
    td: TensorDict
    env_options: dict[str, Any]
    replay: bool  # re-render the demo's own transitions (image_size differs from the recording)
    path: str = ""

    @property
    def length(self) -> int:
        return int(self.td.shape[0])


def _jobs_for_seed(
    demo: DemoInfo, seed_index: int, start: int, branches: int, steps: int, seed: int
) -> list[BranchJob]:
    t = torch.arange(start, start + steps)
    actions = demo.td.get("action")[start : start + steps].clone()
    taus = demo_tau(t, demo.length)
    state = demo.td.get("sim_state")[start].clone()
    return [
        BranchJob(
            demo.demo_id,
            seed_index,
            b,
            start,
            state,
            actions,
            taus,
            branch_generator(seed, demo.demo_id, seed_index, b),
        )
        for b in range(branches)
    ]


def _replay_jobs(demo: DemoInfo) -> list[BranchJob]:
    """The demo's own steps as one-step branches with ``theta = 0`` (used to re-render at another size)."""
    acts, states = demo.td.get("action"), demo.td.get("sim_state")
    gen = torch.Generator().manual_seed(0)
    return [
        BranchJob(
            demo.demo_id,
            -1,
            -1,
            t,
            states[t].clone(),
            acts[t : t + 1].clone(),
            demo_tau(t, demo.length).reshape(1),
            gen,
        )
        for t in range(demo.length)
    ]


# ----------------------------------------------------------------------------- the entry point
@dataclass(frozen=True)
class _Unit:
    """One chunk of the dataset: a demo's own transitions (``seed_index=None``) or one seed's branches."""

    name: str
    demo: DemoInfo
    seed_index: int | None
    start: int
    size: int
    offset: int = 0  # first row of the unit in the dataset


@dataclass(frozen=True)
class _UnitContext:
    """What every unit of one run shares (picklable, sent to pool workers)."""

    task: str
    variance: tuple  # (kernel, theta_min, theta_max, points): rebuilt in each process
    groups: list[list[int]]
    norm: Any
    branches: int
    steps: int
    seed: int
    start_method: str = "spawn"

    def policies(self) -> dict[bool, ConePolicy | DemoActionPolicy]:
        kernel, lo, hi, points = self.variance
        cone = ConePolicy(TemporalVariance(kernel, lo, hi, points=points), dims=self.groups, norm=self.norm)
        return {False: cone, True: DemoActionPolicy()}

    def jobs(self, unit: _Unit) -> list[BranchJob]:
        if unit.seed_index is None:
            return _replay_jobs(unit.demo)
        return _jobs_for_seed(unit.demo, unit.seed_index, unit.start, self.branches, self.steps, self.seed)


def _pairs_of(roll: TensorDictBase, job: BranchJob, obs_keys: Sequence[str], replay: bool) -> TensorDict:
    pairs = branch_pairs(roll, job, obs_keys)
    if replay:
        pairs.set("step_in_branch", torch.full_like(pairs.get("step_in_branch"), -1))
        pairs.set("is_demo", torch.ones_like(pairs.get("is_demo")))
    return pairs


def _unit_chunk(unit: _Unit, ctx: _UnitContext, runner: BranchRunner, policies, bar=None) -> TensorDict:
    """All pairs of one unit, run on a one-env runner."""
    replay = unit.seed_index is None
    jobs = ctx.jobs(unit)
    pieces = [_pairs_of(roll, job, runner.obs_keys, replay) for roll, job in zip(runner.run(jobs, policies[replay]), jobs, strict=True)]
    chunk = torch.cat(pieces)
    if bar is not None:
        bar.update(chunk.shape[0])
    return chunk


def _collect_in_process(
    units: Iterable[_Unit], ctx: _UnitContext, store: ds.PairStore, bar, action_dim: int
) -> None:
    """Run ``units`` (any iterable, consumed lazily) on one env in this process, building it per env options."""
    runner, key = None, None
    policies = ctx.policies()
    try:
        for unit in units:
            if runner is None or key != unit.demo.env_options:
                if runner is not None:
                    runner.close()
                runner, key = BranchRunner(ctx.task, unit.demo.env_options, 1), unit.demo.env_options
                if runner.action_dim != action_dim:
                    raise ValueError(f"demos have {action_dim}-D actions, the {ctx.task} env {runner.action_dim}-D")
            ds.write_chunk(store, unit.name, _unit_chunk(unit, ctx, runner, policies, bar), unit.offset)
    finally:
        if runner is not None:
            runner.close()


_WORKER_STATE: dict[str, Any] = {}


PARENT_POLL_S = 0.5


def _pool_init(parent: int) -> None:
    torch.set_num_threads(1)
    _exit_with_parent(parent)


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


def _pool_unit(unit: _Unit, ctx: _UnitContext, out_dir: str, total: int) -> tuple[str, int]:
    """Run one unit in a pool worker (its own env, built once per env options) and write its rows."""
    from tvr_rl.demos.storage import load_demo

    key = json.dumps(unit.demo.env_options, sort_keys=True)
    if _WORKER_STATE.get("key") != key:
        if "runner" in _WORKER_STATE:
            _WORKER_STATE["runner"].close()
        _WORKER_STATE.update(key=key, runner=BranchRunner(ctx.task, unit.demo.env_options, 1), policies=ctx.policies())
    demos = _WORKER_STATE.setdefault("demos", {})
    if unit.demo.path not in demos:
        demos[unit.demo.path] = load_demo(unit.demo.path)
    unit = dataclasses.replace(unit, demo=DemoInfo(**{**unit.demo.__dict__, "td": demos[unit.demo.path]}))
    if _WORKER_STATE.get("store_dir") != out_dir:  # the memmap is opened once per worker and run
        _WORKER_STATE.update(store_dir=out_dir, store=ds.PairStore(out_dir, total))
    chunk = _unit_chunk(unit, ctx, _WORKER_STATE["runner"], _WORKER_STATE["policies"])
    ds.write_chunk(_WORKER_STATE["store"], unit.name, chunk, unit.offset)
    return unit.name, chunk.shape[0]


class _UnitQueue:
    """The units left to run, shared by this process's loop and the threads that feed the worker processes."""

    def __init__(self, units: Iterable[_Unit], bar):
        self._units = collections.deque(units)
        self._lock = threading.Lock()
        self._bar = bar
        self.stopped = threading.Event()

    def take(self) -> _Unit | None:
        with self._lock:
            return self._units.popleft() if self._units and not self.stopped.is_set() else None

    def __iter__(self):
        return iter(self.take, None)

    def update(self, rows: int) -> None:  # the progress bar, from any thread
        with self._lock:
            self._bar.update(rows)


def _collect_in_pool(
    units: list[_Unit], ctx: _UnitContext, store: ds.PairStore, bar, workers: int, action_dim: int
) -> None:
    """``workers`` envs side by side: this process and ``workers - 1`` worker processes, each running whole units.

    Every process takes the next unit from one queue as soon as it has written its last, so none waits
    on another, and the time a worker takes to start is spent sampling here. Only a unit's identity goes
    to a worker (the demo is memory-mapped there from its path) and only its row count comes back.
    """
    from concurrent.futures import Future, ProcessPoolExecutor

    queue = _UnitQueue(units, bar)
    errors: list[BaseException] = []

    def submit(unit: _Unit | None) -> Future | None:
        if unit is None:
            return None
        light = dataclasses.replace(unit, demo=DemoInfo(**{**unit.demo.__dict__, "td": None}))
        return pool.submit(_pool_unit, light, ctx, str(store.out_dir), store.total)

    def feed(future: Future | None) -> None:  # one thread per worker process: keep it busy
        try:
            while future is not None:
                queue.update(future.result()[1])
                future = submit(queue.take())
        except BaseException as err:  # noqa: BLE001 - re-raised by the main thread
            errors.append(err)
            queue.stopped.set()

    pool = ProcessPoolExecutor(
        workers - 1, mp_context=mp.get_context(ctx.start_method), initializer=_pool_init, initargs=(os.getpid(),)
    )
    feeders: list[threading.Thread] = []
    try:
        # The first units are submitted from this thread, before any other starts: a forked worker
        # then copies a process with no thread of ours running.
        first = [submit(queue.take()) for _ in range(workers - 1)]
        feeders = [threading.Thread(target=feed, args=(f,), name="tvfs-feed", daemon=True) for f in first]
        for thread in feeders:
            thread.start()
        _collect_in_process(queue, ctx, store, queue, action_dim)
    except BaseException:
        queue.stopped.set()  # workers finish (and mark) the unit they run; nothing new starts
        raise
    finally:
        for thread in feeders:
            thread.join()
        pool.shutdown(wait=True, cancel_futures=True)
    if errors:
        raise errors[0]


def _collect_parallel_env(
    units: list[_Unit], ctx: _UnitContext, store: ds.PairStore, bar, workers: int, action_dim: int
) -> None:
    """``workers`` branches side by side in one TorchRL ``ParallelEnv`` (lock-step)."""
    policies = ctx.policies()
    runner, runner_key = None, None

    def segment_key(u: _Unit):
        return json.dumps(u.demo.env_options, sort_keys=True), u.seed_index is None

    try:
        # Branches of consecutive seeds (of every demo with the same env options) are batched
        # together, so that all workers stay busy even when N is not a multiple of the worker count.
        for key, segment in itertools.groupby(units, key=segment_key):
            segment = list(segment)
            replay = key[1]
            if runner is None or runner_key != key[0]:
                if runner is not None:
                    runner.close()
                runner = BranchRunner(ctx.task, segment[0].demo.env_options, workers, start_method=ctx.start_method)
                runner_key = key[0]
                if runner.action_dim != action_dim:
                    raise ValueError(f"demos have {action_dim}-D actions, the {ctx.task} env {runner.action_dim}-D")
            unit_jobs = [ctx.jobs(u) for u in segment]
            flat = [(ui, job) for ui, jobs in enumerate(unit_jobs) for job in jobs]
            results: dict[int, list[TensorDict]] = {}
            for b in range(0, len(flat), workers):
                batch = flat[b : b + workers]
                rolls = runner.run([job for _, job in batch], policies[replay])
                for (ui, job), roll in zip(batch, rolls, strict=True):
                    results.setdefault(ui, []).append(_pairs_of(roll, job, runner.obs_keys, replay))
                    bar.update(results[ui][-1].shape[0])
                    if len(results[ui]) == len(unit_jobs[ui]):
                        ds.write_chunk(store, segment[ui].name, torch.cat(results.pop(ui)), segment[ui].offset)
    finally:
        if runner is not None:
            runner.close()
