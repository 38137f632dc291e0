"""robosuite Door as a TorchRL env: specs, determinism, exact branching (in this and another process), F/T."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import torch
from tensordict import TensorDict

pytestmark = pytest.mark.door

RESTORE_POINTS = (0, 20, 50, 62)  # reset, approach, grasped and turning, latch nearly free


@pytest.fixture(scope="module")
def env64():
    from tvr_rl.envs.door import DoorEnv

    env = DoorEnv(image_size=64, seed=0)
    yield env
    env.close()


@pytest.fixture(scope="module")
def env64_full():
    from tvr_rl.envs.door import DoorEnv

    env = DoorEnv(image_size=64, seed=0, camera_quality="full")
    yield env
    env.close()


@pytest.fixture(scope="module")
def env_nocam():
    from tvr_rl.envs.door import DoorEnv

    env = DoorEnv(camera=False, seed=0)
    yield env
    env.close()


@pytest.fixture(scope="module")
def expert_rollout(env64):
    """The expert's first 70 steps at 64 px: approach, grasp, and the handle turning (unlatching)."""
    from tvr_rl.demos.door_policies import POLICIES
    from tvr_rl.demos.storage import record_demo

    env64.set_seed(4)
    return record_demo(env64, POLICIES["expert"](env64, 4), max_steps=70)


@pytest.fixture(scope="module")
def expert_rollout_full(env64_full):
    """The same rollout with ``camera_quality="full"`` (robosuite's own rendering)."""
    from tvr_rl.demos.door_policies import POLICIES
    from tvr_rl.demos.storage import record_demo

    env64_full.set_seed(4)
    return record_demo(env64_full, POLICIES["expert"](env64_full, 4), max_steps=70)


ROLLOUTS = {"fast": ("env64", "expert_rollout"), "full": ("env64_full", "expert_rollout_full")}


def _assert_equal_step(out: TensorDict, demo: TensorDict, t: int) -> None:
    for key in demo["next"].keys():
        assert torch.equal(out["next", key], demo["next", key][t]), f"step {t}: next {key!r} differs after restore"


def test_check_env_specs(env64, env_nocam):
    from torchrl.envs.utils import check_env_specs

    check_env_specs(env64)
    check_env_specs(env_nocam)
    assert {"pixels", "depth"} <= set(env64.observation_spec.keys())
    assert not {"pixels", "depth"} & set(env_nocam.observation_spec.keys())


def test_keys_shapes_and_options(env64):
    td = env64.reset()
    assert td["pixels"].shape == (64, 64, 3) and td["pixels"].dtype == torch.uint8
    assert td["depth"].shape == (64, 64, 1) and td["depth"].dtype == torch.float32
    assert 0.5 < td["depth"].min() and td["depth"].max() < 10.0  # metres, not robosuite's normalised [0, 1]
    assert td["force_torque"].shape == (32, 6) and td["velocity"].shape == (6,)
    assert td["position"].shape == (3,) and td["goal_position"].shape == (3,)
    assert td["sim_state"].dtype == torch.uint8 and td["success"].dtype == torch.bool
    assert env64.sim.options["horizon"] == 300 and env64.sim.action_dim == 7 and env64.task == "door"
    # upright (opencv convention): the light wall is at the top, the darker floor at the bottom
    quarter = td["pixels"].shape[0] // 4
    assert td["pixels"][:quarter].float().mean() > td["pixels"][-quarter:].float().mean() + 15


def test_same_seed_same_rollout(env_nocam):
    actions = torch.rand(12, 7, generator=torch.Generator().manual_seed(0)) * 2 - 1

    def run(seed):
        env_nocam.set_seed(seed)
        td = env_nocam.reset()
        out = []
        for a in actions:
            td["action"] = a
            td = env_nocam.step(td)
            out.append(td["next"].clone())
            td = env_nocam.step_mdp(td)
        return torch.stack(out)

    a, b, c = run(3), run(3), run(4)
    for key in a.keys():
        assert torch.equal(a[key], b[key]), key
    assert not torch.equal(a["goal_position"], c["goal_position"])  # another seed places the door elsewhere


