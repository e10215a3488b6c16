"""Dataset loader errors name the broken piece and the fix."""
from __future__ import annotations

import shutil

import cv2
import numpy as np
import pytest

from semloc.core.errors import DatasetError
from semloc.core.io import dataset
from semloc.core.io.colmap_model import ColmapImage, ColmapModel, write_text
from semloc.core.io.dataset import Dataset
from semloc.core.types import Camera, ImageRecord, Pose


@pytest.fixture
def small(tmp_path):
    cam = Camera("PINHOLE", 16, 12, [10, 10, 8, 6])
    write_text(ColmapModel({1: cam}, {1: ColmapImage("db/a.png", 1, Pose.identity())}), tmp_path / "sparse")
    for name in ("db/a.png", "query/night/q.png"):
        dataset.write_image(tmp_path / "images" / name, np.full((12, 16, 3), 80, np.uint8))
    qcam = Camera("SIMPLE_RADIAL", 16, 12, [12, 8, 6, 0.01])
    dataset.write_queries(tmp_path / dataset.QUERIES, [ImageRecord("query/night/q.png", qcam)])
    dataset.write_conditions(tmp_path / dataset.CONDITIONS, {"query/night/q.png": "night"})
    dataset.write_poses(tmp_path / dataset.GROUND_TRUTH, {"query/night/q.png": Pose.identity()})
    return tmp_path


def test_opens_and_reads(small):
    ds = Dataset.open(small)
    assert [r.name for r in ds.database] == ["db/a.png"] and ds.queries[0].condition == "night"
    assert ds.queries[0].camera.model == "SIMPLE_RADIAL" and ds.queries[0].cam_from_world is None
    assert ds.image("query/night/q.png").pixels.shape == (12, 16, 3)
    assert np.allclose(ds.query_ground_truth()["query/night/q.png"].qvec, [1, 0, 0, 0])


def test_missing_image_is_named(small):
    (small / "images" / "db" / "a.png").unlink()
    with pytest.raises(DatasetError, match=r"database image\(s\) of .*sparse not found under .*images.*db/a.png"):
        Dataset.open(small)


def test_missing_query_image_is_left_to_the_localizer(small, caplog):
    (small / "images" / "query" / "night" / "q.png").unlink()
    ds = Dataset.open(small)
    assert "1 query image(s) not found" in caplog.text
    with pytest.raises(DatasetError, match="missing or corrupt"):
        ds.image("query/night/q.png")


def test_corrupt_image_and_wrong_size(small):
    ds = Dataset.open(small)
    (small / "images" / "db" / "a.png").write_bytes(b"not a png")
    with pytest.raises(DatasetError, match="missing or corrupt"):
        ds.image("db/a.png")
    cv2.imwrite(str(small / "images" / "db" / "a.png"), np.zeros((10, 16, 3), np.uint8))
    with pytest.raises(DatasetError, match="fix the intrinsics or the image"):
        ds.image("db/a.png")


def test_bad_query_lines(small):
    (small / dataset.QUERIES).write_text("query/night/q.png FISHEYE 16 12 1 2 3\n")
    with pytest.raises(DatasetError, match=r"queries_with_intrinsics.txt:1: query 'query/night/q.png': camera model 'FISHEYE'"):
        Dataset.open(small)
    (small / dataset.QUERIES).write_text("query/night/q.png PINHOLE\n")
    with pytest.raises(DatasetError, match="expected `name MODEL WIDTH HEIGHT"):
        Dataset.open(small)
    (small / dataset.QUERIES).unlink()
    with pytest.raises(DatasetError, match="queries_with_intrinsics.txt is missing"):
        Dataset.open(small)


def test_missing_folder_and_model(small, tmp_path):
    with pytest.raises(DatasetError, match="set dataset.path="):
        Dataset.open(tmp_path / "nope")
    shutil.rmtree(small / "sparse")
    with pytest.raises(DatasetError, match="no COLMAP model"):
        Dataset.open(small)
