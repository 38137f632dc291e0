"""VIP's objective (Ma et al., ICLR 2023) as a TorchRL LossModule, and its batches sampled from demos."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.objectives import LossModule

from tvr_rl.demos.storage import load_demos
from tvr_rl.evaluation.metrics import demo_observations
from tvr_rl.models import TemporalVariantModel, make_representation_module
from tvr_rl.objectives import total_loss
from tvr_rl.objectives.vip import EPSILON, VIPLoss, vip_batch
from tvr_rl.training.synthetic import square_episode

torch.set_num_threads(1)

KEYS = ("pixels", "depth")


def _demos(n: int = 2, length: int = 8) -> list[TensorDict]:
    return [square_episode(length, 64, speed=1.0, seed=i) for i in range(n)]


def _embed(model: TemporalVariantModel, batch: TensorDict, group: str) -> torch.Tensor:
    td = batch if group == "current" else batch[group]
    return model.embed(**{key: td[key] for key in model.static_keys})


def _authors_loss(embeddings: dict[str, torch.Tensor], reward: torch.Tensor, gamma: float) -> dict[str, torch.Tensor]:
    """vip/trainer.py's Trainer.update, line for line (V = sim = -||.||_2, torch.log(eps + mean(exp(.))))."""
    e0, es0, es1, eg = (embeddings[group] for group in ("initial", "current", "next", "goal"))
    v_0 = -torch.linalg.norm(e0 - eg, dim=-1)
    v_s = -torch.linalg.norm(es0 - eg, dim=-1)
    v_s_next = -torch.linalg.norm(es1 - eg, dim=-1)
    initial = (1 - gamma) * -v_0.mean()
    lme = torch.log(EPSILON + torch.mean(torch.exp(-(reward + gamma * v_s_next - v_s))))
    return {"initial": initial, "lme": lme, "v_0": v_0, "v_s": v_s, "v_s_next": v_s_next}


def test_is_a_loss_module_with_one_loss_term_and_detached_diagnostics() -> None:
    torch.manual_seed(0)
    model = TemporalVariantModel("rgbd", image_size=64)
    loss_fn = VIPLoss(make_representation_module(model))
    assert isinstance(loss_fn, LossModule) and loss_fn.model is model
    out = loss_fn(vip_batch(_demos(), 6, torch.Generator().manual_seed(0)))
    assert set(out.keys()) == set(loss_fn.out_keys)
    assert all(out[key].shape == () for key in out.keys())
    assert [key for key in out.keys() if key.startswith("loss")] == ["loss_vip"]
    assert out["loss_vip"].requires_grad
    assert not any(out[key].requires_grad for key in out.keys() if key != "loss_vip")
    assert torch.equal(total_loss(out), out["loss_vip"])
    assert loss_fn.in_keys == [
        ("initial", "pixels"),
        ("initial", "depth"),
        "pixels",
        "depth",
        ("next", "pixels"),
        ("next", "depth"),
        ("goal", "pixels"),
        ("goal", "depth"),
    ]


