"""Lap-joint assembly in PyBullet, robot-agnostic: the held beam is driven directly (paper, Sec. IV).

Two 0.30 x 0.05 x 0.05 m beams form a cross half-lap joint. Beam A lies along x, fixed, notch up;
beam B lies along y, notch down, held by a ``JOINT_FIXED`` user constraint whose target pose the
action moves (6-DoF delta pose). Seated, both beams share one bounding-box centre: B's slab sits in
A's notch and A's slab in B's. Each notch is ``0.05 + clearance`` wide (2 mm total by default), so a
lateral offset above ~1 mm lands B's slab on A's shoulders: it jams 25 mm above the seat.

Physics runs at 240 Hz, control at 20 Hz (12 substeps). The force/torque key is the wrench the
constraint applies to B (the "wrist" reading) at every substep: it reads +m·g upward while hovering.
"""

from __future__ import annotations

import os
import struct
import tempfile
from typing import Any

import numpy as np

from tvr_rl.envs import IMAGE_SIZE_RANGE
from tvr_rl.envs.base import KeySpec, SimEnv, StepResult, TaskSim


def _import_pybullet():
    """``import pybullet`` without the build-time line its module init prints on stderr, so that a command's
    error stays one line."""
    import sys

    sys.stderr.flush()
    saved, devnull = os.dup(2), os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        import pybullet
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)
    return pybullet


p = _import_pybullet()


BEAM_LENGTH = 0.30
BEAM_WIDTH = 0.05
HALF_HEIGHT = 0.025
BEAM_B_MASS = 0.4
SEAT = np.array([0.0, 0.0, 0.10])  # beam A's centre, raised off the floor so the floor carries no load
PHYSICS_HZ = 240
CONTROL_HZ = 20
SUBSTEPS = PHYSICS_HZ // CONTROL_HZ
FT_WINDOW = 32
MAX_TRANSLATION = 0.01  # m per control step at |action| = 1 (20 cm/s)
MAX_ROTATION = 0.05  # rad per control step at |action| = 1
MAX_LEAD = 0.005  # how far the constraint target may run ahead of B (no wind-up when jammed)
MAX_FORCE = 100.0  # N; far above the forces of seating (the weight is 3.9 N)
# Where B's target may go, relative to the seat: B stays in the fixed camera's view (it leaves the top of the
# frame ~0.18 m above the seat). Without it a policy can fly B out of the image, where an image-based reward
# sees only beam A and cannot tell how far B went (docs/results/reward_quality.md).
WORKSPACE_LOW = np.array([-0.10, -0.10, -0.03])
WORKSPACE_HIGH = np.array([0.10, 0.10, 0.15])
OBS_FT_SCALE = 0.1  # the policy observation carries the F/T mean in units of 10 N
PROGRESS_ROT_WEIGHT = 0.05  # m per rad when pose error is folded into one progress distance
SUCCESS_DZ = 0.002
SUCCESS_LATERAL = 0.003
SUCCESS_YAW = np.deg2rad(2.0)
_TARGET_LOW, _TARGET_HIGH = SEAT + WORKSPACE_LOW, SEAT + WORKSPACE_HIGH  # in the world frame, for step()
CAMERA_EYE = (0.27, -0.31, 0.33)
CAMERA_TARGET = (0.0, 0.0, 0.13)
CAMERA_NEAR, CAMERA_FAR = 0.05, 2.0
STATE_CAPACITY = 32768  # bytes reserved for PyBullet's serialized world inside sim_state
_EXTRA_FLOATS = 3 + 4 + 1 + FT_WINDOW * 6  # target pos, target quat, initial pose error, F/T window
_HEADER = struct.Struct("<II")  # bullet byte count, episode step
STATE_SIZE = _HEADER.size + STATE_CAPACITY + 8 * _EXTRA_FLOATS


