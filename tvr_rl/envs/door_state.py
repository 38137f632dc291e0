"""The ``sim_state`` blob of the Door task: a fixed-size byte string from which a step is restored exactly.

A robosuite control step runs ``n_substeps`` MuJoCo substeps (25 at 20 Hz over a 2 ms timestep); in each,
``mj_step1`` computes kinematics, the Python controller writes ``ctrl``, and ``mj_step2`` computes forces,
sensors and integrates. After the step, MuJoCo's derived data (body poses, sensors, the camera image) belong
to the state *before* the last integration, not to ``qpos``. To give back the recorded observation bitwise
(images included) without storing it, the blob keeps the state before the last substep (``pre``: time,
qpos, qvel, act, warm start) and the inputs written during it (``inputs``: ctrl, applied forces, mocap, ...);
restoring replays that one substep with ``mj_step1``/``mj_step2``, which rebuilds both the derived data and
the post-step state exactly. A blob recorded at reset (``mode`` 0) instead holds the reset state itself and
is restored with ``mj_forward``.

Layout: ``float64`` slots viewed as ``uint8`` (all offsets in slots)::

    0  magic            blob identifier (MAGIC)
    1  version          layout version (VERSION)
    2  n_pre            size of the pre-substep MuJoCo state
    3  n_inputs         size of the MuJoCo inputs
    4  n_grip           size of the gripper integrator (one value per finger)
    5  n_arm            number of arm joints
    6  n_q              model.nq
    7  mode             0: reset state, restore with mj_forward; 1: after a step, replay the last substep
    8  episode_step     our step counter (truncation at the horizon)
    9  rs_timestep      robosuite's env.timestep
    10 rs_cur_time      robosuite's env.cur_time
    11 rs_done          robosuite's env.done
    12 stale_cache      1: the controllers' cached kinematics were computed at ``cache_qpos`` and are used
                        as such by the next step (a robosuite demo's first step, see DoorSim.reset_to);
                        0: they are recomputed on the next step
    13 door_pos[3]      model.body_pos of the door's root body (the per-episode random placement)
    16 door_quat[4]     model.body_quat of the door's root body
    20 grip[n_grip]     the gripper's integrator (robot.gripper["right"].current_action)
    .. nullspace[n_arm] the OSC controller's ``initial_joint``: its nullspace target, set at reset from the
                        (noisy) initial joint positions
    .. cache_qpos[n_q]  qpos the controllers' cache was computed at (read when stale_cache is 1)
    .. ft[WINDOW*6]     the bias-compensated F/T window, oldest first
    .. pre[n_pre]       mj_getState(PRE_SPEC) before the last substep (mode 1) or at reset (mode 0)
    .. inputs[n_inputs] mj_getState(INPUT_SPEC) after the step
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tvr_rl.extras import missing_extra

try:
    import mujoco
except ModuleNotFoundError as err:  # the [door] extra
    raise missing_extra(err.name, "door", "the door task (tvr_rl.envs.door_state)") from None

MAGIC = 20_260_003.0
VERSION = 1.0
WINDOW = 32
_HEADER = 13

_S = mujoco.mjtState
# What mj_step2 of the last substep starts from (its own results overwrite these)...
PRE_SPEC = int(
    _S.mjSTATE_TIME | _S.mjSTATE_QPOS | _S.mjSTATE_QVEL | _S.mjSTATE_ACT | _S.mjSTATE_WARMSTART | _S.mjSTATE_PLUGIN
)
# ...and what the controller and user write before it (mj_step leaves these untouched).
INPUT_SPEC = int(_S.mjSTATE_INTEGRATION) & ~PRE_SPEC


@dataclass
class DoorState:
    """The decoded contents of a Door ``sim_state`` blob (see the module docstring for the layout)."""

    mode: int
    episode_step: int
    rs_timestep: int
    rs_cur_time: float
    rs_done: bool
    door_pos: np.ndarray
    door_quat: np.ndarray
    grip: np.ndarray
    nullspace: np.ndarray
    stale_cache: bool
    cache_qpos: np.ndarray
    ft: np.ndarray
    pre: np.ndarray
    inputs: np.ndarray


@dataclass(frozen=True)
class DoorStateLayout:
    """Sizes of the variable parts of the blob, fixed for one MuJoCo model."""

    n_pre: int
    n_inputs: int
    n_grip: int
    n_arm: int
    n_q: int

    @classmethod
    def for_model(cls, model: mujoco.MjModel, n_grip: int, n_arm: int) -> DoorStateLayout:
        return cls(
            mujoco.mj_stateSize(model, PRE_SPEC), mujoco.mj_stateSize(model, INPUT_SPEC), n_grip, n_arm, model.nq
        )

    @property
    def _sizes(self) -> tuple[int, int, int, int, int]:
        return (self.n_pre, self.n_inputs, self.n_grip, self.n_arm, self.n_q)

    @property
    def n_slots(self) -> int:
        return _HEADER + 3 + 4 + self.n_grip + self.n_arm + self.n_q + WINDOW * 6 + self.n_pre + self.n_inputs

    @property
    def n_bytes(self) -> int:
        return 8 * self.n_slots

    def pack(self, state: DoorState) -> np.ndarray:
        """Encode ``state`` as a flat ``uint8`` array of ``n_bytes``."""
        header = [
            MAGIC,
            VERSION,
            *self._sizes,
            state.mode,
            state.episode_step,
            state.rs_timestep,
            state.rs_cur_time,
            float(state.rs_done),
            float(state.stale_cache),
        ]
        flat = np.concatenate(
            [
                np.asarray(header, dtype=np.float64),
                state.door_pos,
                state.door_quat,
                state.grip,
                state.nullspace,
                state.cache_qpos,
                state.ft.reshape(-1),
                state.pre,
                state.inputs,
            ]
        ).astype(np.float64, copy=False)
        return flat.view(np.uint8).copy()

    def unpack(self, blob: np.ndarray) -> DoorState:
        """Decode a blob written by :meth:`pack`; raise ``ValueError`` if it is not one for this model."""
        blob = np.ascontiguousarray(blob, dtype=np.uint8).reshape(-1)
        if blob.size != self.n_bytes:
            raise ValueError(
                f"Door sim_state has {blob.size} bytes, this DoorEnv expects {self.n_bytes}; "
                "was it recorded by another task or another robosuite/MuJoCo model?"
            )
        flat = blob.view(np.float64)
        if flat[0] != MAGIC or flat[1] != VERSION:
            raise ValueError(
                f"not a Door sim_state (magic {flat[0]!r}, version {flat[1]!r}; expected {MAGIC}, {VERSION})"
            )
        sizes = self._sizes
        if tuple(int(x) for x in flat[2:7]) != sizes:
            raise ValueError(
                f"Door sim_state sizes {tuple(int(x) for x in flat[2:7])} do not match this model's "
                f"{sizes}; record it again with this robosuite version"
            )
        i = _HEADER
        parts = []
        for n in (3, 4, self.n_grip, self.n_arm, self.n_q, WINDOW * 6, self.n_pre, self.n_inputs):
            parts.append(flat[i : i + n].copy())
            i += n
        door_pos, door_quat, grip, nullspace, cache_qpos, ft, pre, inputs = parts
        return DoorState(
            mode=int(flat[7]),
            episode_step=int(flat[8]),
            rs_timestep=int(flat[9]),
            rs_cur_time=float(flat[10]),
            rs_done=bool(flat[11]),
            stale_cache=bool(flat[12]),
            cache_qpos=cache_qpos,
            door_pos=door_pos,
            door_quat=door_quat,
            grip=grip,
            nullspace=nullspace,
            ft=ft.reshape(WINDOW, 6),
            pre=pre,
            inputs=inputs,
        )


def qpos_qvel_time(model: mujoco.MjModel, pre: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Split a ``PRE_SPEC`` state into (time, qpos, qvel) — the parts robosuite's flat states hold."""
    return float(pre[0]), pre[1 : 1 + model.nq].copy(), pre[1 + model.nq : 1 + model.nq + model.nv].copy()


