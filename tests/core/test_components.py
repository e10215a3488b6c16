"""Components from a config: the registry of built-ins and the one builder (core.components)."""
from __future__ import annotations

import importlib

import pytest

import semloc
from semloc.core import components as C
from semloc.core.errors import DatasetError
from semloc.core.interfaces import KINDS


def test_every_builtin_module_registers_components_of_known_kinds():
    reg = C.registry()
    assert not reg.load_errors
    sources = {}
    for kind in KINDS:
        for name in reg.names(kind):
            sources.setdefault(reg.get(kind, name).cls.__module__, set()).add(kind)
    for module in C.BUILTIN_PLUGINS:
        importlib.import_module(module)
        assert module in sources, f"{module} registers no component"


def test_components_builds_every_field_and_only_the_asked_ones(tmp_path):
    cfg = semloc.compose("localize", [f"dataset.path={tmp_path}", "segmentation=synth", "retrieval=densevlad",
                                      "features=[sift,rootsift]"])
    full = C.components(cfg)
    assert set(full.features) == set(full.matchers) == {"sift", "rootsift"}
    assert full.features["rootsift"].conf.root and not full.features["sift"].conf.root
    assert full.matchers["sift"].conf.ratio_test == 0.8                  # sift.yaml's own matcher key over the group
    for field, kind in (("retrieval", "retrieval"), ("segmentation", "segmentation"), ("map", "map"), ("solver", "solver"),
                        ("temp_solver", "solver"), ("scorer", "scorer")):   # each the class its config node names
        assert type(getattr(full, field)) is C.registry().get(kind, cfg[field].name).cls, field
    reg = C.registry()   # the paper's two solvers: weighted RANSAC for the final pose, PoseLib for the temporary ones
    assert type(full.solver) is reg.get("solver", "weighted_ransac").cls and type(full.temp_solver) is reg.get("solver", "poselib").cls
    part = C.components(cfg, only=("segmentation",))
    assert part.features == {} and part.matchers == {} and part.retrieval is None and part.solver is None
    assert type(part.segmentation) is C.registry().get("segmentation", "deeplabv3plus").cls


def test_a_missing_dataset_folder_is_named_before_the_auto_picks(tmp_path):
    cfg = semloc.compose("localize", [f"dataset.path={tmp_path / 'nowhere'}"])     # auto: ESPNetv2 on "real photos"
    with pytest.raises(DatasetError, match="does not exist"):
        C.components(cfg)


def test_the_api_reexports_the_one_builder():
    assert semloc.api.components is C.components and semloc.build_features is C.build_features
    assert semloc.create is C.create and semloc.registry is C.registry
