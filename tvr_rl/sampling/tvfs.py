"""The TVFS collector: branch short perturbed rollouts off recorded demos (Sec. III-A, Fig. 2).

For a demo of length ``T`` (Sec. IV defaults: interval ``I = 50``, branches ``N = 5``, steps per
branch ``K = 10``, ``theta in [pi/12, pi/4]``):

1. seeds ``Q_i`` are the demo states at ``t = 0, I, 2I, ...`` with ``t + K <= T``, so a demo has
   ``floor((T - K) / I) + 1`` seeds;
2. from each seed, ``N`` branches run ``K`` steps; the action at branch step ``k`` is the demo action
   ``a_demo[t + k]`` perturbed within the cone of half-angle ``theta(tau)``, ``tau = (t + k) / (T - 1)``
   (the task time of the demo step it replaces), see :class:`~tvr_rl.sampling.ConePolicy`;
3. every transition ``(s, ("next", s'))`` is kept as a pair, together with the demo's own ``T``
   transitions: a demo yields exactly ``T + seeds * N * K`` pairs.

A branch starts with ``env.reset(td, set_state=True)`` from the seed's recorded ``sim_state`` and
runs ``env.rollout(K, policy, auto_reset=False, tensordict=reset_td)``; with ``workers > 1`` the env
is a TorchRL ``ParallelEnv`` and ``workers`` branches run side by side. Each branch draws from its
own generator seeded from ``(seed, demo_id, seed_index, branch_index)``, so the dataset does not
depend on the number of workers. Completed seeds are written as chunks (see
:mod:`tvr_rl.sampling.dataset`), so a killed run resumes where it stopped.

Examples:
    >>> from tvr_rl.sampling import sample  # doctest: +SKIP
    >>> summary = sample("demos/lap_joint", "data/lap_joint", workers=2)  # doctest: +SKIP
    >>> summary["pairs"]  # doctest: +SKIP
    700
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import itertools
import json
import math
import os
import shutil
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase

from tvr_rl.sampling import dataset as ds
from tvr_rl.sampling.cone import ConePolicy, normalize_groups
from tvr_rl.sampling.variance import TemporalVariance, check_theta_range

# Action-dimension groups perturbed independently, per task: translation and rotation each keep
# their own cone (a 45 degree turn of a 6-D vector could otherwise swap translation for rotation).
# The door's 7th dimension is the gripper: in no group, so it is copied from the demo.
ACTION_GROUPS: dict[str, list[list[int]]] = {
    "lap_joint": [[0, 1, 2], [3, 4, 5]],
    "door": [[0, 1, 2], [3, 4, 5]],
}
META_KEYS = (
    "demo_id",
    "seed_index",
    "branch_index",
    "step_in_branch",
    "demo_step",
    "tau",
    "theta",
    "cos_sim",
    "is_demo",
)
NEXT_EXTRA_KEYS = ("reward", "done", "terminated", "truncated")


# ----------------------------------------------------------------------------- schedule arithmetic
def seed_starts(length: int, interval: int, steps_per_branch: int) -> list[int]:
    """The demo steps ``t = 0, I, 2I, ...`` with ``t + K <= T`` where branches start (Sec. III-A, step 1)."""
    return list(range(0, length - steps_per_branch + 1, interval))


def num_pairs(length: int, interval: int, branches: int, steps_per_branch: int) -> int:
    """Pairs one demo of ``length`` steps yields: ``T + seeds * N * K``."""
    return length + len(seed_starts(length, interval, steps_per_branch)) * branches * steps_per_branch


def demo_tau(t: torch.Tensor | int, length: int) -> torch.Tensor:
    """Task time ``tau = t / (T - 1)`` of demo step ``t`` (``0`` for a one-step demo)."""
    t = torch.as_tensor(t, dtype=torch.float64)
    return t / (length - 1) if length > 1 else torch.zeros_like(t)


def branch_generator(seed: int, demo_id: int, seed_index: int, branch_index: int) -> torch.Generator:
    """The generator of one branch, from its identity alone (never from worker order)."""
    state = np.random.SeedSequence([seed, demo_id, seed_index, branch_index]).generate_state(2, dtype=np.uint32)
    value = ((int(state[0]) << 32) | int(state[1])) & 0x7FFF_FFFF_FFFF_FFFF
    return torch.Generator().manual_seed(value)


def default_action_groups(task: str, action_dim: int) -> list[list[int]]:
    """:data:`ACTION_GROUPS` of ``task``, or one group of every dimension for an unknown task."""
    groups = ACTION_GROUPS.get(task, [list(range(action_dim))])
    return normalize_groups(groups, action_dim)


# ----------------------------------------------------------------------------- validation
def _check_count(name: str, value: Any, flag: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ValueError(
            f"{name} must be an integer >= 1, got {value!r}; pass e.g. {flag} (Sec. IV uses {_PAPER[name]})"
        )
    return int(value)


_PAPER = {"interval": 50, "branches": 5, "steps_per_branch": 10, "workers": 1}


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


def _demo_fingerprint(td: TensorDictBase) -> str:
    h = hashlib.sha256(td.get("action").contiguous().numpy().tobytes())
    h.update(td.get("sim_state")[0].contiguous().numpy().tobytes())
    return h.hexdigest()[:16]


def _load_demos(
    demos_dir, task: str | None, steps_per_branch: int, image_size: int | None
) -> tuple[str, list[DemoInfo]]:
    from tvr_rl.demos.storage import demo_dirs, load_demo, load_demo_meta

    demos_dir = Path(demos_dir)
    if not demos_dir.is_dir():
        raise FileNotFoundError(
            f"demo directory {demos_dir} does not exist; record demos with `tvr-rl demo --out {demos_dir}`"
        )
    try:
        paths = demo_dirs(demos_dir)
    except FileNotFoundError as err:
        raise ValueError(f"{err}") from None
    metas = [load_demo_meta(p) for p in paths]
    tasks = sorted({m["task"] for m in metas})
    if len(tasks) > 1:
        by_task = {t: [p.name for p, m in zip(paths, metas, strict=True) if m["task"] == t] for t in tasks}
        raise ValueError(f"{demos_dir} mixes demos of several tasks {by_task}; sample one task per directory")
    if task is not None and tasks[0] != task:
        raise ValueError(
            f"{demos_dir} holds {tasks[0]!r} demos but task={task!r} was requested; pass task={tasks[0]!r} or other demos"
        )
    short = [(p.name, m["length"]) for p, m in zip(paths, metas, strict=True) if m["length"] < steps_per_branch]
    if short:
        raise ValueError(
            f"demos {short} are shorter than steps_per_branch={steps_per_branch}; "
            f"lower steps_per_branch to <= {min(n for _, n in short)} or drop those demos"
        )
    demos = []
    for i, (path, meta) in enumerate(zip(paths, metas, strict=True)):
        options = dict(meta["env_options"])
        replay = False
        if image_size is not None and (options.get("image_size") != image_size or not options.get("camera", True)):
            options["image_size"] = int(image_size)
            if "camera" in options:
                options["camera"] = True
            replay = True
        demos.append(DemoInfo(i, path.name, load_demo(path), options, replay, str(path)))
    return tasks[0], demos


# ----------------------------------------------------------------------------- branches on an env
def _make_env(task: str, options: dict[str, Any]):
    from tvr_rl.envs import make_env

    return make_env(task, **options)


@dataclass
class BranchJob:
    """One branch: ``steps`` perturbed demo steps from demo step ``start`` of demo ``demo_id``."""

    demo_id: int
    seed_index: int
    branch_index: int
    start: int
    sim_state: torch.Tensor  # [S] state at demo step ``start``
    demo_actions: torch.Tensor  # [K, A]
    taus: torch.Tensor  # [K]
    generator: torch.Generator


class DemoActionPolicy(TensorDictModuleBase):
    """Replays the demo actions of a schedule unchanged (``theta = 0``, ``cos_sim = 1``).

    Same schedule interface as :meth:`ConePolicy.set_schedule`; used to re-render a demo's own steps.
    """

    in_keys: list = []
    out_keys = ["action", "demo_action", "tau", "theta", "cos_sim"]

    def __init__(self):
        super().__init__()
        self._schedule = None
        self._step = 0

    def set_schedule(self, demo_actions: torch.Tensor, taus: torch.Tensor, generators=None) -> DemoActionPolicy:
        self._schedule, self._step = (demo_actions, taus), 0
        return self

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        actions, taus = self._schedule
        k = self._step
        self._step += 1
        action = actions[..., k, :]
        ones = torch.ones(*action.shape[:-1], 1)
        tensordict.set("action", action.clone())
        tensordict.set("demo_action", action.clone())
        tensordict.set("tau", taus[..., k : k + 1].to(torch.float32))
        tensordict.set("theta", ones * 0.0)
        tensordict.set("cos_sim", ones)
        return tensordict


class BranchRunner:
    """Runs :class:`BranchJob` s on one env (``workers=1``) or a ``ParallelEnv`` of ``workers`` envs.

    Args:
        task: the task name (for ``make_env``).
        env_options: options the demos were recorded with (``meta.json["env_options"]``).
        workers: branches stepped side by side (processes when > 1).
    """

    def __init__(self, task: str, env_options: dict[str, Any], workers: int):
        self.workers = workers
        if workers == 1:
            self.env = _make_env(task, env_options)
        else:
            from torchrl.envs import ParallelEnv

            self.env = ParallelEnv(workers, functools.partial(_make_env, task, dict(env_options)))
        self.obs_keys = [k for k in self.env.full_observation_spec.keys() if k != "sim_state"]
        self.action_dim = int(self.env.action_spec.shape[-1])

    def run(self, jobs: Sequence[BranchJob], policy: ConePolicy | DemoActionPolicy) -> list[TensorDict]:
        """Roll out ``jobs`` (all of the same length ``K``), ``workers`` at a time; one TensorDict ``[K]`` each.

        Every branch starts with ``env.reset(td, set_state=True)`` and runs
        ``env.rollout(K, policy, auto_reset=False, tensordict=reset_td)`` (no early stop on ``done``,
        so a branch always has ``K`` steps).
        """
        out: list[TensorDict] = []
        for start in range(0, len(jobs), self.workers):
            batch = list(jobs[start : start + self.workers])
            n_real = len(batch)
            while len(batch) < self.workers:  # pad the last batch; padded results are dropped
                batch.append(BranchJob(**{**batch[-1].__dict__, "generator": torch.Generator().manual_seed(0)}))
            steps = batch[0].demo_actions.shape[0]
            if self.workers == 1:
                job = batch[0]
                policy.set_schedule(job.demo_actions, job.taus, job.generator)
                states = TensorDict({"sim_state": job.sim_state}, [])
            else:
                policy.set_schedule(
                    torch.stack([j.demo_actions for j in batch]),
                    torch.stack([j.taus for j in batch]),
                    [j.generator for j in batch],
                )
                states = TensorDict({"sim_state": torch.stack([j.sim_state for j in batch])}, [self.workers])
            with torch.no_grad():
                reset_td = self.env.reset(states, set_state=True)
                rollout = self.env.rollout(
                    steps, policy, auto_reset=False, tensordict=reset_td, break_when_any_done=False
                )
            if self.workers == 1:
                out.append(rollout)
            else:
                out.extend(rollout[i] for i in range(n_real))
        return out

    def close(self) -> None:
        self.env.close()


def _pair_keys(obs_keys: Sequence[str]) -> list:
    root = [*obs_keys, "action", "demo_action"]
    nxt = [("next", k) for k in (*obs_keys, *NEXT_EXTRA_KEYS)]
    return root + nxt


def _meta_td(
    n: int,
    *,
    demo_id: int,
    seed_index: int,
    branch_index: int,
    step: torch.Tensor,
    demo_step: torch.Tensor,
    tau: torch.Tensor,
    theta: torch.Tensor,
    cos_sim: torch.Tensor,
    is_demo: bool,
) -> dict[str, torch.Tensor]:
    def col(value, dtype):
        return torch.as_tensor(value, dtype=dtype).reshape(-1, 1).expand(n, 1).clone()

    return {
        "demo_id": col(demo_id, torch.int64),
        "seed_index": col(seed_index, torch.int64),
        "branch_index": col(branch_index, torch.int64),
        "step_in_branch": col(step, torch.int64),
        "demo_step": col(demo_step, torch.int64),
        "tau": col(tau, torch.float32),
        "theta": col(theta, torch.float32),
        "cos_sim": col(cos_sim, torch.float32),
        "is_demo": col(is_demo, torch.bool),
    }


def branch_pairs(rollout: TensorDictBase, job: BranchJob, obs_keys: Sequence[str]) -> TensorDict:
    """The ``K`` pairs of one branch rollout, with its metadata (no ``sim_state``)."""
    k = rollout.shape[0]
    steps = torch.arange(k)
    td = rollout.select(*_pair_keys(obs_keys)).clone()
    td.update(
        _meta_td(
            k,
            demo_id=job.demo_id,
            seed_index=job.seed_index,
            branch_index=job.branch_index,
            step=steps,
            demo_step=job.start + steps,
            tau=rollout.get("tau"),
            theta=rollout.get("theta"),
            cos_sim=rollout.get("cos_sim"),
            is_demo=False,
        )
    )
    return td


def demo_pairs(demo: TensorDictBase, demo_id: int, obs_keys: Sequence[str]) -> TensorDict:
    """The demo's own ``T`` transitions as pairs (``theta = 0``, ``cos_sim = 1``, indices ``-1``)."""
    length = demo.shape[0]
    missing = [k for k in _pair_keys(obs_keys) if k != "demo_action" and k not in demo.keys(True, True)]
    if missing:
        raise ValueError(
            f"demo {demo_id} lacks keys {missing} that the env emits; it was recorded with other env options "
            "(pass image_size=... to re-render it) or another tvr_rl version"
        )
    td = demo.select(*[k for k in _pair_keys(obs_keys) if k != "demo_action"]).clone()
    td.set("demo_action", td.get("action").clone())
    steps = torch.arange(length)
    td.update(
        _meta_td(
            length,
            demo_id=demo_id,
            seed_index=-1,
            branch_index=-1,
            step=-1,
            demo_step=steps,
            tau=demo_tau(steps, length),
            theta=0.0,
            cos_sim=1.0,
            is_demo=True,
        )
    )
    return td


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
    pieces = []
    for job in ctx.jobs(unit):
        (roll,) = runner.run([job], policies[replay])
        pieces.append(_pairs_of(roll, job, runner.obs_keys, replay))
        if bar is not None:
            bar.update(pieces[-1].shape[0])
    return torch.cat(pieces)


