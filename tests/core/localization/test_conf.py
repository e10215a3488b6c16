"""The query half's options: one dataclass (core.localization.conf), composed as `localize:`."""
from __future__ import annotations

import dataclasses

import pytest
from omegaconf import OmegaConf

import semloc
from semloc.core.config import conf_from_options
from semloc.core.errors import ConfigError
from semloc.core.localization.conf import AcceptConf, LocalizeConf


def test_the_paper_numbers_are_the_defaults():
    c = LocalizeConf()
    assert c.top_k == 20 and c.top_k_by_condition == {"night": 30}        # section 4: k = 20 by day, 30 at night
    assert (c.lift, c.visibility, c.projected_points) == ("depth", "paper", "all")
    assert c.max_scale_change is None and c.drop_dynamic_matches and c.clustering == "none"


def test_the_composed_localize_node_is_the_dataclass():
    """conf/common.yaml restates no default: what every command composes is LocalizeConf's fields."""
    node = OmegaConf.to_container(semloc.compose("localize", ["dataset.path=/x"]).localize)
    assert node == dataclasses.asdict(LocalizeConf())
    assert list(node) == [f.name for f in dataclasses.fields(LocalizeConf)]


def test_a_pipeline_changes_only_its_keys():
    node = semloc.compose("localize", ["dataset.path=/x", "pipeline=hierarchical"]).localize
    assert node.clustering == "covisibility" and node.drop_dynamic_matches is False and node.top_k == 20


@pytest.mark.parametrize("options, words", [
    ({"visibility": "cone"}, "localize.visibility must be one of"),
    ({"lift": "mesh"}, "localize.lift must be one of"),
    ({"projected_points": "some"}, "localize.projected_points must be one of"),
    ({"clustering": "kmeans"}, "localize.clustering must be one of"),
    ({"max_scale_change": 1.0}, "max_scale_change must be > 1"),
    ({"lift_radius": -1.0}, "lift_radius must be >= 0"),
    ({"top_k": 0}, "need k >= 1"),
    ({"top_k_by_condition": {"night": 0}}, "need k >= 1"),
    ({"top_k": "many"}, "top_k"),
    ({"topk": 5}, "unknown option 'topk'"),
    ({"accept": {"min_inlier": 3}}, "min_inlier"),
])
def test_bad_values_are_errors_naming_the_key(options, words):
    with pytest.raises(ConfigError, match=words):
        conf_from_options(LocalizeConf, options, "localize")


def test_valid_values_pass_through():
    c = conf_from_options(LocalizeConf, {"max_scale_change": 2, "conditions": ["night"], "accept": {"min_inliers": 30}}, "localize")
    assert c.max_scale_change == 2.0 and c.conditions == ["night"]
    assert c.accept == AcceptConf(min_inliers=30)
