"""The learned reward once per collected batch (``reward_mode="batched"``) against the same reward inside the env."""

from __future__ import annotations

import math
from functools import partial
from pathlib import Path

import pytest
import torch
from tensordict.nn import TensorDictModule
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer, SamplerWithoutReplacement
from torchrl.envs import Compose, ExcludeTransform, RewardSum, StepCounter, TransformedEnv

from tvr_rl.envs import make_env
from tvr_rl.rewards import RewardSpec, make_reward_transform
from tvr_rl.rl import KEEP_KEYS, BatchedReward, evaluate, make_batched_reward, make_environment, make_sac_agent

HORIZON = 5  # episodes of 5 steps: a batch of 12 crosses two episode ends and holds two resets


def dense(model, **options) -> RewardSpec:
    return RewardSpec(kind="dense", model=str(model), **options)


def _step_env(checkpoint, mode):
    base = make_env("lap_joint", image_size=64, horizon=HORIZON, sim_state=False, seed=7)
    reward = make_reward_transform(dense(checkpoint, mode=mode), task="lap_joint")
    env = TransformedEnv(base, Compose(reward))
    dropped = [k for k in env.observation_spec.keys() if k not in KEEP_KEYS]
    return env.append_transform(Compose(ExcludeTransform(*dropped), StepCounter(), RewardSum()))


def _policy():
    """A deterministic policy of the observation (the same actions on both sides)."""
    torch.manual_seed(0)
    return TensorDictModule(torch.nn.Sequential(torch.nn.Linear(18, 6), torch.nn.Tanh()), ["observation"], ["action"])


def _collect(env_fn, batches=2, postproc=None):
    collector = Collector(
        env_fn, _policy(), frames_per_batch=12, total_frames=12 * batches, auto_register_policy_transforms=False
    )
    out = [postproc(b) if postproc else b for b in collector]
    collector.shutdown()
    return torch.cat(out)


@pytest.mark.parametrize("mode", ["progress", "delta"])
def test_batched_reward_equals_the_per_step_transform_across_episode_ends(smoke_checkpoint, mode):
    online = _collect(partial(_step_env, smoke_checkpoint, mode))
    spec = dense(smoke_checkpoint, mode=mode)
    batched_env = partial(make_environment, "lap_joint", spec, reward_mode="batched", horizon=HORIZON, seed=7)
    labeller = BatchedReward(make_reward_transform(spec, task="lap_joint"))
    offline = _collect(batched_env, postproc=labeller)
    assert int(online["next", "done"].sum()) == 4  # episode ends inside batches, and resets after them
    assert not {"pixels", "depth", "embedding", "recon_error"} & (set(offline.keys()) | set(offline["next"].keys()))
    torch.testing.assert_close(offline["observation"], online["observation"])  # the same transitions
    for key in ("reward", "progress", "episode_reward"):
        torch.testing.assert_close(offline["next", key], online["next", key], atol=1e-4, rtol=1e-4)
    torch.testing.assert_close(offline["progress"], online["progress"], atol=1e-4, rtol=1e-4)
    assert torch.equal(offline["next", "env_reward"], online["next", "env_reward"])  # the env's own: success


def test_relabelling_in_a_replay_buffer_keeps_the_envs_own_reward(smoke_checkpoint):
    # Stored transitions carry a training reward (distance) and the env's own one (success, 0/1).
    env = TransformedEnv(
        make_env("lap_joint", image_size=64, horizon=HORIZON, sim_state=False),
        make_reward_transform(RewardSpec(kind="distance"), task="lap_joint"),
    )
    env.set_seed(3)
    data = env.rollout(8, break_when_any_done=False)
    assert (data["next", "reward"] < 0).all() and set(data["next", "env_reward"].unique().tolist()) <= {0.0, 1.0}
    rb = ReplayBuffer(storage=LazyTensorStorage(16), sampler=SamplerWithoutReplacement(), batch_size=8)
    rb.append_transform(make_reward_transform(dense(smoke_checkpoint), task="lap_joint"))
    rb.extend(data)
    sample = rb.sample()
    assert torch.equal(sample["next", "env_reward"].sort(0).values, data["next", "env_reward"].sort(0).values)
    torch.testing.assert_close(sample["next", "reward"], sample["next", "progress"])  # relabelled: the learned reward
    # the whole buffer was sampled: its rewards are the learned reward of the stored states, not the distance one
    direct = make_reward_transform(dense(smoke_checkpoint), task="lap_joint")(data.clone())
    got, stored = sample["next", "reward"].sort(0).values, data["next", "reward"].sort(0).values
    torch.testing.assert_close(got, direct["next", "reward"].sort(0).values)
    assert (got - stored).abs().max() > 1e-3