def _collect_in_process(units: list[_Unit], ctx: _UnitContext, store: ds.PairStore, bar, action_dim: int) -> None:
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


def _pool_init() -> None:
    torch.set_num_threads(1)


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


def _collect_in_pool(units: list[_Unit], ctx: _UnitContext, store: ds.PairStore, bar, workers: int) -> None:
    """One env per worker process; each worker runs whole units (seeds) and writes their rows.

    Only a unit's identity goes to a worker (the demo is memory-mapped there from its path), and
    only a name comes back, so the processes never wait on each other.
    """
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    light = [dataclasses.replace(u, demo=DemoInfo(**{**u.demo.__dict__, "td": None})) for u in units]
    pool = ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"), initializer=_pool_init)
    try:
        pending = {pool.submit(_pool_unit, u, ctx, str(store.out_dir), store.total) for u in light}
        while pending:
            finished, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in finished:
                bar.update(future.result()[1])
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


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
                runner, runner_key = BranchRunner(ctx.task, segment[0].demo.env_options, workers), key[0]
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


def _demo_obs_keys(demo: TensorDictBase) -> list[str]:
    """The observation keys of a recorded demo: what the env emitted under ``"next"``, minus ``sim_state``."""
    nxt = demo.get("next")
    return [k for k in nxt.keys() if k != "sim_state" and k not in NEXT_EXTRA_KEYS]


