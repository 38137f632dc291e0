"""One typed description of a reward: :class:`RewardSpec` (and :class:`ViewSpec`, one learned view).

Every option of every reward is declared here, once, with its meaning; :meth:`RewardSpec.__post_init__` validates
them, each with a one-line error. :func:`tvr_rl.rewards.make_reward_transform` builds the transform from a spec. The
SAC recipe's ``reward`` config group is this schema (``recipes/sac/reward/*.yaml``), so ``reward.demo_weight=0`` is
the usual Hydra override.

Examples:
    >>> spec = RewardSpec(kind="dense", model="docs/results/models/lap_joint_seated", demo_weight=2.0)
    >>> spec.demo_weight, spec.mode
    (2.0, 'progress')
    >>> RewardSpec(kind="distance", demo_weight=2.0)
    Traceback (most recent call last):
    ...
    ValueError: demo_weight=2.0 is an option of the learned reward (kind=dense), not of kind='distance'
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any

from tvr_rl.models.latent import DISTANCES

KINDS = ("dense", "distance", "sparse", "env")
"""``dense``: the learned reward (Eq. (1) on a trained model, with our discounts); ``distance``: -gamma ||x - x_g||
(the paper's hand-crafted baseline); ``sparse``: ``scale`` on success; ``env``: the task's own reward (the door's is
robosuite's shaped reward)."""
NOVELTIES = ("recon", "demo")
"""The novelty measure: ``recon``, the autoencoder's reconstruction error (reference ``anchors["recon_ref"]``);
``demo``, the image distance to the nearest demo frame (``anchors["demo_ref"]``)."""
DEMO_MODES = ("subtract", "scale")
"""How the near-goal demo discount applies: ``subtract``, ``p - v * clip(p_eq1, 0, 1) * n_demo``; ``scale``,
``p - max(p_eq1, 0) * (1 - exp(-v * n_demo))``."""
DEMO_MODALITIES = ("images", "pose")
"""What the near-goal demo discount compares with the demos' frames: the normalised images, or the pose (lap joint)."""
MODES = ("progress", "delta")
"""The reward of a transition: ``progress``, the value of s_{t+1} (the paper's); ``delta``, its difference
v(s_{t+1}) - v(s_t) (potential-based shaping)."""
PRECISIONS = ("float32", "bfloat16")
"""What the reward model computes in: ``float32``, or ``bfloat16`` under ``torch.autocast`` (a speed option; the
rewards move by up to ~0.02, measured on the documented lap-joint reward)."""
REDUCES = ("min", "mean")
"""How several views' progress combine: ``min`` (every view must see progress) or ``mean`` (weighted by
``weights``)."""


def _number(name: str, value: Any, *, low: float = 0.0, strict: bool = False, hint: str = "") -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        number = math.nan
    ok = math.isfinite(number) and (number > low if strict else number >= low)
    if not ok or isinstance(value, bool):
        bound = f"> {low:g}" if strict else f">= {low:g}"
        raise ValueError(f"{name}={value!r} must be a finite number {bound}{hint}")
    return number


def _choice(name: str, value: Any, choices: tuple[str, ...]) -> str:
    if value not in choices:
        raise ValueError(f"{name}={value!r} is not one of {list(choices)}")
    return value


@dataclass
class ViewSpec:
    """One learned view: a trained model and the discounts applied to its Eq. (1).

    Args:
        model: checkpoint (file or ``tvr-rl train`` folder) of the model.
        novelty_weight: w of the reconstruction-novelty discount ``p - w * max(0, ln(e / e_ref))`` (ours).
            ``None``: the measure's default where the checkpoint carries its reference (2 for ``recon``, 1 for
            ``demo``); else 0 for ``recon`` and an error for ``demo``. 0: Eq. (1) alone, the paper's reward.
        novelty: the novelty measure, :data:`NOVELTIES`.
        demo_weight: v of the near-goal demo discount (ours); 0: off.
        demo_tolerance: kappa: the demo distance is free up to ``kappa * anchors["demo_ref"]``.
        demo_mode: how the demo discount applies, :data:`DEMO_MODES`.
        demo_modality: what it compares with the demos' frames, :data:`DEMO_MODALITIES`.
    """

    model: str | None = None
    novelty_weight: float | None = None
    novelty: str = "recon"
    demo_weight: float = 0.0
    demo_tolerance: float = 1.0
    demo_mode: str = "subtract"
    demo_modality: str = "images"

    def __post_init__(self) -> None:
        if self.model is not None and not (isinstance(self.model, str) and self.model):
            raise ValueError(f"model={self.model!r} must be the path of a `tvr-rl train` checkpoint")
        if self.novelty_weight is not None:
            self.novelty_weight = _number("novelty_weight", self.novelty_weight, hint=" (0: Eq. (1) alone)")
        _choice("novelty", self.novelty, NOVELTIES)
        self.demo_weight = _number("demo_weight", self.demo_weight, hint=" (0: no near-goal demo discount)")
        self.demo_tolerance = _number("demo_tolerance", self.demo_tolerance, strict=True)
        _choice("demo_mode", self.demo_mode, DEMO_MODES)
        _choice("demo_modality", self.demo_modality, DEMO_MODALITIES)
        if self.demo_weight and self.novelty == "demo" and self.novelty_weight != 0:
            raise ValueError(
                f"demo_weight={self.demo_weight:g} goes with novelty='recon' (novelty='demo' already discounts by "
                "the demo distance everywhere); set one of them"
            )


LEARNED_FIELDS = tuple(f.name for f in fields(ViewSpec))


@dataclass
class RewardSpec(ViewSpec):
    """A reward of the comparison: its kind, and for ``dense`` the learned views, their combination, the shaping.

    Args:
        name: the reward's name in run folders and figures (``dense``, ``dense_paper``, ...).
        kind: :data:`KINDS`.
        model, novelty_weight, novelty, demo_weight, demo_tolerance, demo_mode, demo_modality: the main learned
            view (:class:`ViewSpec`), reading the env's own camera; ``kind="dense"`` only.
        views: more learned views, each a model trained on another camera's demos (ours; the env renders those
            cameras too).
        reduce: how the views' progress combine, :data:`REDUCES`.
        weights: with ``reduce="mean"``, one weight >= 0 per view, the main one first (``None``: equal).
        distance: d of Eq. (1), :data:`DISTANCES`.
        precision: :data:`PRECISIONS`.
        compile: ``torch.compile`` the reward model (ours; a speed option, off by default): compiled on the first
            batch and once more for a dynamic batch size (25-70 s each on a CPU; the SAC recipe's ``timing.json``
            records it as ``reward_compile_s``); the rewards are the uncompiled ones within float32 round-off.
        mode: :data:`MODES` (any kind but ``env``).
        scale: multiplies the reward (any kind).
        success_bonus: b added on every transition into a successful state (ours; any kind; 0: off).
        gamma: the distance baseline's scale (``None``: the task's ``distance_gamma``).
    """

    name: str = ""
    kind: str = "distance"
    views: list[ViewSpec] = field(default_factory=list)
    reduce: str = "min"
    weights: list[float] | None = None
    distance: str = "l2"
    precision: str = "float32"
    compile: bool = False
    mode: str = "progress"
    scale: float = 1.0
    success_bonus: float = 0.0
    gamma: float | None = None

    def __post_init__(self) -> None:
        _choice("kind", self.kind, KINDS)
        self.name = self.name or self.kind
        if not (isinstance(self.name, str) and self.name.replace("_", "").replace("-", "").isalnum()):
            raise ValueError(f"name={self.name!r} must be a folder name of letters, digits, '_' and '-'")
        learned = self.kind == "dense"
        if not learned:
            default = ViewSpec()
            for key in (*LEARNED_FIELDS, "views", "weights"):
                value = getattr(self, key)
                if value != getattr(default, key, None) and value != []:
                    raise ValueError(
                        f"{key}={value!r} is an option of the learned reward (kind=dense), not of kind={self.kind!r}"
                    )
            if self.reduce != "min" or self.distance != "l2" or self.precision != "float32" or self.compile:
                raise ValueError(
                    f"reduce, distance, precision and compile are options of kind=dense, not of {self.kind!r}"
                )
        elif not self.model:
            raise ValueError(
                "kind=dense needs model=<checkpoint of `tvr-rl train`>, e.g. model=docs/results/models/lap_joint_seated"
            )
        super().__post_init__()
        self.views = [v if isinstance(v, ViewSpec) else ViewSpec(**dict(v)) for v in self.views]
        for view in self.views:
            if not view.model:
                raise ValueError(f"a view needs model=<checkpoint>, got {view}")
        _choice("reduce", self.reduce, REDUCES)
        if self.weights is not None:
            self.weights = [_number("weights[]", w) for w in self.weights]
            if self.reduce != "mean":
                raise ValueError(f"weights={self.weights} weight a mean; set reduce=mean too")
            if len(self.weights) != 1 + len(self.views) or not sum(self.weights) > 0:
                raise ValueError(
                    f"weights={self.weights} needs one weight per view ({1 + len(self.views)}: the main model first, "
                    "then each of views) with a positive sum, e.g. [0.1, 0.9]"
                )
        if self.reduce != "min" and not self.views:
            raise ValueError(f"reduce={self.reduce!r} combines several views; give views too")
        _choice("distance", self.distance, DISTANCES)
        _choice("precision", self.precision, PRECISIONS)
        if not isinstance(self.compile, bool):
            raise ValueError(f"compile={self.compile!r} must be true or false")
        _choice("mode", self.mode, MODES)
        if self.kind == "env" and self.mode != "progress":
            raise ValueError("mode=delta differences a state's value; kind=env is the env's own reward, use progress")
        self.scale = _number("scale", self.scale, strict=True)
        self.success_bonus = _number("success_bonus", self.success_bonus, hint=" (0: off)")
        if self.gamma is not None:
            if self.kind != "distance":
                raise ValueError(f"gamma={self.gamma} is the distance baseline's scale, not an option of {self.kind!r}")
            self.gamma = _number("gamma", self.gamma, strict=True)

    def learned_views(self) -> list[ViewSpec]:
        """The main view (this spec's own model and discounts) and then :attr:`views`."""
        return [ViewSpec(**{key: getattr(self, key) for key in LEARNED_FIELDS}), *self.views]