def test_evaluation_of_a_batched_env_scores_the_learned_reward(smoke_checkpoint):
    options = dict(horizon=HORIZON, seed=0)
    step_env = make_environment("lap_joint", dense(smoke_checkpoint), **options)
    batched_env = make_environment("lap_joint", dense(smoke_checkpoint), reward_mode="batched", **options)
    actor, _ = make_sac_agent(18, step_env.action_spec, hidden_sizes=(8, 8))
    labeller = make_batched_reward("lap_joint", dense(smoke_checkpoint))
    a = evaluate(step_env, actor, seeds=[10_000, 10_001], max_steps=HORIZON)
    b = evaluate(batched_env, actor, seeds=[10_000, 10_001], max_steps=HORIZON, relabel=labeller.transform)
    assert a.keys() == b.keys()
    for key in a:
        assert a[key] == pytest.approx(b[key], abs=1e-3), key
    with pytest.raises(ValueError, match="reward_mode='later' is not one of"):
        make_environment("lap_joint", dense(smoke_checkpoint), reward_mode="later", **options)


@pytest.mark.parametrize("task", ["lap_joint", "door"])
def test_evaluation_without_the_camera_scores_the_same_ground_truth(task, smoke_checkpoint):
    """The recipe's default (eval.learned_return=false): the env without images gives the dense env's success and
    progress numbers exactly (the camera does not touch the physics); only the learned return is left out (NaN)."""
    model = smoke_checkpoint if task == "lap_joint" else str(DOOR_MODELS / "door")
    seeds, steps = ([10_000, 10_001], 30) if task == "lap_joint" else ([10_000], 20)
    learned = make_environment(task, dense(model), reward_mode="batched", horizon=steps)
    bare = make_environment(task, RewardSpec(kind="env"), horizon=steps)
    assert "pixels" in learned.observation_spec.keys() and "pixels" not in bare.observation_spec.keys()
    obs = learned.observation_spec["observation"].shape[-1]
    torch.manual_seed(0)  # the actor's initial weights: whatever earlier tests drew, the same policy every run
    actor, _ = make_sac_agent(obs, learned.action_spec, hidden_sizes=(8, 8))
    labeller = make_batched_reward(task, dense(model))
    a = evaluate(learned, actor, seeds=seeds, max_steps=steps, relabel=labeller.transform)
    b = evaluate(bare, actor, seeds=seeds, max_steps=steps, score_return=False)
    assert a["progress_gt_max"] > 0 and math.isnan(b.pop("return")) and not math.isnan(a.pop("return"))
    assert a == b


def test_bfloat16_precision_gives_the_float32_rewards_within_its_round_off():
    # The committed lap-joint model (a trained one: the smoke model's anchors lie too close for a tolerance in
    # reward units), on the images of a real rollout, episode ends included.
    model = Path(__file__).resolve().parents[2] / "docs" / "results" / "models" / "lap_joint"
    env = make_environment("lap_joint", dense(model), reward_mode="batched", horizon=HORIZON, seed=7)
    data = env.rollout(4 * HORIZON, _policy(), break_when_any_done=False)
    rewards = {}
    for precision in ("float32", "bfloat16"):
        labeller = make_batched_reward("lap_joint", dense(model, precision=precision))
        assert labeller.transform[0].precision == precision
        rewards[precision] = labeller(data.clone())["next", "reward"]
    assert rewards["bfloat16"].dtype == torch.float32
    assert not torch.equal(rewards["bfloat16"], rewards["float32"])  # computed in another precision...
    torch.testing.assert_close(rewards["bfloat16"], rewards["float32"], atol=0.05, rtol=0.0)  # ...to within 0.05


def test_an_unknown_precision_is_refused_naming_it(smoke_checkpoint):
    with pytest.raises(ValueError, match=r"precision='float16' is not one of \['float32', 'bfloat16'\]"):
        dense(smoke_checkpoint, precision="float16")


def test_progress_mode_and_reward_scale_reach_the_batched_reward(smoke_checkpoint):
    env = make_environment("lap_joint", dense(smoke_checkpoint), reward_mode="batched", horizon=HORIZON, seed=7)
    data = env.rollout(2 * HORIZON, _policy(), break_when_any_done=False)
    plain = make_batched_reward("lap_joint", dense(smoke_checkpoint))(data.clone())
    delta = make_batched_reward("lap_joint", dense(smoke_checkpoint, mode="delta", scale=2.0))(data.clone())
    torch.testing.assert_close(plain["next", "reward"], plain["next", "progress"])  # Eq. (1): p of s_{t+1}
    torch.testing.assert_close(delta["next", "reward"], 2.0 * (plain["next", "progress"] - plain["progress"]))


DOOR_MODELS = Path(__file__).parents[2] / "docs" / "results" / "models"


