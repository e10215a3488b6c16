"""What a new user meets first: errors that list what exists, a missing dataset in one line, quiet
libraries, a map built without labels for a run without semantics, and localize taking the map's own
build options (issue 22)."""
from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import pytest

import semloc
from semloc.cli import main

CONF = Path(__file__).resolve().parents[1] / "conf"


def _err(capsys) -> list[str]:
    return capsys.readouterr().err.strip().splitlines()


@pytest.mark.parametrize("override,group", [("features=[nonexistent]", "features"), ("solver=nonexistent", "solver"),
                                            ("pipeline=nonexistent", "pipeline"), ("features=[sift,nope]", "features")])
def test_an_unknown_group_option_lists_the_groups_files(override, group, capsys):
    assert main(["localize", "dataset.path=d", "map_dir=m", "out=o", override]) == 2
    err = _err(capsys)
    assert len(err) == 1
    for f in (CONF / group).glob("*.yaml"):          # every option the group's folder holds
        assert f.stem in err[0], (f.stem, err[0])
    assert f"unknown {group} option" in err[0]


def test_an_unknown_key_lists_the_components_options(capsys):
    from semloc.plugins.features.sift import RootSIFTConf

    assert main(["localize", "dataset.path=d", "map_dir=m", "out=o", "features.rootsift.bogus=1"]) == 2
    err = _err(capsys)
    assert len(err) == 1 and "'bogus'" in err[0]
    for f in dataclasses.fields(RootSIFTConf):       # the component's own options, from its Conf
        assert f.name in err[0], f.name
    # every option of the component's Conf is in the composed node (conf/features/rootsift.yaml lists only
    # what it changes), so one its file does not list is set like any other
    assert semloc.compose("localize", ["features.rootsift.sigma=1.2"]).features.rootsift.sigma == 1.2
    assert main(["localize", "dataset.path=d", "map_dir=m", "out=o", "localize.top_kk=3"]) == 2
    err = _err(capsys)[0]
    assert "'top_kk'" in err and "top_k," in err and "min_matches" in err


@pytest.mark.parametrize("command", ["localize", "build-map", "evaluate", "compare"])
def test_a_missing_dataset_path_is_one_line(command, capsys):
    rest = {"localize": ["map_dir=m", "out=o"], "build-map": ["map_dir=m"], "evaluate": ["out=o"],
            "compare": ["pipeline=[sift]", "out=o"]}[command]
    assert main([command, *rest]) == 2
    err = _err(capsys)
    assert len(err) == 1 and "missing required option(s): dataset.path" in err[0]


def test_libraries_below_warning_are_quiet_unless_verbose():
    """faiss logs "Loading faiss with AVX2 support" / "Could not load library with AVX512..." at INFO when
    imported: quiet by default, shown with -v; semloc's own INFO lines are shown either way."""
    import subprocess
    import sys

    code = ("import logging, sys; from semloc.cli import configure_logging; configure_logging({v}); import faiss; "
            "logging.getLogger('semloc.core.mapping.build').info('semloc progress')")
    quiet, verbose = (subprocess.run([sys.executable, "-c", code.format(v=v)], capture_output=True, text=True).stderr
                      for v in (False, True))
    assert "faiss" in verbose and "semloc progress" in verbose
    assert "faiss" not in quiet and "semloc progress" in quiet


def test_localize_takes_the_maps_pipeline_and_options(tmp_path):
    """api.adopt_map_options on a map.json written by hand: the map's pipeline and nodes come in where the
    command line is silent, a matcher-only option keeps the map's features, the dataset folder stays the
    localize run's, and a seed on the command line does not reach the map's recorded retrieval seed."""
    import semloc
    from semloc import api

    (tmp_path / "map.json").write_text(json.dumps({"format_version": 1, "parts": {}, "build_config": {
        "pipeline": "rootsift", "segmentation_auto": False,
        "features": {"rootsift": {"name": "rootsift", "max_keypoints": 700, "contrast_threshold": 0.01}},
        "retrieval": {"name": "densevlad", "clusters": 32, "seed": 0, "step": 4},
        "segmentation": {"name": "label_files", "root": "${dataset.path}", "oracle": True},
        "map": {"name": "depth", "voxel_size": 0.3}}}))
    over = [f"map_dir={tmp_path}", "out=o", "dataset.path=/data/elsewhere", "seed=3", "features.rootsift.matcher.ratio_test=0.7"]
    cfg = api.command_config("localize", over)
    assert cfg.method.name == "rootsift" and semloc.compose("localize", over).method.name == "default"
    assert cfg.features.rootsift.max_keypoints == 700 and cfg.features.rootsift.matcher.ratio_test == 0.7
    assert cfg.retrieval.clusters == 32 and cfg.retrieval.seed == 0 and cfg.seed == 3
    assert cfg.segmentation.root == "/data/elsewhere" and cfg.map.voxel_size == 0.3
    assert set(cfg.adopted_from_map) == {"pipeline", "features", "retrieval", "segmentation", "map"}
    # what the command line names stays its own
    cfg = api.command_config("localize", [*over, "features.rootsift.max_keypoints=900", "pipeline=hybrid"])
    assert cfg.method.name == "hybrid" and cfg.features.rootsift.max_keypoints == 900 and "features" not in cfg.adopted_from_map