def _versions() -> dict[str, str]:
    import importlib.metadata as md

    out = {}
    for name in ("tvr_rl", "torch", "torchrl", "tensordict", "numpy", "pybullet", "robosuite", "mujoco"):
        try:
            out[name] = md.version(name)
        except md.PackageNotFoundError:
            continue
    return out


def _prepare_out_dir(out_dir: Path, config: dict[str, Any], overwrite: bool) -> bool:
    """Make ``out_dir`` ready; return whether an unfinished run of the same config is resumed."""
    ours = ("config.json", "chunks", ds.STORE_NAME, "pairs", "meta.json", "summary.json")
    if overwrite and out_dir.exists():
        for name in ours:
            path = out_dir / name
            shutil.rmtree(path) if path.is_dir() else path.unlink(missing_ok=True)
    if (out_dir / "meta.json").exists():
        raise FileExistsError(
            f"{out_dir} already holds a complete TVFS dataset; pass overwrite=True (--overwrite) to replace it "
            "or choose another output directory"
        )
    out_dir.mkdir(parents=True, exist_ok=True)
    config_file = out_dir / "config.json"
    if config_file.exists():
        previous = json.loads(config_file.read_text())
        if previous != config:
            diff = sorted(k for k in set(previous) | set(config) if previous.get(k) != config.get(k))
            raise ValueError(
                f"{out_dir} holds an unfinished TVFS run with different {diff} "
                f"(was {[previous.get(k) for k in diff]}, now {[config.get(k) for k in diff]}); rerun with the "
                "same options to resume, or pass overwrite=True to start over"
            )
        return True
    ds.write_json_atomic(config_file, config)
    return False


