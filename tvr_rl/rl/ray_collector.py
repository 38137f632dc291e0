"""``collector.backend=ray``: TorchRL's ``RayCollector`` with the envs and the acting policy on the Ray workers' CPUs.

The learner (this process, where the GPU is) keeps the policy it trains; each Ray actor holds one env (its
simulator and camera) and a CPU copy of the policy, and gets the learner's weights at every
``update_policy_weights_()`` (TorchRL's ``RayWeightSyncScheme``: torch.distributed over gloo, CPU tensors). The
workers need no GPU. Imported only for ``backend="ray"`` (it needs the ``[ray]`` extra). See docs/scale-out.md.
"""

from __future__ import annotations

import io
from collections.abc import Callable, Sequence

import torch
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.collectors.distributed import RayCollector
from torchrl.envs import EnvBase


class WorkerCollector(Collector):
    """The collector inside one Ray actor: a plain :class:`~torchrl.collectors.Collector` with a one-line repr.

    Ray prefixes an actor's log lines with its repr; ``Collector``'s repr prints the whole env and policy, which
    would put ~70 lines into the driver's output for every actor.
    """

    def __repr__(self) -> str:
        return f"collector_worker_{self.worker_idx}"


def cpu_copy(module: torch.nn.Module) -> torch.nn.Module:
    """A copy of ``module`` with every tensor on the CPU, the plain tensors it holds besides its parameters and
    buffers included (a ``TanhNormal`` actor's ``low``/``high``), so that it unpickles on a machine without a GPU."""
    buffer = io.BytesIO()
    torch.save(module, buffer)
    buffer.seek(0)
    return torch.load(buffer, map_location="cpu", weights_only=False)


class LearnerRayCollector(RayCollector):
    """A ``RayCollector`` (``sync=True``: one batch is ``frames_per_batch / num_workers`` steps from each actor)
    whose actors act with a CPU copy of ``policy`` and receive ``policy``'s current weights at each
    ``update_policy_weights_()``.

    Args:
        create_env_fns: one env constructor per Ray actor (each seeded as the caller wants).
        policy: the learner's policy, on any device; it is never moved.
        **kwargs: :class:`~torchrl.collectors.distributed.RayCollector`'s keyword arguments.
    """

    def __init__(self, create_env_fns: Sequence[Callable[[], EnvBase]], policy: torch.nn.Module, **kwargs) -> None:
        self._learner_policy = policy
        super().__init__(list(create_env_fns), cpu_copy(policy), collector_class=WorkerCollector, **kwargs)
        # Connect the weight sync now rather than at the first update (TorchRL warns when iteration starts
        # before it): the actors then start from the learner's weights whatever their copy holds.
        self.update_policy_weights_()

    def update_policy_weights_(self, policy_or_weights=None, **kwargs) -> None:
        """With no argument: send the learner policy's current weights (not the stale CPU copy's) to every actor."""
        if policy_or_weights is None and not kwargs:
            policy_or_weights = TensorDict.from_module(self._learner_policy).data
        super().update_policy_weights_(policy_or_weights, **kwargs)
