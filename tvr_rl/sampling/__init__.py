"""Temporal variant forward sampling (TVFS, Sec. III-A): variance kernels, the cone on actions, the sampler.

``TemporalVariance`` maps task time to a cone half-angle, ``cone_perturb`` draws an action in the cone,
``TemporalVariantActions`` applies it to any TorchRL env's actions, and ``sample`` grows a pair dataset
from recorded demos: restore a seed state ``Q_i``, roll out ``N`` branches of ``K`` steps on
``TransformedEnv(env, TemporalVariantActions(...))``, keep every transition.

Examples:
    >>> from tvr_rl.sampling import TemporalVariance, cone_perturb, sample, load_pairs  # doctest: +SKIP
    >>> summary = sample("demos/lap_joint", "data/lap_joint", interval=50, branches=5, steps_per_branch=10)  # doctest: +SKIP
    >>> pairs = load_pairs("data/lap_joint")  # TensorDict [num_pairs], memory-mapped  # doctest: +SKIP
"""

from __future__ import annotations

from tvr_rl.sampling.branches import DemoReplay, SeedState, branch_generator, sample_seed_state, tvfs_env
from tvr_rl.sampling.cone import cone_perturb, normalize_groups, sample_cap_cosine
from tvr_rl.sampling.dataset import PAIRS_FORMAT_VERSION, load_pairs, load_pairs_meta, pair_loader, pairs_checksum
from tvr_rl.sampling.transforms import RestoreState, TemporalVariantActions
from tvr_rl.sampling.tvfs import default_action_groups, num_pairs, sample, seed_state_steps
from tvr_rl.sampling.variance import KERNELS, TemporalVariance, check_theta_range

__all__ = [
    "KERNELS",
    "PAIRS_FORMAT_VERSION",
    "DemoReplay",
    "RestoreState",
    "SeedState",
    "TemporalVariance",
    "TemporalVariantActions",
    "branch_generator",
    "check_theta_range",
    "cone_perturb",
    "default_action_groups",
    "load_pairs",
    "load_pairs_meta",
    "normalize_groups",
    "num_pairs",
    "pair_loader",
    "pairs_checksum",
    "sample",
    "sample_cap_cosine",
    "sample_seed_state",
    "seed_state_steps",
    "tvfs_env",
]