@pytest.mark.parametrize("quality", ["fast", "full"])
def test_restore_replays_bitwise(quality, request):
    env64, demo = (request.getfixturevalue(name) for name in ROLLOUTS[quality])
    assert env64.sim.options["camera_quality"] == quality
    assert demo["handle_angle"][RESTORE_POINTS[-1]] > 0.8, "the restore points should include unlatching"
    env64.set_seed(99)
    env64.reset()  # another episode (door elsewhere) in between
    for t0 in RESTORE_POINTS:
        td = env64.reset(TensorDict({"sim_state": demo["sim_state"][t0]}, []), set_state=True)
        for key in demo.keys():
            if key in td.keys() and key != "action":
                assert torch.equal(td[key], demo[key][t0]), f"restored {key!r} at step {t0} differs"
        for t in range(t0, min(t0 + 4, demo.shape[0])):
            td["action"] = demo["action"][t]
            td = env64.step(td)
            _assert_equal_step(td, demo, t)
            td = env64.step_mdp(td)


_CHILD = textwrap.dedent(
    """
    import sys, torch
    from tensordict import TensorDict
    from tvr_rl.envs.door import DoorEnv
    data = torch.load(sys.argv[1])
    env = DoorEnv(image_size=64, seed=123, camera_quality=sys.argv[3])
    env.reset()
    outs = []
    for state, actions in zip(data["states"], data["actions"]):
        td = env.reset(TensorDict({"sim_state": state}, []), set_state=True)
        first = td.clone()
        steps = []
        for a in actions:
            td["action"] = a
            td = env.step(td)
            steps.append(td["next"].clone())
            td = env.step_mdp(td)
        outs.append({"first": first.to_dict(), "next": torch.stack(steps).to_dict()})
    torch.save(outs, sys.argv[2])
    """
)


@pytest.mark.slow
@pytest.mark.parametrize("quality", ["fast", "full"])
def test_restore_in_another_process(quality, request, tmp_path):
    demo = request.getfixturevalue(ROLLOUTS[quality][1])
    points = (0, 50, 62)
    torch.save(
        {"states": [demo["sim_state"][t] for t in points], "actions": [demo["action"][t : t + 3] for t in points]},
        tmp_path / "in.pt",
    )
    script = tmp_path / "child.py"
    script.write_text(_CHILD)
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    subprocess.run(
        [sys.executable, str(script), str(tmp_path / "in.pt"), str(tmp_path / "out.pt"), quality],
        check=True,
        env=env,
        timeout=240,
        capture_output=True,
    )
    outs = torch.load(tmp_path / "out.pt")
    for t0, out in zip(points, outs, strict=True):
        for key, value in out["first"].items():
            if key in demo.keys() and key != "action":
                assert torch.equal(value, demo[key][t0]), f"fresh process: restored {key!r} at {t0} differs"
        for key, value in out["next"].items():
            if key in demo["next"].keys():
                assert torch.equal(value, demo["next", key][t0 : t0 + 3]), f"fresh process: {key!r} after {t0}"


def test_force_torque_bias_and_contact(env_nocam, expert_rollout):
    env_nocam.set_seed(1)
    td = env_nocam.reset()
    for _ in range(30):  # settle in place, gripper open: only the hand's own weight loads the sensor
        td["action"] = torch.tensor([0, 0, 0, 0, 0, 0, -1.0])
        td = env_nocam.step_mdp(env_nocam.step(td))
    ft = td["force_torque"]
    assert ft[:, :3].norm(dim=-1).max() < 0.5, f"unloaded force should be ~0 N, got {ft[:, :3]}"
    assert ft[:, 3:].norm(dim=-1).max() < 0.05
    # the window is at physics rate: 32 distinct substeps, newest last, continuing across control steps
    turning = expert_rollout["next", "force_torque"][55:65]
    assert turning[..., :3].norm(dim=-1).max() > 5.0, "turning the handle should load the wrist"
    prev, cur = expert_rollout["next", "force_torque"][60], expert_rollout["next", "force_torque"][61]
    assert torch.equal(cur[:7], prev[25:])  # 25 substeps per control step


def test_progress_success_and_horizon():
    from tvr_rl.demos.door_policies import POLICIES
    from tvr_rl.demos.storage import record_demo
    from tvr_rl.envs.door import DoorEnv

    env = DoorEnv(camera=False, horizon=150, terminate_on_success=True, seed=2)
    demo = record_demo(env, POLICIES["expert"](env, 2))
    nxt = demo["next"]
    assert nxt["terminated"][-1] and nxt["success"][-1] and not nxt["truncated"].any()
    hinge = nxt["observation"][:, -2]
    assert torch.allclose(nxt["progress_gt"][:, 0], (hinge / 0.3).clamp(0, 1))
    assert torch.equal(nxt["success"][:, 0], hinge > 0.3)
    env.sim.set_horizon(5)
    env.set_seed(0)
    short = env.rollout(50)
    assert short.shape[0] == 5 and short["next", "truncated"][-1] and not short["next", "terminated"].any()
    env.close()


