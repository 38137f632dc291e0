"""Scripted policies for the Door task: an expert, an inexpert one (the paper's door case) and a failing one.

All three share one side-grasp strategy on privileged simulator state (``env.sim``): move in front of the
handle with the gripper pointing into the door and its fingers closing vertically across the lever (the
smaller of the two equivalent wrist rotations), approach along the door normal to a grasp point frozen
before contact, close, then rotate the grasp pose rigidly about the latch axis (unlatch) and about the
hinge axis (pull the door open). The OSC_POSE controller tracks the moving grasp pose: the action is the
pose error in controller units (5 cm, 0.5 rad per unit).

* ``expert``: one turn of the handle to 1.45 rad, then open.
* ``inexpert``: trial and error - turns the handle part way, tries to pull, lets it spring back, several
  times (a plateau of ``progress_gt`` = 0 with ``handle_angle`` going back and forth), then opens the door.
* ``failing``: misses the handle (grasps beside it) on even seeds; on odd seeds grasps it but never turns
  it far enough to unlatch. Either way it goes through the full motion and the door stays shut.

Examples:
    >>> from tvr_rl.envs.door import DoorEnv
    >>> from tvr_rl.demos.door_policies import POLICIES
    >>> from tvr_rl.demos.storage import record_demo
    >>> env = DoorEnv(camera=False, seed=0)
    >>> demo = record_demo(env, POLICIES["expert"](env, 0))
    >>> bool(demo["next", "success"].any())
    True
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
from tensordict import TensorDictBase

POS_SCALE = 0.05  # m per action unit (OSC_POSE output_max)
ROT_SCALE = 0.5  # rad per action unit
UNLATCH_ANGLE = 1.45  # rad about the latch axis, enough to free the latch (~1.2-1.5)
OPEN_ANGLE = 0.45  # rad about the hinge axis (success at 0.3)


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation matrix of ``angle`` about the unit ``axis`` (Rodrigues)."""
    x, y, z = axis / np.linalg.norm(axis)
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * (k @ k)


