"""COLMAP model files: text and binary round trips (with points and tracks), read back by pycolmap."""
from __future__ import annotations

import numpy as np
import pytest

from semloc.core.errors import DatasetError
from semloc.core.io import colmap
from semloc.core.io.colmap_model import ColmapImage, ColmapModel, read_binary, read_model, read_text, write_binary, write_text
from semloc.core.types import Camera, Pose


def sample_model() -> ColmapModel:
    rng = np.random.default_rng(0)
    cams = {1: Camera("SIMPLE_RADIAL", 640, 480, [500.5, 320, 240, 0.01]), 3: Camera("PINHOLE", 100, 80, [90, 91, 50, 40])}
    images = {
        2: ColmapImage("db/a b.jpg", 1, Pose(rng.normal(size=4), rng.normal(size=3)), rng.uniform(0, 400, (5, 2)),
                       np.array([7, -1, 9, -1, -1])),
        5: ColmapImage("db/c.jpg", 3, Pose(rng.normal(size=4), rng.normal(size=3)), np.array([[10.5, 20.25]]), np.array([9])),
    }
    m = ColmapModel(cams, images)
    m.point_ids, m.xyz = np.array([7, 9]), rng.normal(size=(2, 3))
    m.rgb, m.error = np.array([[1, 2, 3], [250, 0, 9]], np.uint8), np.array([0.5, 1.25])
    m.tracks = [np.array([[2, 0]]), np.array([[2, 2], [5, 0]])]
    return m


def assert_same(a: ColmapModel, b: ColmapModel) -> None:
    assert a.cameras.keys() == b.cameras.keys() and a.images.keys() == b.images.keys()
    for k in a.cameras:
        assert a.cameras[k].model == b.cameras[k].model and np.array_equal(a.cameras[k].params, b.cameras[k].params)
    for k, im in a.images.items():
        other = b.images[k]
        assert im.name == other.name and im.camera_id == other.camera_id
        assert np.array_equal(im.cam_from_world.qvec, other.cam_from_world.qvec)
        assert np.array_equal(im.points2d, other.points2d) and np.array_equal(im.point3d_ids, other.point3d_ids)
    assert np.array_equal(a.point_ids, b.point_ids) and np.array_equal(a.xyz, b.xyz) and np.array_equal(a.rgb, b.rgb)
    assert all(np.array_equal(x, y) for x, y in zip(a.tracks, b.tracks))


@pytest.mark.parametrize("write,read", [(write_text, read_text), (write_binary, read_binary)])
def test_round_trip_is_exact(tmp_path, write, read):
    m = sample_model()
    if write is write_text:
        with pytest.raises(DatasetError, match="whitespace"):
            write(m, tmp_path)
        m.images[2].name = "db/a_b.jpg"
    write(m, tmp_path)
    assert_same(m, read(tmp_path))
    assert_same(m, read_model(tmp_path))


def test_pycolmap_reads_our_binary_and_text(tmp_path):
    m = sample_model()
    for fmt, writer in (("bin", write_binary), ("txt", write_text)):
        if fmt == "txt":
            m.images[2].name = "db/a_b.jpg"
        writer(m, tmp_path / fmt)
        got = colmap.read_reconstruction(tmp_path / fmt)
        assert set(got) == {m.images[2].name, "db/c.jpg"}
        cam, pose = got["db/c.jpg"]
        assert cam.model == "PINHOLE" and np.allclose(cam.params, [90, 91, 50, 40])
        assert np.allclose(pose.matrix, m.images[5].cam_from_world.matrix, atol=1e-12)


def test_unsupported_camera_model_is_named(tmp_path):
    (tmp_path / "cameras.txt").write_text("1 OPENCV_FISHEYE 10 10 5 5 5 5 0 0 0 0\n")
    (tmp_path / "images.txt").write_text("")
    with pytest.raises(DatasetError, match="camera 1 uses model OPENCV_FISHEYE.*image_undistorter"):
        read_text(tmp_path)
    with pytest.raises(DatasetError, match="no COLMAP model"):
        read_model(tmp_path / "nothing")
