"""The paper's pipeline end to end on the tiny world, and its behaviour on bad inputs."""
from __future__ import annotations

import json
import shutil

import cv2
import numpy as np
import pytest

import semloc
from semloc import pipeline
from semloc.cli import main
from semloc.core.io.dataset import Dataset, read_poses


@pytest.fixture(scope="module")
def localized(tiny_results):
    """(config, RESULTS, runs) of the tiny world with and without semantics (conftest; the report tests share it)."""
    return tiny_results


def test_day_queries_within_25cm_2deg(localized):
    """3 of the 4 tiny-world day queries within (0.25 m, 2 deg) with the paper's inlier-count hypothesis
    score (measured: 3/4; 4/4 with solver.score=weighted; docs/paper.md has the default world's rows)."""
    _, out, _ = localized
    ev = json.loads((out / "semantic" / "eval.json").read_text())
    day = ev["conditions"]["day"]
    print({c: v["recall"]["benchmark"] for c, v in ev["conditions"].items()})
    assert day["num_queries"] == 4 and day["recall"]["benchmark"][0] >= 0.75


def test_semantic_weighting_weights_the_draws_and_reports_the_ablation(localized):
    """The paper's ablation on the tiny world: semantic-score-weighted RANSAC vs plain RANSAC on the same
    matches. Its 12 queries cannot decide it: within (0.25 m, 2 deg) weighted vs plain measured 4 vs 3 on
    the point-sampled capture and 4 vs 5 on the supersampled one (one fog query). The ablation is
    measured on the default world's 60 queries (docs/paper.md, docs/mvs_log.md); this test checks the
    mechanism: every scored image passed the temporary PnP, and the weighted run draws by unequal
    scores, while the counts are printed."""
    cfg, out, runs = localized
    ev = {v: json.loads((out / v / "eval.json").read_text())["conditions"] for v in runs}
    hits = {v: {c: round(e[c]["recall"]["benchmark"][0] * e[c]["num_queries"]) for c in e} for v, e in ev.items()}
    print("queries within 0.25 m / 2 deg:", hits)
    weighted = [r for r in runs["semantic"] if not r.fallback
                and len({d["semantic_score"] for d in r.retrieved if d["semantic_score"] > 0}) > 1]
    print(f"{len(weighted)} of {len(runs['semantic'])} queries draw by unequal semantic scores")   # measured 5 of 12
    assert weighted, [r.fallback for r in runs["semantic"]]
    scored = [d for r in runs["semantic"] for d in r.retrieved if d["semantic_score"] > 0]
    assert scored and all(d["temp_inliers"] >= cfg.localize.min_temp_inliers for d in scored)


def test_outputs_complete_and_in_submission_format(localized):
    cfg, out, runs = localized
    doc = json.loads((out / "semantic" / "results.json").read_text())
    assert doc["num_queries"] == 12 and len(doc["queries"]) == 12
    poses = read_poses(out / "semantic" / "poses.txt")
    assert set(poses) == {q["name"] for q in doc["queries"] if q["localized"]}
    q = doc["queries"][0]
    assert {"retrieved", "timings", "num_inliers", "reason"} <= set(q)
    assert {"features", "retrieval", "matching", "final_pose", "total"} <= set(q["timings"])
    # the no-semantic variant is timed without the semantic stages it skipped: its total is its own stages
    from semloc.core.localization.localizer import SEMANTIC_STAGES

    for r in runs["no_semantic"]:
        assert not set(SEMANTIC_STAGES) & set(r.timings)
        own = sum(v for k, v in r.timings.items() if k != "total")
        assert own <= r.timings["total"] <= own + 0.05, r.timings
    assert len(q["retrieved"]) == min(cfg.localize.top_k, 19)
    for line in (out / "semantic" / "poses.txt").read_text().splitlines():
        name, *vals = line.split()
        assert name.startswith("query/") and len(vals) == 7


