"""Reading and writing robosuite's own demonstration files (``demo.hdf5``) for the Door task.

robosuite's layout (``robosuite.wrappers.DataCollectionWrapper`` + ``gather_demonstrations_as_hdf5`` in
``robosuite/scripts/collect_human_demonstrations.py``)::

    data/                  attrs: env ("Door"), env_info (JSON), date, time, repository_version
        demo_<i>/          attrs: model_file (the MJCF XML of the episode, door placement included)
            states         (T, 1 + nq + nv) float64: [time, qpos, qvel] before actions[t]
            actions        (T, 7)

No observations are stored. :func:`export_robosuite` adds one dataset robosuite ignores, ``sim_states``
(our ``sim_state`` blobs), so that our own exports import back exactly. :func:`import_robosuite` replays every demo in a :class:`~tvr_rl.envs.door.DoorEnv`
from ``states[0]`` (with the door where the XML puts it) to render every modality, and writes one of our
demos (:func:`tvr_rl.demos.storage.save_demo`) per robosuite demo. :func:`export_robosuite` goes the
other way: the MuJoCo state of every step is recovered from our ``sim_state`` blobs.

Examples:
    >>> from tvr_rl.demos.robosuite_hdf5 import import_robosuite
    >>> paths = import_robosuite("demo.hdf5", "demos/door_robosuite", image_size=64)  # doctest: +SKIP
"""

from __future__ import annotations

import datetime
import json
import os
import re
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase

from tvr_rl.demos.storage import load_demos_with_meta, save_demo
from tvr_rl.extras import missing_extra
from tvr_rl.io import move_into, staging_dir

try:
    import h5py
    import mujoco
except ModuleNotFoundError as err:  # the [door] extra
    raise missing_extra(
        err.name, "door", "robosuite's demo.hdf5 import and export (tvr_rl.demos.robosuite_hdf5)"
    ) from None

DOOR_ROOT_BODY = "Door_main"
POLICY_NAME = "robosuite_hdf5"


class _ReplayActions:
    """Plays recorded actions open loop and measures how far the replay drifts from the recorded states."""

    def __init__(self, sim, actions: np.ndarray, states: np.ndarray):
        self.sim, self.actions, self.states = sim, actions, states
        self.t = 0
        self.max_state_error = 0.0
        self.errors: list[float] = []

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        d = self.sim.data
        now = np.concatenate([[d.time], d.qpos, d.qvel])
        self.errors.append(float(np.abs(now - self.states[self.t]).max()))
        self.max_state_error = max(self.max_state_error, self.errors[-1])
        td.set("action", torch.as_tensor(self.actions[self.t], dtype=torch.float32))
        self.t += 1
        return td


def _door_pose(xml: str, where: str) -> tuple[np.ndarray, np.ndarray]:
    """The door's placement (root body pos, quat) written in a robosuite model XML."""
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as err:
        raise ValueError(f"{where}: model_file is not valid XML ({err})") from err
    for body in root.iter("body"):
        if body.get("name") == DOOR_ROOT_BODY:
            pos = np.array([float(x) for x in body.get("pos", "0 0 0").split()])
            quat = np.array([float(x) for x in body.get("quat", "1 0 0 0").split()])
            mujoco.mju_normalize4(quat)  # as MuJoCo's compiler does, to the last bit
            return pos, quat
    raise ValueError(f"{where}: model_file has no body {DOOR_ROOT_BODY!r}; is this a robosuite Door demo?")


def _demo_names(data: h5py.Group) -> list[str]:
    names = [k for k in data.keys() if re.fullmatch(r"demo_\d+", k)]
    return sorted(names, key=lambda k: int(k.split("_")[1]))