def _rotvec(rot: np.ndarray) -> np.ndarray:
    """Axis-angle vector of a rotation matrix."""
    cos = np.clip((np.trace(rot) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arccos(cos)
    if angle < 1e-8:
        return np.zeros(3)
    w = np.array([rot[2, 1] - rot[1, 2], rot[0, 2] - rot[2, 0], rot[1, 0] - rot[0, 1]])
    if np.pi - angle < 1e-4:  # near pi the skew part vanishes; use the symmetric part
        axis = np.sqrt(np.clip((np.diag(rot) + 1.0) / 2.0, 0.0, None))
        axis *= np.sign(w + (w == 0))
        return axis * angle
    return w / (2.0 * np.sin(angle)) * angle


class RobosuiteDoorView:
    """The privileged state a scripted policy reads, from a plain robosuite ``Door`` env (or a wrapper of one).

    Lets the same policies drive robosuite directly, e.g. through its ``DataCollectionWrapper`` to write
    demos in robosuite's own hdf5 layout. Looks the sim up on every access: wrappers rebuild it on reset.
    """

    def __init__(self, env):
        from robosuite.wrappers import Wrapper

        self.env = env
        self.base = env
        while isinstance(self.base, Wrapper):
            self.base = self.base.env

    def _data(self):
        return self.base.sim.data

    @property
    def handle_pos(self) -> np.ndarray:
        return np.array(self.base._handle_xpos)

    @property
    def eef_pos(self) -> np.ndarray:
        return np.array(self._data().site_xpos[self.base.robots[0].eef_site_id["right"]])

    @property
    def eef_rot(self) -> np.ndarray:
        return np.array(self._data().site_xmat[self.base.robots[0].eef_site_id["right"]]).reshape(3, 3)

    def joint_frame(self, which: str) -> tuple[np.ndarray, np.ndarray]:
        names = {"hinge": self.base.door.joints[0], "latch": self.base.door.joints[1]}
        if which not in names:
            raise ValueError(f"joint must be 'hinge' or 'latch', got {which!r}")
        j = self.base.sim.model.joint_name2id(names[which])
        return np.array(self._data().xanchor[j]), np.array(self._data().xaxis[j])


@dataclass(frozen=True)
class DoorSchedule:
    """What a scripted door policy does once it holds the handle.

    Attributes:
        turns: latch angles (rad) to turn the handle to, in order; after each one but the last the policy
            tries to pull (``pull_tries`` steps) and lets the handle spring back to ``release_angle``.
        release_angle: latch angle the handle is let back to between tries.
        pull_tries: steps spent pulling at each failed try.
        grasp_offset: offset (m, world) of the grasp point from the handle (a miss when large).
        open_angle: hinge angle (rad) to pull the door to after the last turn.
        turn_rate: rad per step while turning.
    """

    turns: tuple[float, ...] = (UNLATCH_ANGLE,)
    release_angle: float = 0.1
    pull_tries: int = 0
    grasp_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    open_angle: float = OPEN_ANGLE
    turn_rate: float = 0.06


class ScriptedDoorPolicy:
    """A side-grasp door policy on privileged state; call it on a TensorDict to write ``"action"``.

    Args:
        env: a :class:`~tvr_rl.envs.door.DoorEnv` (its ``sim`` is read for the handle and joint frames), or
            a :class:`RobosuiteDoorView` of a plain robosuite ``Door`` env.
        schedule: what to do once the handle is held.
        seed: seeds the small per-episode variations (approach height jitter).
    """

    def __init__(self, env, schedule: DoorSchedule, seed: int = 0):
        self.env = env
        self.sim = env if isinstance(env, RobosuiteDoorView) else env.sim
        self.schedule = schedule
        self.seed = int(seed)
        self.reset()

    def reset(self) -> None:
        """Forget the episode: the next call plans a new grasp from the current state."""
        self._rng = np.random.default_rng(self.seed)
        self._phase = "pregrasp"
        self._t = 0  # steps in the current phase
        self._plan: dict[str, np.ndarray] | None = None
        self._segments: list[tuple[str, float]] = []
        self._theta = 0.0  # current commanded latch angle
        self._phi = 0.0  # current commanded hinge angle
        self.phase_log: list[str] = []

    # -- planning ----------------------------------------------------------------------------------------
    def _make_plan(self) -> dict[str, np.ndarray]:
        sim = self.sim
        handle = sim.handle_pos
        latch_anchor, latch_axis = sim.joint_frame("latch")
        hinge_anchor, hinge_axis = sim.joint_frame("hinge")
        eef = sim.eef_pos
        normal = -latch_axis if np.dot(-latch_axis, eef - handle) > 0 else latch_axis  # out of the door
        # Gripper frame columns: x = finger closing axis (vertical), z = approach (into the door).
        z = -normal
        best = None
        for up in (np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, -1.0])):
            x = up - np.dot(up, z) * z
            x /= np.linalg.norm(x)
            rot = np.stack([x, np.cross(z, x), z], axis=1)
            angle = np.linalg.norm(_rotvec(rot @ sim.eef_rot.T))
            if best is None or angle < best[0]:
                best = (angle, rot)
        grasp = handle - 0.012 * normal + np.asarray(self.schedule.grasp_offset)
        grasp[2] += self._rng.uniform(-0.004, 0.004)
        # Turning direction: the one that moves the lever's free end down (as a person pushes a lever).
        lever = handle - latch_anchor
        down = np.cross(latch_axis, lever)[2] < 0
        latch_sign = 1.0 if down else -1.0
        # Opening direction: the one that moves the handle out of the door plane, towards the robot.
        hinge_sign = 1.0 if np.dot(np.cross(hinge_axis, handle - hinge_anchor), normal) > 0 else -1.0
        return {
            "grasp": grasp,
            "rot": best[1],
            "normal": normal,
            "latch_anchor": latch_anchor,
            "latch_axis": latch_sign * latch_axis,
            "hinge_anchor": hinge_anchor,
            "hinge_axis": hinge_sign * hinge_axis,
        }

    def _target(self, theta: float, phi: float) -> tuple[np.ndarray, np.ndarray]:
        """The grasp pose turned by ``theta`` about the latch axis, then by ``phi`` about the hinge axis."""
        p = self._plan
        r_latch = _rotation(p["latch_axis"], theta)
        pos = p["latch_anchor"] + r_latch @ (p["grasp"] - p["latch_anchor"])
        rot = r_latch @ p["rot"]
        r_hinge = _rotation(p["hinge_axis"], phi)
        return p["hinge_anchor"] + r_hinge @ (pos - p["hinge_anchor"]), r_hinge @ rot

    def _track(self, pos: np.ndarray, rot: np.ndarray, grip: float, gain: float = 1.0) -> np.ndarray:
        dp = gain * (pos - self.sim.eef_pos) / POS_SCALE
        dr = gain * _rotvec(rot @ self.sim.eef_rot.T) / ROT_SCALE
        return np.concatenate([np.clip(dp, -1, 1), np.clip(dr, -1, 1), [grip]])

    def _next(self, phase: str) -> None:
        self._phase, self._t = phase, 0

    # -- acting --------------------------------------------------------------------------------------------
    def act(self) -> np.ndarray:
        """The next action from the simulator's current state, as a float64 array [7]."""
        if self._plan is None:
            self._plan = self._make_plan()
            self._segments = self._turn_segments()
        p, s = self._plan, self.schedule
        self._t += 1
        self.phase_log.append(self._phase)
        eef = self.sim.eef_pos
        if self._phase == "pregrasp":
            target = p["grasp"] + 0.08 * p["normal"]
            rot_err = np.linalg.norm(_rotvec(p["rot"] @ self.sim.eef_rot.T))
            if (np.linalg.norm(target - eef) < 0.01 and rot_err < 0.08) or self._t > 60:
                self._next("approach")
            return self._track(target, p["rot"], -1.0)
        if self._phase == "approach":
            if np.linalg.norm(p["grasp"] - eef) < 0.008 or self._t > 40:
                self._next("close")
            return self._track(p["grasp"], p["rot"], -1.0)
        if self._phase == "close":
            if self._t >= 8:
                self._next("turn")
            return self._track(p["grasp"], p["rot"], 1.0)
        if self._phase == "turn":
            return self._turn(s)
        # "open": pull the door about its hinge, holding the final latch angle
        self._phi = min(s.open_angle, self._phi + 0.025)
        pos, rot = self._target(self._theta, self._phi)
        return self._track(pos, rot, 1.0, gain=1.5)

    def _turn_segments(self) -> list[tuple[str, float]]:
        """The sequence of (kind, value) the turn phase works through."""
        s = self.schedule
        segments: list[tuple[str, float]] = []
        for i, angle in enumerate(s.turns):
            segments.append(("turn", angle))
            if i < len(s.turns) - 1:
                segments.append(("pull", float(s.pull_tries)))
                segments.append(("turn", s.release_angle))
        segments.append(("hold", 6.0))
        return segments

    def _turn(self, s: DoorSchedule) -> np.ndarray:
        kind, value = self._segments[0]
        if kind == "turn":
            step = np.clip(value - self._theta, -s.turn_rate, s.turn_rate)
            self._theta += step
            if abs(value - self._theta) < 1e-9:
                self._pop()
        elif kind == "pull":
            # try to open while still latched: a small pull about the hinge, then give up
            self._phi = 0.05 * min(1.0, self._t / max(value, 1.0))
            if self._t >= value:
                self._phi = 0.0
                self._pop()
        else:  # hold the final angle a few steps so the latch clears before pulling
            if self._t >= value:
                self._pop()
        pos, rot = self._target(self._theta, self._phi)
        return self._track(pos, rot, 1.0, gain=1.5)

    def _pop(self) -> None:
        self._segments.pop(0)
        self._t = 0
        if not self._segments:
            self._next("open")

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        td.set("action", torch.as_tensor(self.act(), dtype=torch.float32, device=td.device))
        return td