def test_bad_queries_are_recorded_and_the_run_goes_on(tiny_map, tmp_path):
    cfg, comps = tiny_map
    data = tmp_path / "broken"
    shutil.copytree(cfg.dataset.path, data)
    (data / "images" / "query" / "fog" / "0000.jpg").unlink()                                   # missing
    (data / "images" / "query" / "snow" / "0000.jpg").write_bytes(b"\xff\xd8 truncated")          # corrupt
    cv2.imwrite(str(data / "images" / "query" / "dusk" / "0001.jpg"), np.zeros((240, 320, 3), np.uint8))  # no features
    noise = np.random.default_rng(0).integers(0, 255, (240, 320, 3), dtype=np.uint8)
    cv2.imwrite(str(data / "images" / "query" / "night" / "0000.jpg"), noise)                     # no true match
    bcfg = cfg.copy()
    bcfg.dataset.path = str(data)
    bcfg.segmentation.root = str(data)   # the same database in another folder: the same map (core.mapping.fingerprint)
    loc = pipeline.Localizer(bcfg, comps)
    res = {r.name: r for r in loc.run({"run": True})["run"]}
    assert len(res) == 12
    assert res["query/fog/0000.jpg"].error and res["query/snow/0000.jpg"].error and not res["query/dusk/0001.jpg"].error
    assert not res["query/fog/0000.jpg"].localized and "missing or corrupt" in res["query/fog/0000.jpg"].reason
    assert not res["query/snow/0000.jpg"].localized and "missing or corrupt" in res["query/snow/0000.jpg"].reason
    assert not res["query/dusk/0001.jpg"].localized and "2D-3D matches" in res["query/dusk/0001.jpg"].reason
    night = res["query/night/0000.jpg"]
    assert not night.localized or night.num_inliers < 12
    assert sum(r.localized for r in res.values()) >= 4  # the untouched day queries still localize
    block = pipeline.write_results(tmp_path / "out", list(res.values()), {"provenance": loc.provenance(True)},
                                   submission="robotcar")
    assert block["failed"]["all"] == 2 and "failed 2/12" in block["flags"]      # counted, and flagged
    assert len(json.loads((tmp_path / "out" / "results.json").read_text())["queries"]) == 12
    full = [l.split()[0] for l in (tmp_path / "out" / "poses.txt").read_text().splitlines()]
    short = [l.split()[0] for l in (tmp_path / "out" / "submission_robotcar.txt").read_text().splitlines()]
    assert full and all(n.startswith("query/") for n in full) and short == [n.split("/", 1)[1] for n in full]


