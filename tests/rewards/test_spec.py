"""RewardSpec: every field's bad value is one line naming the field, the value and what is allowed."""

from __future__ import annotations

import dataclasses

import pytest

from tvr_rl.rewards import RewardSpec, ViewSpec
from tvr_rl.rewards.spec import LEARNED_FIELDS

MODEL = "docs/results/models/lap_joint_seated"
BAD = [  # (field, value, kind, what the error says)
    ("kind", "shaped", "dense", "kind='shaped' is not one of ['dense', 'distance', 'sparse', 'env']"),
    ("name", "a/b", "dense", "name='a/b' must be a folder name"),
    ("model", "", "dense", "kind=dense needs model=<checkpoint of `tvr-rl train`>"),
    ("novelty_weight", -1, "dense", "novelty_weight=-1 must be a finite number >= 0"),
    ("novelty_weight", "x", "dense", "novelty_weight='x' must be a finite number >= 0"),
    ("novelty", "pixels", "dense", "novelty='pixels' is not one of ['recon', 'demo']"),
    ("demo_weight", float("inf"), "dense", "demo_weight=inf must be a finite number >= 0"),
    ("demo_tolerance", 0, "dense", "demo_tolerance=0 must be a finite number > 0"),
    ("demo_mode", "times", "dense", "demo_mode='times' is not one of ['subtract', 'scale']"),
    ("demo_modality", "force", "dense", "demo_modality='force' is not one of ['images', 'pose']"),
    ("views", [{"novelty_weight": 0}], "dense", "a view needs model=<checkpoint>"),
    ("reduce", "max", "dense", "reduce='max' is not one of ['min', 'mean']"),
    ("weights", [1.0, 2.0], "dense", "weights=[1.0, 2.0] weight a mean; set reduce=mean too"),
    ("distance", "manhattan", "dense", "distance='manhattan' is not one of ['l2', 'cosine']"),
    ("precision", "float16", "dense", "precision='float16' is not one of ['float32', 'bfloat16']"),
    ("compile", "yes", "dense", "compile='yes' must be true or false"),
    ("mode", "potential", "dense", "mode='potential' is not one of ['progress', 'delta']"),
    ("scale", 0, "dense", "scale=0 must be a finite number > 0"),
    ("success_bonus", -1, "sparse", "success_bonus=-1 must be a finite number >= 0"),
    ("gamma", -2, "distance", "gamma=-2 must be a finite number > 0"),
    ("gamma", 2, "sparse", "gamma=2 is the distance baseline's scale, not an option of 'sparse'"),
    ("demo_weight", 2, "distance", "demo_weight=2 is an option of the learned reward (kind=dense), not of"),
    ("mode", "delta", "env", "mode=delta differences a state's value; kind=env is the env's own reward"),
]


@pytest.mark.parametrize(("field", "value", "kind", "says"), BAD, ids=[f"{f}={v!r}" for f, v, *_ in BAD])
def test_a_bad_value_is_one_line_naming_it(field, value, kind, says):
    fields = {"kind": kind, "model": MODEL if kind == "dense" else None, field: value}
    with pytest.raises(ValueError) as error:
        RewardSpec(**fields)
    assert says in str(error.value) and "\n" not in str(error.value)


def test_every_field_has_a_bad_value_case():
    covered = {field for field, *_ in BAD}
    assert {f.name for f in dataclasses.fields(RewardSpec)} <= covered


def test_the_views_and_the_defaults():
    spec = RewardSpec(kind="dense", model=MODEL, views=[{"model": MODEL, "demo_weight": 1}], reduce="mean")
    assert isinstance(spec.views[0], ViewSpec) and spec.views[0].demo_weight == 1.0
    main, view = spec.learned_views()
    assert main.model == MODEL and [getattr(main, f) for f in LEARNED_FIELDS][1:] == [
        None,
        "recon",
        0.0,
        1.0,
        "subtract",
        "images",
    ]
    assert RewardSpec().kind == "distance" and RewardSpec().name == "distance"
