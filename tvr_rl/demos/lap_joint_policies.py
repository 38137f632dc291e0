"""Scripted lap-joint demonstrators: an expert, a hesitant (inexpert) one, and one that jams.

All three read only the policy ``observation`` (B's pose relative to the seat), so they would work
on any env that exposes it. The strategy is what seats reliably in this simulation (docs/tasks/lap_joint.md,
"Demonstrators"): align about 4 cm above the seat, then descend while holding the alignment, slowly (0.6 mm a step)
from just above where B's shoulders reach A's. At the default 2 mm clearance a lateral offset of 1 mm still seats
and 1.5 mm jams on A's shoulders.
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDictBase

from tvr_rl.envs.lap_joint import MAX_ROTATION, MAX_TRANSLATION

HOVER = 0.04  # m above the seat where B aligns before descending
HOVER_HESITANT = 0.06
ENGAGE = 0.027  # m above the seat where B's shoulders start to pass A's (engagement at 25 mm)
FAST_DESCENT = 0.002  # m per step in free space
SLOW_DESCENT = 0.0006  # m per step once engaged (~1.2 cm/s)
GAIN = 0.8


class LapJointScripted:
    """A phase machine over ``observation = [dp(3), rotvec(3), velocity(6), ft(6)]``.

    Args:
        lateral_offset: where in xy (m, relative to the seat) B is aligned before descending;
            zero seats, >= 1.5 mm jams on A's shoulders.
        hesitant: descend in back-and-forth bursts with pauses and lateral wobble in free space.
        seed: seed of the variant's own randomness (hesitation pattern).
    """

    def __init__(self, *, lateral_offset=(0.0, 0.0), hesitant: bool = False, seed: int = 0):
        self.lateral_offset = np.asarray(lateral_offset, dtype=np.float64)
        self.hesitant = hesitant
        self.hover = HOVER_HESITANT if hesitant else HOVER
        self.seed = seed
        self.reset()

    def reset(self) -> None:
        self.rng = np.random.default_rng(self.seed)
        self.phase = "align"
        self.t = 0

    def _action(self, dp: np.ndarray, rv: np.ndarray) -> np.ndarray:
        target = np.array([self.lateral_offset[0], self.lateral_offset[1], dp[2]])
        aligned = np.linalg.norm(dp[:2] - self.lateral_offset) < 3e-4 and np.linalg.norm(rv) < 3e-3
        if self.phase == "align":
            target[2] = self.hover
            if aligned and abs(dp[2] - self.hover) < 1e-3:
                self.phase = "descend"
        if self.phase == "descend":
            speed = FAST_DESCENT if dp[2] > ENGAGE + 0.004 else SLOW_DESCENT
            step = -speed
            if self.hesitant and dp[2] > ENGAGE:
                # Trial and error above the joint: bursts down, back up, a pause, lateral wobble.
                cycle = self.t % 12
                step = -0.0015 if cycle < 6 else (0.001 if cycle < 10 else 0.0)
                target[:2] += self.rng.normal(0.0, 1.5e-3, size=2) if cycle < 6 else 0.0
            target[2] = dp[2] + step
            if dp[2] < 0.0005:
                target[2] = dp[2]
        move = np.clip(GAIN * (target - dp) / MAX_TRANSLATION, -1, 1)
        if self.phase == "descend":
            move[2] = np.clip((target[2] - dp[2]) / MAX_TRANSLATION, -1, 1)
        turn = np.clip(-GAIN * rv / MAX_ROTATION, -1, 1)
        return np.concatenate([move, turn])

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        obs = td.get("observation").detach().cpu().double().numpy()
        action = self._action(obs[0:3], obs[3:6])
        self.t += 1
        td.set("action", torch.as_tensor(action, dtype=torch.float32, device=td.device))
        return td


def expert(env, seed: int = 0) -> LapJointScripted:
    """Aligns exactly, then seats."""
    return LapJointScripted(seed=seed)


def inexpert(env, seed: int = 0) -> LapJointScripted:
    """Hesitates above the joint (back and forth, wobbling), then seats."""
    return LapJointScripted(hesitant=True, seed=seed)


def failing(env, seed: int = 0) -> LapJointScripted:
    """Aligns 2-4 mm off along x or y (the other axis within 0.5 mm) and jams on A's shoulders.

    Offsets just past the 1 mm per-side clearance can slip in under the 100 N push at the corner
    contact; 2 mm and more jam.
    """
    rng = np.random.default_rng(seed)
    offset = np.array([rng.choice([-1.0, 1.0]) * rng.uniform(0.002, 0.004), rng.uniform(-0.0005, 0.0005)])
    if rng.random() < 0.5:
        offset = offset[::-1].copy()
    return LapJointScripted(lateral_offset=offset, seed=seed)


POLICIES = {"expert": expert, "inexpert": inexpert, "failing": failing}
