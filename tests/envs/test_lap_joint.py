"""LapJointEnv on real PyBullet: specs, F/T convention, determinism, exact restore and replay."""

from __future__ import annotations

import multiprocessing as mp

import gymnasium as gym
import numpy as np
import pybullet as pb
import pytest
import torch
from gym_check_utils import check_gym_env
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from tvr_rl.demos import load_demos
from tvr_rl.envs import PRIVILEGED_KEYS, make_env, task_options
from tvr_rl.envs.lap_joint import BEAM_B_MASS, CONTROL_HZ

OBS_KEYS = [
    "pixels",
    "depth",
    "force_torque",
    "velocity",
    "observation",
    "pose",
    "position",
    "goal_position",
    "progress_gt",
    "success",
    "sim_state",
]


def test_check_env_specs_with_and_without_camera():
    env = make_env("lap_joint", image_size=64)
    check_env_specs(env, seed=0)
    assert env.observation_spec["pixels"].shape == (64, 64, 3)
    assert env.observation_spec["depth"].shape == (64, 64, 1)
    blind = make_env("lap_joint", camera=False)
    check_env_specs(blind, seed=0)
    assert "pixels" not in blind.observation_spec.keys() and "depth" not in blind.observation_spec.keys()
    assert blind.observation_spec["force_torque"].shape == (32, 6)


def test_make_env_rejects_unknown_task_and_option():
    with pytest.raises(ValueError, match="valid tasks: .*lap_joint"):
        make_env("peg_in_hole")
    with pytest.raises(ValueError, match="valid options: .*image_size"):
        make_env("lap_joint", img_size=64)
    assert "clearance" in task_options("lap_joint")


def test_image_is_metric_and_sees_the_joint():
    env = make_env("lap_joint", image_size=64)
    env.set_seed(0)
    td = env.reset()
    depth = td["depth"]
    # The camera looks at the joint from ~0.5 m; the image centre is on the joint, nothing lies
    # beyond the far plane (2 m).
    assert 0.3 < depth[32, 32, 0] < 0.6 and depth.max() <= 2.0 + 1e-4
    assert td["pixels"].dtype == torch.uint8 and td["pixels"].float().std() > 10


class Hold:
    """Zero delta-pose: the constraint holds B where it is."""

    def __call__(self, td):
        return td.set("action", torch.zeros(6))


def test_hovering_reads_weight_upward_on_b():
    env = make_env("lap_joint", camera=False)
    env.set_seed(1)
    env.reset()
    td = env.rollout(5, Hold())
    ft = td["next", "force_torque"][-1]
    weight = BEAM_B_MASS * 9.81
    torch.testing.assert_close(ft[:, 2], torch.full((32,), weight), rtol=1e-3, atol=1e-3)
    assert ft[:, :2].abs().max() < 1e-3 and ft[:, 3:].abs().max() < 1e-3


def test_same_seed_same_rollout_different_seed_different_start():
    def run(seed):
        env = make_env("lap_joint", image_size=64)
        env.set_seed(seed)
        torch.manual_seed(0)
        return env.rollout(20)  # random actions from the spec, seeded by torch

    a, b, c = run(7), run(7), run(8)
    assert all(torch.equal(a[k], b[k]) for k in OBS_KEYS)
    assert torch.equal(a["next", "pixels"], b["next", "pixels"])
    assert not torch.equal(a["position"][0], c["position"][0])


def test_horizon_truncates_and_success_terminates_only_when_asked():
    env = make_env("lap_joint", camera=False, horizon=4)
    env.set_seed(0)
    td = env.rollout(10, break_when_any_done=True)
    assert td.shape == (4,)
    assert td["next", "truncated"][-1].item() and not td["next", "terminated"].any()


def test_gymnasium_env_shares_the_simulation():
    genv = gym.make("tvr_rl/LapJoint-v0", camera=False)
    obs, info = genv.reset(seed=5)
    env = make_env("lap_joint", camera=False)
    env.set_seed(5)
    td = env.reset()
    np.testing.assert_array_equal(obs["observation"], td["observation"].numpy())
    obs, reward, terminated, truncated, info = genv.step(np.zeros(6, dtype=np.float32))
    assert obs["force_torque"].shape == (32, 6) and not terminated and not truncated
    assert set(info) == {"success", "progress_gt"}


def test_gymnasium_check_env_with_rgb_array_rendering():
    env = gym.make("tvr_rl/LapJoint-v0", image_size=64, render_mode="rgb_array")
    check_gym_env(env)
    obs, _ = env.reset(seed=1)
    frame = env.render()
    assert frame.shape == (64, 64, 3) and frame.dtype == np.uint8
    np.testing.assert_array_equal(frame, obs["pixels"])
    assert env.metadata["render_modes"] == ["rgb_array"] and env.metadata["render_fps"] == CONTROL_HZ
    env.close()


def test_gymnasium_observations_leave_out_ground_truth_unless_privileged():
    genv = gym.make("tvr_rl/LapJoint-v0", camera=False)
    obs, info = genv.reset(seed=2)
    assert set(obs) == set(genv.observation_space.spaces) == {"force_torque", "velocity", "observation", "pose"}
    assert not set(obs) & set(PRIVILEGED_KEYS) and set(info) == {"success", "progress_gt"}
    with pytest.warns(UserWarning, match="without a render_mode"):
        assert genv.render() is None
    genv.close()

    full = gym.make("tvr_rl/LapJoint-v0", camera=False, privileged=True)
    first, info = full.reset(seed=2)
    assert set(first) == set(full.observation_space.spaces) == set(OBS_KEYS) - {"pixels", "depth"}
    assert first in full.observation_space and info["progress_gt"] == first["progress_gt"][0]
    np.testing.assert_array_equal(first["observation"], obs["observation"])
    full.step(full.action_space.sample())
    again, _ = full.reset(options={"sim_state": first["sim_state"]})
    assert all(np.array_equal(first[key], again[key]) for key in first)
    full.close()


