"""One simulation core per task, two front ends: a TorchRL ``EnvBase`` and a gymnasium ``Env``.

A task implements :class:`TaskSim` (numpy in, numpy out, no TorchRL). :class:`SimEnv` turns any
``TaskSim`` into a TorchRL env with the key contract of ``docs/architecture.md``; :class:`SimGymEnv`
turns the same core into a gymnasium env. Nothing about a task's physics lives in either front end.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Composite, Unbounded
from torchrl.envs import EnvBase

from tvr_rl.envs import GYM_METADATA


@dataclass(frozen=True)
class KeySpec:
    """Shape and dtype of one observation key a task emits (numpy dtype)."""

    shape: tuple[int, ...]
    dtype: np.dtype
    low: float | None = None
    high: float | None = None


@dataclass
class StepResult:
    """What :meth:`TaskSim.step` returns: observations after the action, and the episode flags."""

    obs: dict[str, np.ndarray]
    reward: float
    terminated: bool
    truncated: bool


class TaskSim(abc.ABC):
    """The simulation of one task, free of TorchRL and gymnasium.

    Subclasses set ``task``, ``action_dim`` and ``options`` (the resolved constructor options, saved
    with every demo) and implement the methods below. Observations are dicts of numpy arrays whose
    keys and shapes are given by :meth:`key_specs`; ``sim_state`` is a flat ``uint8`` array from
    which :meth:`set_state` restores the step exactly, in this or any other process.
    """

    task: str
    action_dim: int
    options: dict[str, Any]

    @abc.abstractmethod
    def key_specs(self) -> dict[str, KeySpec]:
        """Every observation key with its shape and dtype (``progress_gt``, ``success``, ``sim_state`` included)."""

    @abc.abstractmethod
    def reset(self, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """Start a new episode whose randomness is drawn from ``rng``; return the first observation."""

    @abc.abstractmethod
    def step(self, action: np.ndarray) -> StepResult:
        """Apply one control action in [-1, 1]^action_dim."""

    @abc.abstractmethod
    def set_state(self, sim_state: np.ndarray) -> dict[str, np.ndarray]:
        """Restore the step ``sim_state`` was recorded at and return the observation recorded with it."""

    def progress_raw(self) -> float:
        """Ground-truth progress of the current state *before* ``progress_gt``'s clipping to [0, 1]: below 0 when the
        task is farther from done than at the episode's start. For evaluation only (off-demo reward quality),
        never an input to a reward."""
        raise NotImplementedError(f"{type(self).__name__} does not report an unclipped ground-truth progress")

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release simulator resources."""


def _torch_dtype(dtype: np.dtype) -> torch.dtype:
    return torch.from_numpy(np.zeros(1, dtype=dtype)).dtype


def _spec_for(key_spec: KeySpec, device):
    dtype = _torch_dtype(key_spec.dtype)
    if dtype == torch.bool:
        return Binary(n=key_spec.shape[-1], shape=key_spec.shape, dtype=torch.bool, device=device)
    if key_spec.low is not None and key_spec.high is not None:
        return Bounded(key_spec.low, key_spec.high, shape=key_spec.shape, dtype=dtype, device=device)
    return Unbounded(shape=key_spec.shape, dtype=dtype, device=device)


_STEP_KEYS = ("reward", "terminated", "truncated", "done")


class SimEnv(EnvBase):
    """A TorchRL env over a :class:`TaskSim`.

    * ``reset()`` starts an episode from the env's seeded generator (:meth:`set_seed`);
    * ``reset(TensorDict({"sim_state": s}, []), set_state=True)`` restores the recorded step exactly;
    * the horizon ends an episode as ``truncated``; ``terminated`` only on success when the task was
      built with ``terminate_on_success=True``.
    """

    _supports_set_state = True

    def __init__(self, sim: TaskSim, *, seed: int | None = None, device=None):
        super().__init__(device=device, batch_size=torch.Size([]))
        self.sim = sim
        self._rng = np.random.default_rng(seed)
        self._key_specs = sim.key_specs()
        self.observation_spec = Composite(
            {key: _spec_for(spec, self.device) for key, spec in self._key_specs.items()},
            shape=(),
            device=self.device,
        )
        self.action_spec = Bounded(-1.0, 1.0, shape=(sim.action_dim,), dtype=torch.float32, device=self.device)
        self.reward_spec = Unbounded(shape=(1,), dtype=torch.float32, device=self.device)
        self.done_spec = Composite(
            {
                key: Binary(n=1, shape=(1,), dtype=torch.bool, device=self.device)
                for key in ("done", "terminated", "truncated")
            },
            shape=(),
            device=self.device,
        )

    @property
    def task(self) -> str:
        return self.sim.task

    @property
    def options(self) -> dict[str, Any]:
        return dict(self.sim.options)

    def _obs_td(self, obs: dict[str, np.ndarray], with_flags: bool = False) -> TensorDict:
        keys = [*self._key_specs, *_STEP_KEYS] if with_flags else self._key_specs
        return TensorDict(
            {key: torch.from_numpy(np.ascontiguousarray(obs[key])) for key in keys},
            batch_size=[],
            device=self.device,
        )

    def _reset(self, tensordict: TensorDictBase | None = None, set_state: bool = False, **kwargs) -> TensorDictBase:
        if set_state:
            if tensordict is None or "sim_state" not in tensordict.keys():
                raise ValueError(
                    "reset(td, set_state=True) needs td['sim_state'] (a uint8 tensor recorded by this task); "
                    f"got keys {[] if tensordict is None else list(tensordict.keys())}"
                )
            state = tensordict.get("sim_state").detach().cpu().numpy()
            obs = self.sim.set_state(state)
        else:
            obs = self.sim.reset(self._rng)
        out = self._obs_td(obs)
        false = torch.zeros(1, dtype=torch.bool, device=self.device)
        out.update({"done": false, "terminated": false.clone(), "truncated": false.clone()})
        return out

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action").detach().cpu().numpy().astype(np.float64)
        result = self.sim.step(action)
        obs = dict(result.obs)
        # numpy then from_numpy: one torch.tensor call per flag costs more than the rest of the step.
        obs["reward"] = np.array([result.reward], dtype=np.float32)
        obs["terminated"] = np.array([result.terminated])
        obs["truncated"] = np.array([result.truncated])
        obs["done"] = np.array([result.terminated or result.truncated])
        return self._obs_td(obs, with_flags=True)

    def _set_seed(self, seed: int | None) -> None:
        self._rng = np.random.default_rng(seed)

    def close(self, *, raise_if_closed: bool = True) -> None:
        self.sim.close()
        super().close(raise_if_closed=raise_if_closed)


