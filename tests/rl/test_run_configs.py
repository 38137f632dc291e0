"""Every committed run's config.yaml still reads as a reward spec (old flat keys translated), and the new recipe's
config.yaml reads back the same way."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from sac_recipe_utils import compose_config

from tvr_rl.rewards import RewardSpec
from tvr_rl.rl.config import translate_legacy

ROOT = Path(__file__).resolve().parents[2]
RUNS = sorted((ROOT / "docs" / "results").glob("**/runs/**/seed_*/config.yaml"))


def test_every_committed_run_config_translates_to_the_spec_it_ran():
    assert len(RUNS) > 250
    kinds = {}
    for path in RUNS:
        config = yaml.safe_load(path.read_text())
        if config["reward"] == "progress_gt":  # a diagnostic removed before the spec: plotted, never rebuilt
            with pytest.raises(ValueError, match="progress_gt, a diagnostic replaced by pose_error"):
                translate_legacy(config)
            continue
        reward, diagnostic = translate_legacy(config)
        assert isinstance(reward, RewardSpec)
        assert reward.name == path.parent.parent.name, path  # <task>/<reward name>/seed_<k>
        kinds[reward.name] = kinds.get(reward.name, 0) + 1
        if isinstance(config["reward"], dict):  # today's layout: the spec itself (e.g. the comparisons' runs)
            assert reward == RewardSpec(**config["reward"]) and (
                reward.kind != "dense" or (ROOT / reward.model).exists()
            )
            continue
        if reward.kind == "dense":
            assert (ROOT / reward.model).exists() or Path(reward.model).is_absolute(), path
            assert reward.demo_weight == float(config.get("demo_weight") or 0)
            if config.get("novelty_weight") is not None:
                assert reward.novelty_weight == float(config["novelty_weight"])
            assert [v.model for v in reward.views] == [v["model"] for v in config.get("reward_views") or []]
        for key in ("oracle_lateral", "oracle_rotation", "oracle_pose_error"):
            if config.get(key):
                assert diagnostic.name == key and diagnostic.weight == float(config[key])
        if config.get("oracle_progress"):
            assert diagnostic.name == "oracle_progress"
        if config["reward"] == "pose_error":
            assert diagnostic.name == "pose_error" and reward.kind == "distance"
    assert {"dense", "distance", "sparse", "pose_error"} <= set(kinds)


@pytest.mark.parametrize(
    "reward", ["dense", "dense_paper", "vip", "vip_neargoal", "vip_door", "distance", "sparse", "env"]
)
def test_a_new_config_reads_back_as_the_spec_it_runs(reward):
    from omegaconf import OmegaConf

    cfg = OmegaConf.to_container(compose_config("preset=smoke", f"reward={reward}"), resolve=True)
    spec, diagnostic = translate_legacy(yaml.safe_load(yaml.safe_dump(cfg)))
    assert spec == RewardSpec(**cfg["reward"]) and diagnostic is None and spec.name == reward


def test_every_committed_run_config_is_a_valid_config_of_today():
    """Upgraded (the flat reward keys into the reward's spec, moved keys into their sections), every recorded config
    merges into the typed schema: the reproduce commands compare against it, and a finished run is kept."""
    from omegaconf import OmegaConf

    from tvr_rl.rl.config import SACConfig, upgrade_config

    for path in RUNS:
        config = yaml.safe_load(path.read_text())
        if config["reward"] == "progress_gt":
            continue
        OmegaConf.merge(OmegaConf.structured(SACConfig), upgrade_config(config))