def compensate_ft(raw: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """Wrist force and torque in the sensor frame minus the weight of the hand and fingers below it.

    Args:
        raw: ``[n, 21]`` per substep: force (3), torque (3), the sensor site's rotation matrix (9), the
            centre of mass of the subtree below the sensor (3) and the site position (3), world frame.
        weight: ``[3]`` the subtree's weight, ``mass * gravity`` (world frame).

    Returns:
        ``[n, 6]``. At rest the sensor reads minus the subtree's weight and minus its moment about the
        site, in the site frame; adding both back leaves the contact and inertial loads.
    """
    rot_t = raw[:, 6:15].reshape(-1, 3, 3).transpose(0, 2, 1)
    lever = raw[:, 15:18] - raw[:, 18:21]
    moment = np.stack(
        [
            lever[:, 1] * weight[2] - lever[:, 2] * weight[1],
            lever[:, 2] * weight[0] - lever[:, 0] * weight[2],
            lever[:, 0] * weight[1] - lever[:, 1] * weight[0],
        ],
        axis=-1,
    )
    out = np.empty((len(raw), 6))
    out[:, :3] = raw[:, 0:3] + rot_t @ weight
    out[:, 3:] = raw[:, 3:6] + np.einsum("nij,nj->ni", rot_t, moment)
    return out


class DoorPrivilegedState:
    """Privileged simulator state for scripted policies (mixed into ``DoorSim``; reads its MuJoCo data)."""

    data: mujoco.MjData
    model: mujoco.MjModel

    @property
    def handle_pos(self) -> np.ndarray:
        """World position of the handle site (a copy)."""
        return self.data.site_xpos[self._handle_site].copy()

    @property
    def eef_pos(self) -> np.ndarray:
        """World position of the grip site (a copy)."""
        return self.data.site_xpos[self._eef_site].copy()

    @property
    def eef_rot(self) -> np.ndarray:
        """World orientation of the grip site as a 3x3 matrix (a copy)."""
        return self.data.site_xmat[self._eef_site].reshape(3, 3).copy()

    @property
    def hinge_angle(self) -> float:
        return float(self.data.qpos[self._hinge_adr])

    @property
    def handle_angle(self) -> float:
        return float(self.data.qpos[self._handle_adr])

    @property
    def door_frame(self) -> tuple[np.ndarray, np.ndarray]:
        """World position and 3x3 orientation of the door's root body (its random placement)."""
        return self.data.xpos[self._door_root].copy(), self.data.xmat[self._door_root].reshape(3, 3).copy()

    def joint_frame(self, which: str) -> tuple[np.ndarray, np.ndarray]:
        """World anchor and axis of the ``"hinge"`` or ``"latch"`` joint."""
        names = {"hinge": self.env.door.joints[0], "latch": self.env.door.joints[1]}
        if which not in names:
            raise ValueError(f"joint must be 'hinge' or 'latch', got {which!r}")
        j = self.model.joint(names[which]).id
        return self.data.xanchor[j].copy(), self.data.xaxis[j].copy()