def test_terms_match_the_authors_formula_by_hand() -> None:
    torch.manual_seed(0)
    model = TemporalVariantModel("rgbd", image_size=64, latent_dim=16)
    batch = vip_batch(_demos(), 5, torch.Generator().manual_seed(1))
    batch["reward"] = torch.tensor([-1.0, 0.0, -1.0, -1.0, 0.0])  # any given reward is used as is
    out = VIPLoss(model, gamma=0.9)(batch)
    with torch.no_grad():
        emb = {group: _embed(model, batch, group) for group in ("initial", "current", "next", "goal")}
        ref = _authors_loss(emb, batch["reward"], gamma=0.9)
        l1 = torch.cat(list(emb.values())).norm(p=1, dim=-1).mean()
        l2 = torch.cat(list(emb.values())).norm(dim=-1).mean()
    torch.testing.assert_close(out["vip_initial"], ref["initial"])
    torch.testing.assert_close(out["vip_log_mean_exp"], ref["lme"])
    torch.testing.assert_close(out["loss_vip"], ref["initial"] + ref["lme"])
    torch.testing.assert_close(out["v_initial"], ref["v_0"].mean())
    torch.testing.assert_close(out["v_current"], ref["v_s"].mean())
    torch.testing.assert_close(out["v_next"], ref["v_s_next"].mean())
    torch.testing.assert_close(out["vip_td"], (batch["reward"] + 0.9 * ref["v_s_next"] - ref["v_s"]).mean())
    torch.testing.assert_close(out["embedding_l1"], l1)
    torch.testing.assert_close(out["embedding_l2"], l2)
    assert out["vip_negatives"] == 0

    # The authors' penalties: full_loss = l2weight * l2loss + l1weight * l1loss + V_loss, over all 4B embeddings.
    weighted = VIPLoss(model, gamma=0.9, l1_weight=0.01, l2_weight=0.1)(batch)
    torch.testing.assert_close(weighted["loss_vip"], 0.1 * l2 + 0.01 * l1 + ref["initial"] + ref["lme"])


def test_negatives_are_the_authors_shuffled_pairs_with_reward_minus_one() -> None:
    torch.manual_seed(0)
    model = TemporalVariantModel("rgb", image_size=64, latent_dim=16)
    batch = vip_batch(_demos(), 6, torch.Generator().manual_seed(2))
    torch.manual_seed(7)
    out = VIPLoss(model, gamma=0.98, num_negatives=2)(batch)
    torch.manual_seed(7)
    with torch.no_grad():
        es0, es1, eg = (_embed(model, batch, group) for group in ("current", "next", "goal"))
        v_neg, v_next_neg = [], []
        for _ in range(2):
            perm = torch.randperm(6)
            v_neg.append(-torch.linalg.norm(es0[perm] - eg, dim=-1))
            v_next_neg.append(-torch.linalg.norm(es1[perm] - eg, dim=-1))
        r_neg = -torch.ones(12)
        neg = torch.log(EPSILON + torch.mean(torch.exp(-(r_neg + 0.98 * torch.cat(v_next_neg) - torch.cat(v_neg)))))
    torch.testing.assert_close(out["vip_negatives"], neg)
    torch.testing.assert_close(out["loss_vip"], out["vip_initial"] + out["vip_log_mean_exp"] + neg)


def test_default_reward_is_minus_one_and_zero_where_the_current_frame_is_the_goal() -> None:
    torch.manual_seed(0)
    model = TemporalVariantModel("rgb", image_size=64, latent_dim=16)
    batch = vip_batch(_demos(), 4, torch.Generator().manual_seed(3)).exclude("reward")
    batch["pixels"][2] = batch["goal", "pixels"][2]  # sample 2 is at its goal
    out = VIPLoss(model)(batch)
    with torch.no_grad():
        emb = {group: _embed(model, batch, group) for group in ("initial", "current", "next", "goal")}
        ref = _authors_loss(emb, torch.tensor([-1.0, -1.0, 0.0, -1.0]), gamma=0.98)
    torch.testing.assert_close(out["vip_log_mean_exp"], ref["lme"])
    batch["reward"] = torch.tensor([-1.0, -1.0, 0.0, -1.0]).unsqueeze(-1)  # [B, 1] is read too
    torch.testing.assert_close(VIPLoss(model)(batch)["loss_vip"], out["loss_vip"])


def test_gradient_reaches_the_static_encoder_only() -> None:
    torch.manual_seed(0)
    model = TemporalVariantModel("rgbd", image_size=64, latent_dim=16)
    total_loss(VIPLoss(model, num_negatives=1, l1_weight=0.1)(vip_batch(_demos(), 6))).backward()
    grads = [p.grad for p in model.static_encoder.parameters()]
    assert all(g is not None for g in grads) and any(g.abs().sum() > 0 for g in grads)
    for part in (model.static_decoder, model.dynamic_encoder):
        assert all(p.grad is None for p in part.parameters())


