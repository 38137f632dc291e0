"""What each key of the SAC recipe's config accepts: declared beside the key (``allowed``), checked once before
anything runs, a bad value one line naming the key, the value and what is allowed."""

from __future__ import annotations

import dataclasses
import typing
from pathlib import Path

import pytest
import yaml
from omegaconf import OmegaConf
from sac_recipe_utils import compose_config

from tvr_rl.rl.config import Allowed, SACConfig, check_config, check_values, upgrade_config

RECIPE = Path(__file__).resolve().parents[2] / "recipes" / "sac"


def _rules(schema: type = SACConfig, prefix: str = "") -> list[tuple[str, Allowed, type]]:
    hints = typing.get_type_hints(schema)
    out = []
    for f in dataclasses.fields(schema):
        if "allowed" in f.metadata:
            out.append((prefix + f.name, f.metadata["allowed"], hints[f.name]))
        if dataclasses.is_dataclass(hints[f.name]):
            out += _rules(hints[f.name], f"{prefix}{f.name}.")
    return out


def _bad(rule: Allowed):
    """A value of the key's type that ``rule`` refuses."""
    if rule.choices:
        return "nope"
    if rule.number_or:
        return "nope"
    if rule.low is not None:
        return rule.low if rule.above else rule.low - 1
    return rule.high + 1


def test_every_declared_rule_refuses_a_bad_value_naming_the_key():
    rules = _rules()
    assert len(rules) >= 30 and {"optim.gamma", "eval.episodes", "checkpoint.keep", "env.image_size"} <= {
        k for k, _, _ in rules
    }
    check_values(OmegaConf.structured(SACConfig))  # the defaults pass
    for key, rule, _ in rules:
        cfg = OmegaConf.structured(SACConfig)
        bad = _bad(rule)
        if key == "network.hidden_sizes":
            bad = [256, bad]  # one bad element of the list
        OmegaConf.update(cfg, key, bad)
        with pytest.raises(ValueError) as err:
            check_values(cfg)
        message = str(err.value)
        assert message.startswith(f"{key}=") and rule.describe() in message and "\n" not in message, message


def test_floats_refuse_nan_and_inf_and_lists_refuse_empty():
    for key, value in (("optim.lr", float("nan")), ("optim.tau", float("inf")), ("optim.target_entropy", "nan")):
        cfg = OmegaConf.structured(SACConfig)
        OmegaConf.update(cfg, key, value)
        with pytest.raises(ValueError, match=rf"^{key}="):
            check_values(cfg)
    cfg = OmegaConf.structured(SACConfig)
    cfg.network.hidden_sizes = []
    with pytest.raises(ValueError, match=r"network.hidden_sizes=\[\] must not be empty"):
        check_values(cfg)
    cfg = OmegaConf.structured(SACConfig)
    cfg.optim.target_entropy = -3.5  # a number is allowed beside auto
    cfg.checkpoint.every = None
    check_values(cfg)


def test_the_rule_reads_as_what_is_allowed():
    assert Allowed(low=1).describe() == ">= 1"
    assert Allowed(low=0, above=True, high=1).describe() == "in (0, 1]"
    assert Allowed(low=1, null=True).describe() == "null or >= 1"
    assert Allowed(choices=("soft", "hard")).describe() == "one of soft, hard"
    assert Allowed(number_or=("auto",), low=float("-inf")).describe() == "auto or a number"


@pytest.mark.parametrize("preset", sorted(p.stem for p in (RECIPE / "preset").glob("*.yaml")))
def test_every_preset_passes_the_checks(preset):
    check_config(compose_config(f"preset={preset}", "reward=distance"))


@pytest.mark.parametrize("reward", sorted(p.stem for p in (RECIPE / "reward").glob("*.yaml")))
def test_every_reward_group_passes_the_checks(reward):
    check_config(compose_config("preset=smoke", f"reward={reward}"))


def test_every_committed_run_config_passes_the_checks():
    """The rules refuse no value a recorded run was made with (its rerun or resume still starts)."""
    runs = sorted((Path(__file__).resolve().parents[2] / "docs" / "results").rglob("seed_*/config.yaml"))
    assert len(runs) > 50
    for path in runs:
        config = yaml.safe_load(path.read_text())
        if config["reward"] == "progress_gt":
            continue
        check_values(OmegaConf.merge(OmegaConf.structured(SACConfig), upgrade_config(config)))