def test_the_door_opens_at_most_its_hinge_limit(env_nocam):
    """robosuite's Door hinge is limited to [0, 0.4] rad (23 degrees): an expert asked for 1.2 rad stops there, so no
    demo can show the door wider open than that (docs/tasks/door.md, docs/results/door_sac.md)."""
    from tvr_rl.demos.door_policies import DoorSchedule, ScriptedDoorPolicy

    model, rs = env_nocam.sim.env.sim.model, env_nocam.sim.env
    hinge = model.joint_name2id(rs.door.joints[0])
    assert model.jnt_limited[hinge] and np.allclose(model.jnt_range[hinge], [0.0, 0.4])
    env_nocam.set_seed(0)
    td = env_nocam.reset()
    policy = ScriptedDoorPolicy(env_nocam, DoorSchedule(open_angle=1.2), seed=0)
    angles = []
    for _ in range(100):
        td = env_nocam.step(policy(td))["next"]
        angles.append(float(td["observation"][-2]))
    assert 0.39 < max(angles) < 0.41  # MuJoCo's soft joint limit lets it overshoot by ~6 mrad


def test_bad_sim_state_and_action(env_nocam):
    with pytest.raises(ValueError, match="bytes"):
        env_nocam.reset(TensorDict({"sim_state": torch.zeros(10, dtype=torch.uint8)}, []), set_state=True)
    with pytest.raises(ValueError, match="finite"):
        env_nocam.sim.step(np.full(7, np.nan))


def test_gymnasium_front_end():
    import gymnasium as gym

    import tvr_rl.envs  # noqa: F401 - registers the gym ids

    env = gym.make("tvr_rl/Door-v0", image_size=64, reflections=False, privileged=True)
    obs, info = env.reset(seed=0)
    assert obs["pixels"].shape == (64, 64, 3) and "success" in info and "sim_state" in obs
    assert (env.unwrapped.sim.model.mat_reflectance == 0).all()
    for _ in range(3):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert np.isfinite(reward) and not terminated and not truncated
    first, _ = env.reset(seed=5)
    again, _ = env.reset(options={"sim_state": first["sim_state"]})
    assert all(np.array_equal(first[k], again[k]) for k in first)
    env.close()


def test_gymnasium_check_env_with_rgb_array_rendering():
    import gymnasium as gym
    from gym_check_utils import check_gym_env

    from tvr_rl.envs import PRIVILEGED_KEYS
    from tvr_rl.envs.door import CONTROL_FREQ

    env = gym.make("tvr_rl/Door-v0", image_size=64, reflections=False, render_mode="rgb_array")
    check_gym_env(env)
    obs, info = env.reset(seed=3)
    assert not set(obs) & set(PRIVILEGED_KEYS) and set(obs) == set(env.observation_space.spaces)
    assert set(info) == {"success", "progress_gt"}
    np.testing.assert_array_equal(env.render(), obs["pixels"])
    assert env.metadata["render_fps"] == CONTROL_FREQ
    env.close()


def test_render_survives_another_env_closing(env64):
    """Another camera env closed or collected in the same process leaves this env's images intact.

    robosuite releases whatever GL context is current when an env's renderer is freed; without making
    its own context current before each render, an env then read garbage depth (NaN, 1e37) and robosuite's
    depth assertion ended the run (seen in SAC: the evaluation env's reset after a temporary env was freed).
    """
    import gc

    from tvr_rl.envs.door import DoorEnv

    env64.set_seed(11)
    before = env64.reset()
    other = DoorEnv(image_size=64, seed=1)
    other.rollout(2)
    other.close()
    del other
    gc.collect()
    env64.set_seed(11)
    after = env64.reset()
    for key in ("pixels", "depth"):
        assert torch.equal(after[key], before[key]), f"{key} changed after another env was freed"
    step = env64.rand_step(after)
    assert torch.isfinite(step["next", "depth"]).all()