def expert(env, seed: int) -> ScriptedDoorPolicy:
    """Grasp, one turn of the handle to 1.45 rad, open (~150 steps)."""
    return ScriptedDoorPolicy(env, DoorSchedule(), seed)


def inexpert(env, seed: int) -> ScriptedDoorPolicy:
    """Trial and error: three partial turns with failed pulls between them, then a full turn and open."""
    rng = np.random.default_rng(10_000 + int(seed))
    partial = tuple(float(a) for a in rng.uniform(0.5, 0.9, size=3))
    return ScriptedDoorPolicy(env, DoorSchedule(turns=(*partial, UNLATCH_ANGLE), pull_tries=8), seed)


def failing(env, seed: int) -> ScriptedDoorPolicy:
    """Misses the handle (even seeds: grasps 7 cm beside it) or never unlatches (odd seeds: turns to 0.6 rad)."""
    if int(seed) % 2 == 0:
        schedule = DoorSchedule(grasp_offset=(0.0, 0.0, 0.07))
    else:
        schedule = DoorSchedule(turns=(0.6, 0.3, 0.6), pull_tries=10, release_angle=0.3)
    return ScriptedDoorPolicy(env, schedule, seed)


POLICIES: dict[str, Callable[..., ScriptedDoorPolicy]] = {"expert": expert, "inexpert": inexpert, "failing": failing}