def _quat_to_rotvec(q: np.ndarray) -> np.ndarray:
    """PyBullet quaternion (x, y, z, w) to a rotation vector, shortest rotation."""
    q = np.asarray(q, dtype=np.float64)
    if q[3] < 0:
        q = -q
    s = np.linalg.norm(q[:3])
    if s < 1e-12:
        return 2.0 * q[:3]
    angle = 2.0 * np.arctan2(s, q[3])
    return q[:3] / s * angle


def _rotvec_to_quat(v: np.ndarray) -> np.ndarray:
    angle = float(np.linalg.norm(v))
    if angle < 1e-12:
        return np.array([0.5 * v[0], 0.5 * v[1], 0.5 * v[2], 1.0])
    axis = v / angle
    return np.concatenate([axis * np.sin(angle / 2), [np.cos(angle / 2)]])


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.asarray(p.multiplyTransforms([0, 0, 0], a, [0, 0, 0], b)[1])


def yaw_of(q: np.ndarray) -> float:
    """Rotation of B about the vertical axis relative to the seat, in radians."""
    return float(p.getEulerFromQuaternion(q)[2])


class LapJointSim(TaskSim):
    """The PyBullet simulation of the lap joint (numpy in, numpy out)."""

    task = "lap_joint"
    action_dim = 6

    def __init__(
        self,
        *,
        image_size: int = 128,
        camera: bool = True,
        clearance: float = 0.002,
        horizon: int = 200,
        terminate_on_success: bool = False,
        sim_state: bool = True,
    ):
        lo, hi = IMAGE_SIZE_RANGE
        if camera and not lo <= image_size <= hi:
            raise ValueError(f"image_size must be in [{lo}, {hi}] pixels, got {image_size}")
        if not 0.0 <= clearance <= 0.01:
            raise ValueError(f"clearance must be in [0, 0.01] m (total gap of each notch), got {clearance}")
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1 control steps, got {horizon}")
        self.options: dict[str, Any] = {
            "image_size": int(image_size),
            "camera": bool(camera),
            "clearance": float(clearance),
            "horizon": int(horizon),
            "terminate_on_success": bool(terminate_on_success),
            "sim_state": bool(sim_state),
        }
        self.with_sim_state = bool(sim_state)
        self.image_size = int(image_size)
        self.camera = bool(camera)
        self.horizon = int(horizon)
        self.terminate_on_success = bool(terminate_on_success)
        self.client = p.connect(p.DIRECT)
        self._build_world(clearance)
        self._ft = np.zeros((FT_WINDOW, 6))
        self._target_pos = SEAT.copy()
        self._target_quat = np.array([0.0, 0.0, 0.0, 1.0])
        self._step = 0
        self._initial_error = 1.0
        shm = "/dev/shm" if os.path.isdir("/dev/shm") else None
        fd, self._state_file = tempfile.mkstemp(prefix="tvr_lap_joint_", suffix=".bullet", dir=shm)
        os.close(fd)
        self._restores = 0
        self._view = p.computeViewMatrix(CAMERA_EYE, CAMERA_TARGET, [0, 0, 1], physicsClientId=self.client)
        self._proj = p.computeProjectionMatrixFOV(50, 1.0, CAMERA_NEAR, CAMERA_FAR, physicsClientId=self.client)

    # ----------------------------------------------------------------------------- world
    def _beam(self, boxes: list[tuple[list[float], list[float]]], mass: float, position, color) -> int:
        c = self.client
        half = [b[0] for b in boxes]
        offsets = [b[1] for b in boxes]
        col = p.createCollisionShapeArray(
            [p.GEOM_BOX] * len(boxes), halfExtents=half, collisionFramePositions=offsets, physicsClientId=c
        )
        vis = p.createVisualShapeArray(
            [p.GEOM_BOX] * len(boxes),
            halfExtents=half,
            visualFramePositions=offsets,
            rgbaColors=[color] * len(boxes),
            physicsClientId=c,
        )
        body = p.createMultiBody(mass, col, vis, basePosition=position, physicsClientId=c)
        p.changeDynamics(
            body, -1, lateralFriction=0.5, activationState=p.ACTIVATION_STATE_DISABLE_SLEEPING, physicsClientId=c
        )
        return body

    def _build_world(self, clearance: float) -> None:
        c = self.client
        p.resetSimulation(physicsClientId=c)
        p.setPhysicsEngineParameter(
            fixedTimeStep=1.0 / PHYSICS_HZ, deterministicOverlappingPairs=1, numSubSteps=0, physicsClientId=c
        )
        p.setGravity(0, 0, -9.81, physicsClientId=c)
        notch = BEAM_WIDTH + clearance
        block = (BEAM_LENGTH - notch) / 2
        h, w = HALF_HEIGHT / 2, BEAM_WIDTH / 2
        x_block = notch / 2 + block / 2
        # Beam A along x: bottom slab plus two shoulders that leave the notch on top.
        beam_a = [
            ([BEAM_LENGTH / 2, w, h], [0, 0, -h]),
            ([block / 2, w, h], [-x_block, 0, h]),
            ([block / 2, w, h], [x_block, 0, h]),
        ]
        # Beam B along y: top slab plus two shoulders that leave the notch below.
        beam_b = [
            ([w, BEAM_LENGTH / 2, h], [0, 0, h]),
            ([w, block / 2, h], [0, -x_block, -h]),
            ([w, block / 2, h], [0, x_block, -h]),
        ]
        self.beam_a = self._beam(beam_a, 0.0, SEAT.tolist(), [0.75, 0.55, 0.33, 1])
        self.beam_b = self._beam(beam_b, BEAM_B_MASS, (SEAT + [0, 0, 0.1]).tolist(), [0.35, 0.55, 0.8, 1])
        floor = p.createVisualShape(
            p.GEOM_BOX, halfExtents=[0.5, 0.5, 0.005], rgbaColor=[0.8, 0.8, 0.8, 1], physicsClientId=c
        )
        stand = p.createVisualShape(
            p.GEOM_BOX, halfExtents=[0.02, 0.02, 0.0375], rgbaColor=[0.3, 0.3, 0.3, 1], physicsClientId=c
        )
        p.createMultiBody(0, -1, floor, basePosition=[0, 0, -0.005], physicsClientId=c)
        for x in (-0.12, 0.12):
            p.createMultiBody(0, -1, stand, basePosition=[x, 0, 0.0375], physicsClientId=c)
        self.constraint = p.createConstraint(
            self.beam_b,
            -1,
            -1,
            -1,
            p.JOINT_FIXED,
            [0, 0, 0],
            [0, 0, 0],
            (SEAT + [0, 0, 0.1]).tolist(),
            physicsClientId=c,
        )
        p.changeConstraint(self.constraint, maxForce=MAX_FORCE, physicsClientId=c)
        self._fresh_world = p.saveState(physicsClientId=c)

    # ----------------------------------------------------------------------------- keys
    def key_specs(self) -> dict[str, KeySpec]:
        specs = {}
        if self.camera:
            s = self.image_size
            specs["pixels"] = KeySpec((s, s, 3), np.dtype(np.uint8), 0, 255)
            specs["depth"] = KeySpec((s, s, 1), np.dtype(np.float32))
        specs.update(
            force_torque=KeySpec((FT_WINDOW, 6), np.dtype(np.float32)),
            velocity=KeySpec((6,), np.dtype(np.float32)),
            observation=KeySpec((18,), np.dtype(np.float32)),
            pose=KeySpec((6,), np.dtype(np.float32)),
            position=KeySpec((3,), np.dtype(np.float32)),
            goal_position=KeySpec((3,), np.dtype(np.float32)),
            progress_gt=KeySpec((1,), np.dtype(np.float32), 0.0, 1.0),
            success=KeySpec((1,), np.dtype(np.bool_)),
        )
        if self.with_sim_state:
            specs["sim_state"] = KeySpec((STATE_SIZE,), np.dtype(np.uint8), 0, 255)
        return specs

    def pose(self) -> tuple[np.ndarray, np.ndarray]:
        """B's position and quaternion (x, y, z, w) in the world frame."""
        pos, quat = p.getBasePositionAndOrientation(self.beam_b, physicsClientId=self.client)
        return np.asarray(pos), np.asarray(quat)

    def pose_error(self) -> tuple[np.ndarray, np.ndarray]:
        """B's position relative to the seat, and its rotation vector relative to the seat."""
        pos, quat = self.pose()
        return pos - SEAT, _quat_to_rotvec(quat)

    @staticmethod
    def _progress_distance(dp: np.ndarray, rv: np.ndarray) -> float:
        return float(np.sqrt(dp @ dp) + PROGRESS_ROT_WEIGHT * np.sqrt(rv @ rv))

    @staticmethod
    def _seated(dp: np.ndarray, quat: np.ndarray) -> bool:
        return bool(
            abs(dp[2]) < SUCCESS_DZ and np.hypot(dp[0], dp[1]) < SUCCESS_LATERAL and abs(yaw_of(quat)) < SUCCESS_YAW
        )

    def is_success(self) -> bool:
        """Seated: |dz| < 2 mm, lateral < 3 mm, |yaw| < 2 degrees."""
        pos, quat = self.pose()
        return self._seated(pos - SEAT, quat)

    def progress_raw(self) -> float:
        """``1 - pose error / the episode's initial pose error``, unclipped (``progress_gt`` clips it to [0, 1])."""
        return 1.0 - self._progress_distance(*self.pose_error()) / self._initial_error

    def render(self) -> tuple[np.ndarray, np.ndarray]:
        """RGB ``[H, W, 3]`` uint8 and metric depth ``[H, W, 1]`` float32 from the fixed camera."""
        s = self.image_size
        _, _, rgba, depth, _ = p.getCameraImage(
            s,
            s,
            self._view,
            self._proj,
            renderer=p.ER_TINY_RENDERER,
            flags=p.ER_NO_SEGMENTATION_MASK,
            shadow=0,
            physicsClientId=self.client,
        )
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(s, s, 4)[..., :3]
        d = np.asarray(depth, dtype=np.float64).reshape(s, s, 1)
        metric = CAMERA_FAR * CAMERA_NEAR / (CAMERA_FAR - (CAMERA_FAR - CAMERA_NEAR) * d)
        return np.ascontiguousarray(rgb), metric.astype(np.float32)

    def _observe(self, sim_state: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """The observation of the current step (``sim_state``: the bytes it was restored from)."""
        if self.with_sim_state and sim_state is None:
            sim_state = self._checkpoint()
        pos, quat = self.pose()
        dp, rv = pos - SEAT, _quat_to_rotvec(quat)
        lin, ang = p.getBaseVelocity(self.beam_b, physicsClientId=self.client)
        vel = np.array([*lin, *ang])
        ft_mean = self._ft[-SUBSTEPS:].mean(axis=0)
        progress = 1.0 - self._progress_distance(dp, rv) / self._initial_error
        obs = {
            "force_torque": self._ft.astype(np.float32),
            "velocity": vel.astype(np.float32),
            "observation": np.concatenate([dp, rv, vel, OBS_FT_SCALE * ft_mean]).astype(np.float32),
            "pose": np.concatenate([pos, rv]).astype(np.float32),  # B's, as the robot holding it knows it
            "position": pos.astype(np.float32),
            "goal_position": SEAT.astype(np.float32),
            "progress_gt": np.array([min(max(progress, 0.0), 1.0)], dtype=np.float32),
            "success": np.array([self._seated(dp, quat)]),
        }
        if self.with_sim_state:
            obs["sim_state"] = sim_state.copy()
        if self.camera:
            obs["pixels"], obs["depth"] = self.render()
        return obs

    # ----------------------------------------------------------------------------- dynamics
    def _drive(self) -> None:
        p.changeConstraint(
            self.constraint,
            self._target_pos.tolist(),
            jointChildFrameOrientation=self._target_quat.tolist(),
            maxForce=MAX_FORCE,
            physicsClientId=self.client,
        )

    def _substeps(self, n: int) -> None:
        c = self.client
        readings = np.empty((n, 6))
        for i in range(n):
            p.stepSimulation(physicsClientId=c)
            readings[i] = p.getConstraintState(self.constraint, physicsClientId=c)
        self._ft = np.concatenate([self._ft, readings])[-FT_WINDOW:]

    def reset(self, rng: np.random.Generator) -> dict[str, np.ndarray]:
        c = self.client
        p.restoreState(self._fresh_world, physicsClientId=c)
        offset = np.array([rng.uniform(-0.03, 0.03), rng.uniform(-0.03, 0.03), rng.uniform(0.07, 0.11)])
        rpy = [rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), rng.uniform(-0.35, 0.35)]
        pos, quat = SEAT + offset, np.asarray(p.getQuaternionFromEuler(rpy))
        p.resetBasePositionAndOrientation(self.beam_b, pos.tolist(), quat.tolist(), physicsClientId=c)
        p.resetBaseVelocity(self.beam_b, [0, 0, 0], [0, 0, 0], physicsClientId=c)
        self._target_pos, self._target_quat = pos.copy(), quat.copy()
        self._drive()
        self._ft = np.zeros((FT_WINDOW, 6))
        self._substeps(FT_WINDOW)  # settle in the grip and fill the F/T window with real readings
        self._step = 0
        self._initial_error = max(self._progress_distance(*self.pose_error()), 1e-6)
        return self._observe()

    def step(self, action: np.ndarray) -> StepResult:
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(self.action_dim), -1.0, 1.0)
        pos, _ = self.pose()
        target = np.clip(self._target_pos + MAX_TRANSLATION * a[:3], _TARGET_LOW, _TARGET_HIGH)
        self._target_pos = pos + np.clip(target - pos, -MAX_LEAD, MAX_LEAD)
        self._target_quat = _quat_mul(_rotvec_to_quat(MAX_ROTATION * a[3:]), self._target_quat)
        self._drive()
        self._substeps(SUBSTEPS)
        self._step += 1
        obs = self._observe()
        success = bool(obs["success"][0])
        terminated = success and self.terminate_on_success
        return StepResult(obs, float(success), terminated, self._step >= self.horizon and not terminated)

    # ----------------------------------------------------------------------------- state
    def get_state(self) -> np.ndarray:
        """Everything a restore needs, as ``uint8 [STATE_SIZE]``: PyBullet's serialized world (bodies,
        velocities, contact caches), the constraint target (not part of PyBullet's state), the
        episode step, the initial pose error (progress normaliser) and the F/T window."""
        p.saveBullet(self._state_file, physicsClientId=self.client)
        with open(self._state_file, "rb") as f:
            blob = f.read()
        if len(blob) > STATE_CAPACITY:
            raise RuntimeError(f"PyBullet state is {len(blob)} bytes, more than the {STATE_CAPACITY} reserved")
        extras = np.concatenate([self._target_pos, self._target_quat, [self._initial_error], self._ft.ravel()])
        out = np.zeros(STATE_SIZE, dtype=np.uint8)
        _HEADER.pack_into(out, 0, len(blob), self._step)
        out[_HEADER.size : _HEADER.size + len(blob)] = np.frombuffer(blob, dtype=np.uint8)
        out[_HEADER.size + STATE_CAPACITY :] = np.frombuffer(extras.astype("<f8").tobytes(), dtype=np.uint8)
        return out

    def _restore(self, state: np.ndarray) -> None:
        n, step = _HEADER.unpack_from(state, 0)
        # PyBullet caches a restored file by its name: each restore reads a file of a new name.
        self._restores += 1
        path = f"{self._state_file}.{self._restores}"
        try:
            with open(path, "wb") as f:
                f.write(state[_HEADER.size : _HEADER.size + n].tobytes())
            # A restore keeps PyBullet's contact caches of B (manifolds, warm starts) from whatever ran
            # before, so the next step depended on the history (TVFS differed with the worker count and after a
            # resume): B is moved away from everything and one collision pass drops them, then the file restores.
            p.resetBasePositionAndOrientation(self.beam_b, [0, 0, 10], [0, 0, 0, 1], physicsClientId=self.client)
            p.performCollisionDetection(physicsClientId=self.client)
            p.restoreState(fileName=path, physicsClientId=self.client)
        finally:
            os.remove(path)
        extras = np.frombuffer(state[_HEADER.size + STATE_CAPACITY :].tobytes(), dtype="<f8")
        self._target_pos, self._target_quat = extras[0:3].copy(), extras[3:7].copy()
        self._initial_error = float(extras[7])
        self._ft = extras[8:].reshape(FT_WINDOW, 6).copy()
        self._step = int(step)
        self._drive()

    def _checkpoint(self) -> np.ndarray:
        """Serialize the state and continue from its restored copy.

        PyBullet keeps solver caches that no saved state holds (the first step after a restore can
        differ from the same step of a continuing simulation when a constraint saturates). With
        ``sim_state`` on, every step therefore continues from the restored state it just recorded:
        the recording and any replay from any of its states run the same computation, bitwise.
        """
        state = self.get_state()
        self._restore(state)
        return state

    def set_state(self, sim_state: np.ndarray) -> dict[str, np.ndarray]:
        state = np.ascontiguousarray(sim_state, dtype=np.uint8).reshape(-1)
        if state.shape[0] != STATE_SIZE:
            raise ValueError(
                f"lap_joint sim_state must hold {STATE_SIZE} bytes, got {state.shape[0]}: "
                "was it recorded by another task or another tvr_rl version?"
            )
        self._restore(state)
        # Right after a restore PyBullet serializes a few solver bookkeeping fields (island tags,
        # the time accumulator) differently until the next step; the physical state is the recorded
        # one, so the recorded bytes are returned.
        return self._observe(sim_state=state)

    def close(self) -> None:
        if self.client is not None and p.isConnected(self.client):
            p.disconnect(self.client)
        if os.path.exists(self._state_file):
            os.remove(self._state_file)
        self.client = None