def test_random_actions_through_many_resets():
    """Saturated random actions for several episodes never leave the simulation non-finite."""
    from tvr_rl.envs.door import DoorEnv

    env = DoorEnv(camera=False, horizon=40, seed=3)
    generator = torch.Generator().manual_seed(0)
    td = env.reset()
    for _ in range(4 * 40):
        td["action"] = torch.randint(0, 2, (7,), generator=generator).float() * 2 - 1
        td = env.step(td)
        assert torch.isfinite(td["next", "observation"]).all()
        assert torch.isfinite(td["next", "force_torque"]).all()
        td = env.step_mdp(td) if not td["next", "done"].item() else env.reset()
    env.close()


def _hidden(sim, prefix: str):
    """A render of ``sim`` with the visual geoms of the bodies named ``prefix...`` left out."""
    m = sim.model
    geoms = [g for g in range(m.ngeom) if m.geom_group[g] == 1 and m.body(m.geom_bodyid[g]).name.startswith(prefix)]
    assert geoms, prefix
    m.geom_group[geoms] = 3
    try:
        return sim.render()[0]
    finally:
        m.geom_group[geoms] = 1


def test_fast_camera_images(env64, env64_full, expert_rollout):
    """The default camera is "fast"; its images show the scene, and door, handle and gripper are visible in them.

    "Visible": leaving the gripper, the door's latch (handle) or the door panel out of the render changes about
    as many pixels as with the full camera (the arm's low-poly collision hulls must not hide them). At reset the
    gripper faces the camera; later the wrist hides it from ``sideview`` in both settings.
    """
    from tvr_rl.envs.door import DoorEnv

    assert env64.sim.options["camera_quality"] == "fast" == DoorEnv.__init__.__kwdefaults__["camera_quality"]
    images = {}
    for name, env in (("fast", env64), ("full", env64_full)):
        images[name] = env.reset(TensorDict({"sim_state": expert_rollout["sim_state"][0]}, []), set_state=True)
    pixels, depth = images["fast"]["pixels"], images["fast"]["depth"]
    assert pixels.shape == (64, 64, 3) and pixels.dtype == torch.uint8
    assert depth.shape == (64, 64, 1) and depth.dtype == torch.float32
    assert 0.5 < depth.min() and depth.max() < 10.0
    assert pixels.float().std() > 20 and len(torch.unique(pixels.reshape(-1, 3), dim=0)) > 200, "a blank frame"
    assert not torch.equal(pixels, images["full"]["pixels"]), "fast should render differently from full"
    # the same scene: only the arm's outline and anti-aliased edges differ
    assert (pixels.int() - images["full"]["pixels"].int()).abs().amax(-1).gt(30).float().mean() < 0.2
    for prefix, at_least in (("gripper0_", 12), ("Door_latch", 6), ("Door_door", 200)):
        changed = {}
        for name, env in (("fast", env64), ("full", env64_full)):
            without = torch.from_numpy(_hidden(env.sim, prefix))
            changed[name] = int((without.int() - images[name]["pixels"].int()).abs().amax(-1).gt(30).sum())
        assert changed["fast"] >= at_least and changed["fast"] >= 0.6 * changed["full"], (prefix, changed)
    # moving the arm changes the image
    td, before = images["fast"], pixels
    for _ in range(3):
        td["action"] = torch.tensor([0.0, 0.0, 1.0, 0.0, 0.0, 0.0, -1.0])
        td = env64.step_mdp(env64.step(td))
    assert (td["pixels"].int() - before.int()).abs().amax(-1).gt(30).sum() > 40


def test_camera_quality_settings(env64, env64_full):
    """ "full" leaves robosuite's rendering as it is; "fast" changes only visual settings; bad values raise."""
    from tvr_rl.envs.door import DoorEnv, DoorSim

    full, fast = env64_full.sim.model, env64.sim.model
    ctx_full = env64_full.sim.env.sim._render_context_offscreen
    ctx_fast = env64.sim.env.sim._render_context_offscreen
    assert full.vis.quality.offsamples == 4 and ctx_full.con.offWidth == 640 and ctx_full.scn.flags[2] == 1
    assert set(np.unique(full.geom_group)) == {0, 1, 2}
    assert fast.vis.quality.offsamples == 0 and ctx_fast.con.offWidth == 64 and ctx_fast.scn.flags[2] == 0
    assert set(np.unique(fast.geom_group)) == {0, 1, 2, 3, 4} and ctx_fast.vopt.geomgroup[4] == 1
    for field in ("geom_contype", "geom_conaffinity", "geom_size", "body_mass", "dof_damping"):
        assert np.array_equal(getattr(full, field), getattr(fast, field)), field
    with pytest.raises(ValueError, match="camera_quality"):
        DoorSim(camera_quality="low")
    sim = DoorEnv(camera=False, camera_quality="full").sim
    assert sim.options["camera_quality"] == "full" and "pixels" not in sim.key_specs()
    sim.close()