@pytest.mark.slow
def test_a_map_without_labels_and_localize_with_the_maps_options(tiny_world, tmp_path, capsys):
    """build-map for a run without semantics reads no label file (the world's semantics/ is moved away)
    and keeps the points a labelled map removes as dynamic; `semloc localize` takes the map's build options
    (here a non-default SIFT and map voxel size) without being told, refuses a real mismatch, and says
    why a semantic run cannot use this map; results.json says uniform RANSAC."""
    import semloc
    from semloc import pipeline
    from semloc.core.io.mapdir import read_points_ply

    world = tmp_path / "world"
    shutil.copytree(tiny_world, world, ignore=shutil.ignore_patterns("semantics"))
    assert not (world / "semantics").exists()
    build = [f"dataset.path={world}", f"map_dir={tmp_path / 'map'}", "semantic=false", "localize.drop_dynamic_matches=false",
             "features.rootsift.max_keypoints=700", "map.voxel_size=0.3", "map=depth"]
    assert main(["build-map", *build]) == 0
    meta = json.loads((tmp_path / "map" / "map.json").read_text())
    assert meta["build_config"]["segmentation"] == {"name": "none"}
    assert meta["build_config"]["features"]["rootsift"]["max_keypoints"] == 700
    # every sub-stage of the map part is timed
    stages = meta["parts"]["map"]["stages"]
    assert {"depth maps", "points"} <= set(stages) and all(v["seconds"] >= 0 for v in stages.values())
    assert meta["parts"]["features/rootsift"]["stages"]["compute"]["seconds"] > 0
    unlabelled = read_points_ply(tmp_path / "map" / "points.ply")
    # the same map with the world's labels: fewer points (dynamic classes and void removed)
    cfg = semloc.compose("build_map", [f"dataset.path={tiny_world}", f"map_dir={tmp_path / 'labelled'}", "map.voxel_size=0.3",
                                       "features.rootsift.max_keypoints=700", "map=depth", "segmentation=label_files"])
    pipeline.build_map(cfg, semloc.api.components(cfg))
    labelled = read_points_ply(tmp_path / "labelled" / "points.ply")
    assert len(unlabelled) > len(labelled) and set(unlabelled.labels.tolist()) == {255}
    capsys.readouterr()
    # localize without repeating the build options: the map's are used
    out = tmp_path / "out"
    run = [f"dataset.path={world}", f"map_dir={tmp_path / 'map'}", "semantic=false", "localize.drop_dynamic_matches=false",
           "localize.max_queries=2"]
    assert main(["localize", *run, f"out={out}"]) == 0
    doc = json.loads((out / "results.json").read_text())
    assert doc["config"]["features"]["rootsift"]["max_keypoints"] == 700 and doc["config"]["map"]["voxel_size"] == 0.3
    assert doc["segmentation"] == "none" and len(doc["queries"]) == 2
    assert "unlabelled map (segmentation=none, picked: the run uses no label)" in doc["provenance"]["flags"]
    assert {"features", "map", "segmentation"} <= set(doc["provenance"]["adopted_from_map"])
    assert "uniform RANSAC" in doc["method"]["description"] and "semantic-score-weighted" not in doc["method"]["description"]
    # a build option given on the command line that the map was not built with: refused
    assert main(["localize", *run, f"out={tmp_path / 'o2'}", "features.rootsift.max_keypoints=900"]) == 2
    assert "built with another config" in _err(capsys)[-1]
    # the semantic run cannot use a map without labels, and says what to do
    assert main(["localize", f"dataset.path={world}", f"map_dir={tmp_path / 'map'}", f"out={tmp_path / 'o3'}"]) == 2
    err = _err(capsys)[-1]
    assert "segmentation=none" in err and "drop_dynamic_matches=false" in err
