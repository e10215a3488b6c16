"""core.io.nvm on a hand-written NVM_V3 file: cameras (focal length, world-to-camera quaternion, camera centre,
radial k), points with their measurements, several models, and the COLMAP model made of them. Every pose
and pixel below is computed by hand from the format's convention (module docstring): q rotates world to
camera, (cx, cy, cz) is the camera centre so t = -R c, measurements are pixels from the top-left corner with
the principal point at the image centre, VisualSFM undistorts m as m (1 + k |m|^2). Malformed files are
test_fuzz_readers.py's."""
from __future__ import annotations

import numpy as np
import pytest

from semloc.core.errors import DatasetError
from semloc.core.io import nvm

# camera a: identity rotation, centre (1, 2, 3), f 500, 640x480 images, k 0
# camera b: q = (1, 0, 1, 0) (not unit: 90 degrees about y once normalized), centre (4, 0, -2), f 400, 800x600, k 0.05
# camera c: q = (0, 0, 0, 1): 180 degrees about z, centre 0, f 300, a 10-field line (no trailing 0), k -0.1
# point 0 at (1.2, 1.9, 8): in a, (0.2, -0.1, 5) -> pixel (500*0.04 + 320, 500*-0.02 + 240) = (340, 230)
# point 1 at (-1, 0, -2): 5 m along b's optical axis -> b's principal point (400, 300)
# point 2: b's measured (distorted) m_d = (0.5, 0.25) focal units = pixel (600, 400); VisualSFM's undistorted
#   m_u = m_d (1 + 0.05 * 0.3125) = (0.5078125, 0.25390625); at depth 4: x_cam = (2.03125, 1.015625, 4),
#   X = R_b^T (x_cam - t_b) = (0, 1.015625, 0.03125)
# point 3: no observation
TEXT = """NVM_V3 FixedK 500 320 500 240

3
./db/a.jpg 500 1 0 0 0 1 2 3 0 0
db/b.jpg 400 1 0 1 0 4 0 -2 0.05 0
db/c.jpg 300 0 0 0 1 0 0 0 -0.1

4
1.2 1.9 8 255 128 0 2 0 7 340 230 1 3 100.5 200.25
-1 0 -2 10 20 30 1 1 0 400 300
0 1.015625 0.03125 1 2 3 1 1 5 600 400
5 5 5 0 0 0 0

1
night/d.jpg 100 1 0 0 0 0 0 0 0 0
0

0
ply
format ascii 1.0
this is not NVM and is never read
"""

R_B = np.array([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]])     # 90 degrees about y: x_cam = (X_z, X_y, -X_x)
SIZES = {"db/a.jpg": (640, 480), "db/b.jpg": (800, 600), "db/c.jpg": (320, 240)}


@pytest.fixture
def models(tmp_path):
    (tmp_path / "model.nvm").write_text(TEXT)
    return nvm.read_nvm(tmp_path / "model.nvm")


def test_every_model_in_file_order_and_nothing_after_the_terminating_zero(models):
    assert len(models) == 2
    assert [c.name for c in models[0].cameras] == ["db/a.jpg", "db/b.jpg", "db/c.jpg"]    # "./" dropped
    assert [c.name for c in models[1].cameras] == ["night/d.jpg"]
    assert models[1].xyz.shape == (0, 3) and models[1].tracks == [] and models[1].measurements == []


def test_camera_focal_and_radial(models):
    a, b, c = models[0].cameras
    assert (a.focal, b.focal, c.focal) == (500.0, 400.0, 300.0)
    assert (a.radial, b.radial, c.radial) == (0.0, 0.05, -0.1)