class LapJointEnv(SimEnv):
    """The lap-joint task as a TorchRL env.

    Args:
        image_size: side of the square RGB and depth images, in pixels (64, 128 or 256 typical).
        camera: render ``pixels`` and ``depth``; ``False`` drops them from the spec (much faster).
        clearance: total gap of each notch in metres (2 mm default).
        horizon: control steps before the episode is ``truncated``.
        terminate_on_success: end the episode (``terminated``) at the first seated step.
        sim_state: emit ``sim_state`` (needed to record demos and branch from them; RL can turn it
            off: saving and restoring the world after every step costs ~0.7 ms a step, and the trajectory differs).
        seed: seed of the reset distribution (also settable with ``env.set_seed``).
        device: where the tensordicts live.

    Examples:
        >>> env = LapJointEnv(image_size=64, seed=0)
        >>> td = env.rollout(3)
        >>> td["next", "force_torque"].shape
        torch.Size([3, 32, 6])
    """

    def __init__(
        self,
        *,
        image_size: int = 128,
        camera: bool = True,
        clearance: float = 0.002,
        horizon: int = 200,
        terminate_on_success: bool = False,
        sim_state: bool = True,
        seed: int | None = None,
        device=None,
    ):
        sim = LapJointSim(
            image_size=image_size,
            camera=camera,
            clearance=clearance,
            horizon=horizon,
            terminate_on_success=terminate_on_success,
            sim_state=sim_state,
        )
        super().__init__(sim, seed=seed, device=device)
