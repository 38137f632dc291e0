"""Where TVFS runs: this process and ``workers - 1`` worker processes, or ``workers`` Ray actors, each with its
own env (Sec. III-A).

The dataset is made of parts with fixed row ranges (:mod:`tvr_rl.sampling.dataset`): a demo's own
transitions, or one seed state's ``N`` branches. Every process (or Ray actor, :class:`RayPartSampler`) runs
whole parts with a :class:`PartSampler` (its env, the demos it has mapped, the dataset memmap) and writes
their rows itself; :func:`sample_parts` hands the parts out, one queue for all of them.
"""

from __future__ import annotations

import collections
import dataclasses
import hashlib
import json
import multiprocessing as mp
import os
import socket
import sys
import threading
import time
import warnings
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict

import tvr_rl.sampling.dataset as ds
from tvr_rl.extras import missing_extra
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
BACKENDS = ("process", "ray")
RAY_PARTS_AHEAD = 2  # parts queued on each Ray actor at a time
RAY_DRIVER_SAMPLES = True  # the driver samples parts itself while Ray and its actors start


def check_backend(backend: str, address: str | None, start_method: str) -> None:
    """Refuse an unknown ``backend``, and the options of one backend given to the other (before any work)."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {list(BACKENDS)}, got {backend!r}; pass e.g. --backend ray")
    if backend != "ray" and address is not None:
        raise ValueError(
            f"address={address!r} is a Ray cluster's, but backend={backend!r}; "
            "pass backend='ray' (--backend ray) too, or drop the address"
        )
    if backend == "ray" and start_method != "auto":
        raise ValueError(
            f"start_method={start_method!r} is for backend='process' (worker processes); Ray starts its own "
            "actors: drop start_method (--start-method)"
        )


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
    backend: str = "process"
    address: str | None = None  # backend="ray": the cluster to join (connect_ray)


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

    def left(self) -> int:
        """Parts not taken yet (0 once stopped)."""
        with self._lock:
            return 0 if self.stopped.is_set() else len(self._parts)

    def update(self, rows: int) -> None:  # the progress bar, from any thread
        with self._lock:
            self._bar.update(rows)


def sample_parts(parts: list[Part], options: SamplingOptions, writer: ds.PairWriter, bar, action_dim: int) -> None:
    """Run ``parts``: ``options.workers`` envs side by side, this process's and ``workers - 1`` worker processes'
    (``backend="process"``), or ``workers`` Ray actors' (``backend="ray"``, :func:`sample_parts_on_ray`).

    Every process takes the next part from one queue as soon as it has written its last, so none waits on
    another, and the time a worker takes to start is spent sampling here. Only a part's identity goes to a
    worker (the demo is memory-mapped there from its path) and only its row count comes back.

    Args:
        parts: the parts to compute, in dataset order.
        options: the run's options (``workers``, ``start_method``, ``backend``).
        writer: the dataset being written.
        bar: a progress bar (``update(rows)``).
        action_dim: the demos' action size.
    """
    if options.backend == "ray":
        return sample_parts_on_ray(parts, options, writer, bar, action_dim)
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


# ----------------------------------------------------------------------------- Ray actors
def check_ray(address: str | None) -> None:
    """Refuse ``backend="ray"`` without Ray installed, or with an ``address`` (or ``RAY_ADDRESS``) where nothing
    listens: the checks :func:`connect_ray` makes that need no connection (so a run makes them before it writes)."""
    try:
        import ray  # noqa: F401
    except ModuleNotFoundError as err:
        raise missing_extra(
            err.name, "ray", "backend='ray' (--backend ray)", instead="pip install ray, or use backend='process'"
        ) from None
    where = f"at {address!r}" if address else "of RAY_ADDRESS or `ray start` on this machine"
    _check_listening(address or os.environ.get("RAY_ADDRESS"), where)


def connect_ray(address: str | None) -> bool:
    """Connect this process to Ray unless it is already: the cluster at ``address``, else ``RAY_ADDRESS``, else the
    one ``ray start`` began on this machine, else a new local instance (this machine's cores, no dashboard).

    Returns whether this call connected (the caller then disconnects with ``ray.shutdown()``, which also stops a
    local instance it started).
    """
    check_ray(address)
    import ray

    if ray.is_initialized():
        return False
    where = f"at {address!r}" if address else "of RAY_ADDRESS or `ray start` on this machine"
    try:
        ray.init(address=address, include_dashboard=False)
    except (ConnectionError, ValueError, RuntimeError) as err:
        raise ConnectionError(
            f"could not connect to the Ray cluster {where} ({str(err).rstrip('.')}); start one with `ray start --head` "
            "and pass its host:port (--address), or unset RAY_ADDRESS to start a local instance"
        ) from None
    return True


def _check_listening(address: str | None, where: str, timeout: float = 10.0) -> None:
    """Refuse a ``host:port`` where nothing listens (``ray.init`` would retry it forever)."""
    if not address or "://" in address or address in ("auto", "local") or ":" not in address:
        return
    host, port = address.rsplit(":", 1)
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except (OSError, ValueError) as err:
        raise ConnectionError(
            f"no Ray cluster {where}: {address} does not answer ({err}); start one there with "
            "`ray start --head --port=PORT`, or drop --address (and RAY_ADDRESS) to start a local instance"
        ) from None


def _file_digest(path: os.PathLike) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


class RayPartSampler:
    """One Ray actor: a :class:`PartSampler` with its own env, writing its parts into the dataset as a worker
    process does (so ``out_dir`` and the demos must be at the same path on every machine of the cluster).

    Args:
        options: the run's options.
        out_dir: the dataset directory.
        total: rows of the finished dataset.
        action_dim: the demos' action size.
    """

    def __init__(self, options: SamplingOptions, out_dir: str, total: int, action_dim: int):
        torch.set_num_threads(1)
        self.sampler = PartSampler(options, ds.PairWriter(out_dir, total), action_dim)

    def ready(self, config_digest: str, demo_paths: list[str]) -> str | None:
        """``None`` if this actor sees this run's ``config.json`` (by its SHA-256) and the demos, else why not."""
        host, config = socket.gethostname(), self.sampler.writer.out_dir / "config.json"
        if not config.is_file() or _file_digest(config) != config_digest:
            return (
                f"the Ray actor on {host} does not see this run's {config}; put the output directory on a "
                "filesystem every machine of the cluster sees at the same path"
            )
        missing = [p for p in demo_paths if not os.path.isdir(p)]
        if missing:
            return (
                f"the Ray actor on {host} does not see the demos {missing}; put them on a filesystem every "
                "machine of the cluster sees at the same path"
            )
        return None

    def run(self, part: Part) -> int:
        """Compute ``part`` and write it with its marker (:meth:`PartSampler.run`); return its rows."""
        return self.sampler.run(part)

    def __repr__(self) -> str:  # Ray prefixes the actor's log lines with it
        return "tvfs_actor"


def sample_parts_on_ray(
    parts: list[Part], options: SamplingOptions, writer: ds.PairWriter, bar, action_dim: int
) -> None:
    """Run ``parts`` on ``options.workers`` Ray actors (:class:`RayPartSampler`, one CPU each) of the Ray cluster
    at ``options.address`` (:func:`connect_ray`; a local instance started here is stopped at the end).

    While Ray starts (a new local instance takes seconds) and its actors start (each imports torch and the
    simulator), this process samples parts itself, on a thread of its own, as the process backend's driver
    does; it stops after its current part once every actor has started (``RAY_DRIVER_SAMPLES = False``: never). An actor gets its first part once it
    has started and checked that it sees the dataset, then the next one as soon as it has written its last; an
    actor that the cluster cannot place (no free CPU) just gets none. Only a part's identity goes to an actor
    and only its row count comes back.
    """
    if not parts:
        return
    demo_paths = sorted({os.path.abspath(p.demo.path) for p in parts})
    queue = _PartQueue(parts, bar)
    actors_started = threading.Event()  # this process stops sampling
    errors: list[BaseException] = []

    def sample_here() -> None:
        if not RAY_DRIVER_SAMPLES:
            return
        here = PartSampler(options, writer, action_dim)
        try:
            while not actors_started.is_set():
                part = queue.take()
                if part is None:
                    break
                queue.update(here.run(part))
        except BaseException as err:  # noqa: BLE001 - re-raised by the main thread
            errors.append(err)
            queue.stopped.set()
        finally:
            here.close()

    local = threading.Thread(target=sample_here, name="tvfs-here", daemon=True)
    local.start()
    connected, actors = False, []
    try:
        connected = connect_ray(options.address)  # in this thread: ray.init wants the main thread
        actors = _dispatch_on_ray(queue, options, writer, action_dim, demo_paths, actors_started, errors)
    except BaseException:
        queue.stopped.set()  # the thread here finishes (and marks) its part; nothing new starts
        raise
    finally:
        actors_started.set()
        local.join()
        if actors or connected:
            import ray

            for actor in actors:  # a part cut short has no marker: a resume recomputes it
                ray.kill(actor, no_restart=True)
            if connected:
                ray.shutdown()
    if errors:
        raise errors[0]


def _dispatch_on_ray(
    queue: _PartQueue,
    options: SamplingOptions,
    writer: ds.PairWriter,
    action_dim: int,
    demo_paths: list[str],
    actors_started: threading.Event,
    errors: list[BaseException],
) -> list:
    """Start the actors and keep each busy until ``queue`` is empty; set ``actors_started`` once all have
    started. Returns the actors (the caller kills them)."""
    import ray

    cpus = ray.cluster_resources().get("CPU", 0)
    if cpus < 1:
        raise ValueError("the Ray cluster has no CPU for the TVFS actors; add a machine with `ray start --address ...`")
    if cpus < options.workers:
        warnings.warn(
            f"the Ray cluster has {cpus:g} CPUs for {options.workers} TVFS actors of one CPU each: those that find "
            "no free CPU get no part",
            stacklevel=3,
        )
    # Absolute paths (not resolved: a shared filesystem may sit behind another symlink on each machine): an
    # actor's working directory is its machine's Ray directory, not this process's.
    out_dir = os.path.abspath(writer.out_dir)
    remote = ray.remote(num_cpus=1, num_gpus=0)(RayPartSampler)
    actors = [remote.remote(options, out_dir, writer.total, action_dim) for _ in range(options.workers)]
    digest = _file_digest(writer.out_dir / "config.json")
    in_flight = {actor.ready.remote(digest, demo_paths): (actor, None) for actor in actors}  # ref -> (actor, part)
    running, starting = 0, len(actors)  # parts in flight; actors not started yet
    while not errors and (running or (starting and queue.left())):
        done, _ = ray.wait(list(in_flight), num_returns=1, timeout=0.25)
        if not done:
            continue
        actor, part = in_flight.pop(done[0])
        result = ray.get(done[0])
        if part is None:
            if result is not None:
                raise FileNotFoundError(result)
            starting -= 1
            if not starting:
                actors_started.set()
        else:
            running -= 1
            queue.update(result)
        # A started actor holds RAY_PARTS_AHEAD parts (the next one waits in its queue while it runs one),
        # so it never idles for the round trip of its last part's result.
        for _ in range(RAY_PARTS_AHEAD if part is None else 1):
            part = queue.take()
            if part is None:
                break
            part = dataclasses.replace(part, demo=dataclasses.replace(part.demo, path=os.path.abspath(part.demo.path)))
            in_flight[actor.run.remote(part)] = (actor, part)
            running += 1
    return actors
