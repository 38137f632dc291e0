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
from tvr_rl.rewards import DistanceRewardTransform, MinProgressRewardTransform, ProgressRewardTransform
from tvr_rl.rl import KEEP_KEYS, BatchedReward, evaluate, make_batched_reward, make_environment, make_sac_agent
from tvr_rl.rl.env import ORACLE_LATERAL_CAP

HORIZON = 5  # episodes of 5 steps: a batch of 12 crosses two episode ends and holds two resets


def _step_env(checkpoint, mode):
    base = make_env("lap_joint", image_size=64, horizon=HORIZON, sim_state=False, seed=7)
    dropped = [k for k in base.observation_spec.keys() if k not in KEEP_KEYS]
    reward = ProgressRewardTransform.from_checkpoint(checkpoint, mode=mode)
    return TransformedEnv(base, Compose(reward, ExcludeTransform(*dropped), StepCounter(), RewardSum()))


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
    batched_env = partial(
        make_environment,
        "lap_joint",
        "dense",
        reward_model=smoke_checkpoint,
        reward_mode="batched",
        horizon=HORIZON,
        seed=7,
    )
    labeller = BatchedReward(ProgressRewardTransform.from_checkpoint(smoke_checkpoint, mode=mode))
    offline = _collect(batched_env, postproc=labeller)
    assert int(online["next", "done"].sum()) == 4  # episode ends inside batches, and resets after them
    assert not {"pixels", "depth"} & (set(offline.keys()) | set(offline["next"].keys()))
    torch.testing.assert_close(offline["observation"], online["observation"])  # the same transitions
    for key in ("reward", "progress", "episode_reward"):
        torch.testing.assert_close(offline["next", key], online["next", key], atol=1e-4, rtol=1e-4)
    torch.testing.assert_close(offline["progress"], online["progress"], atol=1e-4, rtol=1e-4)
    assert torch.equal(offline["next", "env_reward"], online["next", "env_reward"])  # the env's own: success


def test_relabelling_in_a_replay_buffer_keeps_the_envs_own_reward(smoke_checkpoint):
    # Stored transitions carry a training reward (distance) and the env's own one (success, 0/1).
    env = TransformedEnv(
        make_env("lap_joint", image_size=64, horizon=HORIZON, sim_state=False), DistanceRewardTransform()
    )
    env.set_seed(3)
    data = env.rollout(8, break_when_any_done=False)
    assert (data["next", "reward"] < 0).all() and set(data["next", "env_reward"].unique().tolist()) <= {0.0, 1.0}
    rb = ReplayBuffer(storage=LazyTensorStorage(16), sampler=SamplerWithoutReplacement(), batch_size=8)
    rb.append_transform(ProgressRewardTransform.from_checkpoint(smoke_checkpoint))
    rb.extend(data)
    sample = rb.sample()
    assert torch.equal(sample["next", "env_reward"].sort(0).values, data["next", "env_reward"].sort(0).values)
    torch.testing.assert_close(sample["next", "reward"], sample["next", "progress"])  # relabelled: the learned reward


def test_evaluation_of_a_batched_env_scores_the_learned_reward(smoke_checkpoint):
    options = dict(reward_model=smoke_checkpoint, horizon=HORIZON, seed=0)
    step_env = make_environment("lap_joint", "dense", **options)
    batched_env = make_environment("lap_joint", "dense", reward_mode="batched", **options)
    actor, _ = make_sac_agent(18, step_env.action_spec, hidden_sizes=(8, 8))
    labeller = make_batched_reward("lap_joint", smoke_checkpoint)
    a = evaluate(step_env, actor, seeds=[10_000, 10_001], max_steps=HORIZON)
    b = evaluate(batched_env, actor, seeds=[10_000, 10_001], max_steps=HORIZON, relabel=labeller.transform)
    assert a.keys() == b.keys()
    for key in a:
        assert a[key] == pytest.approx(b[key], abs=1e-3), key
    with pytest.raises(ValueError, match="reward_mode must be one of"):
        make_environment("lap_joint", "dense", reward_mode="later", **options)


