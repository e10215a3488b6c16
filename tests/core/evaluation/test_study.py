"""`semloc compare`: several pipelines, shared stages, skipped rows with reasons, the tables."""
from __future__ import annotations

import csv

import pytest

import semloc
from semloc.core.evaluation import study
from semloc.core.io.mapdir import MapDir


def _cfg(name):
    return semloc.compose("localize", [f"pipeline={name}", "dataset.path=/d", "map_dir=/m", "out=/o"])


def test_pipelines_that_differ_only_in_semantics_share_one_localization_run():
    assert study._share_key(_cfg("hybrid")) == study._share_key(_cfg("hybrid_no_semantic"))
    assert study._share_key(_cfg("hybrid")) != study._share_key(_cfg("sift"))


@pytest.mark.slow
def test_compare_on_the_tiny_world(tiny_world, tmp_path, capsys, monkeypatch):
    from semloc.cli import main

    monkeypatch.delenv("SEMLOC_SUPERPOINT_WEIGHTS", raising=False)
    monkeypatch.setenv("SEMLOC_WEIGHTS_DIR", str(tmp_path / "no_weights"))   # official:superpoint is not there
    rc = main(["compare", "pipeline=[default,rootsift,superpoint]", f"dataset.path={tiny_world}", f"out={tmp_path}",
               "localize.top_k=5", "localize.top_k_by_condition={}", "report=true",   # compare's own option
               "map=depth", "segmentation=label_files", "weights=default"])   # the true depth and labels, by name
    assert rc == 0
    out = capsys.readouterr().out
    assert "skipped: MissingWeightsError" in out and "random weights: retrieval netvlad" in out
    rows = list(csv.reader((tmp_path / "comparison.csv").open()))
    # the tiny world's depth and label files are the renderer's ground truth: every row says so
    assert all("GT depth" in r[-1] and "oracle labels" in r[-1] for r in rows[1:3]), [r[-1] for r in rows[1:]]
    assert [r[0] for r in rows[1:]] == ["default", "rootsift", "superpoint"]
    header = rows[0]
    assert header[1] == "all" and "med. pos (m)" in header and "s/query" in header
    default = rows[1]
    recalls = [float(x) for x in default[1].split(" / ")]
    # recall grows with the threshold, and at least half of the 12 queries localize: the paper-exact defaults
    # (issue 38) give 50.0 / 50.0 / 50.0 here, the earlier ones 33.3 / 58.3 / 58.3 (this bound was > 50 then)
    assert recalls == sorted(recalls) and recalls[-1] >= 50
    # the RootSIFT features were extracted once: the second map adopted the first map's part
    a, b = MapDir.open_existing(tmp_path / "maps" / "default"), MapDir.open_existing(tmp_path / "maps" / "rootsift")
    assert a.meta["parts"]["features/rootsift"] == b.meta["parts"]["features/rootsift"]
    # and the queries' RootSIFT features too: one cache file serves both pipelines
    assert len([d for d in (tmp_path / "query_features").iterdir() if d.is_dir()]) == 1
    assert (tmp_path / "comparison.md").read_text().startswith("| method |")
    assert (tmp_path / "results" / "rootsift" / "poses.txt").exists()
    # and its report: a page per pipeline that ran, recall per condition and pipeline, time per stage
    index = (tmp_path / "report" / "index.html").read_text()
    assert "recall_bars_finest.png" in index and "time.png" in index and "skipped: MissingWeightsError" in index
    for name in ("default", "rootsift"):
        page = (tmp_path / "report" / f"{name}.html").read_text()
        assert page.count('<section class="query ') == 12 and "GT depth" in page


def test_feature_options_apply_only_to_the_pipelines_with_that_feature():
    from semloc.commands import feature_overrides

    ov = ["features.r2d2_paper.top_k=5000", "++features.r2d2_paper.min_scale=1.0", "localize.top_k=5"]
    assert feature_overrides(ov, "hybrid") == ov
    assert feature_overrides(ov, "sift") == ["localize.top_k=5"]
    assert feature_overrides(ov, None) == ["localize.top_k=5"]       # the compare config itself: features [sift]
    cfg = semloc.compose("localize", ["pipeline=hybrid", *feature_overrides(ov, "hybrid")])
    assert cfg.features.r2d2_paper.top_k == 5000 and cfg.features.r2d2_paper.min_scale == 1.0


def test_ablate_semantic_adds_a_uniform_ransac_twin_of_each_semantic_pipeline(monkeypatch, tmp_path):
    from semloc.cli import main

    seen = {}

    def fake_run(configs, dataset_path, out, components):
        seen.update(configs)
        return []

    monkeypatch.setattr(study, "run", fake_run)
    monkeypatch.setattr(study, "write_tables", lambda rows, out, sets: "")
    rc = main(["compare", "pipeline=[sift,hybrid_no_semantic,hybrid]", "dataset.path=/d", f"out={tmp_path}",
               "ablate_semantic=true", "report=false"])
    assert rc == 0
    # no twin of a run without semantics, and a listed pipeline is never replaced by a twin of its name
    assert list(seen) == ["sift", "sift_no_semantic", "hybrid_no_semantic", "hybrid"]
    assert seen["hybrid_no_semantic"].method.name == "hybrid_no_semantic"
    assert seen["sift"].semantic and not seen["sift_no_semantic"].semantic
    strip = lambda c: {k: v for k, v in c.items() if k != "semantic"}     # noqa: E731
    assert strip(seen["sift"]) == strip(seen["sift_no_semantic"])            # the same map, features and solver
    assert study._share_key(seen["sift"]) == study._share_key(seen["sift_no_semantic"])