def test_vip_batch_on_recorded_lap_joint_demos(lap_joint_demos) -> None:
    demos = [*load_demos(lap_joint_demos["expert"]), *load_demos(lap_joint_demos["failing"])]
    observations = [demo_observations(demo, KEYS) for demo in demos]  # [T + 1] each
    batch = vip_batch(demos, 16, torch.Generator().manual_seed(0), keys=KEYS)
    assert batch.batch_size == torch.Size([16])
    for td in (batch, batch["next"], batch["initial"], batch["goal"]):
        assert td["pixels"].shape == (16, 64, 64, 3) and td["pixels"].dtype == torch.uint8
        assert td["depth"].shape == (16, 64, 64, 1) and td["depth"].dtype == torch.float32
    assert torch.equal(batch["reward"], -torch.ones(16))
    s, t, g = batch["initial_index"], batch["current_index"], batch["goal_index"]
    last = torch.tensor([demos[d].shape[0] for d in batch["demo_index"].tolist()])
    assert bool(((0 <= s) & (s <= t) & (t < g) & (g <= last)).all())
    for b, d in enumerate(batch["demo_index"].tolist()):  # VIP's sub-trajectory: frames s, t, t+1, g of demo d
        for group, index in (("initial", s[b]), ("current", t[b]), ("next", t[b] + 1), ("goal", g[b])):
            td = batch if group == "current" else batch[group]
            for key in KEYS:
                assert torch.equal(td[key][b], observations[d][key][index]), (group, key, b)

    whole = vip_batch(demos, 16, torch.Generator().manual_seed(0), keys=KEYS, sub_trajectories=False)
    for b, d in enumerate(whole["demo_index"].tolist()):  # o_0, o_g: the demo's first and last observations
        for key in KEYS:
            assert torch.equal(whole["initial", key][b], demos[d][key][0])
            assert torch.equal(whole["goal", key][b], demos[d]["next", key][-1])
            assert torch.equal(whole[key][b], observations[d][key][whole["current_index"][b]])
    whole_last = torch.tensor([demos[d].shape[0] for d in whole["demo_index"].tolist()])
    assert bool((whole["initial_index"] == 0).all()) and torch.equal(whole["goal_index"], whole_last)
    assert set(whole["demo_index"].tolist()) == {0, 1}

    again = vip_batch(demos, 16, torch.Generator().manual_seed(0), keys=KEYS)
    assert (again == batch).all()
    other = vip_batch(demos, 16, torch.Generator().manual_seed(1), keys=KEYS)
    assert not torch.equal(other["current_index"], batch["current_index"])
    assert set(vip_batch(demos, 2).keys()) >= {"pixels", "depth", "pose"}  # the default keys: every static one held
    loss = total_loss(VIPLoss(TemporalVariantModel("rgbd", image_size=64, latent_dim=16))(batch))
    assert torch.isfinite(loss)


def test_a_few_adam_steps_reduce_the_loss_on_a_fixed_batch() -> None:
    torch.manual_seed(0)
    model = TemporalVariantModel("rgb", image_size=64, latent_dim=16)
    loss_fn = VIPLoss(model)
    batch = vip_batch(_demos(2, 8), 16, torch.Generator().manual_seed(0))
    optimizer = torch.optim.Adam(model.static_encoder.parameters(), lr=1e-3)
    history = []
    for _ in range(15):
        loss = total_loss(loss_fn(batch))
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        history.append(loss.item())
    assert history[-1] < history[0] - 0.3, history  # from the collapsed 1.0 (phi constant) well down


