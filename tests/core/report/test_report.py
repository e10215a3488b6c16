"""`semloc report` on the tiny world's results, opened in a real headless browser; what results.json
gained for it, checked against the dataset and the query's own keypoints; `semloc export-map`."""
from __future__ import annotations

import json
from pathlib import Path
from urllib.parse import unquote

import cv2
import numpy as np
import pytest

from semloc.cli import main
from semloc.core.io.dataset import Dataset
from semloc.core.report import figures, slug


@pytest.fixture(scope="module")
def report(tiny_results, tmp_path_factory):
    """The report of the tiny world's two runs (semantic, no_semantic), written by the CLI."""
    _, results, _ = tiny_results
    out = tmp_path_factory.mktemp("report")
    assert main(["report", str(results), f"out={out}"]) == 0
    return out


@pytest.mark.slow
def test_report_opens_in_a_browser_with_every_picture_and_a_section_per_query(browser, tiny_results, report):
    """index.html and both run pages load without a console error, page error or failed request; every
    <img> decodes in the browser and its file exists and is not blank; each run page has one section per
    query of its results.json; each page's header shows every provenance flag of the runs it shows."""
    _, results, _ = tiny_results
    docs = {run: json.loads((results / run / "results.json").read_text()) for run in ("semantic", "no_semantic")}
    page = browser.new_page()
    problems: list[str] = []
    page.on("console", lambda m: problems.append(f"console {m.type}: {m.text}") if m.type == "error" else None)
    page.on("pageerror", lambda e: problems.append(f"page error: {e}"))
    page.on("requestfailed", lambda r: problems.append(f"request failed: {r.url} {r.failure}"))
    checked = set()
    for name, runs in {"index.html": list(docs), "semantic.html": ["semantic"], "no_semantic.html": ["no_semantic"]}.items():
        page.goto((report / name).as_uri())
        page.evaluate("document.querySelectorAll('img').forEach(i => { i.loading = 'eager'; })")   # lazy ones too
        page.wait_for_function("Array.from(document.images).every(i => i.complete)", timeout=60_000)
        images = page.evaluate("Array.from(document.images).map(i => [i.getAttribute('src'), i.naturalWidth])")
        assert images, name
        for src, width in images:
            assert width > 0, f"{name}: {src} does not decode in the browser"
            path = report / unquote(src)
            if path not in checked:
                pixels = cv2.imread(str(path), cv2.IMREAD_COLOR)
                assert pixels is not None and pixels.std() > 1.0, f"{name}: {src} is missing or blank"
                checked.add(path)
        head = page.locator("header.provenance").inner_text()
        for run in runs:
            flags = docs[run]["provenance"]["flags"]
            assert flags and all(f in head for f in flags), (name, run, head)
        if name != "index.html":
            assert page.locator("section.query").count() == len(docs[runs[0]]["queries"]) == 12
    assert not problems, problems
    conds = {"all"} | set(json.loads((results / "semantic" / "eval.json").read_text())["conditions"])
    assert {report / f"charts/recall_{c}.png" for c in conds} <= checked      # a curve per condition
    assert report / "charts/time.png" in checked


def test_failures_come_first(tiny_results, report):
    """A run page lists its queries that have no pose, or one beyond the finest threshold, before the right ones."""
    _, results, _ = tiny_results
    ev = json.loads((results / "semantic" / "eval.json").read_text())
    text = (report / "semantic.html").read_text()
    pos = {q: text.index(f'id="q-{slug(q)}"') for q in ev["errors"]}
    right = [q for q, (p, r) in ev["errors"].items() if p <= 0.25 and r <= 2]   # the tiny world: standard thresholds
    wrong = [q for q in ev["errors"] if q not in right]
    assert right and wrong and max(pos[q] for q in wrong) < min(pos[q] for q in right)


def test_results_hold_the_inlier_keypoints_and_the_segmentation_used(tiny_results, tiny_map, report):
    """results.json's `inliers` are keypoints RootSIFT finds in the query (within 0.05 px per axis: rounded to 0.1), as many
    per kind as inliers_by_kind says; the segmentation file is the query's label file the run read
    (segmentation=label_files); the report's inlier picture has SIFT's colour at every isolated inlier."""
    cfg, results, _ = tiny_results
    _, comps = tiny_map
    ds = Dataset.open(cfg.dataset.path)
    doc = json.loads((results / "semantic" / "results.json").read_text())
    sift = comps.features["rootsift"]
    checked = 0
    for q in doc["queries"]:
        labels = cv2.imread(str(results / "semantic" / q["segmentation"]), cv2.IMREAD_UNCHANGED)
        assert labels is not None, q["segmentation"]
        np.testing.assert_array_equal(labels, ds.semantics(q["name"]))
        if not q["localized"]:
            continue
        inl = np.array(q["inliers"]["rootsift"]).reshape(-1, 2)
        assert {k: len(v) for k, v in q["inliers"].items()} == q["inliers_by_kind"] and len(inl) == q["num_inliers"]
        kp = sift.extract(ds.image(q["name"])).keypoints
        d = np.abs(inl[:, None] - kp[None]).max(axis=2).min(axis=1)     # per axis: rounded to 0.1 px
        assert d.max() <= 0.0501, (q["name"], d.max())
        picture = cv2.imread(str(report / "semantic" / f"{slug(q['name'])}.inliers.png"))[..., ::-1].astype(int)
        gap = np.linalg.norm(inl[:, None] - inl[None], axis=2) + np.eye(len(inl)) * 1e9
        alone = inl[gap.min(1) > 2 * figures.MARKER_RADIUS + 2]
        for x, y in alone:
            assert tuple(picture[int(y), int(x)]) == figures.KIND_COLOURS["rootsift"], (q["name"], x, y)
        checked += len(alone)
    assert checked >= 30, checked
    nosem = json.loads((results / "no_semantic" / "results.json").read_text())
    assert all(q["segmentation"] for q in nosem["queries"])   # the shared run segmented every query once


def test_export_map_writes_the_points_in_the_cityscapes_palette(tiny_map, tmp_path, capsys):
    """open3d reads the exported PLY: the map's points, each in its class's official Cityscapes colour
    (cityscapesScripts' labels.py, written out here), the train id as `label`."""
    import open3d as o3d

    from semloc.core.io.mapdir import read_points_ply

    cfg, _ = tiny_map
    official = {0: (128, 64, 128), 1: (244, 35, 232), 2: (70, 70, 70), 3: (102, 102, 156), 4: (190, 153, 153),
                5: (153, 153, 153), 6: (250, 170, 30), 7: (220, 220, 0), 8: (107, 142, 35), 9: (152, 251, 152)}
    out = tmp_path / "map.ply"
    assert main(["export-map", str(cfg.map_dir), f"out={out}"]) == 0
    pts = read_points_ply(Path(cfg.map_dir) / "points.ply")
    cloud = o3d.io.read_point_cloud(str(out))
    np.testing.assert_allclose(np.asarray(cloud.points), pts.xyz, atol=1e-4)
    rgb = np.round(np.asarray(cloud.colors) * 255).astype(int)
    present = [c for c in official if np.any(pts.labels == c)]
    assert len(present) >= 4, present
    for c in present:
        assert np.all(rgb[pts.labels == c] == official[c]), c
    assert main(["export-map", str(cfg.map_dir), f"out={tmp_path / 'map.txt'}"]) == 2
    assert "must end in .ply" in capsys.readouterr().err