@pytest.mark.parametrize("task", ["lap_joint", "door"])
def test_evaluation_without_the_camera_scores_the_same_ground_truth(task, smoke_checkpoint):
    """The recipe's default (eval.learned_return=false): the env without images gives the dense env's success and
    progress numbers exactly (the camera does not touch the physics); only the learned return is left out (NaN)."""
    model = smoke_checkpoint if task == "lap_joint" else str(DOOR_MODELS / "door")
    seeds, steps = ([10_000, 10_001], 30) if task == "lap_joint" else ([10_000], 20)
    dense = make_environment(task, "dense", reward_model=model, reward_mode="batched", horizon=steps)
    bare = make_environment(task, "env", horizon=steps)
    assert "pixels" in dense.observation_spec.keys() and "pixels" not in bare.observation_spec.keys()
    actor, _ = make_sac_agent(dense.observation_spec["observation"].shape[-1], dense.action_spec, hidden_sizes=(8, 8))
    labeller = make_batched_reward(task, model)
    a = evaluate(dense, actor, seeds=seeds, max_steps=steps, relabel=labeller.transform)
    b = evaluate(bare, actor, seeds=seeds, max_steps=steps, score_return=False)
    assert a["progress_gt_max"] > 0 and math.isnan(b.pop("return")) and not math.isnan(a.pop("return"))
    assert a == b


def test_bfloat16_precision_gives_the_float32_rewards_within_its_round_off():
    # The committed lap-joint model (a trained one: the smoke model's anchors lie too close for a tolerance in
    # reward units), on the images of a real rollout, episode ends included.
    model = Path(__file__).resolve().parents[2] / "docs" / "results" / "models" / "lap_joint"
    env = make_environment("lap_joint", "dense", reward_model=model, reward_mode="batched", horizon=HORIZON, seed=7)
    data = env.rollout(4 * HORIZON, _policy(), break_when_any_done=False)
    rewards = {}
    for precision in ("float32", "bfloat16"):
        labeller = make_batched_reward("lap_joint", model, precision=precision)
        assert labeller.transform.precision == precision
        rewards[precision] = labeller(data.clone())["next", "reward"]
    assert rewards["bfloat16"].dtype == torch.float32
    assert not torch.equal(rewards["bfloat16"], rewards["float32"])  # computed in another precision...
    torch.testing.assert_close(rewards["bfloat16"], rewards["float32"], atol=0.05, rtol=0.0)  # ...to within 0.05


def test_an_unknown_precision_is_refused_naming_it(smoke_checkpoint):
    with pytest.raises(ValueError, match=r"precision must be one of \['float32', 'bfloat16'\].*'float16'"):
        ProgressRewardTransform.from_checkpoint(smoke_checkpoint, precision="float16")


def test_progress_mode_and_reward_scale_reach_the_batched_reward(smoke_checkpoint):
    env = make_environment(
        "lap_joint", "dense", reward_model=smoke_checkpoint, reward_mode="batched", horizon=HORIZON, seed=7
    )
    data = env.rollout(2 * HORIZON, _policy(), break_when_any_done=False)
    plain = make_batched_reward("lap_joint", smoke_checkpoint)(data.clone())
    delta = make_batched_reward("lap_joint", smoke_checkpoint, progress_mode="delta", reward_scale=2.0)(data.clone())
    torch.testing.assert_close(plain["next", "reward"], plain["next", "progress"])  # Eq. (1): p of s_{t+1}
    torch.testing.assert_close(delta["next", "reward"], 2.0 * (plain["next", "progress"] - plain["progress"]))


def test_the_oracle_diagnostics_subtract_the_capped_lateral_offset_and_the_rotation(smoke_checkpoint):
    env = make_environment(
        "lap_joint", "dense", reward_model=smoke_checkpoint, reward_mode="batched", horizon=HORIZON, seed=7
    )
    data = env.rollout(2 * HORIZON, _policy(), break_when_any_done=False)
    plain = make_batched_reward("lap_joint", smoke_checkpoint)(data.clone())
    oracle = make_batched_reward("lap_joint", smoke_checkpoint, oracle_lateral=10.0)(data.clone())
    offset = data["next", "observation"][..., :2].norm(dim=-1, keepdim=True)  # B's lateral offset from the seat
    assert (offset > ORACLE_LATERAL_CAP).any()  # the cap is exercised by the rollout
    expected = plain["next", "reward"] - 10.0 * offset.clamp(max=ORACLE_LATERAL_CAP)
    torch.testing.assert_close(oracle["next", "reward"], expected)
    torch.testing.assert_close(oracle["next", "progress"], plain["next", "progress"])  # the learned p unchanged
    rotated = make_batched_reward("lap_joint", smoke_checkpoint, oracle_rotation=0.5)(data.clone())
    rotation = data["next", "observation"][..., 3:6].norm(dim=-1, keepdim=True)  # B's rotation vector, radians
    assert (rotation > 0.01).any()
    torch.testing.assert_close(rotated["next", "reward"], plain["next", "reward"] - 0.5 * rotation)
    posed = make_batched_reward("lap_joint", smoke_checkpoint, oracle_pose_error=10.0)(data.clone())
    ceiling = make_environment("lap_joint", "pose_error", horizon=HORIZON, seed=7)  # the same rollout, its reward
    ceiling_data = ceiling.rollout(2 * HORIZON, _policy(), break_when_any_done=False)
    torch.testing.assert_close(ceiling_data["next", "observation"], data["next", "observation"])
    torch.testing.assert_close(posed["next", "reward"], plain["next", "reward"] + ceiling_data["next", "reward"])
    with pytest.raises(ValueError, match=r"oracle_lateral must be >= 0.*-1"):
        make_batched_reward("lap_joint", smoke_checkpoint, oracle_lateral=-1)
    with pytest.raises(ValueError, match=r"oracle_rotation must be >= 0.*-2"):
        make_batched_reward("lap_joint", smoke_checkpoint, oracle_rotation=-2)


