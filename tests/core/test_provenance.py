"""Every result says what it rests on: the flags of ground-truth depth, oracle labels, random weights,
dropped features, fallbacks and failures reach results.json, eval.json and the printed tables."""
from __future__ import annotations

import json
import shutil

import semloc
from semloc.cli import main
from semloc.core import provenance
from semloc.core.io.dataset import Dataset


def test_a_synthetic_worlds_depth_labels_and_sparse_points_are_flagged(tiny_world):
    ds = Dataset.open(tiny_world)
    flags = lambda *ov: provenance.flags(  # noqa: E731
        {"depth": provenance.depth_source(semloc.compose("localize", list(ov)), ds),
         "segmentation": {"oracle": semloc.compose("localize", list(ov)).segmentation.get("oracle", False)}})
    assert flags() == []                                  # the defaults: the map from the images, a model segmenter
    assert flags("map=depth", "segmentation=label_files") == ["GT depth", "oracle labels"]   # asked for by name
    assert flags("map=sparse", "segmentation=label_files") == ["GT depth", "GT sparse points", "oracle labels"]
    # the world's sparse/ points come from its true depth: map=mvs triangulates its own unless told otherwise
    assert flags("map=mvs", "segmentation=synth") == []
    assert flags("map=mvs", "map.sfm=dataset", "segmentation=synth") == ["MVS seeded by GT SfM points"]
    assert flags("map=mvs", "map.sfm=triangulate", "segmentation=synth") == []
    # the paper filters by N and tau alone: a photometric cost cut before it is semloc's option, named
    assert flags("map=mvs", "map.patchmatch.max_cost=0.7", "segmentation=synth") == ["MVS cost cut 0.7 (not the paper's)"]
    # depth maps at half the images' resolution (map=mvs_fast, issue 40's build time): named
    assert flags("map=mvs_fast", "segmentation=synth") == ["MVS filter N=1 tau=0.02 (the paper's: N=1 tau=0.01)",
                                                           "MVS filter bilinear (not the paper's)",
                                                           "MVS upsample bilinear (not the paper's)",
                                                           "MVS at scale 0.5 (not the paper's)"]
    assert flags("map=mvs", "map.patchmatch.min_views=2", "segmentation=synth") == [
        "MVS filter N=2 tau=0.01 (the paper's: N=1 tau=0.01)"]
    # ... and where max_image_size caps it (the tiny world's 320 px images at 160)
    assert flags("map=mvs", "map.patchmatch.max_image_size=160", "segmentation=synth") == ["MVS at scale 0.5 (not the paper's)"]
    assert flags("map=mvs", "map.patchmatch.max_image_size=320", "segmentation=synth") == []
    # the filter reading neighbour depths interpolated rather than at the pixel: named
    assert flags("map=mvs", "map.patchmatch.filter_sample=bilinear", "segmentation=synth") == [
        "MVS filter bilinear (not the paper's)"]
    # the filtered depth interpolated at the camera's pixels instead of read at the PatchMatch pixel: named
    assert flags("map=mvs", "map.patchmatch.upsample=bilinear", "segmentation=synth") == [
        "MVS upsample bilinear (not the paper's)"]
    # the lift-only fill is not the paper's depth for lifting: named
    assert flags("map=mvs", "map.lift_fill=neighbours", "segmentation=synth") == ["lift fill=neighbours"]


def test_a_dropped_feature_and_random_weights_are_flagged(tiny_world, monkeypatch):
    """The demo leaves out a feature without weights; the provenance of the run names it, and a NetVLAD
    without weights is named as random."""
    from semloc.commands import _without_missing_weights

    monkeypatch.delenv("SEMLOC_R2D2_N8_BIG_WEIGHTS", raising=False)
    cfg = _without_missing_weights(semloc.compose("localize", ["pipeline=hybrid", f"dataset.path={tiny_world}",
                                                               "weights=default"]))   # auto: semloc's NetVLAD here
    assert list(cfg.features) == ["rootsift"] and list(cfg.dropped_features) == ["r2d2_paper"]
    block = provenance.of_components(cfg, semloc.api.components(cfg), Dataset.open(tiny_world), True)
    f = provenance.flags(block)
    assert "r2d2_paper left out" in f and "random weights: retrieval netvlad" in f
    assert provenance.title("hybrid", block).startswith("hybrid [") and "r2d2_paper left out" in provenance.title("hybrid", block)


def test_options_that_are_not_the_papers_are_flagged(tiny_world):
    ds = Dataset.open(tiny_world)
    block = lambda *ov: provenance.of_components(  # noqa: E731
        cfg := semloc.compose("localize", [f"dataset.path={tiny_world}", *ov]), semloc.api.components(cfg), ds, True)
    assert not any("scale" in f for f in provenance.flags(block()))
    robust = provenance.flags(block("pipeline=hybrid_superpoint_robust", "features=[sift]"))
    assert "max scale change 2 (not the paper's)" in robust and "LO-RANSAC (not the paper's)" in robust
    assert "RANSAC score weighted (not the paper's)" in provenance.flags(block("solver.score=weighted"))
    kinds = provenance.flags(block("solver.kind_score=log", "solver.kind_sampling=stratified"))
    assert "RANSAC kind score log (not the paper's)" in kinds and "RANSAC kind sampling stratified (not the paper's)" in kinds
    assert not any("kind" in f for f in provenance.flags(block()))
    # the paper scores every candidate on every match: the preemptive subset is semloc's earlier option
    assert "RANSAC preemptive 100 (not the paper's)" in provenance.flags(block("solver=weighted_ransac_preemptive"))
    assert not any("preemptive" in f for f in provenance.flags(block()))


