"""TVFS as TorchRL transforms: the temporal-variant cone on an env's actions (Sec. III-A), and a state restore.

:class:`TemporalVariantActions` makes any TorchRL env a TVFS branch: the policy proposes the demo action
and its task time ``tau``, the env takes that action turned by at most ``theta(tau)`` within each group
of action dimensions (:func:`~tvr_rl.sampling.cone_perturb`). :class:`RestoreState` lets
``reset(td, set_state=True)`` of a ``TransformedEnv`` hand a recorded state to the env inside it, so
that a branch starts from its seed state ``Q_i``.

Examples:
    >>> import torch
    >>> from tensordict import TensorDict
    >>> from torchrl.envs import Compose, TransformedEnv
    >>> from tvr_rl.envs import make_env
    >>> from tvr_rl.sampling import RestoreState, TemporalVariantActions, TemporalVariance
    >>> base = make_env("lap_joint", camera=False, horizon=20)
    >>> cone = TemporalVariantActions(TemporalVariance(), groups=[[0, 1, 2], [3, 4, 5]],
    ...                               generator=torch.Generator().manual_seed(0))
    >>> env = TransformedEnv(base, Compose(RestoreState(), cone))
    >>> sorted(env.full_action_spec.keys())
    ['demo_action', 'tau']
    >>> q = base.reset()["sim_state"]  # a recorded state: the seed state of the branch
    >>> start = env.reset(TensorDict({"sim_state": q}, []), set_state=True)
    >>> def demo_policy(td):  # what the demo did at this step, and when (task time)
    ...     return td.update({"demo_action": torch.full((6,), 0.2), "tau": torch.tensor([0.5])})
    >>> branch = env.rollout(3, demo_policy, tensordict=start, auto_reset=False)
    >>> bool((branch["next", "cos_sim"] >= torch.cos(branch["next", "theta"]) - 1e-6).all())
    True
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded, Composite
from torchrl.envs import Transform

from tvr_rl.sampling.cone import NormLike, cone_perturb
from tvr_rl.sampling.variance import TemporalVariance

RECORDED_KEYS = ("sampled_action", "theta", "cos_sim")
"""What :class:`TemporalVariantActions` records of every step, under ``"next"``."""


class TemporalVariantActions(Transform):
    """Turn the demo action by at most ``theta(tau)`` before the env steps: TVFS's action (Sec. III-A).

    A transform on the action. The policy writes the demo action ``demo_action [*B, A]`` and its task
    time ``tau [*B, 1]`` in ``[0, 1]`` (the transformed env's action spec holds these two keys,
    ``demo_action`` with the env's action bounds); the env receives ``action``, drawn uniformly from
    the cap ``cos(action[g], demo_action[g]) >= cos(theta(tau))`` of every group ``g``, with ``theta``
    from ``variance``. What was drawn is recorded under ``"next"``, as TorchRL's ``LastAction`` records
    an action: ``sampled_action [*B, A]`` (the action the env took), ``theta [*B, 1]`` (radians) and
    ``cos_sim [*B, 1]`` (the realised cosine to the demo action, the smallest over the groups), all
    float32 and in the observation spec; at the root they are those of the step before (after a
    reset: zeros, ``0`` and ``1``).

    Every step draws from ``generator``. :meth:`draw_branches` instead draws the steps of several
    branches ahead, in one pass, each branch from its own generator: that is how TVFS runs, and why its
    dataset does not depend on which process ran which branch.

    Args:
        variance: the :class:`TemporalVariance` mapping ``tau`` to ``theta`` (default: the paper's).
        groups: action-dimension groups with a cone each, e.g. ``[[0, 1, 2], [3, 4, 5]]`` (``None``:
            one group of every dimension); a dimension in no group (the door's gripper) copies the demo.
        norm, low, high: see :func:`~tvr_rl.sampling.cone_perturb`.
        generator: the generator of step-by-step draws (``None``: torch's global RNG).

    Examples:
        On stored data (any batch shape), without an env:

        >>> import torch
        >>> from tensordict import TensorDict
        >>> from tvr_rl.sampling import TemporalVariantActions
        >>> cone = TemporalVariantActions(generator=torch.Generator().manual_seed(0))
        >>> td = cone(TensorDict({"demo_action": torch.full((4, 3), 0.3), "tau": torch.rand(4, 1)}, [4]))
        >>> td["action"].shape, td["theta"].shape, td["cos_sim"].shape
        (torch.Size([4, 3]), torch.Size([4, 1]), torch.Size([4, 1]))
    """

    def __init__(
        self,
        variance: TemporalVariance | None = None,
        groups: Sequence[Sequence[int]] | Sequence[int] | None = None,
        *,
        norm: NormLike = "preserve",
        low: float | Sequence[float] | torch.Tensor = -1.0,
        high: float | Sequence[float] | torch.Tensor = 1.0,
        generator: torch.Generator | None = None,
    ):
        super().__init__(in_keys_inv=["action"], out_keys_inv=["demo_action", "tau"])
        self.variance = variance if variance is not None else TemporalVariance()
        self.groups = groups
        self.norm = norm
        self.low = low
        self.high = high
        self.generator = generator
        self._plan: list[tuple[torch.Tensor, ...]] | None = None  # per step: demo_action, tau, action, theta, cos_sim
        self._plan_steps = 1  # K, steps per drawn branch
        self._next = 0  # the next planned step

    # ----------------------------------------------------------------- the draws
    def _draw(self, demo_action: torch.Tensor, tau: torch.Tensor, generator) -> tuple[torch.Tensor, ...]:
        """``(action, theta [*B, 1], cos_sim [*B, 1])`` for ``demo_action [*B, A]`` at ``tau [*B]`` (float64)."""
        theta = self.variance(tau)
        action, cos = cone_perturb(
            demo_action, theta, generator, dims=self.groups, norm=self.norm, low=self.low, high=self.high
        )
        return action, theta.to(torch.float32).unsqueeze(-1), cos.to(torch.float32).unsqueeze(-1)

    def draw_branches(
        self, demo_action: torch.Tensor, tau: torch.Tensor, generators: Sequence[torch.Generator]
    ) -> TemporalVariantActions:
        """Draw now the actions of ``N = len(generators)`` branches that follow the same ``K`` demo steps.

        A branch's perturbations are open loop (they depend on the demo, not on the state reached), so
        all ``N * K`` are drawn in one pass, branch ``b`` from ``generators[b]``: the numbers
        :func:`~tvr_rl.sampling.cone_perturb` draws for that branch alone, so a branch depends on its own
        generator only. The next ``N * K`` steps of the (unbatched) env take them, branch after branch,
        each checking that the policy gave the demo action it was drawn for; after those the transform
        draws step by step again.

        Args:
            demo_action: ``[K, A]`` the demo actions of the ``K`` steps.
            tau: ``[K]`` their task times (float64: ``theta`` is computed in it).
            generators: one generator per branch.
        """
        n, steps = len(generators), demo_action.shape[0]
        if demo_action.ndim != 2 or tau.shape != (steps,) or n < 1:
            raise ValueError(
                f"draw_branches needs demo_action [K, A], tau [K] and >= 1 generator, got {tuple(demo_action.shape)}, "
                f"{tuple(tau.shape)} and {n}"
            )
        demo = demo_action.expand(n, *demo_action.shape).contiguous()
        taus = tau.expand(n, steps).contiguous()
        action, theta, cos = self._draw(demo, taus.to(torch.float64), list(generators))
        columns = (demo, taus.to(torch.float32).unsqueeze(-1), action, theta, cos)
        # Step after step, branch after branch: one tuple per step.
        self._plan = list(zip(*(x.flatten(0, 1).unbind(0) for x in columns), strict=True))
        self._plan_steps, self._next = steps, 0
        return self

    def _planned(self, demo_action: torch.Tensor, tau: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """The next planned step, for the policy's ``demo_action [A]`` and ``tau [1]``."""
        if demo_action.ndim != 1:
            raise ValueError(
                f"draw_branches() serves an unbatched env one step at a time, got demo_action {tuple(demo_action.shape)}"
            )
        i = self._next
        want_action, want_tau, action, theta, cos = self._plan[i]
        if not torch.equal(demo_action, want_action):  # (tau goes with the demo action: not compared, every step)
            raise RuntimeError(
                f"step {i % self._plan_steps} of drawn branch {i // self._plan_steps} was drawn for demo action "
                f"{want_action.tolist()} at tau {float(want_tau)}, the policy gave {demo_action.tolist()} at tau "
                f"{tau.tolist()}; replay the branch's demo steps from the first one for each branch"
            )
        self._next += 1
        if self._next == len(self._plan):
            self._plan = None  # spent: step-by-step draws again
        return action, theta, cos

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """On stored data: read ``demo_action [*B, A]`` and ``tau [*B, 1]``, write ``action``, ``theta``, ``cos_sim``."""
        tau = tensordict.get("tau").squeeze(-1).to(torch.float64)
        action, theta, cos = self._draw(tensordict.get("demo_action"), tau, self.generator)
        return tensordict.update({"action": action, "theta": theta, "cos_sim": cos})

    # ----------------------------------------------------------------- in an env
    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        demo_action, tau = tensordict.get("demo_action"), tensordict.get("tau")
        if self._plan is not None:
            action, theta, cos = self._planned(demo_action, tau)
        else:
            action, theta, cos = self._draw(demo_action, tau.squeeze(-1).to(torch.float64), self.generator)
        # The env steps with `action`; `_step` records the draw under "next".
        return tensordict.update({"action": action, "theta": theta, "cos_sim": cos})

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        next_tensordict.set("sampled_action", tensordict.get("action"))
        next_tensordict.set("theta", tensordict.get("theta"))
        next_tensordict.set("cos_sim", tensordict.get("cos_sim"))
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        batch = tensordict_reset.batch_size
        action_dim = self.parent.full_action_spec["action"].shape[-1]
        tensordict_reset.set("sampled_action", torch.zeros(*batch, action_dim, device=tensordict_reset.device))
        tensordict_reset.set("theta", torch.zeros(*batch, 1, device=tensordict_reset.device))
        tensordict_reset.set("cos_sim", torch.ones(*batch, 1, device=tensordict_reset.device))
        return tensordict_reset

    # ----------------------------------------------------------------- specs
    def transform_action_spec(self, action_spec: Composite) -> Composite:
        """The policy's actions: ``demo_action`` (the env's ``action`` spec) and ``tau [*B, 1]`` in ``[0, 1]``."""
        action = action_spec["action"]
        out = action_spec.clone()
        del out["action"]
        out["demo_action"] = action.clone()
        out["tau"] = Bounded(0.0, 1.0, shape=(*action.shape[:-1], 1), dtype=torch.float32, device=action.device)
        return out

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        """Adds ``sampled_action`` (the env's ``action`` spec), ``theta [*B, 1]`` and ``cos_sim [*B, 1]``."""
        action = self.parent.full_action_spec["action"]
        batch, device = action.shape[:-1], action.device
        observation_spec["sampled_action"] = action.clone()
        observation_spec["theta"] = Bounded(0.0, math.pi, shape=(*batch, 1), dtype=torch.float32, device=device)
        observation_spec["cos_sim"] = Bounded(-1.0, 1.0, shape=(*batch, 1), dtype=torch.float32, device=device)
        return observation_spec

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.variance!r}, groups={self.groups!r}, norm={self.norm!r})"


class RestoreState(Transform):
    """Let ``reset(td, set_state=True)`` of a ``TransformedEnv`` hand ``td[key]`` to the env inside it.

    A ``TransformedEnv`` gives its base env's ``reset`` only the entries of its state spec, and the
    envs of this package emit their restore blob ``sim_state`` as an observation only (so that
    collectors need not send 34 KB back to the env every step). This transform declares it as state
    too: the restore then works through any stack of transforms, as it does on the bare env.

    Args:
        key: the observation that restores the env's state.

    Examples:
        >>> from tensordict import TensorDict
        >>> from torchrl.envs import TransformedEnv
        >>> from tvr_rl.envs import make_env
        >>> from tvr_rl.sampling import RestoreState
        >>> env = TransformedEnv(make_env("lap_joint", camera=False, horizon=20), RestoreState())
        >>> q = env.reset()["sim_state"]
        >>> td = env.reset(TensorDict({"sim_state": q}, []), set_state=True)
        >>> bool((td["sim_state"] == q).all())
        True
    """

    def __init__(self, key: str = "sim_state"):
        super().__init__()
        self.key = key

    def transform_state_spec(self, state_spec: Composite) -> Composite:
        observations = self.parent.full_observation_spec
        if self.key not in observations.keys(True):
            raise KeyError(
                f"RestoreState: the env emits no {self.key!r} to restore (observations: "
                f"{sorted(map(str, observations.keys(True, True)))}); pass key= the state observation"
            )
        state_spec[self.key] = observations[self.key].clone()
        return state_spec
