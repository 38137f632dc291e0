"""The data collector: one TorchRL collector class per ``backend``, all yielding ``[frames_per_batch]`` batches."""

from __future__ import annotations

from collections.abc import Callable
from functools import partial

from torchrl.collectors import BaseCollector, Collector, MultiAsyncCollector, MultiSyncCollector
from torchrl.envs import EnvBase, ExplorationType

from tvr_rl.extras import missing_extra

BACKENDS = ("single", "multisync", "multiasync", "ray")


def make_collector(
    env_fn: Callable[[], EnvBase],
    policy,
    *,
    frames_per_batch: int,
    total_frames: int,
    init_random_frames: int = 0,
    backend: str = "single",
    num_workers: int = 2,
    device: str = "cpu",
    seed: int | None = None,
) -> BaseCollector:
    """A collector that runs ``policy`` (stochastic) in envs built by ``env_fn``.

    Args:
        env_fn: a picklable env constructor (``tvr_rl.rl.environment_factory``) for process backends.
        frames_per_batch: env steps per yielded batch (summed over workers).
        total_frames: env steps after which iteration stops.
        init_random_frames: the first steps act uniformly at random (SAC warm-up).
        backend: ``single`` (this process; ``num_envs`` in the env makes it a ``ParallelEnv``),
            ``multisync`` / ``multiasync`` (``num_workers`` processes, TorchRL's
            ``MultiSyncCollector`` / ``MultiAsyncCollector``), ``ray`` (``num_workers`` Ray actors, each with
            one env, acting with a CPU copy of ``policy``; :class:`~tvr_rl.rl.ray_collector.LearnerRayCollector`;
            needs the ``[ray]`` extra and a Ray cluster: ``RAY_ADDRESS``, else a new local Ray instance).
        device: where the policy acts and the batches land (the envs stay on the CPU); ``ray``: where the
            learner's policy is (the actors act on their CPUs and the batches land on the CPU).
        seed: seed of the envs' resets, given to ``env_fn(seed=...)`` so that an env's very first reset (which a
            collector does when it builds it, before any ``set_seed``) is seeded too; process workers get
            ``seed + 2**24 * i`` (far from the evaluation seeds). ``None``: unseeded envs (call ``collector.set_seed``).

    The caller calls ``collector.update_policy_weights_()`` after each update round so process
    and Ray workers act with the current policy.
    """
    if backend not in BACKENDS:
        raise ValueError(f"unknown collector backend {backend!r}; valid backends: {list(BACKENDS)}")
    if frames_per_batch < 1 or total_frames < 1:
        raise ValueError(f"frames_per_batch and total_frames must be >= 1, got {frames_per_batch} and {total_frames}")
    common = dict(
        frames_per_batch=frames_per_batch,
        total_frames=total_frames,
        init_random_frames=init_random_frames,
        exploration_type=ExplorationType.RANDOM,
        env_device="cpu",  # the simulators run on the CPU; a learned reward moves its own inputs
        policy_device=device,
        storing_device=device,
        auto_register_policy_transforms=False,  # the policy needs no env transform
    )
    if backend == "single":
        return Collector(env_fn if seed is None else partial(env_fn, seed=seed), policy, **common)
    if num_workers < 1:
        raise ValueError(f"collector.num_workers must be >= 1 for backend {backend!r}, got {num_workers}")
    fns = [env_fn if seed is None else partial(env_fn, seed=seed + 2**24 * i) for i in range(num_workers)]
    if backend in ("multisync", "multiasync"):
        from torchrl.weight_update import SharedMemWeightSyncScheme

        # atomic: each worker acts with a private copy of the weights, replaced at update_policy_weights_() only (the
        # default from torchrl v0.16); not atomic, a worker reads the learner's weights while an optimizer step writes them
        schemes = {"policy": SharedMemWeightSyncScheme(atomic=True)}
        kind = MultiSyncCollector if backend == "multisync" else MultiAsyncCollector
        return kind(fns, policy, weight_sync_schemes=schemes, **common)
    return _ray_collector(
        fns, policy, frames_per_batch=frames_per_batch, total_frames=total_frames, init_random_frames=init_random_frames
    )


def _ray_collector(
    fns: list[Callable[[], EnvBase]],
    policy,
    *,
    frames_per_batch: int,
    total_frames: int,
    init_random_frames: int,
) -> BaseCollector:
    """``backend="ray"``: a :class:`~tvr_rl.rl.ray_collector.LearnerRayCollector` of one Ray actor per env
    constructor of ``fns``, each collecting an equal share of every batch on its CPU."""
    num_workers = len(fns)
    try:
        import ray  # noqa: F401
    except ModuleNotFoundError as err:
        raise missing_extra(
            err.name, "ray", "collector.backend=ray", instead="pip install ray, or use multisync"
        ) from None
    if frames_per_batch % num_workers:
        raise ValueError(
            f"collector.frames_per_batch={frames_per_batch} must be a multiple of collector.num_workers={num_workers} "
            "for backend 'ray' (each Ray actor collects an equal share of every batch)"
        )
    from tvr_rl.rl.ray_collector import LearnerRayCollector

    return LearnerRayCollector(
        fns,
        policy,
        sync=True,
        frames_per_batch=frames_per_batch,
        total_frames=total_frames,
        init_random_frames=init_random_frames,
        exploration_type=ExplorationType.RANDOM,
        # The actors act on their CPUs (a CPU copy of the policy); the learner moves each batch where it trains.
        env_device="cpu",
        policy_device="cpu",
        storing_device="cpu",
        collector_kwargs={"auto_register_policy_transforms": False},
        remote_configs={"num_cpus": 1, "num_gpus": 0},  # one core per actor, no GPU (TorchRL's default wants 0.2)
    )