def test_localize_and_evaluate_print_and_write_the_flags(tiny_map, tmp_path, capsys):
    cfg, _ = tiny_map
    args = [f"dataset.path={cfg.dataset.path}", f"map_dir={cfg.map_dir}", f"out={tmp_path}"]
    assert main(["localize", *args]) == 0
    line = capsys.readouterr().out
    assert "[GT depth, oracle labels" in line
    doc = json.loads((tmp_path / "results.json").read_text())
    assert doc["provenance"]["depth"]["ground_truth"] == ["depth"] and doc["provenance"]["segmentation"]["oracle"]
    assert main(["evaluate", f"dataset.path={cfg.dataset.path}", f"out={tmp_path}"]) == 0
    printed = capsys.readouterr().out
    assert "GT depth, oracle labels" in printed.splitlines()[0]
    (tmp_path / "results.json").unlink()                       # poses alone: the table says nothing is known
    assert main(["evaluate", f"dataset.path={cfg.dataset.path}", f"out={tmp_path}"]) == 0
    assert "provenance unknown" in capsys.readouterr().out.splitlines()[0]


def test_uniform_sampling_fallbacks_are_counted_per_condition(tiny_map, tmp_path, capsys):
    """No temporary pose reaches 10 000 inliers, so every retrieved image scores 0 and every query with
    matches falls back to uniform sampling: each one is counted, per condition, and flagged."""
    cfg, _ = tiny_map
    assert main(["localize", f"dataset.path={cfg.dataset.path}", f"map_dir={cfg.map_dir}", f"out={tmp_path}",
                 "localize.min_temp_inliers=10000"]) == 0
    doc = json.loads((tmp_path / "results.json").read_text())
    with_matches = [q for q in doc["queries"] if q["num_matches"] >= 4]
    assert with_matches and all(q["fallback"].startswith("uniform") for q in with_matches)
    fb = doc["provenance"]["uniform_fallback"]
    assert fb["all"] == len(with_matches) and fb.get("night", 0) == sum(q["condition"] == "night" for q in with_matches)
    assert f"uniform fallback {len(with_matches)}/12" in doc["provenance"]["flags"]
    assert f"uniform fallback {len(with_matches)}/12" in capsys.readouterr().out


def test_failed_queries_are_counted_and_localize_fails_when_all_do(tiny_map, tmp_path, capsys):
    cfg, _ = tiny_map
    data = tmp_path / "noqueries"
    shutil.copytree(cfg.dataset.path, data)
    shutil.rmtree(data / "images" / "query")
    rc = main(["localize", f"dataset.path={data}", f"map_dir={cfg.map_dir}", f"out={tmp_path / 'out'}"])
    captured = capsys.readouterr()
    assert rc == 1 and "every query failed" in captured.err
    doc = json.loads((tmp_path / "out" / "results.json").read_text())
    assert all("cannot read image" in q["reason"] and q["error"] for q in doc["queries"])
    assert doc["num_failed"] == 12 and doc["provenance"]["failed"]["all"] == 12
    assert "failed 12/12" in doc["provenance"]["flags"] and "12 failed with an error" in captured.out


def test_method_of_says_how_this_run_weighted_and_what_its_map_holds():
    import semloc
    from semloc.core.provenance import method_of

    cfg = semloc.compose("localize", ["dataset.path=/tmp", "pipeline=hybrid"])
    assert method_of(cfg, True)["description"] == "NetVLAD + RootSIFT + R2D2, dense semantic map, semantic-score-weighted RANSAC"
    assert method_of(cfg, False)["description"] == ("NetVLAD + RootSIFT + R2D2, dense semantic map, uniform RANSAC "
                                                    "(semantic=false: no semantic score)")
    unlabelled = semloc.compose("localize", ["dataset.path=/tmp", "pipeline=hybrid", "segmentation=none"])
    assert method_of(unlabelled, False)["description"] == ("NetVLAD + RootSIFT + R2D2, dense map without labels "
                                                           "(segmentation=none), uniform RANSAC (semantic=false: no semantic score)")
    plain = semloc.compose("localize", ["dataset.path=/tmp", "pipeline=hybrid_no_semantic"])
    assert method_of(plain, False)["description"] == "NetVLAD + RootSIFT + R2D2, dense map, uniform RANSAC (no semantics)"


def test_every_semantic_pipeline_names_its_weighting():
    """A run of a semantic pipeline with semantic=false is described by replacing `method.weighting`: a
    pipeline that weights semantically without naming it would describe an unweighted run as weighted."""
    import semloc
    from semloc import api

    for name in api.group_options("pipeline"):
        cfg = semloc.compose("localize", ["dataset.path=/tmp", f"pipeline={name}"])
        assert bool(cfg.method.get("weighting")) == bool(cfg.semantic), name
        if cfg.method.get("weighting"):
            assert cfg.method.weighting in cfg.method.description, name