def _door_rollout(env, actions):
    """``actions`` in order, from the reset of seed 3."""
    replay = iter(actions)
    env.set_seed(3)
    return env.rollout(len(actions), lambda td: td.set("action", next(replay)))


def _door_progress(env, actions):
    return _door_rollout(env, actions)["next", "progress"]


def test_reward_views_are_the_minimum_of_each_cameras_reward():
    """More views (ours): the door env renders the view model's camera too, and the reward is the smaller of the
    two models' p, each the number its model gives in an env of its own camera; batched labels agree."""
    pytest.importorskip("robosuite")
    side, bird = str(DOOR_MODELS / "door"), str(DOOR_MODELS / "door_birdview")
    views = [{"model": bird, "novelty_weight": 0}]
    torch.manual_seed(0)
    actions = torch.rand(5, 7) * 2 - 1
    both = make_environment("door", dense(side, views=views), horizon=20, seed=3)
    assert {"pixels_birdview", "depth_birdview"} <= set(both.base_env.observation_spec.keys())
    p = _door_progress(both, actions)
    p_side = _door_progress(make_environment("door", dense(side), horizon=20, seed=3), actions)
    p_bird = _door_progress(make_environment("door", dense(bird, novelty_weight=0), horizon=20, seed=3), actions)
    torch.testing.assert_close(p, torch.minimum(p_side, p_bird))
    assert (p < p_side).any() and (p < p_bird).any()  # each camera's reward is the smaller one somewhere

    env = make_environment("door", dense(side, views=views), horizon=20, seed=3, reward_mode="batched")
    labelled = make_batched_reward("door", dense(side, views=views))(_door_rollout(env, actions))
    torch.testing.assert_close(labelled["next", "reward"], p, atol=1e-5, rtol=1e-5)
    assert "pixels_birdview" not in labelled["next"].keys()
    mean = make_batched_reward("door", dense(side, views=views, reduce="mean"))(_door_rollout(env, actions))
    torch.testing.assert_close(mean["next", "reward"], (p_side + p_bird) / 2, atol=1e-5, rtol=1e-5)
    # a weighted mean (ours): the weights are the models', the main one first, and need not sum to 1
    weighted = make_batched_reward("door", dense(side, views=views, reduce="mean", weights=[1, 3]))
    torch.testing.assert_close(
        weighted(_door_rollout(env, actions))["next", "reward"], 0.25 * p_side + 0.75 * p_bird, atol=1e-5, rtol=1e-5
    )
    assert not torch.allclose(0.25 * p_side + 0.75 * p_bird, (p_side + p_bird) / 2, atol=1e-3)


def test_reward_views_refuse_what_cannot_work(smoke_checkpoint):
    pytest.importorskip("robosuite")
    side, bird = str(DOOR_MODELS / "door"), str(DOOR_MODELS / "door_birdview")
    with pytest.raises(ValueError, match="sees camera 'sideview', as another of the reward's models does"):
        make_environment("door", dense(side, views=[{"model": side}]))
    with pytest.raises(TypeError, match="unexpected keyword argument 'path'"):
        dense(side, views=[{"path": side}])
    with pytest.raises(ValueError, match="more views need a task that renders extra cameras"):
        make_environment("lap_joint", dense(smoke_checkpoint, views=[{"model": str(smoke_checkpoint)}]))
    with pytest.raises(ValueError, match=r"views=\[.*\] is an option of the learned reward \(kind=dense\)"):
        RewardSpec(kind="distance", views=[{"model": side}])
    with pytest.raises(FileNotFoundError, match="reward model /nonexistent does not exist"):
        make_environment("door", dense(side, views=[{"model": "/nonexistent"}]))
    reward = make_reward_transform(dense(side, views=[{"model": bird}]))
    with pytest.raises(ValueError, match="trained on task 'door', the env is 'lap_joint'"):
        TransformedEnv(make_env("lap_joint", image_size=64, seed=0), reward)
    with pytest.raises(ValueError, match="reduce='mean' combines several views; give views too"):
        dense(side, reduce="mean")
    with pytest.raises(ValueError, match="reduce='max' is not one of \\['min', 'mean'\\]"):
        dense(side, views=[{"model": bird}], reduce="max")
    for weights, reduce, says in (
        ([0.1, 0.9], "min", r"weights=\[0.1, 0.9\] weight a mean; set reduce=mean too"),
        ([1.0], "mean", r"weights=\[1.0\] needs one weight per view \(2: the main model first"),
        ([-1, 2], "mean", r"weights\[\]=-1 must be a finite number >= 0"),
        ([0, 0], "mean", r"weights=\[0.0, 0.0\] needs one weight per view .* with a positive sum"),
        (["a", 1], "mean", r"weights\[\]='a' must be a finite number >= 0"),
    ):
        with pytest.raises(ValueError, match=says):
            dense(side, views=[{"model": bird}], reduce=reduce, weights=weights)
