"""robosuite's Door task (Panda, OSC_POSE) as a :class:`~tvr_rl.envs.base.TaskSim` and a TorchRL env.

The robot must grasp the door's lever handle, turn it to unlatch (~1.2-1.5 rad) and pull the door open;
success is ``hinge_qpos > 0.3`` rad. The env steps robosuite's own ``Door.step`` (its controller, physics
and shaped reward) but reads observations straight from MuJoCo: robosuite's observables are switched off
(they cost time and hold sampling timers that would have to be restored) and replaced by a per-substep hook
that records the wrist force/torque at physics rate. See ``docs/tasks/door.md``.

Examples:
    >>> from tvr_rl.envs.door import DoorEnv
    >>> env = DoorEnv(image_size=64, seed=0)
    >>> td = env.rollout(3)
    >>> td["pixels"].shape, td["force_torque"].shape
    (torch.Size([3, 64, 64, 3]), torch.Size([3, 32, 6]))
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from collections.abc import Sequence  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

from tvr_rl.extras import missing_extra  # noqa: E402

try:
    import mujoco
    import robosuite
    from robosuite.controllers import load_composite_controller_config
    from robosuite.utils.camera_utils import get_real_depth_map
except ModuleNotFoundError as err:  # the door's simulator stack is the [door] extra, not a core dependency
    raise missing_extra(err.name, "door", "the door task (tvr_rl.envs.door)") from None

from tvr_rl.envs import IMAGE_SIZE_RANGE  # noqa: E402
from tvr_rl.envs.base import KeySpec, SimEnv, StepResult, TaskSim  # noqa: E402
from tvr_rl.envs.door_state import (  # noqa: E402
    INPUT_SPEC,
    PRE_SPEC,
    WINDOW,
    DoorPrivilegedState,
    DoorState,
    DoorStateLayout,
    compensate_ft,
)

INTEGRATION = int(mujoco.mjtState.mjSTATE_INTEGRATION)

CAMERA = "sideview"
HANDLE_CAMERA = "handleview"
MASKED_CAMERA = "handleview_masked"
PAINTED_CAMERA = "handleview_painted"
CAMERAS = ("sideview", "frontview", "birdview", "agentview", HANDLE_CAMERA, MASKED_CAMERA, PAINTED_CAMERA)
"""The Door cameras an env may render (``camera_name``): robosuite's ``sideview`` (the default: door, handle and
gripper from the side), ``birdview`` (from above: the door's swing is the panel's rotation in the image; ours for
the learned reward, docs/results/door_sac.md), ``frontview``, ``agentview``; and ``handleview`` (ours, not
robosuite's: a close view of the lever handle, where the handle's turn is the largest change in the image; added
to the model only by the envs that render it, :data:`HANDLE_CAMERA_POSE`); ``handleview_masked`` (ours: the same
camera with the robot not drawn, so that only the door, its handle and the scene change its image: the door behind
the robot is seen, which a real camera cannot do); ``handleview_painted`` (ours: ``handleview`` with the robot's
pixels painted one colour, :data:`PAINT_RGB`, depth :data:`PAINT_DEPTH`: what a real robot with known kinematics and
a calibrated camera can do, its mask rendered from the robot's geoms alone; the door behind it stays hidden)."""
PAINT_RGB = (128, 128, 128)
"""The colour of the robot's pixels in ``handleview_painted``."""
PAINT_DEPTH = 0.0
"""The depth (metres) of the robot's pixels in ``handleview_painted``: no reading, as a depth camera's dropout."""
HANDLE_CAMERA_POSE = {"lookat": (-0.14, -0.249, 1.075), "azimuth": 225.0, "elevation": -25.0, "distance": 0.55}
"""Where ``handleview`` looks from, in MuJoCo's free-camera terms (degrees, metres): at the mean handle position
of the door placements (x, y within +-2 cm of it), from the robot's side of the door, above the lever."""
# ``camera_quality``: "full" is robosuite's own rendering; "fast" draws most of the arm and its pedestal with
# their low-poly collision geoms (the visual meshes are ~160k of the scene's ~182k triangles, and Mesa's
# software rasteriser is geometry-bound), without multisampling, into an offscreen buffer of the image's size
# and without the mirrored pass of the floor's reflection (see ``DoorSim._setup_fast_camera``).
CAMERA_QUALITIES = ("fast", "full")
_HIDDEN_GROUP = 3  # geom group of the arm's visual meshes in "fast" (not drawn: vopt.geomgroup[3] is off)
_PROXY_GROUP = 4  # geom group of the arm's collision geoms in "fast" (drawn)
_ROBOT_GROUP = 5  # geom group of the robot's other drawn geoms when an env renders handleview_masked (drawn elsewhere)
# Links that keep their visual meshes in "fast": the wrist (link6, link7) holding the gripper, whose
# convex collision hulls would hide the hand and fingers (the gripper's own geoms are never swapped).
_KEEP_VISUAL = ("link6", "link7")
_ARM_RGBA = (0.9, 0.9, 0.9, 1.0)  # the Panda's white links
_MOUNT_RGBA = (0.2, 0.2, 0.2, 1.0)  # the pedestal's dark grey
SUCCESS_HINGE = 0.3  # rad, robosuite's Door._check_success
CONTROL_FREQ = 20
# The low-dimensional ``observation`` vector, in order: (name, size).
OBSERVATION_LAYOUT: tuple[tuple[str, int], ...] = (
    ("joint_pos", 7),
    ("joint_vel", 7),
    ("eef_pos", 3),
    ("eef_quat_xyzw", 4),
    ("gripper_qpos", 2),
    ("gripper_qvel", 2),
    ("handle_pos", 3),
    ("handle_to_eef", 3),
    ("door_pos", 3),
    ("hinge_qpos", 1),
    ("handle_qpos", 1),
)
OBSERVATION_DIM = sum(n for _, n in OBSERVATION_LAYOUT)


def make_robosuite_door(*, camera: bool, horizon: int, seed: int = 0):
    """The robosuite ``Door`` env with the settings this task uses (also what the benchmark compares to)."""
    return robosuite.make(
        "Door",
        robots="Panda",
        controller_configs=load_composite_controller_config(controller="BASIC", robot="Panda"),
        has_renderer=False,
        has_offscreen_renderer=camera,
        use_camera_obs=False,
        use_object_obs=True,
        reward_shaping=True,
        control_freq=CONTROL_FREQ,
        hard_reset=False,
        ignore_done=True,
        horizon=horizon,
        seed=seed,
    )


def with_handle_camera(xml: str) -> str:
    """``xml`` (a Door model's) with the fixed ``handleview`` camera of :data:`HANDLE_CAMERA_POSE` in its worldbody."""
    pose = HANDLE_CAMERA_POSE
    az, el = np.radians(pose["azimuth"]), np.radians(pose["elevation"])
    forward = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    pos = np.asarray(pose["lookat"]) - pose["distance"] * forward
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    axes = " ".join(f"{v:.6f}" for v in (*right, *up))
    camera = f'<camera name="{HANDLE_CAMERA}" mode="fixed" pos="{" ".join(f"{v:.6f}" for v in pos)}" xyaxes="{axes}"/>'
    if "<worldbody>" not in xml or f'name="{HANDLE_CAMERA}"' in xml:
        raise ValueError(f"cannot add the {HANDLE_CAMERA} camera: the model has no <worldbody> or already has one")
    return xml.replace("<worldbody>", f"<worldbody>\n    {camera}", 1)


class DoorSim(DoorPrivilegedState, TaskSim):
    """The Door simulation core (numpy in, numpy out).

    Args:
        image_size: side of the square ``pixels``/``depth`` images of ``camera_name``'s camera.
        camera: render ``pixels`` and ``depth`` (off: no GL needed; on a CPU ~1.6x the steps/s of ``"fast"``, ~6x of ``"full"``).
        horizon: steps before an episode is ``truncated``.
        terminate_on_success: end the episode as ``terminated`` when the door opens.
        reflections: keep the floor's reflection (off: ``mat_reflectance = 0``, cheaper software rendering).
        camera_quality: ``"fast"`` (most of the arm drawn with its low-poly collision geoms, no multisampling,
            no reflection pass, an offscreen buffer of the image's size: ~7x cheaper renders on a CPU) or
            ``"full"`` (robosuite's own rendering: the images of the task before ``camera_quality`` existed).
        camera_name: which camera renders ``pixels``/``depth`` (:data:`CAMERAS`; default ``"sideview"``).
        extra_cameras: more of :data:`CAMERAS` to render besides ``camera_name`` (ours; default none), each as
            ``pixels_<name>``/``depth_<name>`` (e.g. ``pixels_birdview``): the views of a learned reward that
            needs several cameras to agree (:class:`~tvr_rl.rewards.MultiViewProgress`).
    """

    task = "door"
    action_dim = 7

    def __init__(
        self,
        *,
        image_size: int = 128,
        camera: bool = True,
        horizon: int = 300,
        terminate_on_success: bool = False,
        reflections: bool = True,
        camera_quality: str = "fast",
        camera_name: str = CAMERA,
        extra_cameras: Sequence[str] = (),
    ):
        if camera_quality not in CAMERA_QUALITIES:
            raise ValueError(f"camera_quality must be one of {CAMERA_QUALITIES}, got {camera_quality!r}")
        if camera_name not in CAMERAS:
            raise ValueError(f"camera_name must be one of {CAMERAS} (the Door's cameras), got {camera_name!r}")
        extra_cameras = tuple(extra_cameras)
        for name in extra_cameras:
            if name not in CAMERAS or name == camera_name or extra_cameras.count(name) > 1:
                raise ValueError(
                    f"extra_cameras must name each of {CAMERAS} at most once and not camera_name={camera_name!r} "
                    f"(the Door's cameras; that one already renders pixels/depth), got {list(extra_cameras)}"
                )
        if extra_cameras and not camera:
            raise ValueError(f"extra_cameras={list(extra_cameras)} needs camera=True (they are rendered like pixels)")
        lo, hi = IMAGE_SIZE_RANGE
        if camera and not lo <= int(image_size) <= hi:
            raise ValueError(f"image_size must be in [{lo}, {hi}] pixels, got {image_size}")
        if int(horizon) < 1:
            raise ValueError(f"horizon must be >= 1 step, got {horizon}")
        self.image_size = int(image_size)
        self.camera = bool(camera)
        self.horizon = int(horizon)
        self.terminate_on_success = bool(terminate_on_success)
        self.reflections = bool(reflections)
        self.camera_quality = str(camera_quality)
        self.camera_name = str(camera_name)
        self.extra_cameras = extra_cameras
        self.options: dict[str, Any] = {
            "image_size": self.image_size,
            "camera": self.camera,
            "horizon": self.horizon,
            "terminate_on_success": self.terminate_on_success,
            "reflections": self.reflections,
            "camera_quality": self.camera_quality,
        }
        if self.camera_name != CAMERA:  # recorded only when not the default: older recordings' options stay valid
            self.options["camera_name"] = self.camera_name
        if self.extra_cameras:
            self.options["extra_cameras"] = list(self.extra_cameras)
        # The first model is only there to be saved and reloaded (below), so it gets no render context
        # (~0.5 s of EGL set-up saved); the reloaded one does.
        self.env = make_robosuite_door(camera=False, horizon=self.horizon)
        self.env.has_offscreen_renderer = self.camera
        # Reload the model from its own saved XML, as robosuite's DataCollectionWrapper does for every demo:
        # saving rounds a few parameters (armatures, one body quaternion) to 6 digits, so only the reloaded
        # model replays robosuite's demo files bitwise, and our exports load back to the same physics.
        xml = self.env.sim.model.get_xml()
        if {HANDLE_CAMERA, MASKED_CAMERA, PAINTED_CAMERA} & {self.camera_name, *self.extra_cameras}:
            xml = with_handle_camera(xml)
        self.env.reset_from_xml_string(xml)
        # Observations come from MuJoCo directly; the per-substep hook records the F/T window instead.
        self.env._update_observables = self._on_substep
        self.env._get_observations = lambda force_update=False: {}
        self._setup_references()
        self._ft = np.zeros((WINDOW, 6))
        self._raw = np.zeros((self.n_substeps, 21))
        self._pre = np.zeros(self.layout.n_pre)
        self._inputs = np.zeros(self.layout.n_inputs)
        self._mode = 0
        self._episode_step = 0
        self._substep = 0
        self._cache_qpos: np.ndarray | None = None
        self._const_pose: np.ndarray | None = None
        self.reset(np.random.default_rng(0))

    # -- setup -------------------------------------------------------------------------------------------
    def _setup_references(self) -> None:
        env = self.env
        self.model: mujoco.MjModel = env.sim.model._model
        self.data: mujoco.MjData = env.sim.data._data
        m = self.model
        if not self.reflections:
            m.mat_reflectance[:] = 0.0
        self.robot = env.robots[0]
        self.gripper = self.robot.gripper["right"]
        self.n_substeps = int(env.control_timestep / env.model_timestep)
        sensors = self.gripper.important_sensors
        f_id, t_id = m.sensor(sensors["force_ee"]).id, m.sensor(sensors["torque_ee"]).id
        self._f_adr, self._t_adr = int(m.sensor_adr[f_id]), int(m.sensor_adr[t_id])
        self._ft_site = int(m.sensor_objid[f_id])
        self._ft_body = int(m.site_bodyid[self._ft_site])
        self._hand_weight = m.body_subtreemass[self._ft_body] * m.opt.gravity  # world-frame force of gravity
        self._eef_site = int(self.robot.eef_site_id["right"])
        self._handle_site = int(env.door_handle_site_id)
        self._door_root = int(m.body(env.door.root_body).id)
        self._door_body = int(env.object_body_ids["door"])
        self._hinge_adr = int(env.hinge_qpos_addr)
        self._handle_adr = int(env.handle_qpos_addr)
        self._arm_qpos = np.asarray(self.robot._ref_joint_pos_indexes)
        self._arm_qvel = np.asarray(self.robot._ref_joint_vel_indexes)
        self._grip_qpos = np.asarray(self.robot._ref_gripper_joint_pos_indexes["right"])
        self._grip_qvel = np.asarray(self.robot._ref_gripper_joint_vel_indexes["right"])
        # The Panda gripper's integrator starts as [0] and broadcasts to one value per finger on the first step.
        self._n_grip = len(self._grip_qpos)
        self.layout = DoorStateLayout.for_model(m, self._n_grip, len(self._arm_qpos))
        self._vel = np.zeros(6)
        if self.camera and self.camera_quality == "fast":
            self._setup_fast_camera()
        if self.camera and {MASKED_CAMERA, PAINTED_CAMERA} & {self.camera_name, *self.extra_cameras}:
            self._setup_masked_camera()

    def _setup_fast_camera(self) -> None:
        """Cheaper rendering (``camera_quality="fast"``); only visual fields of the model change, not physics.

        CPU time of one 64 px render with Mesa's software EGL (``docs/tasks/door.md``): 52.7 ms ("full"); each
        change below alone 28.1, 28.7 (no MSAA), 49.3 (buffer size), 40.7 ms (no reflection); all of them 8.1 ms.

        - the arm below the wrist (links 0-5) and the pedestal are drawn with their collision geoms
          (convex hulls of 200-300 triangles, link1's of 12.5k; the pedestal a cylinder and two boxes) instead
          of their visual meshes (~125k triangles); the wrist (links 6, 7) and the gripper keep theirs, or
          link6's hull would hide the hand. Geom groups: those visual meshes move to group 3 (not drawn),
          those collision geoms to group 4 (drawn, Panda white / pedestal grey); contacts do not use groups.
        - no multisampling (robosuite's framebuffer has 4x MSAA) and a framebuffer of the image's size
          (robosuite's is 640x480): MuJoCo's ``vis.quality.offsamples`` and ``vis.global_.off*``.
        - no mirrored reflection pass (``mjRND_REFLECTION`` off: the floor's reflectance is 0.01).
        """
        m = self.model
        context = self.env.sim._render_context_offscreen
        arm = (self.robot.robot_model.naming_prefix, self.robot.robot_model.base.naming_prefix)
        keep = tuple(self.robot.robot_model.naming_prefix + link for link in _KEEP_VISUAL)
        for g in range(m.ngeom):
            name = m.geom(g).name
            body = m.body(m.geom_bodyid[g]).name
            if not name.startswith(arm) or body in keep:
                continue
            if m.geom_group[g] == 1 and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
                m.geom_group[g] = _HIDDEN_GROUP
            elif m.geom_group[g] == 0:
                m.geom_group[g] = _PROXY_GROUP
                m.geom_rgba[g] = _ARM_RGBA if name.startswith(arm[0]) else _MOUNT_RGBA
        context.vopt.geomgroup[_HIDDEN_GROUP] = 0
        context.vopt.geomgroup[_PROXY_GROUP] = 1  # robosuite's resets only set groups 0 and 1
        context.scn.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0  # robosuite only touches the segmentation flags
        m.vis.quality.offsamples = 0
        m.vis.global_.offwidth = m.vis.global_.offheight = self.image_size
        context.gl_ctx.make_current()
        context.con.free()  # rebuild the MuJoCo render context with the new framebuffer (as robosuite resizes it)
        context.con = mujoco.MjrContext(m, mujoco.mjtFontScale.mjFONTSCALE_150)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, context.con)

    def _setup_masked_camera(self) -> None:
        """Put every drawn geom of the robot (arm, pedestal, gripper: the subtree of its root body) in a group of its
        own, drawn by every camera but ``handleview_masked``; only visual fields change, not physics."""
        m = self.model
        root = m.body(self.robot.robot_model.root_body).id
        for g in range(m.ngeom):
            b = int(m.geom_bodyid[g])
            while b not in (0, root):
                b = int(m.body_parentid[b])
            if b == root and m.geom_group[g] == 1:
                m.geom_group[g] = _ROBOT_GROUP
        self.env.sim._render_context_offscreen.vopt.geomgroup[_ROBOT_GROUP] = 1

    @property
    def arm_controller(self):
        """The arm's OSC controller (robosuite builds a new one at every reset)."""
        return self.robot.composite_controller.part_controllers["right"]

    # -- TaskSim -----------------------------------------------------------------------------------------
    def key_specs(self) -> dict[str, KeySpec]:
        s = self.image_size
        f32 = np.dtype(np.float32)
        specs = {
            "force_torque": KeySpec((WINDOW, 6), f32),
            "velocity": KeySpec((6,), f32),
            "observation": KeySpec((OBSERVATION_DIM,), f32),
            "position": KeySpec((3,), f32),
            "goal_position": KeySpec((3,), f32),
            "handle_angle": KeySpec((1,), f32),
            "progress_gt": KeySpec((1,), f32, 0.0, 1.0),
            "success": KeySpec((1,), np.dtype(np.bool_)),
            "sim_state": KeySpec((self.layout.n_bytes,), np.dtype(np.uint8), 0, 255),
        }
        if self.camera:
            specs["pixels"] = KeySpec((s, s, 3), np.dtype(np.uint8), 0, 255)
            specs["depth"] = KeySpec((s, s, 1), f32)
        for name in self.extra_cameras:
            specs[f"pixels_{name}"] = KeySpec((s, s, 3), np.dtype(np.uint8), 0, 255)
            specs[f"depth_{name}"] = KeySpec((s, s, 1), f32)
        return specs

    def reset(self, rng: np.random.Generator) -> dict[str, np.ndarray]:
        # robosuite draws the door placement and the joint noise from env.rng (its sampler keeps a reference).
        self.env.rng = rng
        self.env.placement_initializer.rng = rng
        self.env.reset()
        m, d = self.model, self.data
        placed = m.body_pos[self._door_root].copy(), m.body_quat[self._door_root].copy()
        state = np.empty(mujoco.mj_stateSize(m, INTEGRATION))
        mujoco.mj_getState(m, d, state, INTEGRATION)
        self._const_pose = None
        self._place_door(*placed)  # mj_setConst overwrites MuJoCo's data: put the reset state back
        mujoco.mj_setState(m, d, state, INTEGRATION)
        mujoco.mj_forward(m, d)
        self._cache_qpos = None
        self._refresh_controllers()
        return self._start_episode()

    def set_horizon(self, horizon: int) -> None:
        """Change the episode length (``options["horizon"]`` follows), e.g. to replay a demo of that length."""
        if int(horizon) < 1:
            raise ValueError(f"horizon must be >= 1 step, got {horizon}")
        self.horizon = int(horizon)
        self.options["horizon"] = self.horizon
        self.env.horizon = self.horizon

    def reset_to(self, door_pos: np.ndarray, door_quat: np.ndarray, flat_state: np.ndarray) -> dict[str, np.ndarray]:
        """Start an episode from a robosuite flat state ``[time, qpos, qvel]`` with the door at the given pose.

        This is how robosuite replays its own demos (``sim.reset()``, ``set_state_from_flattened``, ``forward``).
        """
        flat_state = np.asarray(flat_state, dtype=np.float64).reshape(-1)
        expected = 1 + self.model.nq + self.model.nv
        if flat_state.size != expected:
            raise ValueError(f"a Door flat state has {expected} numbers (time, qpos, qvel), got {flat_state.size}")
        m, d = self.model, self.data
        self.env.rng = self.env.placement_initializer.rng = np.random.default_rng(0)  # leave the caller's alone
        self.env.reset()
        self._place_door(door_pos, door_quat)
        # robosuite's DataCollectionWrapper records every episode after a deterministic reset, which builds
        # the controllers at the noiseless initial pose (nullspace target and cached kinematics, used as is
        # by the first step), and only then sets the recorded state.
        mujoco.mj_resetData(m, d)
        d.qpos[self._arm_qpos] = self.robot.init_qpos
        self._cache_qpos = d.qpos.copy()
        self._prime_controllers(self._cache_qpos)
        self.arm_controller.initial_joint = np.array(self.robot.init_qpos, dtype=np.float64)
        mujoco.mj_resetData(m, d)
        self.env.sim.set_state_from_flattened(flat_state)
        mujoco.mj_forward(m, d)
        return self._start_episode()

    def _place_door(self, pos: np.ndarray, quat: np.ndarray) -> None:
        """Put the door's root body at ``pos``/``quat`` and recompute the model constants that depend on it.

        MuJoCo's compiler derives ``dof_invweight0`` & co. (constraint regularisation) from the initial
        configuration; robosuite moves the door in the compiled model without recomputing them, so they
        would depend on the process's history. ``mj_setConst`` makes them a function of the placement
        (as in a model compiled with the door there) and clobbers ``data``: callers set the state after.
        """
        m = self.model
        m.body_pos[self._door_root] = pos
        m.body_quat[self._door_root] = quat
        pose = np.concatenate([m.body_pos[self._door_root], m.body_quat[self._door_root]])
        if self._const_pose is None or not np.array_equal(pose, self._const_pose):
            mujoco.mj_setConst(m, self.data)
            self._const_pose = pose

    def _refresh_controllers(self) -> None:
        """Make every controller recompute its cached kinematics on the next step (as after any step)."""
        for controller in self.robot.composite_controller.part_controllers.values():
            controller.new_update = True

    def _prime_controllers(self, qpos: np.ndarray) -> None:
        """Compute the controllers' cached kinematics at ``qpos`` (leaves MuJoCo's data at that pose)."""
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = qpos
        mujoco.mj_forward(self.model, self.data)
        for controller in self.robot.composite_controller.part_controllers.values():
            controller.new_update = True
            controller.update()

    def _start_episode(self) -> dict[str, np.ndarray]:
        self.gripper.current_action = np.zeros_like(self.gripper.current_action)
        self._ft[:] = self._ft_reading()
        mujoco.mj_getState(self.model, self.data, self._pre, PRE_SPEC)
        mujoco.mj_getState(self.model, self.data, self._inputs, INPUT_SPEC)
        self._mode = 0
        self._episode_step = 0
        return self._observe()

    def step(self, action: np.ndarray) -> StepResult:
        action = np.asarray(action, dtype=np.float64).reshape(-1)
        if action.shape != (self.action_dim,) or not np.all(np.isfinite(action)):
            raise ValueError(f"Door action must be 7 finite numbers in [-1, 1], got {action}")
        action = np.clip(action, -1.0, 1.0)
        self._substep = 0
        if self.n_substeps == 1:
            mujoco.mj_getState(self.model, self.data, self._pre, PRE_SPEC)
        _, reward, _, _ = self.env.step(action)
        n = self._substep
        new = compensate_ft(self._raw[:n], self._hand_weight)
        if n >= WINDOW:
            self._ft[:] = new[-WINDOW:]
        else:
            self._ft[:-n] = self._ft[n:]
            self._ft[-n:] = new
        self._cache_qpos = None  # a step leaves every controller due for an update
        mujoco.mj_getState(self.model, self.data, self._inputs, INPUT_SPEC)
        self._mode = 1
        self._episode_step += 1
        obs = self._observe()
        terminated = self.terminate_on_success and bool(obs["success"][0])
        truncated = self._episode_step >= self.horizon and not terminated
        return StepResult(obs=obs, reward=float(reward), terminated=terminated, truncated=truncated)

    def set_state(self, sim_state: np.ndarray) -> dict[str, np.ndarray]:
        st = self.layout.unpack(sim_state)
        m, d, env = self.model, self.data, self.env
        self._place_door(st.door_pos, st.door_quat)
        self.gripper.current_action = st.grip.copy()
        self.arm_controller.initial_joint = st.nullspace.copy()
        env.timestep, env.cur_time, env.done = st.rs_timestep, st.rs_cur_time, st.rs_done
        self._episode_step, self._mode = st.episode_step, st.mode
        self._ft[:] = st.ft
        self._pre[:], self._inputs[:] = st.pre, st.inputs
        if st.stale_cache:
            self._cache_qpos = st.cache_qpos.copy()
            self._prime_controllers(self._cache_qpos)
        else:
            self._cache_qpos = None
            self._refresh_controllers()
        mujoco.mj_setState(m, d, st.pre, PRE_SPEC)
        mujoco.mj_setState(m, d, st.inputs, INPUT_SPEC)
        if st.mode == 0:
            mujoco.mj_forward(m, d)
        else:  # replay the step's last substep: rebuilds derived data and the post-step state exactly
            mujoco.mj_step1(m, d)
            mujoco.mj_step2(m, d)
        return self._observe()

    def close(self) -> None:
        self.env.close()

    # -- per-substep hook and observations ---------------------------------------------------------------
    def _on_substep(self, force: bool = False) -> None:
        """Called by robosuite after every physics substep (replaces ``_update_observables``).

        Only copies the raw readings; the bias compensation runs once per control step, vectorised.
        """
        k = self._substep
        if k == self.n_substeps - 2:
            mujoco.mj_getState(self.model, self.data, self._pre, PRE_SPEC)
        self._copy_raw(self._raw[k])
        self._substep = k + 1

    def _copy_raw(self, row: np.ndarray) -> None:
        d = self.data
        row[0:3] = d.sensordata[self._f_adr : self._f_adr + 3]
        row[3:6] = d.sensordata[self._t_adr : self._t_adr + 3]
        row[6:15] = d.site_xmat[self._ft_site]
        row[15:18] = d.subtree_com[self._ft_body]
        row[18:21] = d.site_xpos[self._ft_site]

    def _ft_reading(self) -> np.ndarray:
        """The compensated F/T of MuJoCo's current data, ``[6]``."""
        row = np.empty((1, 21))
        self._copy_raw(row[0])
        return compensate_ft(row, self._hand_weight)[0]

    def progress_raw(self) -> float:
        """The hinge angle over the success angle, unclipped (``progress_gt`` clips it to [0, 1])."""
        return float(self.data.qpos[self._hinge_adr] / SUCCESS_HINGE)

    def _observe(self) -> dict[str, np.ndarray]:
        m, d = self.model, self.data
        eef = d.site_xpos[self._eef_site]
        handle = d.site_xpos[self._handle_site]
        quat_wxyz = np.empty(4)
        mujoco.mju_mat2Quat(quat_wxyz, d.site_xmat[self._eef_site])
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_SITE, self._eef_site, self._vel, 0)
        hinge = d.qpos[self._hinge_adr]
        handle_q = d.qpos[self._handle_adr]
        obs_vec = np.concatenate(
            [
                d.qpos[self._arm_qpos],
                d.qvel[self._arm_qvel],
                eef,
                quat_wxyz[[1, 2, 3, 0]],
                d.qpos[self._grip_qpos],
                d.qvel[self._grip_qvel],
                handle,
                handle - eef,
                d.xpos[self._door_body],
                [hinge],
                [handle_q],
            ]
        )
        state = DoorState(
            mode=self._mode,
            episode_step=self._episode_step,
            rs_timestep=self.env.timestep,
            rs_cur_time=self.env.cur_time,
            rs_done=self.env.done,
            door_pos=m.body_pos[self._door_root],
            door_quat=m.body_quat[self._door_root],
            grip=np.broadcast_to(np.asarray(self.gripper.current_action, dtype=np.float64), (self._n_grip,)),
            nullspace=np.asarray(self.arm_controller.initial_joint, dtype=np.float64),
            stale_cache=self._cache_qpos is not None,
            cache_qpos=self._cache_qpos if self._cache_qpos is not None else np.zeros(m.nq),
            ft=self._ft,
            pre=self._pre,
            inputs=self._inputs,
        )
        f32 = np.float32
        obs = {
            "force_torque": self._ft.astype(f32),
            "velocity": np.concatenate([self._vel[3:], self._vel[:3]]).astype(f32),
            "observation": obs_vec.astype(f32),
            "position": eef.astype(f32),
            "goal_position": handle.astype(f32),
            "handle_angle": np.array([handle_q], dtype=f32),
            "progress_gt": np.array([np.clip(hinge / SUCCESS_HINGE, 0.0, 1.0)], dtype=f32),
            "success": np.array([hinge > SUCCESS_HINGE]),
            "sim_state": self.layout.pack(state),
        }
        if self.camera:
            obs["pixels"], obs["depth"] = self.render()
        for name in self.extra_cameras:
            obs[f"pixels_{name}"], obs[f"depth_{name}"] = self.render(name)
        return obs

    def render(self, camera_name: str | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The ``camera_name`` camera (default: the env's) as (``[H, W, 3]`` uint8 upright RGB, ``[H, W, 1]`` float32
        metric depth)."""
        if not self.camera:
            raise RuntimeError("this DoorSim was built with camera=False; build it with camera=True to render")
        s = self.image_size
        # robosuite makes an env's GL context current only when it creates it, and an env that is closed or
        # garbage-collected releases whatever context is current: with more than one env in a process
        # (training and evaluation), a render would then read another context's or no framebuffer (garbage
        # depth, NaN). Make ours current every time (a no-op when it already is).
        context = self.env.sim._render_context_offscreen
        if context is not None:
            context.gl_ctx.make_current()
        camera_name = self.camera_name if camera_name is None else camera_name
        if camera_name == MASKED_CAMERA:  # the handle camera without the robot's geoms
            groups = context.vopt.geomgroup
            shown = groups[_PROXY_GROUP], groups[_ROBOT_GROUP]
            groups[_PROXY_GROUP] = groups[_ROBOT_GROUP] = 0
            try:
                rgb, depth = self.env.sim.render(width=s, height=s, camera_name=HANDLE_CAMERA, depth=True)
            finally:
                groups[_PROXY_GROUP], groups[_ROBOT_GROUP] = shown
        elif camera_name == PAINTED_CAMERA:
            return self._render_painted(context, s)
        else:
            rgb, depth = self.env.sim.render(width=s, height=s, camera_name=camera_name, depth=True)
        depth = get_real_depth_map(self.env.sim, depth)
        # MuJoCo reads the framebuffer bottom-up; flip to the upright (opencv) convention.
        return np.ascontiguousarray(rgb[::-1]), np.ascontiguousarray(depth[::-1, :, None], dtype=np.float32)

    def robot_mask(self, camera_name: str = HANDLE_CAMERA) -> np.ndarray:
        """``[H, W]`` bool, upright: the pixels of ``camera_name`` where the robot is the nearest surface. The robot's
        geoms drawn alone give where it projects; a pixel counts where that depth is not behind the scene's (a part
        of the door in front of the arm stays the door's). Needs ``handleview_masked`` or ``handleview_painted``
        among the env's cameras (the robot's geoms then have a group of their own)."""
        context = self.env.sim._render_context_offscreen
        context.gl_ctx.make_current()
        _, scene = self.env.sim.render(
            width=self.image_size, height=self.image_size, camera_name=camera_name, depth=True
        )
        return self._robot_mask(context, self.image_size, camera_name, get_real_depth_map(self.env.sim, scene)[::-1])

    def _robot_mask(self, context, s: int, camera_name: str, scene_depth: np.ndarray) -> np.ndarray:
        groups = context.vopt.geomgroup
        saved = groups.copy()
        try:
            groups[:] = 0
            groups[_ROBOT_GROUP] = 1
            groups[_PROXY_GROUP] = saved[_PROXY_GROUP]  # the arm's proxies where camera_quality="fast" draws them
            _, raw = self.env.sim.render(width=s, height=s, camera_name=camera_name, depth=True)
        finally:
            groups[:] = saved
        robot = get_real_depth_map(self.env.sim, raw)[::-1]
        return np.ascontiguousarray((raw[::-1] < 1.0) & (robot <= scene_depth + 1e-3))

    def _render_painted(self, context, s: int) -> tuple[np.ndarray, np.ndarray]:
        rgb, depth = self.env.sim.render(width=s, height=s, camera_name=HANDLE_CAMERA, depth=True)
        rgb = np.ascontiguousarray(rgb[::-1])
        depth = np.ascontiguousarray(get_real_depth_map(self.env.sim, depth)[::-1], dtype=np.float32)
        mask = self._robot_mask(context, s, HANDLE_CAMERA, depth)
        rgb[mask] = PAINT_RGB
        depth[mask] = PAINT_DEPTH
        return rgb, np.ascontiguousarray(depth[:, :, None])


class DoorEnv(SimEnv):
    """robosuite Door (Panda, OSC_POSE, 20 Hz) as a TorchRL env with the tvr_rl key contract.

    Keys: ``pixels``/``depth`` (``camera_name``'s camera, ``sideview`` by default; absent with ``camera=False``), ``force_torque`` [32, 6],
    ``velocity`` [6], ``observation`` [36] (:data:`OBSERVATION_LAYOUT`), ``position`` (gripper),
    ``goal_position`` (handle), ``handle_angle``, ``progress_gt``, ``success``, ``sim_state``.
    The reward is robosuite's shaped Door reward.

    Examples:
        >>> env = DoorEnv(camera=False, seed=0)
        >>> td = env.reset()
        >>> td["observation"].shape
        torch.Size([36])
    """

    def __init__(
        self,
        *,
        image_size: int = 128,
        camera: bool = True,
        horizon: int = 300,
        terminate_on_success: bool = False,
        seed: int | None = None,
        reflections: bool = True,
        camera_quality: str = "fast",
        camera_name: str = CAMERA,
        extra_cameras: Sequence[str] = (),
        device=None,
    ):
        sim = DoorSim(
            image_size=image_size,
            camera=camera,
            horizon=horizon,
            terminate_on_success=terminate_on_success,
            reflections=reflections,
            camera_quality=camera_quality,
            camera_name=camera_name,
            extra_cameras=extra_cameras,
        )
        super().__init__(sim, seed=seed, device=device)
