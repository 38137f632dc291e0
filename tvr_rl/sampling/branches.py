"""The branches of one seed state, in the paper's three steps (Sec. III-A, Fig. 2), and their pairs.

For a seed state ``Q_i`` (demo step ``t``), each of its ``N`` branches

1. restores ``Q_i``: ``env.reset(TensorDict({"sim_state": Q_i}), set_state=True)``;
2. runs ``K`` steps: ``env.rollout(K, DemoReplay(...))`` on ``TransformedEnv(env, TemporalVariantActions(...))``
   (:func:`tvfs_env`): the demo policy proposes the demo actions ``a_demo[t + k]``, the transform turns
   each within its cone;
3. keeps every transition as a pair (:func:`branch_pairs`), with its metadata (:data:`META_KEYS`).

:func:`sample_seed_state` does the three for the ``N`` branches, :func:`replay_demo` re-renders a demo's
own transitions, :func:`demo_pairs` takes them as recorded. :mod:`tvr_rl.sampling.tvfs` plans the dataset.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs import Compose, EnvBase, TransformedEnv

from tvr_rl.sampling.cone import NormLike
from tvr_rl.sampling.transforms import RestoreState, TemporalVariantActions
from tvr_rl.sampling.variance import TemporalVariance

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


def branch_generator(rng_seed: int, demo_id: int, seed_index: int, branch_index: int) -> torch.Generator:
    """The generator of one branch, from the run's RNG seed and the branch's identity alone (never worker order)."""
    state = np.random.SeedSequence([rng_seed, demo_id, seed_index, branch_index]).generate_state(2, dtype=np.uint32)
    value = ((int(state[0]) << 32) | int(state[1])) & 0x7FFF_FFFF_FFFF_FFFF
    return torch.Generator().manual_seed(value)


@dataclass(frozen=True)
class SeedState:
    """The seed state ``Q_i``: demo step ``step`` of demo ``demo_id``, and the ``K`` demo steps its branches follow."""

    demo_id: int
    index: int  # i: the dataset's ``seed_index``
    step: int  # t: the demo step of Q_i
    sim_state: torch.Tensor  # [S] what restores Q_i
    demo_action: torch.Tensor  # [K, A] a_demo[t : t + K]
    tau: torch.Tensor  # [K] float64, task times of those steps

    @classmethod
    def of_demo(cls, demo: TensorDictBase, demo_id: int, index: int, step: int, steps: int) -> SeedState:
        """Seed state ``index`` of ``demo`` at demo step ``step``, for branches of ``steps`` steps."""
        return cls(
            demo_id,
            index,
            step,
            demo.get("sim_state")[step].clone(),
            demo.get("action")[step : step + steps].clone(),
            demo_tau(torch.arange(step, step + steps), demo.shape[0]),
        )


class DemoReplay:
    """The demo policy of a branch: call ``k`` writes ``demo_action`` and ``tau`` of the ``k``-th demo step.

    A callable on tensordicts, as ``env.rollout`` takes a policy; not an ``nn.Module``: it has no
    parameters, and a module's call would cost more than the replay itself, at every step.

    Args:
        demo_action: ``[K, A]`` the demo actions to propose, in order.
        tau: ``[K]`` their task times (written as float32 ``[1]``).

    :meth:`restart` rewinds it for the next branch.
    """

    def __init__(self, demo_action: torch.Tensor, tau: torch.Tensor):
        self.demo_action = demo_action
        self.tau = tau.to(torch.float32).unsqueeze(-1)
        self._steps = list(zip(demo_action.unbind(0), self.tau.unbind(0), strict=True))  # indexed once, not per call
        self._k = 0

    def restart(self) -> DemoReplay:
        self._k = 0
        return self

    def __call__(self, tensordict: TensorDictBase) -> TensorDictBase:
        k = self._k
        if k >= len(self._steps):
            raise RuntimeError(f"DemoReplay has replayed its {k} steps; restart() it for the next branch")
        self._k += 1
        demo_action, tau = self._steps[k]
        return tensordict.update({"demo_action": demo_action, "tau": tau})


def tvfs_env(
    task: str,
    env_options: dict[str, Any],
    variance: TemporalVariance,
    groups: Sequence[Sequence[int]] | None,
    norm: NormLike = "preserve",
) -> TransformedEnv:
    """The env TVFS branches on: ``TransformedEnv(make_env(task, **env_options), RestoreState() + TemporalVariantActions)``."""
    from tvr_rl.envs import make_env

    cone = TemporalVariantActions(variance, groups, norm=norm)
    return TransformedEnv(make_env(task, **env_options), Compose(RestoreState(), cone))


def observation_keys(env: EnvBase) -> list[str]:
    """The observations a pair keeps: the task env's own, less ``sim_state`` (34 KB a step for the lap joint)."""
    base = env.base_env if isinstance(env, TransformedEnv) else env
    return [k for k in base.full_observation_spec.keys() if k != "sim_state"]