def test_set_keys_renames_the_groups_and_the_modalities() -> None:
    model = TemporalVariantModel("rgb", image_size=64, latent_dim=16)
    batch = vip_batch(_demos(), 4, torch.Generator().manual_seed(0), keys=("pixels",))
    reference = VIPLoss(model)(batch)
    loss_fn = VIPLoss(model)
    loss_fn.set_keys(pixels="rgb", initial="start", goal="end", reward="r")
    assert loss_fn.in_keys == [("start", "rgb"), "rgb", ("next", "rgb"), ("end", "rgb")]
    renamed = TensorDict(
        {
            "rgb": batch["pixels"],
            "next": {"rgb": batch["next", "pixels"]},
            "start": {"rgb": batch["initial", "pixels"]},
            "end": {"rgb": batch["goal", "pixels"]},
            "r": batch["reward"],
        },
        batch_size=[4],
    )
    torch.testing.assert_close(loss_fn(renamed)["loss_vip"], reference["loss_vip"])


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"gamma": 1.0}, "gamma must be in \\[0, 1\\).*got 1.0"),
        ({"gamma": -0.1}, "gamma must be in .*got -0.1"),
        ({"num_negatives": -1}, "num_negatives must be an int >= 0.*got -1"),
        ({"num_negatives": 1.5}, "num_negatives .*got 1.5"),
        ({"l1_weight": -1.0}, "l1_weight must be >= 0.*got -1.0"),
        ({"l2_weight": float("nan")}, "l2_weight must be >= 0.*got nan"),
    ],
)
def test_bad_options_are_one_line_errors(options: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match) as err:
        VIPLoss(TemporalVariantModel("rgb", image_size=64, latent_dim=16), **options)
    assert "\n" not in str(err.value)


def test_bad_inputs_are_one_line_errors() -> None:
    model = TemporalVariantModel("rgbd", image_size=64, latent_dim=16)
    demos = _demos()
    batch = vip_batch(demos, 4, torch.Generator().manual_seed(0))
    bad_reward = batch.exclude("reward").set("reward", torch.zeros(4, 3))
    short, stacked = demos[1][:0], torch.stack([demos[0][:4], demos[1][:4]])
    no_next_depth = demos[1].exclude(("next", "depth"))
    cases = [
        (TypeError, "TemporalVariantModel.*got Linear", lambda: VIPLoss(torch.nn.Linear(2, 2))),
        (KeyError, "VIPLoss needs .*goal.*depth.*modalities", lambda: VIPLoss(model)(batch.exclude(("goal", "depth")))),
        (ValueError, "one value per sample \\(4\\), got shape \\(4, 3\\)", lambda: VIPLoss(model)(bad_reward)),
        (ValueError, "at least one demo, got none", lambda: vip_batch([], 4)),
        (ValueError, "batch_size must be an int >= 1, got 0", lambda: vip_batch(demos, 0)),
        (ValueError, "batch_size must be an int >= 1, got 2.0", lambda: vip_batch(demos, 2.0)),
        (ValueError, "demo 1 has 1 observation \\(T=0\\).*>= 2", lambda: vip_batch([demos[0], short], 4)),
        (
            ValueError,
            "demo 0 must be a TensorDict of batch size \\[T\\], got \\(2, 4\\)",
            lambda: vip_batch([stacked], 4),
        ),
        (KeyError, "demo 1 lacks .*next.*depth", lambda: vip_batch([demos[0], no_next_depth], 4)),
        (KeyError, "demo 0 lacks .*pose", lambda: vip_batch(demos, 4, keys=("pixels", "pose"))),
        (ValueError, "demo 0 holds no static key", lambda: vip_batch([demos[0].select("velocity")], 4)),
        (ValueError, "demo 1's 'pixels' is \\(32, 32, 3\\)", lambda: vip_batch([demos[0], square_episode(4, 32)], 4)),
        (TypeError, "generator must be a torch.Generator or None, got int", lambda: vip_batch(demos, 4, 0)),
    ]
    for error, match, call in cases:
        with pytest.raises(error, match=match) as err:
            call()
        assert "\n" not in str(err.value), str(err.value)