def _read_robosuite(hdf5_path: Path) -> list[dict]:
    """Every demo of a robosuite Door hdf5 file, checked; raise ``ValueError`` naming what is wrong."""
    if not hdf5_path.is_file():
        raise FileNotFoundError(f"robosuite demo file {hdf5_path} does not exist")
    try:
        f = h5py.File(hdf5_path, "r")
    except OSError as err:
        raise ValueError(f"{hdf5_path} is not an hdf5 file ({err})") from err
    with f:
        if "data" not in f:
            raise ValueError(
                f"{hdf5_path} has no 'data' group; expected robosuite's demo.hdf5 layout "
                "(data/demo_<i>/{{states, actions}})"
            )
        data = f["data"]
        env_name = data.attrs.get("env")
        if env_name is None:
            raise ValueError(f"{hdf5_path}: data has no 'env' attribute; expected a robosuite demo file of 'Door'")
        if isinstance(env_name, bytes):
            env_name = env_name.decode()
        if env_name != "Door":
            raise ValueError(f"{hdf5_path} holds demos of robosuite env {env_name!r}; this importer reads 'Door'")
        env_info = data.attrs.get("env_info")
        if env_info is not None:
            try:
                info = json.loads(env_info)
            except (TypeError, json.JSONDecodeError):
                info = {}
            robots = info.get("robots") if isinstance(info, dict) else None
            if robots is not None and robots not in ("Panda", ["Panda"]):
                raise ValueError(f"{hdf5_path} was recorded with robots {robots!r}; DoorEnv uses 'Panda'")
        names = _demo_names(data)
        if not names:
            raise ValueError(f"{hdf5_path} holds no demos (no data/demo_<i> groups)")
        demos = []
        for name in names:
            grp = data[name]
            where = f"{hdf5_path}:data/{name}"
            missing = [k for k in ("states", "actions") if k not in grp]
            if "model_file" not in grp.attrs:
                missing.append("model_file (attribute)")
            if missing:
                raise ValueError(f"{where} is missing {missing}; a robosuite demo has states, actions, model_file")
            states = np.asarray(grp["states"], dtype=np.float64)
            actions = np.asarray(grp["actions"], dtype=np.float64)
            if states.ndim != 2 or actions.ndim != 2 or actions.shape[1] != 7 or len(states) != len(actions):
                raise ValueError(
                    f"{where}: expected states (T, D) and actions (T, 7) of one length T, got "
                    f"{states.shape} and {actions.shape}"
                )
            if len(actions) == 0:
                raise ValueError(f"{where} is empty (0 steps)")
            xml = grp.attrs["model_file"]
            xml = xml.decode() if isinstance(xml, bytes) else str(xml)
            pos, quat = _door_pose(xml, where)
            first_blob = np.asarray(grp["sim_states"][0], dtype=np.uint8) if "sim_states" in grp else None
            demos.append(
                {
                    "name": name,
                    "where": where,
                    "states": states,
                    "actions": actions,
                    "door_pos": pos,
                    "door_quat": quat,
                    "first_blob": first_blob,
                }
            )
    return demos


def import_robosuite(
    hdf5_path: str | os.PathLike, out_dir: str | os.PathLike, *, image_size: int = 128, overwrite: bool = False
) -> list[Path]:
    """Convert a robosuite Door ``demo.hdf5`` into our demos, rendering every modality by replay.

    Args:
        hdf5_path: the file robosuite's ``gather_demonstrations_as_hdf5`` wrote.
        out_dir: directory to write ``demo_0000/``, ``demo_0001/``, ... into (one per robosuite demo, in order).
        image_size: camera resolution of the replay env.
        overwrite: replace existing ``demo_XXXX`` directories instead of raising ``FileExistsError``. The demos are
            written into a hidden folder in ``out_dir`` first and moved in once all are written: a failed or killed
            import leaves the old demos as they were (the next import removes a killed one's folder).

    Returns:
        The demo directories written. Each demo's ``meta.json`` names the source file and demo and holds
        ``replay_max_state_error``: the largest difference between the replayed and the recorded
        [time, qpos, qvel] (robosuite stores no warm start or controller state, so a replay is close, not
        always bitwise).

    Raises:
        ValueError: the file is not a robosuite Door demo file, or a demo lacks a dataset.
    """
    from tvr_rl.envs.door import DoorEnv

    hdf5_path, out_dir = Path(hdf5_path), Path(out_dir)
    demos = _read_robosuite(hdf5_path)
    paths = [out_dir / f"demo_{i:04d}" for i in range(len(demos))]
    existing = [p for p in paths if p.exists()]
    if existing and not overwrite:
        raise FileExistsError(f"{existing[0]} already exists; pass overwrite=True or choose another out_dir")
    env = DoorEnv(image_size=image_size, camera=True, horizon=max(len(d["actions"]) for d in demos))
    nq_nv = 1 + env.sim.model.nq + env.sim.model.nv
    created = not out_dir.exists()
    staging = staging_dir(out_dir, out_dir.name)
    written = []
    try:
        for demo, final in zip(demos, paths, strict=True):
            path = staging / final.name
            if demo["states"].shape[1] != nq_nv:
                raise ValueError(
                    f"{demo['where']}: states have {demo['states'].shape[1]} columns, the Door model "
                    f"has 1 + nq + nv = {nq_nv}; was it recorded with another robot or gripper?"
                )
            steps = len(demo["actions"])
            env.sim.set_horizon(steps)
            if demo["first_blob"] is not None:  # written by export_robosuite: restore our exact first state
                blob = demo["first_blob"]
            else:
                blob = env.sim.reset_to(demo["door_pos"], demo["door_quat"], demo["states"][0])["sim_state"]
            td = env.reset(TensorDict({"sim_state": torch.from_numpy(blob)}, []), set_state=True)
            actions = np.clip(demo["actions"], -1.0, 1.0)
            replay = _ReplayActions(env.sim, actions, demo["states"])
            rollout = env.rollout(steps, replay, auto_reset=False, tensordict=td, break_when_any_done=False).clone()
            meta = {
                "task": "door",
                "env_options": env.options,
                "seed": None,
                "policy": POLICY_NAME,
                "source": str(hdf5_path),
                "source_demo": demo["name"],
                "replay_max_state_error": replay.max_state_error,
            }
            written.append(save_demo(rollout, path, metadata=meta))
        move_into(written, out_dir)  # only once every demo is written
    except BaseException:
        if created:
            shutil.rmtree(out_dir, ignore_errors=True)  # nothing of a fresh folder's failed import stays
        raise
    finally:
        env.close()
        shutil.rmtree(staging, ignore_errors=True)
    return paths


