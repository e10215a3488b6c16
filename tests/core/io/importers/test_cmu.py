"""Extended CMU Seasons, one slice: a tiny dataset in the layout and line formats its readme documents."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from semloc.core.errors import DatasetError
from semloc.core.io import dataset, importers
from semloc.core.io.dataset import Dataset

AACHEN = ("data", "kapture_samples", "Aachen-Day-Night")


def _jpg(path, w=64, h=48):
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.full((h, w, 3), 128, np.uint8))


def test_extended_cmu_seasons_slice(tmp_path):
    root = tmp_path / "cmu"
    sl = root / "slice2"
    (sl / "camera-poses").mkdir(parents=True)
    (root / "intrinsics.txt").write_text(
        "# Camera ID, model, width, height, fx fy cx cy k1 k2 p1 p2\n"
        "c0 OPENCV 1024 768 868.993378 866.063001 525.942323 420.042529 -0.399431 0.188924 0.000153 0.000571\n"
        "c1 OPENCV 1024 768 873.382641 876.489513 529.324138 397.272397 -0.397066 0.181925 0.000176 -0.000579\n")
    db_line = "img_00122_c0_1303398475046031us.jpg 0.636779 0.569692 0.379586 -0.354792 -85.392177 55.210379 -2.980700"
    (sl / "ground-truth-database-images-slice2.txt").write_text(db_line + "\n")
    queries = ["img_01234_c1_1287503834101237us.jpg", "img_01235_c0_1287503834101300us.jpg"]
    (sl / "test-images-slice2.txt").write_text("\n".join(queries) + "\n")
    (sl / "camera-poses" / "slice2_query.txt").write_text(f"{queries[0]} 1 0 0 0 1.0 2.0 3.0\n")
    _jpg(sl / "database" / db_line.split()[0])
    for q in queries:
        _jpg(sl / "query" / q)
    ds = Dataset.open(importers.import_cmu(root, 2, tmp_path / "out"))
    (r,) = ds.database
    assert r.name == "database/img_00122_c0_1303398475046031us.jpg" and r.camera.model == "OPENCV"
    np.testing.assert_allclose(r.cam_from_world.center, [-85.392177, 55.210379, -2.980700], atol=1e-9)
    q = np.array([0.636779, 0.569692, 0.379586, -0.354792])
    np.testing.assert_allclose(r.cam_from_world.qvec, q / np.linalg.norm(q), atol=1e-12)
    assert [(x.name, x.condition, x.camera.params[0]) for x in ds.queries] == [
        ("query/" + queries[0], "urban", 873.382641), ("query/" + queries[1], "urban", 868.993378)]
    gt = ds.query_ground_truth()
    assert list(gt) == ["query/" + queries[0]] and np.allclose(gt["query/" + queries[0]].center, [1, 2, 3])
    assert importers.cmu_region(12) == "suburban" and importers.cmu_region(20) == "park"
    assert dataset.submission_name("query/" + queries[0], "cmu") == queries[0]
    with pytest.raises(DatasetError, match="does not name a camera"):
        (sl / "test-images-slice2.txt").write_text("img_1_c7_1us.jpg\n")
        importers.import_cmu(root, 2, tmp_path / "out2")
