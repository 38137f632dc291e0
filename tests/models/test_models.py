"""Shapes, input conventions and causality of the Section III-B models."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from tvr_rl.models import (
    CausalConv1d,
    DynamicEncoder,
    StaticDecoder,
    StaticEncoder,
    TemporalVariantModel,
    make_embedding_module,
    make_representation_module,
)

torch.set_num_threads(1)


def _obs(batch: tuple[int, ...], size: int) -> TensorDict:
    g = torch.Generator().manual_seed(0)
    return TensorDict(
        {
            "pixels": torch.randint(0, 256, (*batch, size, size, 3), dtype=torch.uint8, generator=g),
            "depth": 3.0 * torch.rand(*batch, size, size, 1, generator=g),
            "force_torque": 200.0 * torch.randn(*batch, 32, 6, generator=g),
            "velocity": torch.randn(*batch, 6, generator=g),
        },
        batch_size=batch,
    )


@pytest.mark.parametrize("size", [64, 128, 256])
def test_representation_module_shapes(size: int) -> None:
    module = make_representation_module(TemporalVariantModel("rgbd", image_size=size))
    with torch.no_grad():
        out = module(_obs((2, 1), size))
    assert out["embedding"].shape == (2, 1, 64)
    assert out["delta_embedding"].shape == (2, 1, 64)
    assert out["recon_pixels"].shape == (2, 1, size, size, 3)
    assert out["recon_depth"].shape == (2, 1, size, size, 1)
    assert 0.0 <= float(out["recon_pixels"].min()) and float(out["recon_pixels"].max()) <= 1.0
    torch.testing.assert_close(out["delta_embedding"].norm(dim=-1), torch.ones(2, 1))


@pytest.mark.parametrize("size", [64, 96, 128, 256])
def test_static_encoder_takes_any_input_size(size: int) -> None:
    enc = StaticEncoder("rgbd", image_size=64)
    obs = _obs((3,), size)
    assert enc(pixels=obs["pixels"], depth=obs["depth"]).shape == (3, 64)


def test_modalities_select_keys() -> None:
    rgb = TemporalVariantModel("rgb", image_size=64)
    depth = TemporalVariantModel("depth", image_size=64)
    assert make_representation_module(rgb).in_keys == ["pixels", "force_torque", "velocity"]
    assert make_representation_module(depth).out_keys == ["embedding", "delta_embedding", "recon_depth"]
    emb = make_embedding_module(depth)
    assert emb.in_keys == ["depth"] and emb.out_keys == ["embedding"]
    out = emb(_obs((4,), 64).select("depth"))
    assert out["embedding"].shape == (4, 64)


def test_pose_modality_is_encoded_not_reconstructed() -> None:
    """``rgbd+pose`` (the paper's "images, depth maps and poses"): the pose moves the embedding, the decoder and
    the reconstruction error stay on the images."""
    model = TemporalVariantModel("rgbd+pose", image_size=64)
    module = make_representation_module(model)
    assert module.in_keys == ["pixels", "depth", "pose", "force_torque", "velocity"]
    assert module.out_keys == ["embedding", "delta_embedding", "recon_pixels", "recon_depth"]
    obs = _obs((3,), 64)
    obs["pose"] = torch.zeros(3, 6)
    moved = obs.clone()
    moved["pose"][:, 2] = 0.003  # 3 mm higher, same images
    with torch.no_grad():
        h, err = model.embed_with_recon_error(pixels=obs["pixels"], depth=obs["depth"], pose=obs["pose"])
        h2, err2 = model.embed_with_recon_error(pixels=moved["pixels"], depth=moved["depth"], pose=moved["pose"])
        out = module(obs)
    assert (h - h2).norm(dim=-1).min() > 0
    torch.testing.assert_close(out["embedding"], h)
    # the reconstruction error compares the decoded images with the images only
    with torch.no_grad():
        recon = model.static_decoder(h)
    assert sorted(recon) == ["depth", "pixels"]
    x, _ = model.static_encoder.preprocess(pixels=obs["pixels"], depth=obs["depth"], pose=obs["pose"])
    sq = sum((recon[k] - x[k]).pow(2).flatten(1).sum(1) for k in ("pixels", "depth"))
    torch.testing.assert_close(err, sq / (64 * 64 * 4))
    with pytest.raises(ValueError, match="needs 'pose'"):
        model.embed(pixels=obs["pixels"], depth=obs["depth"])
    with pytest.raises(ValueError, match=r"'pose' must be \[..., 6\]"):
        model.embed(pixels=obs["pixels"], depth=obs["depth"], pose=torch.zeros(3, 7))


def test_embedding_module_matches_full_module() -> None:
    model = TemporalVariantModel("rgbd", image_size=64)
    obs = _obs((3,), 64)
    full = make_representation_module(model)(obs.clone())
    emb = make_embedding_module(model)(obs.select("pixels", "depth"))
    torch.testing.assert_close(full["embedding"], emb["embedding"])


def test_decoder_shapes() -> None:
    out = StaticDecoder("rgbd", image_size=128)(torch.zeros(5, 64))
    assert out["pixels"].shape == (5, 3, 128, 128) and out["depth"].shape == (5, 1, 128, 128)


def test_causal_conv_output_at_t_ignores_later_inputs() -> None:
    conv = CausalConv1d(6, 8, kernel_size=3, dilation=4)
    x = torch.randn(2, 6, 32)
    t = 20
    y = x.clone()
    y[..., t + 1 :] = torch.randn(2, 6, 32 - t - 1)
    assert conv(x).shape == (2, 8, 32)
    torch.testing.assert_close(conv(x)[..., : t + 1], conv(y)[..., : t + 1], rtol=0, atol=0)
    assert not torch.allclose(conv(x)[..., t + 1 :], conv(y)[..., t + 1 :])


def test_dynamic_encoder_is_causal_over_the_window() -> None:
    enc = DynamicEncoder()
    ft = torch.randn(3, 32, 6)
    for t in (0, 10, 30):
        changed = ft.clone()
        changed[:, t + 1 :] += 100.0
        a, b = enc.features(ft), enc.features(changed)
        torch.testing.assert_close(a[..., : t + 1], b[..., : t + 1], rtol=0, atol=0)
    # The newest reading reaches the output (it is the one the encoder keeps).
    changed = ft.clone()
    changed[:, -1] += 1.0
    assert not torch.allclose(enc(ft, torch.zeros(3, 6)), enc(changed, torch.zeros(3, 6)))


def test_input_errors_name_the_fix() -> None:
    with pytest.raises(ValueError, match="modalities must be one of"):
        StaticEncoder("thermal")
    with pytest.raises(ValueError, match="image_size must be 64, 128 or 256"):
        TemporalVariantModel(image_size=100)
    with pytest.raises(ValueError, match="channels-last"):
        StaticEncoder("rgb", image_size=64)(pixels=torch.zeros(2, 3, 64, 64, dtype=torch.uint8))
    with pytest.raises(ValueError, match="needs 'depth'"):
        StaticEncoder("rgbd", image_size=64)(pixels=torch.zeros(2, 64, 64, 3, dtype=torch.uint8))
    with pytest.raises(ValueError, match="force_torque must be"):
        DynamicEncoder()(torch.zeros(2, 32, 3), torch.zeros(2, 6))


def test_model_config_rebuilds_architecture() -> None:
    model = TemporalVariantModel("rgb", latent_dim=32, image_size=64, depth_scale=3.0)
    clone = TemporalVariantModel(**model.config)
    clone.load_state_dict(model.state_dict())
    obs = _obs((2,), 64)
    torch.testing.assert_close(model.embed(pixels=obs["pixels"]), clone.embed(pixels=obs["pixels"]))