def test_oracle_progress_puts_the_ground_truth_progress_under_the_learned_discounts(smoke_checkpoint):
    env = make_environment(
        "lap_joint", "dense", reward_model=smoke_checkpoint, reward_mode="batched", horizon=HORIZON, seed=7
    )
    data = env.rollout(2 * HORIZON, _policy(), break_when_any_done=False)
    bare = make_batched_reward("lap_joint", smoke_checkpoint, novelty_weight=0, oracle_progress=True)(data.clone())
    # with no discount the reward is the ground-truth progress: 1 - 10 * pose error, and pose error is what
    # progress_gt = 1 - error / the episode's initial error is made of, so the two are affine within an episode
    gt = data["next", "progress_gt"]
    inside = (gt > 0) & (gt < 1)
    assert inside.sum() >= 4
    ratio = ((1 - bare["next", "reward"]) / (1 - gt))[inside]  # = 10 * the episode's initial error
    episode = data["next", "observation"].new_zeros(gt.shape, dtype=torch.long)
    episode[HORIZON:] = 1
    for k in (0, 1):
        r = ratio[episode[inside] == k]
        assert r.numel() and r.min() > 0.3 and torch.allclose(r, r[0].expand_as(r), rtol=1e-4)
    # the learned novelty discount still applies, to the new base: its difference to Eq. (1) is the bases' difference
    # (the committed model: its novelty is active at the start height, where these rollouts stay)
    model = Path(__file__).parents[2] / "docs" / "results" / "models" / "lap_joint_seated"
    runs = {}
    for name, weight, oracle in (("eq1", 0, False), ("plain", 2, False), ("oracle", 2, True), ("bare", 0, True)):
        runs[name] = make_batched_reward("lap_joint", model, novelty_weight=weight, oracle_progress=oracle)(
            data.clone()
        )
    discount = runs["plain"]["next", "reward"] - runs["eq1"]["next", "reward"]
    assert (discount < -0.01).any()  # the discount is active on this rollout
    torch.testing.assert_close(runs["oracle"]["next", "reward"] - runs["bare"]["next", "reward"], discount)
    torch.testing.assert_close(runs["bare"]["next", "reward"], bare["next", "reward"])  # no learned part left
    torch.testing.assert_close(runs["oracle"]["progress"][1:HORIZON], runs["oracle"]["next", "progress"][: HORIZON - 1])
    with pytest.raises(ValueError, match=r"oracle_progress must be true or false.*'yes'"):
        make_batched_reward("lap_joint", smoke_checkpoint, oracle_progress="yes")


DOOR_MODELS = Path(__file__).parents[2] / "docs" / "results" / "models"


def _door_rollout(env, actions):
    """``actions`` in order, from the reset of seed 3."""
    replay = iter(actions)
    env.set_seed(3)
    return env.rollout(len(actions), lambda td: td.set("action", next(replay)))


def _door_progress(env, actions):
    return _door_rollout(env, actions)["next", "progress"]