# Keys a policy should not see: the restore blob and the simulator's ground truth. The gymnasium env leaves them
# out of its observations unless built with ``privileged=True``; ``success`` and ``progress_gt`` are in ``info``.
PRIVILEGED_KEYS: tuple[str, ...] = ("sim_state", "progress_gt", "success", "position", "goal_position")


class SimGymEnv(gym.Env):
    """The same :class:`TaskSim` as a gymnasium env with a ``Dict`` observation space.

    * ``render_mode``: ``None`` or ``"rgb_array"`` (``render()`` returns the camera's ``pixels``; needs a task
      built with its camera on);
    * ``privileged``: ``False`` (default) leaves :data:`PRIVILEGED_KEYS` out of the observations and of
      ``observation_space``; ``True`` returns every key of the task, ``sim_state`` included (what
      ``reset(options={"sim_state": s})`` restores). ``info`` always holds ``success`` and ``progress_gt``.
    """

    # Every task controls at 20 Hz (the lap joint: 240 Hz physics, 12 substeps; the door: robosuite's control_freq).
    metadata = GYM_METADATA

    def __init__(self, sim: TaskSim, *, render_mode: str | None = None, privileged: bool = False):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        key_specs = sim.key_specs()
        if render_mode == "rgb_array" and "pixels" not in key_specs:
            raise ValueError(
                f"render_mode='rgb_array' renders the camera's pixels, but this {sim.task} env has no camera (camera=False)"
            )
        self.sim = sim
        self.render_mode = render_mode
        self.privileged = bool(privileged)
        self._rng = np.random.default_rng()
        self._obs_keys = [key for key in key_specs if self.privileged or key not in PRIVILEGED_KEYS]
        spaces = {}
        for key in self._obs_keys:
            spec = key_specs[key]
            if spec.dtype == np.bool_:
                spaces[key] = gym.spaces.MultiBinary(spec.shape)
            else:
                low = -np.inf if spec.low is None else spec.low
                high = np.inf if spec.high is None else spec.high
                spaces[key] = gym.spaces.Box(low, high, shape=spec.shape, dtype=spec.dtype)
        self.observation_space = gym.spaces.Dict(spaces)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(sim.action_dim,), dtype=np.float32)
        self._last_obs: dict[str, np.ndarray] | None = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        if options and "sim_state" in options:
            obs = self.sim.set_state(np.asarray(options["sim_state"], dtype=np.uint8))
        else:
            obs = self.sim.reset(self._rng)
        self._last_obs = obs
        return self._observation(obs), self._info(obs)

    def step(self, action):
        result = self.sim.step(np.asarray(action, dtype=np.float64))
        self._last_obs = result.obs
        return self._observation(result.obs), result.reward, result.terminated, result.truncated, self._info(result.obs)

    def _observation(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {key: obs[key] for key in self._obs_keys}

    @staticmethod
    def _info(obs: dict[str, np.ndarray]) -> dict[str, Any]:
        return {"success": bool(obs["success"][0]), "progress_gt": float(obs["progress_gt"][0])}

    def render(self):
        """The camera image of the last step (``[H, W, 3]`` uint8, a copy) with ``render_mode="rgb_array"``;
        ``None`` before the first reset or without a render mode."""
        if self.render_mode is None:
            gym.logger.warn("render() was called without a render_mode: build the env with render_mode='rgb_array'")
            return None
        return None if self._last_obs is None else self._last_obs["pixels"].copy()

    def close(self):
        self.sim.close()
