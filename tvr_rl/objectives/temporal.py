"""The hybrid temporal-enforcement / reconstruction loss of Section III-B as a TorchRL ``LossModule``."""

from __future__ import annotations

import functools
import operator
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torchrl.objectives import LossModule

from tvr_rl.models.assembly import TemporalVariantModel


class TemporalVariantLoss(LossModule):
    """:math:`l = l^{recon} + \\lambda \\cdot l^{temporal}` over pairs :math:`(s_t, s_{t+1})` (Section III-B, Eq. (3)-(8)).

    .. math::

        \\hat h(s_{t+1}) &= \\mathbf{E^s}(s_t) + \\mathbf{\\bar E^d}(s_t)                                  \\quad (3) \\\\
        l^{temporal} &= \\mathrm{MSE}[\\hat h(s_{t+1}), \\mathbf{E^s}(s_{t+1})]                            \\quad (4) \\\\
        l^{recon} &= \\mathrm{MSE}[\\mathbf{D^s}(\\mathbf{E^s}(s_t)), s_t]
                     + \\mathrm{MSE}[\\mathbf{D^s}(\\hat h(s_{t+1})), s_{t+1}]                           \\quad (5)-(7) \\\\
        l &= l^{recon} + \\lambda \\cdot l^{temporal}                                                    \\quad (8)

    The reconstruction MSE is over the normalised static modalities (pixels / 255, ``clamp(depth / depth_scale,
    0, 1)``, at the model's ``image_size``), averaged over every channel of every pixel, so with ``"rgbd"`` the
    RGB channels weigh 3 to depth's 1, as one 4-channel image.

    Args:
        model: a :class:`~tvr_rl.models.TemporalVariantModel` (or the ``TensorDictModule`` wrapping one).
        lambda_temporal: :math:`\\lambda` (10 in the paper).

    Input TensorDict (batch ``[B]`` or any batch shape): the static keys of the model's ``modalities``,
    ``force_torque``, ``velocity`` for :math:`s_t`, and ``("next", <static key>)`` for :math:`s_{t+1}`. Key
    names can be changed with :meth:`set_keys` (``pixels``, ``depth``, ``pose``, ``force_torque``, ``velocity``).

    Returns:
        A TensorDict of scalars, in TorchRL's convention: every ``loss_*`` entry is a weighted term with gradients
        and their sum is the total :math:`l` (Eq. (8); :func:`total_loss`, or any TorchRL trainer's sum):

        * ``loss_recon``: :math:`l^{recon}`;
        * ``loss_temporal``: :math:`\\lambda \\cdot l^{temporal}`;
        * ``recon_mse``, ``temporal_mse``: :math:`l^{recon}` and the unweighted :math:`l^{temporal}`, detached,
          for logging.

    Examples:
        >>> from tvr_rl.models import TemporalVariantModel
        >>> loss_fn = TemporalVariantLoss(TemporalVariantModel("rgb", image_size=64))
        >>> s = {"pixels": torch.zeros(8, 64, 64, 3, dtype=torch.uint8)}
        >>> td = TensorDict({**s, "force_torque": torch.zeros(8, 32, 6), "velocity": torch.zeros(8, 6),
        ...                  "next": s}, batch_size=[8])
        >>> out = loss_fn(td)
        >>> total_loss(out).backward()
        >>> sorted(out.keys())
        ['loss_recon', 'loss_temporal', 'recon_mse', 'temporal_mse']
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable TensorDict keys; ``("next", key)`` is read for :math:`s_{t+1}`.

        Attributes:
            pixels: RGB image ``[..., H, W, 3]`` uint8.
            depth: depth map ``[..., H, W, 1]`` float32, metres.
            pose: the object's pose ``[..., 6]`` (modalities ``"rgbd+pose"``).
            force_torque: F/T window ``[..., 32, 6]``, newest last.
            velocity: end-effector velocity ``[..., 6]``.
        """

        pixels: NestedKey = "pixels"
        depth: NestedKey = "depth"
        pose: NestedKey = "pose"
        force_torque: NestedKey = "force_torque"
        velocity: NestedKey = "velocity"

    default_keys = _AcceptedKeys
    out_keys = ["loss_recon", "loss_temporal", "recon_mse", "temporal_mse"]

    def __init__(self, model: TemporalVariantModel | TensorDictModule, lambda_temporal: float = 10.0) -> None:
        super().__init__()
        if isinstance(model, TensorDictModule):
            model = model.module
        if not isinstance(model, TemporalVariantModel):
            raise TypeError(
                f"model must be a TemporalVariantModel (or a TensorDictModule wrapping one), got {type(model).__name__}"
            )
        if lambda_temporal < 0:
            raise ValueError(f"lambda_temporal must be >= 0 (the paper uses 10), got {lambda_temporal}")
        self.model = model
        self.register_buffer("lambda_temporal", torch.tensor(float(lambda_temporal)))
        self._set_in_keys()

    @property
    def functional(self) -> bool:
        # Plain parameters updated by one optimizer: no target networks, no vmap over parameter copies.
        return False

    def _set_in_keys(self) -> None:
        static = [getattr(self.tensor_keys, key) for key in self.model.static_keys]
        dynamic = [self.tensor_keys.force_torque, self.tensor_keys.velocity]
        self.in_keys = [*static, *dynamic, *(_next(key) for key in static)]

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        self._set_in_keys()  # no value estimator here; only the in_keys follow set_keys

    def _read_static(self, td: TensorDictBase, next_step: bool) -> dict[str, torch.Tensor]:
        out = {}
        for key in self.model.static_keys:
            td_key = getattr(self.tensor_keys, key)
            td_key = _next(td_key) if next_step else td_key
            value = td.get(td_key, None)
            if value is None:
                raise KeyError(
                    f"TemporalVariantLoss needs {td_key!r} (modalities={self.model.config['modalities']!r}); "
                    f"the TensorDict holds {sorted(map(str, td.keys(True, True)))}. "
                    "Rename with loss.set_keys(...) or build the model with modalities matching the data"
                )
            out[key] = value
        return out

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        model = self.model
        enc = model.static_encoder
        x_t, batch_shape = enc.preprocess(**self._read_static(tensordict, next_step=False))
        x_next, _ = enc.preprocess(**self._read_static(tensordict, next_step=True))
        n = next(iter(x_t.values())).shape[0]

        # E^s on s_t and s_{t+1} in one pass (no batch statistics anywhere, so this equals two passes).
        h = enc.encode({key: torch.cat([x_t[key], x_next[key]]) for key in model.static_keys})
        h_t, h_next = h[:n], h[n:]
        force_torque = tensordict.get(self.tensor_keys.force_torque)
        velocity = tensordict.get(self.tensor_keys.velocity)
        delta = model.dynamic_encoder(force_torque, velocity).reshape(n, -1)  # \bar E^d(s_t), unit norm

        h_hat = h_t + delta  # Eq. (3)
        loss_temporal = (h_hat - h_next).pow(2).mean()  # Eq. (4)

        recon = model.static_decoder(torch.cat([h_t, h_hat]))  # D^s(E^s(s_t)) and D^s(\hat h(s_{t+1}))
        sq_t = sq_next = 0.0
        numel = 0
        for key in model.image_keys:  # a pose is encoded, not reconstructed
            sq_t = sq_t + (recon[key][:n] - x_t[key]).pow(2).sum()  # Eq. (6)
            sq_next = sq_next + (recon[key][n:] - x_next[key]).pow(2).sum()  # Eq. (7)
            numel += x_t[key].numel()
        loss_recon = (sq_t + sq_next) / numel  # Eq. (5)

        del batch_shape
        return TensorDict(
            {
                "loss_recon": loss_recon,
                "loss_temporal": self.lambda_temporal * loss_temporal,  # Eq. (8) is their sum
                "recon_mse": loss_recon.detach(),
                "temporal_mse": loss_temporal.detach(),
            },
            batch_size=[],
        )


def total_loss(losses: TensorDictBase) -> torch.Tensor:
    """The sum of the ``loss_*`` entries of a loss module's output (the total to backpropagate), in their order.

    For :class:`TemporalVariantLoss` this is ``loss_recon + lambda * l_temporal``, Eq. (8), computed as before
    the terms were returned separately (same value, same gradients).

    Raises:
        ValueError: when ``losses`` has no ``loss_*`` entry.
    """
    terms = [value for key, value in losses.items() if isinstance(key, str) and key.startswith("loss_")]
    if not terms:
        raise ValueError(f"no 'loss_*' entry to sum; got keys {sorted(map(str, losses.keys()))}")
    return functools.reduce(operator.add, terms)


def _next(key: NestedKey) -> tuple[str, ...]:
    return ("next", *key) if isinstance(key, tuple) else ("next", key)
