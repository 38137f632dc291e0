"""Representation models of Section III-B: static encoder, dynamic encoder, static decoder, assembled.

``TemporalVariantModel`` holds :math:`\\mathbf{E^s}`, :math:`\\mathbf{\\bar E^d}` and :math:`\\mathbf{D^s}`;
``make_representation_module`` / ``make_embedding_module`` wrap it as ``TensorDictModule``s.
"""

from __future__ import annotations

from tvr_rl.models.assembly import (
    DYNAMIC_KEYS,
    TemporalVariantModel,
    make_embedding_module,
    make_novelty_module,
    make_representation_module,
)
from tvr_rl.models.decoder import StaticDecoder
from tvr_rl.models.encoders import (
    MODALITIES,
    CausalConv1d,
    DynamicEncoder,
    StaticEncoder,
    normalize_force_torque,
    preprocess_static,
    static_keys,
)

__all__ = [
    "DYNAMIC_KEYS",
    "MODALITIES",
    "CausalConv1d",
    "DynamicEncoder",
    "StaticDecoder",
    "StaticEncoder",
    "TemporalVariantModel",
    "make_embedding_module",
    "make_novelty_module",
    "make_representation_module",
    "normalize_force_torque",
    "preprocess_static",
    "static_keys",
]