def sample(
    demos_dir: str | os.PathLike,
    out_dir: str | os.PathLike,
    *,
    interval: int = 50,
    branches: int = 5,
    steps_per_branch: int = 10,
    theta_min: float = math.pi / 12,
    theta_max: float = math.pi / 4,
    kernel: str | Callable[[torch.Tensor], torch.Tensor] = "quadratic",
    workers: int = 1,
    seed: int = 0,
    image_size: int | None = None,
    overwrite: bool = False,
    progress: bool = True,
    task: str | None = None,
    points: Sequence[Sequence[float]] | None = None,
    action_groups: Sequence[Sequence[int]] | None = None,
    norm: str | tuple[float, float] = "preserve",
    backend: str = "processes",
) -> dict[str, Any]:
    """Run TVFS on every demo of ``demos_dir`` and write the pair dataset to ``out_dir`` (Sec. III-A).

    Args:
        demos_dir: a directory of demos (``demo_*/``, see :mod:`tvr_rl.demos.storage`), all of one task.
        out_dir: the dataset directory (layout in :mod:`tvr_rl.sampling.dataset`). An unfinished run
            there with the same options is resumed; a complete one needs ``overwrite=True``.
        interval: ``I``, demo steps between seeds.
        branches: ``N``, branches per seed.
        steps_per_branch: ``K``, steps per branch.
        theta_min, theta_max: range of the cone half-angle in radians, ``0 < theta_min <= theta_max <= pi``.
        kernel: the temporal variance kernel (:class:`TemporalVariance`); ``points`` for ``"piecewise"``.
        workers: branches stepped in parallel processes (a ``ParallelEnv``); the data do not depend on it.
        seed: root of every branch's generator.
        image_size: re-render pixels and depth at this size (camera turned on); the demo's own
            transitions are then replayed, one restored step at a time. ``None``: as recorded.
        overwrite: replace a complete dataset in ``out_dir``.
        progress: show a tqdm bar (pairs, pairs/s, ETA).
        task: if given, the task the demos must be of.
        action_groups: dimension groups with their own cone (default :data:`ACTION_GROUPS` of the task).
        norm: ``"preserve"`` or a ``(lo, hi)`` range of norm scale factors (see :func:`cone_perturb`).
        backend: how ``workers > 1`` run: ``"processes"`` (default; each worker process owns an env
            and runs whole seeds, writing their chunks) or ``"parallel_env"`` (a TorchRL
            ``ParallelEnv``, ``workers`` branches in lock-step). A callable ``kernel`` must then be
            picklable (a module-level function).

    Returns:
        The summary also written to ``out_dir/summary.json``: ``pairs``, ``seeds``, ``demos``,
        ``seconds`` (this run), ``pairs_per_second``, ``resumed_chunks``, ``computed_chunks``, ``out``.

    Raises:
        ValueError: for bad options or demos (before any sampling starts).
        FileExistsError: ``out_dir`` holds a complete dataset and ``overwrite`` is false.
    """
    t0 = time.perf_counter()
    threads = torch.get_num_threads()
    try:
        # One intra-op thread: the tensors are small, the env steps dominate, and OpenMP threads
        # competing with the env workers for the same cores slow every copy down many times over.
        torch.set_num_threads(1)
        return _sample(**{k: v for k, v in locals().items() if k != "threads"})
    finally:
        torch.set_num_threads(threads)