def export_robosuite(demos_dir: str | os.PathLike, hdf5_path: str | os.PathLike) -> Path:
    """Write our Door demos under ``demos_dir`` as a robosuite ``demo.hdf5`` (every demo, successful or not).

    ``states`` are recovered from each step's ``sim_state``; ``model_file`` is the Door model XML with the
    demo's door placement. Returns ``hdf5_path``.
    """
    # Through tvr_rl.envs.door, whose import error names the [door] extra when robosuite is missing.
    from tvr_rl.envs.door import DoorSim, load_composite_controller_config, robosuite

    demos = load_demos_with_meta(demos_dir)
    wrong = [m.get("task") for _, m in demos if m.get("task") != "door"]
    if wrong:
        raise ValueError(f"{demos_dir} holds demos of task {wrong[0]!r}; robosuite export writes Door demos only")
    hdf5_path = Path(hdf5_path)
    hdf5_path.parent.mkdir(parents=True, exist_ok=True)
    sim = DoorSim(camera=False)
    tmp = hdf5_path.with_name(f".{hdf5_path.name}.tmp")
    try:
        with h5py.File(tmp, "w") as f:
            data = f.create_group("data")
            for i, (demo, meta) in enumerate(demos, start=1):
                blobs = demo.get("sim_state").numpy()
                states = []
                for blob in blobs:
                    sim.set_state(blob)
                    d = sim.data
                    states.append(np.concatenate([[d.time], d.qpos, d.qvel]))
                sim.set_state(blobs[0])  # the model now holds this demo's door placement
                grp = data.create_group(f"demo_{i}")
                grp.attrs["model_file"] = sim.env.sim.model.get_xml()
                grp.attrs["success"] = bool(meta.get("success", False))
                grp.create_dataset("states", data=np.asarray(states))
                grp.create_dataset("actions", data=demo.get("action").numpy().astype(np.float64))
                grp.create_dataset("sim_states", data=blobs)  # ours; robosuite ignores it
            now = datetime.datetime.now()
            data.attrs["date"] = f"{now.month}-{now.day}-{now.year}"
            data.attrs["time"] = f"{now.hour}:{now.minute}:{now.second}"
            data.attrs["repository_version"] = robosuite.__version__
            data.attrs["env"] = "Door"
            data.attrs["env_info"] = json.dumps(
                {
                    "env_name": "Door",
                    "robots": "Panda",
                    "controller_configs": load_composite_controller_config(controller="BASIC", robot="Panda"),
                }
            )
        os.replace(tmp, hdf5_path)
    finally:
        sim.close()
        if tmp.exists():
            tmp.unlink()
    return hdf5_path