def test_reward_views_are_the_minimum_of_each_cameras_reward():
    """``reward_views`` (ours): the door env renders the view model's camera too, and the reward is the smaller of
    the two models' p, each the number its model gives in an env of its own camera; batched labels agree."""
    pytest.importorskip("robosuite")
    side, bird = str(DOOR_MODELS / "door"), str(DOOR_MODELS / "door_birdview")
    views = [{"model": bird, "novelty_weight": 0}]
    torch.manual_seed(0)
    actions = torch.rand(5, 7) * 2 - 1
    both = make_environment("door", "dense", reward_model=side, reward_views=views, horizon=20, seed=3)
    assert {"pixels_birdview", "depth_birdview"} <= set(both.base_env.observation_spec.keys())
    p = _door_progress(both, actions)
    p_side = _door_progress(make_environment("door", "dense", reward_model=side, horizon=20, seed=3), actions)
    p_bird = _door_progress(
        make_environment("door", "dense", reward_model=bird, novelty_weight=0, horizon=20, seed=3), actions
    )
    torch.testing.assert_close(p, torch.minimum(p_side, p_bird))
    assert (p < p_side).any() and (p < p_bird).any()  # each camera's reward is the smaller one somewhere

    env = make_environment(
        "door", "dense", reward_model=side, reward_views=views, horizon=20, seed=3, reward_mode="batched"
    )
    labelled = make_batched_reward("door", side, reward_views=views)(_door_rollout(env, actions))
    torch.testing.assert_close(labelled["next", "reward"], p, atol=1e-5, rtol=1e-5)
    assert "pixels_birdview" not in labelled["next"].keys()
    mean = make_batched_reward("door", side, reward_views=views, views_reduce="mean")(_door_rollout(env, actions))
    torch.testing.assert_close(mean["next", "reward"], (p_side + p_bird) / 2, atol=1e-5, rtol=1e-5)
    # a weighted mean (ours): the weights are the models', reward_model's first, and need not sum to 1
    weighted = make_batched_reward("door", side, reward_views=views, views_reduce="mean", views_weights=[1, 3])
    torch.testing.assert_close(
        weighted(_door_rollout(env, actions))["next", "reward"], 0.25 * p_side + 0.75 * p_bird, atol=1e-5, rtol=1e-5
    )
    assert not torch.allclose(0.25 * p_side + 0.75 * p_bird, (p_side + p_bird) / 2, atol=1e-3)


def test_reward_views_refuse_what_cannot_work(smoke_checkpoint):
    pytest.importorskip("robosuite")
    side = str(DOOR_MODELS / "door")
    with pytest.raises(ValueError, match="sees camera 'sideview', as another of the reward's models does"):
        make_environment("door", "dense", reward_model=side, reward_views=[{"model": side}])
    with pytest.raises(ValueError, match=r"a reward_views entry is \{model: <checkpoint>, ...\}.* got \{'path'"):
        make_environment("door", "dense", reward_model=side, reward_views=[{"path": side}])
    with pytest.raises(ValueError, match="reward_views need a task that renders extra cameras"):
        make_environment("lap_joint", "dense", reward_model=smoke_checkpoint, reward_views=[{"model": side}])
    with pytest.raises(ValueError, match="reward_views .* go with reward=dense, not 'distance'"):
        make_environment("door", "distance", reward_views=[{"model": side}])
    with pytest.raises(FileNotFoundError, match="reward model /nonexistent does not exist"):
        make_environment("door", "dense", reward_model=side, reward_views=[{"model": "/nonexistent"}])
    bird = str(DOOR_MODELS / "door_birdview")
    reward = MinProgressRewardTransform.from_checkpoints([side, bird], [None, "birdview"])
    with pytest.raises(ValueError, match="trained on task 'door', the env is 'lap_joint'"):
        TransformedEnv(make_env("lap_joint", image_size=64, seed=0), reward)
    with pytest.raises(ValueError, match="two members read the same images"):
        MinProgressRewardTransform.from_checkpoints([side, bird], [None, None])
    with pytest.raises(ValueError, match="needs >= 2 ProgressRewardTransforms"):
        MinProgressRewardTransform(list(reward.members)[:1])
    with pytest.raises(ValueError, match="reduce must be one of \\['min', 'mean'\\].* got 'max'"):
        MinProgressRewardTransform(list(reward.members), reduce="max")
    with pytest.raises(ValueError, match="views_reduce='mean' combines several views' rewards; pass views"):
        make_environment("door", "dense", reward_model=side, views_reduce="mean")
    with pytest.raises(ValueError, match=r"views_weights=\[1, 3\] combines several views' rewards; pass views"):
        make_environment("door", "dense", reward_model=side, views_reduce="mean", views_weights=[1, 3])
    members = list(reward.members)
    for weights, reduce, says in (
        ([0.1, 0.9], "min", r"view weights \[0.1, 0.9\] weight a mean; pass reduce='mean'"),
        ([1.0], "mean", r"view weights \[1.0\] need one weight per model \(2: reward_model first"),
        ([-1, 2], "mean", r"view weights \[-1.0, 2.0\] must be numbers >= 0 with a positive sum"),
        ([0, 0], "mean", r"view weights \[0.0, 0.0\] must be numbers >= 0 with a positive sum"),
        (["a", 1], "mean", r"view weights \['a', 1\] must be numbers >= 0"),
    ):
        with pytest.raises(ValueError, match=says):
            MinProgressRewardTransform(members, reduce=reduce, weights=weights)
