"""The tvr_rl.rl factories on the real lap-joint env: keys kept, evaluation, checkpoints."""

from __future__ import annotations

import pytest
import torch
from torchrl.envs import ExplorationType

from tvr_rl.rewards import RewardSpec
from tvr_rl.rl import (
    evaluate,
    evaluation_seeds,
    latest_checkpoint,
    load_training_state,
    make_environment,
    make_loss_module,
    make_optimizers,
    make_replay_buffer,
    make_sac_agent,
    sac_update,
    save_training_state,
)


def _agent(env):
    actor, qvalue = make_sac_agent(
        env.observation_spec["observation"].shape[-1], env.action_spec, hidden_sizes=(16, 16)
    )
    loss, updater = make_loss_module(actor, qvalue, env.action_spec)
    return actor, loss, updater, make_optimizers(loss)


def test_dense_env_drops_images_after_the_reward(smoke_checkpoint):
    env = make_environment("lap_joint", RewardSpec(kind="dense", model=str(smoke_checkpoint)), horizon=5, seed=0)
    td = env.rollout(3)
    keys = set(td["next"].keys())
    assert {"observation", "reward", "env_reward", "progress", "progress_gt", "success", "episode_reward"} <= keys
    assert not {"pixels", "depth", "force_torque", "embedding", "recon_error", "progress_eq1"} & keys
    assert "pixels" not in env.observation_spec.keys()


def test_evaluate_runs_whole_episodes_on_fixed_seeds():
    env = make_environment("lap_joint", "distance", horizon=7, seed=0)
    actor, *_ = _agent(env)
    seeds = evaluation_seeds(3)
    assert seeds == [10_000, 10_001, 10_002]
    first = evaluate(env, actor, seeds=seeds, max_steps=7)
    env.rollout(4)  # training-like use in between must not change what evaluation sees
    second = evaluate(env, actor, seeds=seeds, max_steps=7)
    assert first == second
    assert first["episode_length"] == 7.0 and 0.0 <= first["success_rate"] <= 1.0
    assert first["return"] < 0  # the distance reward's own return
    # the stochastic policy (as in training) on the same episodes: other actions, reproducible with a seeded torch
    draws = []
    for _ in range(2):
        torch.manual_seed(3)
        draws.append(evaluate(env, actor, seeds=seeds, max_steps=7, exploration=ExplorationType.RANDOM))
    assert draws[0] == draws[1] and draws[0]["return"] != first["return"]


def test_checkpoint_round_trip(tmp_path):
    env = make_environment("lap_joint", "sparse", horizon=10, seed=0)
    actor, loss, updater, optimizers = _agent(env)
    buffer = make_replay_buffer(buffer_size=100, batch_size=8)
    buffer.extend(env.rollout(20, break_when_any_done=False).exclude("loc", "scale"))
    sac_update(loss, optimizers, updater, buffer.sample())
    for steps in (10, 20, 30):
        save_training_state(
            tmp_path,
            counters={"env_steps": steps, "updates": 1},
            modules={"loss": loss},
            optimizers=optimizers,
            replay_buffer=buffer,
            keep=2,
        )
    assert sorted(p.name for p in tmp_path.glob("frames_*")) == ["frames_000000000020", "frames_000000000030"]
    assert torch.load(latest_checkpoint(tmp_path) / "state.pt", weights_only=True)["counters"]["env_steps"] == 30
    _, loss2, _, optimizers2 = _agent(env)
    buffer2 = make_replay_buffer(buffer_size=100, batch_size=8)
    payload = load_training_state(
        latest_checkpoint(tmp_path), modules={"loss": loss2}, optimizers=optimizers2, replay_buffer=buffer2
    )
    assert payload["counters"]["env_steps"] == 30
    for (k, a), b in zip(loss.state_dict().items(), loss2.state_dict().values(), strict=True):
        assert torch.equal(a, b), k
    assert len(buffer2) == len(buffer) == 20
    assert torch.equal(buffer2[:]["observation"], buffer[:]["observation"])
    for name, optimizer in optimizers.items():  # Adam's moments and step counts, value for value
        want, got = optimizer.state_dict()["state"], optimizers2[name].state_dict()["state"]
        assert want.keys() == got.keys() and want, name
        for index, entry in want.items():
            for key, value in entry.items():
                assert torch.equal(torch.as_tensor(got[index][key]), torch.as_tensor(value)), (name, index, key)


def test_collector_backends():
    from tvr_rl.rl import environment_factory, make_collector

    env_fn = environment_factory("lap_joint", "sparse", horizon=10)
    env = env_fn()
    actor, *_ = _agent(env)
    collector = make_collector(env_fn, actor, frames_per_batch=20, total_frames=40, backend="multisync", num_workers=2)
    collector.set_seed(0)
    batches, actions = [], []
    for data in collector:
        batches.append(data.numel())
        actions.append(data["action"].mean().item())
        with torch.no_grad():  # new weights: loc +5 (tanh -> +1), a tiny scale; the workers see them once sent
            head = [m for m in actor.modules() if isinstance(m, torch.nn.Linear)][-1]
            head.weight.zero_()
            head.bias[:6], head.bias[6:] = 5.0, -8.0
        collector.update_policy_weights_()
    collector.shutdown()
    assert batches == [20, 20]
    assert abs(actions[0]) < 0.5 and actions[1] > 0.99  # each worker acts with the weights of the last update
    with pytest.raises(ValueError, match="valid backends"):
        make_collector(env_fn, actor, frames_per_batch=20, total_frames=40, backend="threads")
    try:
        import ray  # noqa: F401
    except ImportError:
        with pytest.raises(ImportError, match="pip install ray"):
            make_collector(env_fn, actor, frames_per_batch=20, total_frames=40, backend="ray")


@pytest.mark.door
def test_the_dense_env_renders_as_the_reward_models_demos_did(tmp_path):
    """A door model trained on 'full' images gets a 'full' camera in the RL env, whatever the env's default."""
    from pathlib import Path

    from tvr_rl.training import load_checkpoint
    from tvr_rl.training.checkpoint import save_checkpoint

    committed = Path(__file__).parents[2] / "docs" / "results" / "models" / "door"
    ckpt = load_checkpoint(committed)
    for demo in ckpt["config"]["data_meta"]["config"]["demos"]:
        demo["env_options"]["camera_quality"] = "full"
    path = tmp_path / "checkpoint.pt"
    save_checkpoint(path, ckpt)
    for model, quality in ((committed, "fast"), (path, "full")):
        spec = RewardSpec(kind="dense", model=str(model))
        env = make_environment("door", spec, reward_mode="batched", horizon=2, seed=0)
        assert env.base_env.sim.camera_quality == quality
        env.close()