def _sample(
    *,
    demos_dir,
    out_dir,
    interval,
    branches,
    steps_per_branch,
    theta_min,
    theta_max,
    kernel,
    workers,
    seed,
    image_size,
    overwrite,
    progress,
    task,
    points,
    action_groups,
    norm,
    backend,
    t0,
) -> dict[str, Any]:
    interval = _check_count("interval", interval, "--interval 50")
    branches = _check_count("branches", branches, "--branches 5")
    steps_per_branch = _check_count("steps_per_branch", steps_per_branch, "--steps 10")
    workers = _check_count("workers", workers, "--workers 2")
    check_theta_range(theta_min, theta_max)
    if backend not in ("processes", "parallel_env"):
        raise ValueError(f"backend must be 'processes' or 'parallel_env', got {backend!r}")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    if image_size is not None and (
        isinstance(image_size, bool) or not isinstance(image_size, int | np.integer) or image_size < 1
    ):
        raise ValueError(f"image_size must be a positive number of pixels or None (as recorded), got {image_size!r}")
    variance = TemporalVariance(kernel, theta_min, theta_max, points=points)
    task, demos = _load_demos(demos_dir, task, steps_per_branch, image_size)
    action_dim = int(demos[0].td.get("action").shape[-1])
    groups = (
        normalize_groups(action_groups, action_dim)
        if action_groups is not None
        else default_action_groups(task, action_dim)
    )
    config = {
        "format_version": ds.PAIRS_FORMAT_VERSION,
        "task": task,
        "interval": interval,
        "branches": branches,
        "steps_per_branch": steps_per_branch,
        "variance": variance.config(),
        "seed": int(seed),
        "image_size": image_size,
        "action_groups": groups,
        "norm": norm if isinstance(norm, str) else [float(x) for x in norm],
        "demos": [
            {
                "demo_id": d.demo_id,
                "name": d.name,
                "length": d.length,
                "env_options": d.env_options,
                "fingerprint": _demo_fingerprint(d.td),
            }
            for d in demos
        ],
    }
    out_dir = Path(out_dir)
    resumed = _prepare_out_dir(out_dir, config, overwrite)
    chunks_dir = out_dir / "chunks"
    chunks_dir.mkdir(exist_ok=True)
    ds.clean_partial_chunks(chunks_dir)
    if resumed and (out_dir / "pairs").is_dir() and not (out_dir / ds.STORE_NAME).exists():
        os.rename(out_dir / "pairs", out_dir / ds.STORE_NAME)  # killed between publishing and meta.json
    done = ds.completed_chunks(chunks_dir) if resumed else set()

    # Canonical unit order: per demo, its own transitions, then its seeds; each owns a fixed row range.
    plan: list[_Unit] = []
    for d in demos:
        plan.append(_Unit(ds.chunk_name(d.demo_id, None), d, None, 0, d.length))
        plan.extend(
            _Unit(ds.chunk_name(d.demo_id, i), d, i, t, branches * steps_per_branch)
            for i, t in enumerate(seed_starts(d.length, interval, steps_per_branch))
        )
    offsets = itertools.accumulate((u.size for u in plan), initial=0)
    plan = [dataclasses.replace(u, offset=o) for u, o in zip(plan, offsets, strict=False)]
    total = sum(u.size for u in plan)
    store = ds.PairStore(out_dir, total)
    todo = [u for u in plan if u.name not in done]

    from tqdm.auto import tqdm

    bar = tqdm(
        total=total,
        initial=total - sum(u.size for u in todo),
        unit="pair",
        desc=f"TVFS {task}",
        disable=not progress,
        smoothing=0.1,
    )
    ctx = _UnitContext(
        task, (kernel, theta_min, theta_max, points), groups, norm, branches, steps_per_branch, int(seed)
    )
    try:
        for unit in todo:  # the demos' own transitions need no env unless re-rendered
            if unit.seed_index is None and not unit.demo.replay:
                chunk = demo_pairs(unit.demo.td, unit.demo.demo_id, _demo_obs_keys(unit.demo.td))
                ds.write_chunk(store, unit.name, chunk, unit.offset)
                bar.update(chunk.shape[0])
        env_units = [u for u in todo if u.seed_index is not None or u.demo.replay]
        if workers == 1:
            _collect_in_process(env_units, ctx, store, bar, action_dim)
        elif backend == "processes":
            _collect_in_pool(env_units, ctx, store, bar, workers)
        else:
            _collect_parallel_env(env_units, ctx, store, bar, workers, action_dim)
    finally:
        bar.close()

    units = [(u.name, u.offset, u.size) for u in plan]
    pairs, checksum = ds.finish_store(store, units)
    seeds = sum(1 for u in plan if u.seed_index is not None)
    counts = {
        "pairs": int(pairs.shape[0]),
        "demo_pairs": sum(d.length for d in demos),
        "branch_pairs": seeds * branches * steps_per_branch,
        "seeds": seeds,
        "branches": seeds * branches,
        "demos": len(demos),
    }
    if counts["pairs"] != total:
        raise RuntimeError(
            f"the dataset holds {counts['pairs']} pairs, expected {total}; {chunks_dir} is inconsistent"
        )
    meta = {
        "format_version": ds.PAIRS_FORMAT_VERSION,
        "config": config,
        "counts": counts,
        "keys": {
            "/".join(k) if isinstance(k, tuple) else k: [list(v.shape[1:]), str(v.dtype)]
            for k, v in pairs.items(True, True)
        },
        "units": [list(u) for u in units],
        "checksum": checksum,
        "versions": _versions(),
    }
    ds.write_json_atomic(out_dir / "meta.json", meta)
    shutil.rmtree(chunks_dir, ignore_errors=True)
    seconds = time.perf_counter() - t0
    summary = {
        "pairs": counts["pairs"],
        "seeds": seeds,
        "demos": len(demos),
        "seconds": round(seconds, 3),
        "pairs_per_second": round(counts["pairs"] / seconds, 2) if seconds > 0 else None,
        "resumed_chunks": len(plan) - len(todo),
        "computed_chunks": len(todo),
        "checksum": meta["checksum"],
        "out": str(out_dir),
    }
    ds.write_json_atomic(out_dir / "summary.json", summary)
    return summary
