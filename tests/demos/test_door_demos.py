"""Scripted Door policies: the expert opens the door, the inexpert one dithers then opens it, the failing one not."""

from __future__ import annotations

import pytest
import torch

pytestmark = pytest.mark.door


@pytest.fixture(scope="module")
def env_until_success():
    """No camera (speed); the episode stops at success so a success-rate sweep stays short."""
    from tvr_rl.envs.door import DoorEnv

    env = DoorEnv(camera=False, terminate_on_success=True)
    yield env
    env.close()


def _success_rate(env, name: str, seeds, horizon: int | None = None) -> float:
    from tvr_rl.demos.door_policies import POLICIES
    from tvr_rl.demos.storage import demo_success, record_demo

    wins = 0
    for seed in seeds:
        env.set_seed(seed)
        wins += demo_success(record_demo(env, POLICIES[name](env, seed), max_steps=horizon))
    return wins / len(seeds)


def test_policy_api(env_until_success):
    from tvr_rl.demos.door_policies import POLICIES

    assert set(POLICIES) == {"expert", "inexpert", "failing"}
    env = env_until_success
    for name, factory in POLICIES.items():
        policy = factory(env, 0)
        env.set_seed(0)
        td = policy(env.reset())
        assert td["action"].shape == (7,) and td["action"].dtype == torch.float32, name
        assert td["action"].abs().max() <= 1.0
        policy.reset()


@pytest.mark.slow
def test_expert_opens_the_door_on_20_seeds(env_until_success):
    assert _success_rate(env_until_success, "expert", range(20)) >= 0.95


@pytest.mark.slow
def test_failing_policy_fails(env_until_success):
    assert _success_rate(env_until_success, "failing", range(10), horizon=200) <= 0.1


@pytest.mark.slow
def test_inexpert_dithers_then_opens(env_until_success):
    from tvr_rl.demos.door_policies import POLICIES
    from tvr_rl.demos.storage import demo_success, record_demo

    env = env_until_success
    env.set_seed(3)
    demo = record_demo(env, POLICIES["inexpert"](env, 3))
    assert demo_success(demo)
    angle = demo["next", "handle_angle"][:, 0]
    progress = demo["next", "progress_gt"][:, 0]
    first_success = int(demo["next", "success"][:, 0].float().argmax())
    grasped = int((angle > 0.2).float().argmax())
    # the plateau: a long stretch holding the handle with the door still shut ...
    assert first_success - grasped > 80
    assert progress[grasped : first_success - 20].max() < 0.34
    # ... in which the handle is turned back and forth: up past 0.45 rad and back below 0.3, at least 3 times
    swings, up = 0, False
    for a in angle[grasped:first_success].tolist():
        if not up and a > 0.45:
            up = True
        elif up and a < 0.3:
            swings, up = swings + 1, False
    assert swings >= 3, f"expected >= 3 back-and-forth turns of the handle, got {swings}"


def test_record_save_load(env_until_success, tmp_path):
    from tvr_rl.demos.door_policies import POLICIES
    from tvr_rl.demos.storage import load_demos_with_meta, record_demo, save_demo

    env = env_until_success
    env.set_seed(1)
    demo = record_demo(env, POLICIES["expert"](env, 1))
    save_demo(
        demo,
        tmp_path / "demo_0000",
        metadata={"task": env.task, "env_options": env.options, "seed": 1, "policy": "expert"},
    )
    ((loaded, meta),) = load_demos_with_meta(tmp_path)
    assert meta["success"] and meta["env_options"]["camera"] is False
    keys = set(demo.keys(include_nested=True, leaves_only=True))
    assert keys == set(loaded.keys(include_nested=True, leaves_only=True)) and ("next", "handle_angle") in keys
    for key in keys:
        assert torch.equal(loaded[key], demo[key]), key
