"""Branch rollouts of TVFS: one branch's job, the policies that follow its schedule, the runner, its pairs.

A :class:`BranchJob` is ``K`` perturbed demo steps from a recorded state; :class:`BranchRunner` runs it
with ``env.reset(td, set_state=True)`` and ``env.rollout(K, policy, auto_reset=False)``;
:func:`branch_pairs` and :func:`demo_pairs` turn a rollout or a demo into dataset rows with their
metadata (:data:`META_KEYS`). :mod:`tvr_rl.sampling.tvfs` plans and writes the dataset.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase

from tvr_rl.sampling.cone import ConePolicy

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


def demo_tau(t: torch.Tensor | int, length: int) -> torch.Tensor:
    """Task time ``tau = t / (T - 1)`` of demo step ``t`` (``0`` for a one-step demo)."""
    t = torch.as_tensor(t, dtype=torch.float64)
    return t / (length - 1) if length > 1 else torch.zeros_like(t)


def branch_generator(seed: int, demo_id: int, seed_index: int, branch_index: int) -> torch.Generator:
    """The generator of one branch, from its identity alone (never from worker order)."""
    state = np.random.SeedSequence([seed, demo_id, seed_index, branch_index]).generate_state(2, dtype=np.uint32)
    value = ((int(state[0]) << 32) | int(state[1])) & 0x7FFF_FFFF_FFFF_FFFF
    return torch.Generator().manual_seed(value)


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
        self._batched = None
        self._step = 0

    def set_schedule(self, demo_actions: torch.Tensor, taus: torch.Tensor, generators=None) -> DemoActionPolicy:
        self._schedule, self._batched, self._step = (demo_actions, taus), (demo_actions, taus), 0
        return self

    def follow(self, branch: int) -> DemoActionPolicy:
        """After a batched :meth:`set_schedule`, act unbatched as branch ``branch`` alone (rewound)."""
        actions, taus = self._batched
        self._schedule, self._step = (actions[branch], taus[branch]), 0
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
        start_method: how the ``ParallelEnv`` starts its processes (``None``: TorchRL's default).
    """

    def __init__(self, task: str, env_options: dict[str, Any], workers: int, start_method: str | None = None):
        self.workers = workers
        if workers == 1:
            self.env = _make_env(task, env_options)
        else:
            from torchrl.envs import ParallelEnv

            self.env = ParallelEnv(
                workers, functools.partial(_make_env, task, dict(env_options)), mp_start_method=start_method
            )
        self.obs_keys = [k for k in self.env.full_observation_spec.keys() if k != "sim_state"]
        self.action_dim = int(self.env.action_spec.shape[-1])

    def run(self, jobs: Sequence[BranchJob], policy: ConePolicy | DemoActionPolicy) -> list[TensorDict]:
        """Roll out ``jobs`` (all of the same length ``K``), ``workers`` at a time; one TensorDict ``[K]`` each.

        Every branch starts with ``env.reset(td, set_state=True)`` and runs
        ``env.rollout(K, policy, auto_reset=False, tensordict=reset_td)`` (no early stop on ``done``,
        so a branch always has ``K`` steps). On one env the actions of all ``jobs`` are drawn in one
        batched :meth:`ConePolicy.set_schedule` and the branches then run in turn (:meth:`ConePolicy.follow`).
        """
        if self.workers == 1:
            # One env: draw every branch's actions in one pass, then run the branches in turn.
            policy.set_schedule(
                torch.stack([j.demo_actions for j in jobs]), torch.stack([j.taus for j in jobs]), [j.generator for j in jobs]
            )
            out = []
            for i, job in enumerate(jobs):
                policy.follow(i)
                out.append(self._rollout(TensorDict({"sim_state": job.sim_state}, []), job, policy))
            return out
        out: list[TensorDict] = []
        for start in range(0, len(jobs), self.workers):
            batch = list(jobs[start : start + self.workers])
            n_real = len(batch)
            while len(batch) < self.workers:  # pad the last batch; padded results are dropped
                batch.append(BranchJob(**{**batch[-1].__dict__, "generator": torch.Generator().manual_seed(0)}))
            policy.set_schedule(
                torch.stack([j.demo_actions for j in batch]),
                torch.stack([j.taus for j in batch]),
                [j.generator for j in batch],
            )
            states = TensorDict({"sim_state": torch.stack([j.sim_state for j in batch])}, [self.workers])
            rollout = self._rollout(states, batch[0], policy)
            out.extend(rollout[i] for i in range(n_real))
        return out

    def _rollout(self, states: TensorDict, job: BranchJob, policy) -> TensorDict:
        with torch.no_grad():
            reset_td = self.env.reset(states, set_state=True)
            return self.env.rollout(
                job.demo_actions.shape[0], policy, auto_reset=False, tensordict=reset_td, break_when_any_done=False
            )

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
    """The ``K`` pairs of one branch rollout, with its metadata (no ``sim_state``).

    The observations are the rollout's own tensors (not copies): the unit's ``torch.cat`` copies them once.
    """
    k = rollout.shape[0]
    steps = torch.arange(k)
    td = rollout.select(*_pair_keys(obs_keys))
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
