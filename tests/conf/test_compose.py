"""Every option of every config group composes and builds through the registry."""
from __future__ import annotations

from importlib import resources

import pytest

import semloc
from semloc.core.errors import MissingWeightsError
from semloc.core.interfaces import KINDS

GROUPS = ["features", "matcher", "retrieval", "segmentation", "map", "solver", "scorer", "dataset", "pipeline"]
COMMANDS = ["demo", "synth", "build-map", "localize", "evaluate", "compare", "train-segmenter"]


def yaml_options(group: str) -> list[str]:
    folder = resources.files("semloc.conf") / group
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".yaml")) if folder.is_dir() else []


def all_options() -> list[tuple[str, str]]:
    reg = semloc.registry()
    out = set()
    for group in GROUPS:
        out.update((group, o) for o in yaml_options(group))
        if group in KINDS:
            out.update((group, n) for n in reg.names(group))
    return sorted(out)


def test_every_group_has_options():
    groups = {g for g, _ in all_options()}
    assert {"features", "matcher", "segmentation", "solver", "dataset", "pipeline"} <= groups


@pytest.mark.parametrize("group,option", all_options())
def test_option_composes_and_builds(group, option):
    override = f"{group}=[{option}]" if group == "features" else f"{group}={option}"
    seg = [] if group == "segmentation" else ["segmentation=synth"]   # the default on real photos needs ESPNetv2's file
    cfg = semloc.compose("localize", [*seg, override, "dataset.path=/tmp/ds", "map_dir=/tmp/m", "out=/tmp/o"])
    try:
        built = semloc.build_components(cfg)
    except MissingWeightsError as exc:  # learned components without weights must say what to set
        # ... naming the option of this group (a pipeline: of the component that lacks them)
        keys = ("features.", "segmentation.", "matcher.", "retrieval.") if group == "pipeline" else (f"{group}.",)
        assert ".weights=" in str(exc) and any(k in str(exc) for k in keys), str(exc)
        return
    if group == "features":
        assert option in built["features"]
    elif group in KINDS:
        assert type(built[group]) is semloc.registry().get(group, cfg[group].name).cls


@pytest.mark.parametrize("command", COMMANDS)
def test_every_command_config_composes(command):
    cfg = semloc.compose(command)
    if command not in ("synth", "evaluate", "train-segmenter"):
        assert list(cfg.features) == ["rootsift"] and cfg.solver.name == "weighted_ransac"   # the paper's SIFT
    else:
        assert "features" not in cfg and "solver" not in cfg      # these commands localize nothing


def test_the_defaults_read_no_ground_truth(tiny_world, tmp_path):
    """The defaults of a command are what a user with only images has: the map from the images, a model
    segmenter and, on a synthetic world, semloc's shipped models (recorded as `auto_picked`); on real photos
    the Cityscapes ESPNetv2 and DenseVLAD. Ground truth (label files, depth files) only when named."""
    from semloc.core import provenance
    from semloc.core.dataset import Dataset

    cfg = semloc.compose("localize", [f"dataset.path={tiny_world}", "map_dir=/tmp/m", "out=/tmp/o"])
    assert cfg.map.name == "mvs" and cfg.segmentation.weights == "semloc:synth_night"
    assert cfg.retrieval.name == "netvlad" and cfg.retrieval.weights == "semloc:netvlad_synth"
    assert dict(cfg.auto_picked) == {"segmentation": "synth", "retrieval": "netvlad_synth", "weights": "synth"}
    block = {"depth": provenance.depth_source(cfg, Dataset.open(tiny_world)), "segmentation": dict(cfg.segmentation)}
    assert provenance.flags(block) == []                      # no GT depth, no oracle labels, no GT SfM points
    real = tmp_path / "photos"
    real.mkdir()
    cfg = semloc.compose("localize", [f"dataset.path={real}", "map_dir=/tmp/m", "out=/tmp/o"])
    assert (cfg.map.name, cfg.segmentation.name, cfg.retrieval.name, cfg.weights) == ("mvs", "espnetv2", "densevlad", "default")
    named = semloc.compose("localize", [f"dataset.path={tiny_world}", "map=depth", "segmentation=label_files"])
    assert named.segmentation.oracle and named.map.name == "depth" and "segmentation" not in named.auto_picked


def test_features_is_a_list_group_and_options_override():
    cfg = semloc.compose("localize", ["features=[sift,rootsift]", "features.rootsift.max_keypoints=100"])
    assert list(cfg.features) == ["sift", "rootsift"]
    feats = semloc.build_features(cfg.features)
    assert feats["rootsift"].conf.max_keypoints == 100 and feats["rootsift"].conf.root


def test_no_target_paths_in_yaml():
    root = resources.files("semloc.conf")
    texts = [p.read_text() for g in [root, *[root / x for x in GROUPS]] if g.is_dir() for p in g.iterdir() if p.name.endswith(".yaml")]
    assert texts and not any("_target_" in t for t in texts)


def test_seed_propagates_to_solver():
    cfg = semloc.compose("localize", ["seed=7"])
    assert semloc.build("solver", cfg.solver).conf.seed == 7


PAPER_PIPELINES = ["hybrid", "sift", "rootsift", "r2d2", "superpoint", "d2net", "hybrid_no_semantic", "vocab_tree",
                   "hybrid_retrieval", "sparse_semantic", "netvlad_d2net", "densevlad_d2net", "semantic_match_consistency",
                   "hybrid_superpoint", "hybrid_aliked"]


@pytest.mark.parametrize("name", PAPER_PIPELINES)
def test_paper_pipelines_say_what_they_are_and_override_only_what_differs(name):
    cfg = semloc.compose("localize", [f"pipeline={name}", "dataset.path=/tmp/ds", "map_dir=/tmp/m", "out=/tmp/o"])
    assert cfg.method.name == name and cfg.method.description and cfg.method.reference
    base = semloc.compose("localize", ["dataset.path=/tmp/ds", "map_dir=/tmp/m", "out=/tmp/o"])
    assert cfg.solver == base.solver and cfg.segmentation == base.segmentation   # never changed by a pipeline
    if name.endswith("no_semantic") or "d2net_" in name or name.startswith(("netvlad_", "densevlad_")):
        assert cfg.semantic is False
    else:
        assert cfg.semantic is True


def test_semantic_match_consistency_scores_per_match_on_the_sparse_map():
    cfg = semloc.compose("localize", ["pipeline=semantic_match_consistency", "dataset.path=/d", "map_dir=/m", "out=/o"])
    assert cfg.scorer.name == "match_consistency" and cfg.map.name == "sparse" and list(cfg.features) == ["sift"]
    assert semloc.compose("localize", ["pipeline=hybrid"]).scorer.name == "image_consistency"
