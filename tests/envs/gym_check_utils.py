"""gymnasium's own ``check_env`` on a ``gymnasium.make`` env, failing on any warning it was not told to expect."""

from __future__ import annotations

import warnings

import gymnasium as gym
from gymnasium.utils.env_checker import check_env

# What check_env always says about these envs: F/T, velocity and depth are unbounded Boxes, and gymnasium.make
# wraps the env (PassiveEnvChecker, OrderEnforcing), which check_env points out.
EXPECTED = (
    "observation space minimum value is -infinity",
    "observation space maximum value is infinity",
    "different from the unwrapped version",
)


def check_gym_env(env: gym.Env) -> None:
    """Run ``check_env(env)`` (render modes included); raise on a gymnasium warning not in ``EXPECTED``."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    unexpected = [
        str(w.message)
        for w in caught
        if not issubclass(w.category, ResourceWarning) and not any(text in str(w.message) for text in EXPECTED)
    ]
    assert not unexpected, unexpected