def test_camera_name_picks_robosuites_camera(env64):
    """``camera_name`` (ours; default ``sideview``) renders another of robosuite's Door cameras, recorded in the
    env's options and read back as a rendering option of recordings; an unknown camera is refused."""
    from tvr_rl.envs import recorded_render_options
    from tvr_rl.envs.door import DoorEnv

    bird = DoorEnv(image_size=64, seed=0, camera_name="birdview")
    try:
        env64.set_seed(0)
        a, b = env64.reset(), bird.reset()
        assert a["pixels"].shape == b["pixels"].shape == (64, 64, 3)
        assert (a["pixels"].float() - b["pixels"].float()).abs().mean() > 10  # another view, not a shifted one
        assert torch.isfinite(b["depth"]).all() and torch.equal(a["observation"], b["observation"])
        assert bird.options["camera_name"] == "birdview" and "camera_name" not in env64.options
        assert recorded_render_options("door", bird.options)["camera_name"] == "birdview"
    finally:
        bird.close()
    with pytest.raises(ValueError, match="camera_name must be one of .*'birdview'.* got 'top'"):
        DoorEnv(camera=False, camera_name="top")


def test_handle_camera_is_added_only_where_asked_and_sees_the_lever_turn(env64, expert_rollout):
    """``handleview`` (ours) is a fixed camera added to the model only by the envs that render it: the physics are the
    sideview env's bitwise, and the lever's turn changes its image more, relative to the reach, than the sideview's."""
    from tvr_rl.envs.door import HANDLE_CAMERA, DoorEnv, with_handle_camera

    assert HANDLE_CAMERA not in env64.sim.model.names.decode()
    handle = DoorEnv(image_size=64, seed=0, camera_name=HANDLE_CAMERA)
    try:
        assert handle.options["camera_name"] == HANDLE_CAMERA
        handle.set_seed(4)
        td = handle.reset()
        frames = [td["pixels"]]
        for action in expert_rollout["action"]:
            td = handle.step(td.set("action", action))["next"]
            frames.append(td["pixels"])
        assert torch.equal(td["observation"], expert_rollout["next", "observation"][-1])
        # the grasp (step 40) to the lever turned (step 70): the change relative to the approach (0 to 40)
        side = [expert_rollout["pixels"][0], expert_rollout["pixels"][40], expert_rollout["next", "pixels"][-1]]

        def turn_over_reach(images):
            reach = (images[1].float() - images[0].float()).pow(2).mean()
            return float((images[2].float() - images[1].float()).pow(2).mean() / reach)

        assert turn_over_reach([frames[0], frames[40], frames[-1]]) > 1.2 * turn_over_reach(side)  # measured 1.41x
    finally:
        handle.close()
    with pytest.raises(ValueError, match="already has one"):
        with_handle_camera(with_handle_camera("<mujoco><worldbody></worldbody></mujoco>"))


def test_masked_handle_camera_does_not_see_the_robot():
    """``handleview_masked`` (ours) is ``handleview`` without the robot's geoms: moving the arm (the door's state kept)
    leaves its image bitwise the same while ``handleview`` beside it in the same env sees the arm move; turning the
    lever changes it."""
    import mujoco

    from tvr_rl.envs.door import HANDLE_CAMERA, MASKED_CAMERA, DoorEnv

    env = DoorEnv(image_size=64, seed=0, camera_name=MASKED_CAMERA, extra_cameras=[HANDLE_CAMERA])
    try:
        env.reset()
        sim = env.sim
        before = sim.render(), sim.render(HANDLE_CAMERA)
        sim.data.qpos[sim._arm_qpos[:4]] += 0.3  # the arm swings towards the handle, the door stays
        mujoco.mj_forward(sim.model, sim.data)
        after = sim.render(), sim.render(HANDLE_CAMERA)
        assert np.array_equal(before[0][0], after[0][0]) and np.array_equal(before[0][1], after[0][1])
        assert np.abs(before[1][0].astype(float) - after[1][0]).mean() > 5  # the unmasked camera sees the arm
        sim.data.qpos[sim.model.joint(sim.env.door.joints[1]).qposadr[0]] = 1.0  # the lever
        mujoco.mj_forward(sim.model, sim.data)
        assert np.abs(sim.render()[0].astype(float) - before[0][0]).mean() > 1
    finally:
        env.close()


