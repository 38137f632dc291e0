"""The hybrid loss of Section III-B, Eq. (3)-(8), as a TorchRL LossModule."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.objectives import LossModule

from tvr_rl.models import TemporalVariantModel, make_representation_module
from tvr_rl.objectives import TemporalVariantLoss
from tvr_rl.training.synthetic import square_episode

torch.set_num_threads(1)


def _pairs(n_episodes: int = 2, length: int = 8, size: int = 64) -> TensorDict:
    return torch.cat([square_episode(length, size, speed=1.0, seed=i) for i in range(n_episodes)])


def test_returns_three_terms_and_backprops_into_every_part() -> None:
    torch.manual_seed(0)
    model = TemporalVariantModel("rgbd", image_size=64)
    loss_fn = TemporalVariantLoss(model)
    assert isinstance(loss_fn, LossModule)
    out = loss_fn(_pairs())
    assert set(out.keys()) == {"loss", "loss_recon", "loss_temporal"}
    assert all(out[key].shape == () for key in out.keys())
    out["loss"].backward()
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
    torch.testing.assert_close(out["loss_temporal"], temporal)
    torch.testing.assert_close(out["loss_recon"], recon)
    torch.testing.assert_close(out["loss"], recon + 10.0 * temporal)  # Eq. (8)


def test_lambda_zero_is_reconstruction_only() -> None:
    out = TemporalVariantLoss(TemporalVariantModel("depth", image_size=64), lambda_temporal=0.0)(_pairs(1, 4))
    torch.testing.assert_close(out["loss"], out["loss_recon"])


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
    assert torch.isfinite(loss_fn(td)["loss"])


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
        loss = loss_fn(batch)["loss"]
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        history.append(loss.item())
    first, last = sum(history[:5]) / 5, sum(history[-5:]) / 5
    assert last < 0.5 * first, history
