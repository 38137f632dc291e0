"""TemporalVariantActions and RestoreState on the real lap-joint env: specs, the cone in a rollout, drawn branches."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import Compose, TransformedEnv
from torchrl.envs.utils import check_env_specs

from tvr_rl.envs import make_env
from tvr_rl.sampling import RestoreState, TemporalVariance, TemporalVariantActions, cone_perturb

GROUPS = [[0, 1, 2], [3, 4, 5]]
TOL = 1e-5


def _env(**cone_options):
    cone = TemporalVariantActions(TemporalVariance(), GROUPS, **cone_options)
    return TransformedEnv(make_env("lap_joint", camera=False, horizon=40), Compose(RestoreState(), cone))


class Replay:
    """Proposes fixed demo actions and task times, one step per call."""

    def __init__(self, demo_action, tau):
        self.demo_action, self.tau, self.k = demo_action, tau.float().unsqueeze(-1), 0

    def __call__(self, td):
        k, self.k = self.k, self.k + 1
        return td.update({"demo_action": self.demo_action[k], "tau": self.tau[k]})


def test_specs_and_keys():
    env = _env(generator=torch.Generator().manual_seed(0))
    check_env_specs(env)
    assert sorted(env.full_action_spec.keys()) == ["demo_action", "tau"]
    assert env.full_action_spec["demo_action"] == env.base_env.action_spec
    for key in ("sampled_action", "theta", "cos_sim"):
        assert key in env.full_observation_spec.keys()
    assert "sim_state" in env.full_state_spec.keys()
    td = env.reset()
    assert torch.equal(td["sampled_action"], torch.zeros(6)) and td["theta"].item() == 0 and td["cos_sim"].item() == 1


def test_rollout_takes_actions_in_the_cone_and_records_them():
    env = _env(generator=torch.Generator().manual_seed(0))
    demo = torch.rand(8, 6, generator=torch.Generator().manual_seed(1)) - 0.5
    tau = torch.linspace(0, 1, 8, dtype=torch.float64)
    branch = env.rollout(8, Replay(demo, tau), break_when_any_done=False)
    sampled, theta, cos = branch["next", "sampled_action"], branch["next", "theta"], branch["next", "cos_sim"]
    torch.testing.assert_close(theta, TemporalVariance()(tau.float()).unsqueeze(-1))
    assert bool((cos >= torch.cos(theta) - TOL).all()) and bool((sampled.abs() <= 1).all())
    for group in GROUPS:
        a, d = sampled[:, group].double(), demo[:, group].double()
        group_cos = (a * d).sum(-1) / (a.norm(dim=-1) * d.norm(dim=-1))
        assert bool((group_cos >= torch.cos(theta.squeeze(-1).double()) - TOL).all())
        assert bool((group_cos >= cos.squeeze(-1).double() - TOL).all())  # cos_sim: the smallest over the groups
    assert not torch.equal(sampled, demo)
    assert torch.equal(branch["sampled_action"][1:], sampled[:-1])  # at the root: the step before
    assert torch.equal(branch["demo_action"], demo)


def test_drawn_branches_are_each_branch_drawn_alone():
    """draw_branches: N branches from one restored seed state, each with its own generator's numbers."""
    env = _env()
    q = env.base_env.rollout(3, lambda td: td.set("action", torch.full((6,), 0.3)))[-1]["next", "sim_state"]
    demo = torch.rand(5, 6, generator=torch.Generator().manual_seed(2)) - 0.5
    tau = torch.linspace(0.2, 0.6, 5, dtype=torch.float64)
    cone = env.transform[-1]
    cone.draw_branches(demo, tau, [torch.Generator().manual_seed(10 + b) for b in range(3)])
    first = None
    for b in range(3):
        start = env.reset(TensorDict({"sim_state": q}, []), set_state=True)
        branch = env.rollout(5, Replay(demo, tau), tensordict=start, auto_reset=False, break_when_any_done=False)
        expected, cos = cone_perturb(demo, TemporalVariance()(tau), torch.Generator().manual_seed(10 + b), dims=GROUPS)
        assert torch.equal(branch["next", "sampled_action"], expected)
        assert torch.equal(branch["next", "cos_sim"].squeeze(-1), cos)
        first = branch if first is None else first
        assert torch.equal(branch[0]["observation"], first[0]["observation"])  # every branch starts at Q_i
    assert cone._plan is None  # spent: step-by-step draws again
    cone.draw_branches(demo, tau, [torch.Generator()])
    with pytest.raises(RuntimeError, match="step 0 of drawn branch 0 was drawn for demo action"):
        env.rollout(1, Replay(demo.flip(0), tau))


def test_forward_on_stored_data():
    cone = TemporalVariantActions(generator=torch.Generator().manual_seed(0))
    td = TensorDict({"demo_action": torch.full((2, 4, 3), 0.3), "tau": torch.rand(2, 4, 1)}, [2, 4])
    out = cone(td)
    assert out["action"].shape == (2, 4, 3) and out["theta"].shape == out["cos_sim"].shape == (2, 4, 1)
    torch.testing.assert_close(out["theta"], TemporalVariance()(td["tau"]))
    assert bool((out["cos_sim"] >= torch.cos(out["theta"]) - TOL).all())


def test_restore_state_through_the_transformed_env():
    env = TransformedEnv(make_env("lap_joint", camera=False, horizon=40), RestoreState())
    rollout = env.rollout(4, lambda td: td.set("action", torch.full((6,), -0.2)))
    restored = env.reset(TensorDict({"sim_state": rollout[2]["sim_state"]}, []), set_state=True)
    assert torch.equal(restored["observation"], rollout[2]["observation"])
    with pytest.raises(KeyError, match="emits no 'blob' to restore"):
        TransformedEnv(make_env("lap_joint", camera=False), RestoreState("blob")).full_state_spec  # noqa: B018