def rollout_buffer(env: EnvBase, branches: int, steps: int) -> TensorDict:
    """An uninitialised ``[branches, steps]`` tensordict shaped like ``env.rollout(steps)`` (from the env's specs)."""
    return env.fake_tensordict().apply(lambda x: x.new_empty((branches, steps, *x.shape)), batch_size=[branches, steps])


def sample_seed_state(
    env: TransformedEnv,
    seed_state: SeedState,
    generators: Sequence[torch.Generator],
    out: TensorDict | None = None,
) -> TensorDict:
    """The ``N * K`` pairs of the ``N = len(generators)`` branches of one seed state, branch after branch.

    ``env`` is a :func:`tvfs_env`; branch ``b`` draws its actions from ``generators[b]``, all ``N`` in
    one pass (:meth:`TemporalVariantActions.draw_branches`). Each branch restores the seed state and runs
    ``K`` steps with ``auto_reset=False, break_when_any_done=False``, so it always has ``K`` steps.

    Args:
        env: the env to branch on.
        seed_state: the seed state and the demo steps its branches follow.
        generators: one generator per branch.
        out: where the branches roll out, a :func:`rollout_buffer` ``[N, K]`` (``None``: a new one). The
            pairs are views of it: a buffer reused for the next seed state overwrites them.
    """
    cone = env.transform[-1]
    n, steps = len(generators), seed_state.demo_action.shape[0]
    replay = DemoReplay(seed_state.demo_action, seed_state.tau)
    cone.draw_branches(seed_state.demo_action, seed_state.tau, generators)
    out = rollout_buffer(env, n, steps) if out is None else out
    with torch.no_grad():
        for b in range(n):
            start = env.reset(TensorDict({"sim_state": seed_state.sim_state}, []), set_state=True)  # 1. Q_i
            env.rollout(  # 2. K steps around the demo (a DemoReplay needs no policy checks: trusted)
                steps,
                replay.restart(),
                tensordict=start,
                auto_reset=False,
                break_when_any_done=False,
                trust_policy=True,
                out=out[b],
            )
    return branch_pairs(out, seed_state, observation_keys(env))  # 3. their N * K pairs


def replay_demo(env: EnvBase, demo: TensorDictBase, demo_id: int) -> TensorDict:
    """A demo's own ``T`` transitions, re-rendered: restore each recorded step and take its recorded action.

    Same pairs as :func:`demo_pairs` (``theta = 0``, ``cos_sim = 1``, indices ``-1``), with the
    observations ``env`` renders (another image size than the recording's).
    """
    base = env.base_env if isinstance(env, TransformedEnv) else env
    length = demo.shape[0]
    actions, states = demo.get("action"), demo.get("sim_state")
    obs_keys = observation_keys(base)
    pairs = []
    with torch.no_grad():
        for t in range(length):
            start = base.reset(TensorDict({"sim_state": states[t].clone()}, []), set_state=True)
            action = actions[t].clone()
            step = base.step(start.update({"action": action, "demo_action": action.clone()}))
            td = step.unsqueeze(0).select(*_pair_keys(obs_keys))
            td.update(
                _meta_td(
                    1,
                    demo_id=demo_id,
                    seed_index=-1,
                    branch_index=-1,
                    step=-1,
                    demo_step=t,
                    tau=demo_tau(t, length).reshape(1).to(torch.float32),
                    theta=0.0,
                    cos_sim=1.0,
                    is_demo=True,
                )
            )
            pairs.append(td)
    return torch.cat(pairs)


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
    step: torch.Tensor | int,
    demo_step: torch.Tensor | int,
    tau: torch.Tensor,
    theta: torch.Tensor | float,
    cos_sim: torch.Tensor | float,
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


def branch_pairs(branches: TensorDictBase, seed_state: SeedState, obs_keys: Sequence[str]) -> TensorDict:
    """The ``N * K`` pairs of a seed state's branch rollouts ``[N, K]`` (of a :func:`tvfs_env`), with their metadata.

    ``action`` is the action the env took (the rollout's ``("next", "sampled_action")``), ``theta`` and
    ``cos_sim`` those of its draw; no ``sim_state``. The pairs are views of the rollouts' tensors (no copy).
    """
    n, k = branches.shape
    flat = branches.reshape(n * k)
    td = flat.select(*[key for key in _pair_keys(obs_keys) if key != "action"])
    td.set("action", flat.get(("next", "sampled_action")))
    steps = torch.arange(k).repeat(n)
    td.update(
        _meta_td(
            n * k,
            demo_id=seed_state.demo_id,
            seed_index=seed_state.index,
            branch_index=torch.arange(n).repeat_interleave(k),
            step=steps,
            demo_step=seed_state.step + steps,
            tau=flat.get("tau"),
            theta=flat.get(("next", "theta")),
            cos_sim=flat.get(("next", "cos_sim")),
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