@pytest.mark.parametrize("mode", ["ansi", "depth_array"])
def test_gymnasium_rejects_other_render_modes(mode):
    with (
        pytest.warns(UserWarning, match="not in the possible render_modes"),
        pytest.raises(ValueError, match="render_mode must be None or one of"),
    ):
        gym.make("tvr_rl/LapJoint-v0", camera=False, render_mode=mode)
    with pytest.raises(ValueError, match="has no camera"):
        gym.make("tvr_rl/LapJoint-v0", camera=False, render_mode="rgb_array")


def _replay(env, demo, t, steps):
    """Restore demo step t in env, then replay `steps` recorded actions; return (restored, nexts)."""
    restored = env.reset(TensorDict({"sim_state": demo["sim_state"][t]}, []), set_state=True)
    nexts = [env.step(TensorDict({"action": demo["action"][k]}, []))["next"].clone() for k in range(t, t + steps)]
    return restored, torch.stack(nexts)


def _assert_matches(demo, t, restored, nexts):
    for key in OBS_KEYS:
        assert torch.equal(restored[key], demo[key][t]), f"restored {key} differs at t={t}"
        assert torch.equal(nexts[key], demo["next", key][t : t + nexts.shape[0]]), f"replayed {key} differs from t={t}"


@pytest.mark.parametrize("policy", ["expert", "failing"])
def test_restore_and_replay_is_bitwise_in_this_and_a_fresh_env(lap_joint_demos, policy):
    demo = load_demos(lap_joint_demos[policy])[0]
    T = demo.shape[0]
    late = T - 6  # expert: seated in the notch; failing: jammed on A's shoulders
    points = [0, T // 3, 2 * T // 3, late]
    recorder = make_env("lap_joint", image_size=64, terminate_on_success=True)
    fresh = make_env("lap_joint", image_size=64, terminate_on_success=True)
    for env in (recorder, fresh):
        for t in points:
            _assert_matches(demo, t, *_replay(env, demo, t, 5))
    # The late point is inside the notch (expert) or jammed on A's shoulders under the full push
    # of the constraint (failing): B touches A there.
    assert demo["observation"][late][2] < 0.0255
    if policy == "failing":
        fresh.reset(TensorDict({"sim_state": demo["sim_state"][late]}, []), set_state=True)
        pb.performCollisionDetection(physicsClientId=fresh.sim.client)
        assert len(pb.getContactPoints(fresh.sim.beam_a, fresh.sim.beam_b, physicsClientId=fresh.sim.client)) > 0
        assert demo["force_torque"][late][:, 2].min() < -20.0  # pressing down on A, far beyond the weight


def _child_replay(path, points, out):
    demo = load_demos(path)[0]
    env = make_env("lap_joint", image_size=64, terminate_on_success=True)
    torch.save([tuple(x.to_dict() for x in _replay(env, demo, t, 5)) for t in points], out)


def test_restore_and_replay_is_bitwise_in_another_process(lap_joint_demos, tmp_path):
    demo = load_demos(lap_joint_demos["failing"])[0]
    points = [10, demo.shape[0] - 6]
    proc = mp.get_context("spawn").Process(
        target=_child_replay, args=(str(lap_joint_demos["failing"]), points, tmp_path / "replay.pt")
    )
    proc.start()
    proc.join(timeout=120)
    assert proc.exitcode == 0
    results = torch.load(tmp_path / "replay.pt")
    for t, (restored, nexts) in zip(points, results, strict=True):
        _assert_matches(demo, t, TensorDict(restored, []), TensorDict(nexts, [5]))


def test_bad_sim_state_is_rejected():
    env = make_env("lap_joint", camera=False)
    with pytest.raises(ValueError, match="sim_state must hold"):
        env.reset(TensorDict({"sim_state": torch.zeros(10, dtype=torch.uint8)}, []), set_state=True)
    with pytest.raises(ValueError, match="needs td\\['sim_state'\\]"):
        env.reset(TensorDict({}, []), set_state=True)


def test_every_step_of_a_demo_replays_exactly_from_its_own_state():
    # Seed 0 saturates the drive at step 5 (a fast descent asks for more than 100 N): PyBullet's solver
    # caches, which no saved state holds, once made a restored step differ there.
    from tvr_rl.demos import record_demo
    from tvr_rl.demos.policies import make_policy

    env = make_env("lap_joint", camera=False, terminate_on_success=True)
    env.set_seed(0)
    demo = record_demo(env, make_policy("lap_joint", "expert", env, 0))
    fresh = make_env("lap_joint", camera=False, terminate_on_success=True)
    for t in range(demo.shape[0]):
        fresh.reset(TensorDict({"sim_state": demo["sim_state"][t]}, []), set_state=True)
        nxt = fresh.step(TensorDict({"action": demo["action"][t]}, []))["next"]
        for key in ("force_torque", "observation", "velocity", "sim_state"):
            assert torch.equal(nxt[key], demo["next", key][t]), f"{key} differs after restoring step {t}"