def test_cam_from_world_is_the_quaternion_and_minus_r_times_the_centre(models):
    a, b, c = (cam.cam_from_world for cam in models[0].cameras)
    np.testing.assert_allclose(a.R, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(a.tvec, [-1, -2, -3], atol=1e-12)
    np.testing.assert_allclose(b.qvec, [np.sqrt(0.5), 0, np.sqrt(0.5), 0], atol=1e-12)
    np.testing.assert_allclose(b.R, R_B, atol=1e-12)
    np.testing.assert_allclose(b.tvec, [2, 0, 4], atol=1e-12)         # -R_B (4, 0, -2) = -(-2, 0, -4)
    np.testing.assert_allclose(c.R, np.diag([-1.0, -1, 1]), atol=1e-12)
    np.testing.assert_allclose(c.tvec, 0, atol=1e-12)
    for cam, centre in zip((a, b, c), ([1, 2, 3], [4, 0, -2], [0, 0, 0])):
        np.testing.assert_allclose(cam.center, centre, atol=1e-12)
        np.testing.assert_allclose(cam.transform(np.array([centre], float)), 0, atol=1e-12)


def test_camera_b_looks_along_minus_world_x(models):
    b = models[0].cameras[1].cam_from_world
    np.testing.assert_allclose(b.transform(np.array([[-1.0, 0, -2]])), [[0, 0, 5]], atol=1e-12)   # 5 m ahead
    np.testing.assert_allclose(b.transform(np.array([[0.0, 1.015625, 0.03125]])), [[2.03125, 1.015625, 4]], atol=1e-12)


def test_points_colours_and_tracks(models):
    m = models[0]
    np.testing.assert_array_equal(m.xyz, [[1.2, 1.9, 8], [-1, 0, -2], [0, 1.015625, 0.03125], [5, 5, 5]])
    assert m.rgb.dtype == np.uint8
    np.testing.assert_array_equal(m.rgb, [[255, 128, 0], [10, 20, 30], [1, 2, 3], [0, 0, 0]])
    assert [t.tolist() for t in m.tracks] == [[[0, 7], [1, 3]], [[1, 0]], [[1, 5]], []]
    assert all(t.dtype.kind == "i" and t.shape[1:] == (2,) for t in m.tracks)
    assert [u.tolist() for u in m.measurements] == [[[340, 230], [100.5, 200.25]], [[400, 300]], [[600, 400]], []]
    assert m.tracks[3].shape == (0, 2) and m.measurements[3].shape == (0, 2)


def test_measurements_are_top_left_pixels_with_the_principal_point_at_the_centre(models):
    """The pinhole projection by hand with the poses read: point 0 in camera a, point 1 in camera b."""
    m = models[0]
    for pid, (cam_index, meas) in ((0, (0, m.measurements[0][0])), (1, (1, m.measurements[1][0]))):
        cam = m.cameras[cam_index]
        w, h = SIZES[cam.name]
        x = cam.cam_from_world.transform(m.xyz[pid : pid + 1])[0]
        np.testing.assert_allclose([cam.focal * x[0] / x[2] + w / 2, cam.focal * x[1] / x[2] + h / 2], meas, atol=1e-9)


def test_nvm_camera_is_simple_radial_centred_with_the_opposite_k(models):
    a, b, c = models[0].cameras
    cam = nvm.nvm_camera(b, 800, 600)
    assert (cam.model, cam.width, cam.height) == ("SIMPLE_RADIAL", 800, 600)
    np.testing.assert_allclose(cam.params, [400, 400, 300, -0.05])
    np.testing.assert_allclose(nvm.nvm_camera(c, 321, 240).params, [300, 160.5, 120, 0.1])


def test_the_opposite_k_reprojects_a_visualsfm_measurement_to_first_order(models):
    """COLMAP's SIMPLE_RADIAL, written out: m = m_u (1 + k' |m_u|^2), pixel f m + (cx, cy); with k' = -k it
    lands within a fraction of a pixel of the measurement VisualSFM's undistortion was made from, with
    k' = +k some 6 px away."""
    m = models[0]
    b = m.cameras[1]
    f, cx, cy, k = nvm.nvm_camera(b, 800, 600).params
    x = b.cam_from_world.transform(m.xyz[2:3])[0]
    mu = x[:2] / x[2]
    np.testing.assert_allclose(mu, [0.5078125, 0.25390625], atol=1e-12)

    def pixel(kk):
        return f * mu * (1 + kk * mu @ mu) + [cx, cy]

    assert np.linalg.norm(pixel(k) - m.measurements[2][0]) < 0.3
    assert np.linalg.norm(pixel(-k) - m.measurements[2][0]) > 5


def test_a_file_may_end_after_its_cameras(tmp_path):
    (tmp_path / "c.nvm").write_text("NVM_V3\n1\nq.jpg 100 1 0 0 0 0 0 0 0 0\n")
    (only,) = nvm.read_nvm(tmp_path / "c.nvm")
    assert [c.name for c in only.cameras] == ["q.jpg"]
    assert only.xyz.shape == (0, 3) and only.rgb.shape == (0, 3) and only.tracks == []


def test_to_colmap_by_hand(models):
    m = models[0]
    cams = {c.name: nvm.nvm_camera(c, *SIZES[c.name]) for c in m.cameras}
    col = nvm.to_colmap(m, cams, rename=lambda n: "images/" + n)
    assert sorted(col.images) == [1, 2, 3]
    assert [col.images[i].name for i in (1, 2, 3)] == ["images/db/a.jpg", "images/db/b.jpg", "images/db/c.jpg"]
    assert len(col.cameras) == 3 and [col.cameras[col.images[i].camera_id].width for i in (1, 2, 3)] == [640, 800, 320]
    # image 1 (a) sees point 0 as its feature 7; image 2 (b) features 0 (point 1), 3 (point 0), 5 (point 2):
    # 2D points in feature-index order, point ids 1-based
    np.testing.assert_array_equal(col.images[1].points2d, [[340, 230]])
    np.testing.assert_array_equal(col.images[1].point3d_ids, [1])
    np.testing.assert_array_equal(col.images[2].points2d, [[400, 300], [100.5, 200.25], [600, 400]])
    np.testing.assert_array_equal(col.images[2].point3d_ids, [2, 1, 3])
    assert col.images[3].points2d.shape == (0, 2) and len(col.images[3].point3d_ids) == 0
    assert [t.tolist() for t in col.tracks] == [[[1, 0], [2, 1]], [[2, 0]], [[2, 2]], []]
    np.testing.assert_array_equal(col.point_ids, [1, 2, 3, 4])
    np.testing.assert_array_equal(col.xyz, m.xyz)
    np.testing.assert_array_equal(col.rgb, m.rgb)
    for i, cam in zip((1, 2, 3), m.cameras):
        np.testing.assert_allclose(col.images[i].cam_from_world.matrix, cam.cam_from_world.matrix)


def test_to_colmap_shares_equal_intrinsics_and_names_missing_ones(models):
    m = models[0]
    same = nvm.nvm_camera(m.cameras[0], 640, 480)
    col = nvm.to_colmap(m, {c.name: same for c in m.cameras})
    assert len(col.cameras) == 1 and {im.camera_id for im in col.images.values()} == {1}
    with pytest.raises(DatasetError, match=r"the files: no intrinsics for NVM image\(s\) \['db/c.jpg'\]"):
        nvm.to_colmap(m, {"db/a.jpg": same, "db/b.jpg": same}, source="the files")