def test_painted_handle_camera_paints_the_robot_one_colour_and_reveals_nothing_behind_it():
    """``handleview_painted`` (ours) is ``handleview`` with the robot's visible pixels set to one colour and depth:
    elsewhere bitwise ``handleview``; where the arm moves, only the pixels of its old and new masks change."""
    import mujoco

    from tvr_rl.envs.door import HANDLE_CAMERA, PAINT_DEPTH, PAINT_RGB, PAINTED_CAMERA, DoorEnv

    alone = DoorEnv(image_size=64, seed=0, camera_name=PAINTED_CAMERA)  # the handle camera is added for it
    try:
        assert alone.reset()["pixels"].shape == (64, 64, 3)
    finally:
        alone.close()
    env = DoorEnv(image_size=64, seed=0, camera_name=PAINTED_CAMERA, extra_cameras=[HANDLE_CAMERA])
    try:
        env.reset()
        sim = env.sim
        (rgb, depth), (full, full_depth), mask = sim.render(), sim.render(HANDLE_CAMERA), sim.robot_mask()
        assert 0.01 < mask.mean() < 0.5  # the gripper is in view at reset
        assert (rgb[mask] == PAINT_RGB).all() and (depth[mask] == PAINT_DEPTH).all()
        assert np.array_equal(rgb[~mask], full[~mask]) and np.array_equal(depth[~mask], full_depth[~mask])
        sim.data.qpos[sim._arm_qpos[:4]] += 0.3  # the arm swings, the door stays
        mujoco.mj_forward(sim.model, sim.data)
        moved, moved_mask = sim.render()[0], sim.robot_mask()
        assert not np.array_equal(mask, moved_mask)
        outside = ~(mask | moved_mask)
        assert np.array_equal(moved[outside], rgb[outside])  # nothing of the door changes
        assert (moved[moved_mask] == PAINT_RGB).all()  # nothing behind the arm is revealed
    finally:
        env.close()


def test_extra_cameras_render_what_their_own_camera_renders(env64):
    """``extra_cameras`` (ours) adds ``pixels_<name>``/``depth_<name>``: the images an env with that ``camera_name``
    renders, bitwise, step after step; the env's own ``pixels`` stay its own camera's; bad lists are refused."""
    from tvr_rl.envs.door import DoorEnv

    both = DoorEnv(image_size=64, seed=0, extra_cameras=["birdview"])
    bird = DoorEnv(image_size=64, seed=0, camera_name="birdview")
    try:
        assert both.options["extra_cameras"] == ["birdview"] and "extra_cameras" not in env64.options
        env64.set_seed(0)
        a, b, c = both.reset(), bird.reset(), env64.reset()
        action = torch.zeros(7)
        action[0] = 0.4
        for _ in range(4):
            a, b, c = (e.step(td.set("action", action))["next"] for e, td in ((both, a), (bird, b), (env64, c)))
            assert torch.equal(a["pixels_birdview"], b["pixels"]) and torch.equal(a["depth_birdview"], b["depth"])
            assert torch.equal(a["pixels"], c["pixels"]) and torch.equal(a["observation"], b["observation"])
        assert not torch.equal(a["pixels"], a["pixels_birdview"])
    finally:
        both.close()
        bird.close()
    for bad in (["top"], ["sideview"], ["birdview", "birdview"]):
        with pytest.raises(ValueError, match=r"extra_cameras must name each of .* got \["):
            DoorEnv(camera=False, extra_cameras=bad)
    with pytest.raises(ValueError, match="extra_cameras=\\['birdview'\\] needs camera=True"):
        DoorEnv(camera=False, extra_cameras=["birdview"])


def test_door_image_size_has_the_lap_joints_bounds():
    from tvr_rl.envs import IMAGE_SIZE_RANGE
    from tvr_rl.envs.door import DoorEnv

    lo, hi = IMAGE_SIZE_RANGE
    for bad in (lo - 1, hi + 1):
        with pytest.raises(ValueError, match=rf"image_size must be in \[{lo}, {hi}\] pixels, got {bad}"):
            DoorEnv(image_size=bad)