def test_commands_exit_nonzero_with_one_line_on_unusable_inputs(tmp_path, capsys):
    assert main(["localize", f"dataset.path={tmp_path / 'none'}", f"map_dir={tmp_path}", f"out={tmp_path}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "does not exist" in err[0]
    assert main(["evaluate", f"dataset.path={tmp_path / 'none'}", f"out={tmp_path}"]) == 2


def test_localize_needs_a_map_built_with_the_same_config(tiny_map, tmp_path, capsys):
    cfg, _ = tiny_map
    args = [f"dataset.path={cfg.dataset.path}", f"map_dir={cfg.map_dir}", f"out={tmp_path}"]
    assert main(["localize", *args, "map.voxel_size=0.5"]) == 2
    assert "built with another config" in capsys.readouterr().err
    assert main(["localize", f"dataset.path={cfg.dataset.path}", f"map_dir={tmp_path / 'nomap'}", f"out={tmp_path}"]) == 2
    assert "not a semloc map" in capsys.readouterr().err


def test_covisibility_clustering_partitions_the_retrieved_images_and_localizes(tiny_map):
    cfg, comps = tiny_map
    cfg = cfg.copy()
    cfg.localize.clustering = "covisibility"
    cfg.localize.max_queries = 4            # the day queries
    loc = pipeline.Localizer(cfg, comps)
    res = loc.run({"run": False})["run"]
    names = [d["name"] for d in res[0].retrieved]
    with loc.stores():
        clusters = loc._clusters(names)
    assert sorted(i for c in clusters for i in c) == list(range(len(names)))
    assert [min(c) for c in clusters] == sorted(min(c) for c in clusters)
    gt = Dataset.open(cfg.dataset.path).query_ground_truth()
    ok = [r for r in res if r.localized and r.cam_from_world.errors_to(gt[r.name])[0] < 0.25]
    assert len(ok) >= 2   # without semantic weighting; one cluster's matches only


def test_per_match_semantic_weights_from_a_scorer_plugin(tiny_map, localized):
    """scorer=match_consistency (Toft et al.) weights each match on its own; on the tiny world it
    localizes the day queries and, at night and dusk, at least as many as plain RANSAC does."""
    import semloc

    cfg, comps = tiny_map
    _, _, runs = localized
    mcfg = cfg.copy()
    mcfg.scorer = semloc.compose("localize", ["scorer=match_consistency"]).scorer
    mcomps = semloc.api.components(mcfg)
    assert type(mcomps.scorer).__name__ == "MatchConsistency"
    res = pipeline.Localizer(mcfg, mcomps).run({"run": True})["run"]
    gt = Dataset.open(cfg.dataset.path).query_ground_truth()

    def hits(results, conds):
        return sum(1 for r in results if r.condition in conds and r.localized
                   and r.cam_from_world.errors_to(gt[r.name])[0] < 0.25 and r.cam_from_world.errors_to(gt[r.name])[1] < 2)

    print(f"\nwithin 0.25 m / 2 deg: match consistency day {hits(res, {'day'})}, night+dusk {hits(res, {'night', 'dusk'})}; "
          f"plain RANSAC night+dusk {hits(runs['no_semantic'], {'night', 'dusk'})}, "
          f"image scores {hits(runs['semantic'], {'night', 'dusk'})}")
    assert hits(res, {"day"}) >= 3
    assert hits(res, {"night", "dusk"}) >= hits(runs["no_semantic"], {"night", "dusk"})
    assert all("semantic_weights" in r.timings for r in res if r.num_matches)


def test_query_feature_cache_is_reused_and_invalidated_by_the_image_file(tiny_map, tmp_path):
    cfg, comps = tiny_map
    c = cfg.copy()
    c.localize.max_queries = 2
    c.localize.query_cache = str(tmp_path / "qc")
    first = pipeline.Localizer(c, comps).run({"run": False})["run"]
    entries = list((tmp_path / "qc").glob("*/*.npz"))      # one folder per feature config, one file per query
    assert len(entries) == 2 and len({e.parent for e in entries}) == 1 and not list((tmp_path / "qc").rglob("*.tmp"))
    sift = comps.features["rootsift"]

    def boom(image):
        raise RuntimeError("extracted again")

    orig, sift.extract = sift.extract, boom
    try:
        again = pipeline.Localizer(c, comps).run({"run": False})["run"]
        assert [r.localized for r in again] == [r.localized for r in first]
        assert all(np.allclose(a.cam_from_world.matrix, b.cam_from_world.matrix) for a, b in zip(first, again) if a.localized)
        print([(a.timings["features"], b.timings["features"]) for a, b in zip(first, again)])
        assert all(b.timings["features"] >= 0.5 * a.timings["features"] for a, b in zip(first, again))   # the cost is still reported
        img = Dataset.open(cfg.dataset.path).root / "images" / first[0].name
        import os
        st = img.stat()
        os.utime(img, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))   # the file changed: extract again
        try:
            changed = pipeline.Localizer(c, comps).run({"run": False})["run"]
        finally:
            os.utime(img, ns=(st.st_atime_ns, st.st_mtime_ns))
        assert "extracted again" in changed[0].reason and changed[1].localized == first[1].localized
        second = next(e for e in entries if first[1].name.replace("/", "|") in e.name)
        second.write_bytes(second.read_bytes()[:100])              # a damaged entry is extracted again
        assert "extracted again" in pipeline.Localizer(c, comps).run({"run": False})["run"][1].reason
    finally:
        sift.extract = orig


def test_same_seed_same_poses_on_a_rerun_and_without_faiss(localized, monkeypatch):
    """A second run, with faiss hidden (numpy retrieval), gives bit-identical poses and inlier counts."""
    from semloc.core import nn_index

    cfg, _, runs = localized
    monkeypatch.setattr(nn_index, "_faiss", lambda: None)
    loc = pipeline.Localizer(cfg, semloc.api.components(cfg))
    assert loc.c.retrieval._nn.backend == "numpy"
    again = {r.name: r for r in loc.run({"semantic": True})["semantic"]}
    for r in runs["semantic"]:
        a = again[r.name]
        assert [d["name"] for d in a.retrieved] == [d["name"] for d in r.retrieved]
        assert a.localized == r.localized and a.num_inliers == r.num_inliers
        if r.localized:
            assert np.array_equal(a.cam_from_world.qvec, r.cam_from_world.qvec)
            assert np.array_equal(a.cam_from_world.tvec, r.cam_from_world.tvec)


def test_a_dataset_without_depth_or_label_files_fails_before_any_part_naming_the_fix(tiny_world, tmp_path):
    """map=depth on a dataset with no depth files (a user's photos) and segmentation=label_files without label
    maps stop before features are computed, and say which option builds without them."""
    import shutil

    import pytest

    import semloc
    from semloc import pipeline
    from semloc.core.errors import DatasetError

    photos = tmp_path / "photos"
    shutil.copytree(tiny_world, photos, ignore=shutil.ignore_patterns("depth", "semantics", "synthetic.json"))
    for extra, match in ((["map=depth", "segmentation=synth"], "map=depth reads the dataset's depth files.*map=mvs"),
                         (["map=mvs", "segmentation=label_files"],
                          "label_files reads label maps.*semantic=false localize.drop_dynamic_matches=false")):
        cfg = semloc.compose("build-map", [f"dataset.path={photos}", f"map_dir={tmp_path / 'map'}", *extra])
        with pytest.raises(DatasetError, match=match):
            pipeline.build_map(cfg, semloc.api.components(cfg))
        assert not (tmp_path / "map" / "features.h5").exists() and not (tmp_path / "map" / "staging").exists()
