"""Hydra override strings, read in one place (semloc.overrides)."""
from __future__ import annotations

from semloc import overrides as ov


def test_key_strips_the_prefixes_and_the_value():
    assert ov.key("+features.sift.top_k=5") == "features.sift.top_k"
    assert ov.key("++map.voxel_size=0.5") == "map.voxel_size"
    assert ov.key("~localize.accept") == "localize.accept"
    assert ov.key("pipeline=hybrid") == "pipeline"
    assert ov.key("features=[sift,r2d2]") == "features"


def test_value_is_everything_after_the_first_equals_sign():
    assert ov.value("features.disk.matcher={name: lightglue, weights: a=b}") == "{name: lightglue, weights: a=b}"
    assert ov.value("~localize.accept") is None
    assert ov.value("out=") == ""


def test_values_without_and_top_level():
    o = ["pipeline=hybrid", "map=mvs", "+pipeline=sift", "features.sift.max_keypoints=10", "~segmentation"]
    assert ov.values(o, "pipeline") == ["hybrid", "sift"]
    assert ov.values(o, "segmentation") == []                  # a deletion sets no value
    assert ov.without(o, "pipeline") == ["map=mvs", "features.sift.max_keypoints=10", "~segmentation"]
    assert ov.without(o, {"map", "segmentation"}) == ["pipeline=hybrid", "+pipeline=sift", "features.sift.max_keypoints=10"]
    assert ov.top_level(o) == {"pipeline", "map", "features", "segmentation"}
