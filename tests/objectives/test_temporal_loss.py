"""The hybrid loss of Section III-B, Eq. (3)-(8), as a TorchRL LossModule."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.objectives import LossModule

from tvr_rl.models import TemporalVariantModel, make_representation_module
from tvr_rl.objectives import TemporalVariantLoss, total_loss
from tvr_rl.training.synthetic import square_episode

torch.set_num_threads(1)


def _pairs(n_episodes: int = 2, length: int = 8, size: int = 64) -> TensorDict:
    return torch.cat([square_episode(length, size, speed=1.0, seed=i) for i in range(n_episodes)])


def test_returns_weighted_loss_terms_and_diagnostics_and_backprops_into_every_part() -> None:
    torch.manual_seed(0)
    model = TemporalVariantModel("rgbd", image_size=64)
    loss_fn = TemporalVariantLoss(model)
    assert isinstance(loss_fn, LossModule)
    out = loss_fn(_pairs())
    assert set(out.keys()) == set(loss_fn.out_keys) == {"loss_recon", "loss_temporal", "recon_mse", "temporal_mse"}
    assert all(out[key].shape == () for key in out.keys())
    # TorchRL's idiom: every loss_* term carries gradients; the diagnostics do not.
    assert out["loss_recon"].requires_grad and out["loss_temporal"].requires_grad
    assert not out["recon_mse"].requires_grad and not out["temporal_mse"].requires_grad
    total_loss(out).backward()
    for part in (model.static_encoder, model.dynamic_encoder, model.static_decoder):
        grads = [p.grad for p in part.parameters()]
        assert all(g is not None for g in grads)
        assert any(g.abs().sum() > 0 for g in grads)


def test_matches_the_paper_equations() -> None:
    torch.manual_seed(0)
    model = TemporalVariantModel("rgb", image_size=64)
    td = _pairs(1, 4)
    out = TemporalVariantLoss(model, lambda_temporal=10.0)(td)
    with torch.no_grad():
        h_t = model.embed(pixels=td["pixels"])
        h_next = model.embed(pixels=td["next", "pixels"])
        h_hat = h_t + model.dynamic_encoder(td["force_torque"], td["velocity"])  # Eq. (3)
        temporal = torch.mean((h_hat - h_next) ** 2)  # Eq. (4)
        target_t = td["pixels"].float().movedim(-1, 1) / 255
        target_next = td["next", "pixels"].float().movedim(-1, 1) / 255
        decoder = model.static_decoder  # unclamped, as the loss sees it
        recon = torch.mean((decoder(h_t)["pixels"] - target_t) ** 2) + torch.mean(
            (decoder(h_hat)["pixels"] - target_next) ** 2
        )  # Eq. (5)-(7)
    torch.testing.assert_close(out["temporal_mse"], temporal)
    torch.testing.assert_close(out["recon_mse"], recon)
    torch.testing.assert_close(out["loss_recon"], recon)
    torch.testing.assert_close(out["loss_temporal"], 10.0 * temporal)
    torch.testing.assert_close(total_loss(out), recon + 10.0 * temporal)  # Eq. (8)


def test_loss_terms_sum_to_the_total_as_torchrl_sums_them() -> None:
    """TorchRL's trainers sum every key starting with "loss": that must be the total, counted once, bitwise the
    total Eq. (8) was computed as before the terms were split (l_recon + lambda * l_temporal)."""
    torch.manual_seed(0)
    out = TemporalVariantLoss(TemporalVariantModel("rgb", image_size=64), lambda_temporal=10.0)(_pairs(1, 4))
    torchrl_sum = sum(value for key, value in out.items() if key.startswith("loss"))
    assert torch.equal(torchrl_sum, total_loss(out))
    assert torch.equal(total_loss(out), out["recon_mse"] + torch.tensor(10.0) * out["temporal_mse"])
    with pytest.raises(ValueError, match="no 'loss_\\*' entry"):
        total_loss(out.select("recon_mse"))


def test_lambda_zero_is_reconstruction_only() -> None:
    out = TemporalVariantLoss(TemporalVariantModel("depth", image_size=64), lambda_temporal=0.0)(_pairs(1, 4))
    torch.testing.assert_close(total_loss(out), out["loss_recon"])
    assert out["loss_temporal"] == 0 and out["temporal_mse"] > 0


def test_accepts_the_tensordict_module_and_set_keys() -> None:
    model = TemporalVariantModel("rgb", image_size=64)
    loss_fn = TemporalVariantLoss(make_representation_module(model))
    assert loss_fn.model is model
    assert loss_fn.in_keys == ["pixels", "force_torque", "velocity", ("next", "pixels")]
    loss_fn.set_keys(pixels="rgb")
    assert loss_fn.in_keys == ["rgb", "force_torque", "velocity", ("next", "rgb")]
    td = _pairs(1, 4)
    td.rename_key_("pixels", "rgb")
    td.rename_key_(("next", "pixels"), ("next", "rgb"))
    assert torch.isfinite(total_loss(loss_fn(td)))


def test_missing_key_error_names_the_key() -> None:
    td = _pairs(1, 4).exclude(("next", "depth"))
    with pytest.raises(KeyError, match="next"):
        TemporalVariantLoss(TemporalVariantModel("rgbd", image_size=64))(td)


def test_loss_decreases_over_50_steps() -> None:
    torch.manual_seed(0)
    model = TemporalVariantModel("rgbd", image_size=64)
    loss_fn = TemporalVariantLoss(model)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    data = _pairs(4, 8)
    g = torch.Generator().manual_seed(0)
    history = []
    for _ in range(50):
        batch = data[torch.randint(0, data.shape[0], (8,), generator=g)]
        loss = total_loss(loss_fn(batch))
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        history.append(loss.item())
    first, last = sum(history[:5]) / 5, sum(history[-5:]) / 5
    assert last < 0.5 * first, history
