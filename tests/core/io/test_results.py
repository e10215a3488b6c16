"""results.json's writer: the same JSON as the standard library writes, numeric lists kept on one line."""
from __future__ import annotations

import json
import math

import numpy as np

from semloc.core.io.results import QueryResult, dumps, segmentation_path, write_results


def test_dumps_reads_back_as_the_standard_librarys_json():
    doc = {"a": [1, 2.5, None, True], "pose": [1.0, 0.0, 0.0, 0.0, -1.5, 2e-7, 3e12],
           "inliers": {"sift": [[10.5, 20.1], [0.0, -3.0]], "r2d2": []}, "empty": {}, "none": None,
           "nested": [{"x": [[1, [2, 3]]]}, "text [1, 2]  with  spaces", []], "uni": "nuit ☾ \"q\"\n",
           "bad": [math.inf, -math.inf], "mixed": [1, "two", [3]]}
    text = dumps(doc)
    assert json.loads(text) == json.loads(json.dumps(doc))
    assert '"sift": [[10.5, 20.1], [0.0, -3.0]]' in text          # a query's inliers: one line per kind
    nan = json.loads(dumps({"v": [math.nan]}))["v"][0]
    assert math.isnan(nan)


def test_write_results_puts_inliers_and_the_segmentation_beside_the_poses(tmp_path):
    """A query's inlier keypoints go into results.json rounded to 0.1 px; its label map (PNG bytes) to
    RESULTS/segmentation/<name>.png, which results.json names; a query without either has none."""
    import cv2

    labels = np.arange(12, dtype=np.uint8).reshape(3, 4)
    png = cv2.imencode(".png", labels)[1].tobytes()
    a = QueryResult("query/night/0001.jpg", "night", inliers={"sift": np.array([[1.04, 2.06], [3.0, 4.56]]), "r2d2": np.zeros((0, 2))},
                    segmentation_png=png)
    b = QueryResult("query/day/0002.jpg", "day")
    write_results(tmp_path, [a, b], {"provenance": {}})
    doc = json.loads((tmp_path / "results.json").read_text())
    qa, qb = doc["queries"]
    assert qa["inliers"] == {"sift": [[1.0, 2.1], [3.0, 4.6]], "r2d2": []}
    assert qa["segmentation"] == segmentation_path(a.name) == "segmentation/query/night/0001.png"
    np.testing.assert_array_equal(cv2.imread(str(tmp_path / qa["segmentation"]), cv2.IMREAD_UNCHANGED), labels)
    assert qb["inliers"] == {} and qb["segmentation"] is None
    assert not list(tmp_path.rglob("*.tmp"))
