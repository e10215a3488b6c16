"""The report's pictures, pixel by pixel: markers where the keypoints are, projected points where a hand
computation puts them."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from semloc.core.io.mapdir import SemanticPoints
from semloc.core.report import figures
from semloc.core.semantic import semantic_projection, semantic_score
from semloc.core.types import Camera, Pose


def _read(path) -> np.ndarray:
    return cv2.cvtColor(cv2.imread(str(path), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB).astype(int)


def _blobs(img: np.ndarray, colour) -> np.ndarray:
    """Centroids (x, y) in COLMAP pixel coordinates (pixel j covers [j, j + 1)) of the regions of `colour`."""
    mask = (np.abs(img - np.array(colour)).max(axis=2) <= 2).astype(np.uint8)
    n, _, _, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
    return centroids[1:] + 0.5


@pytest.mark.parametrize("scale", [1.0, 0.5])
def test_inlier_markers_lie_at_the_keypoints_in_their_kinds_colours(tmp_path, scale):
    """Two kinds' keypoints (given, away from each other) on a uniform grey image: each marker is a disc of
    its kind's colour on its keypoint (times the picture's scale), one per keypoint, and the image is
    untouched away from them. The keypoints sit on pixel corners and centres (integer and odd coordinates:
    at scale 0.5 they swap), where the disc's solid pixels are symmetric about the keypoint: their centroid
    is the keypoint within 0.1 px, and the half-pixel slip of a wrong pixel convention shows."""
    pixels = np.full((150, 200, 3), 120, np.uint8)
    kp = {"sift": np.array([[21.0, 31.0], [100.0, 61.0], [181.0, 20.0]]),
          "r2d2": np.array([[151.0, 121.0], [60.0, 120.0]])}
    path = figures.inlier_picture(pixels, kp, tmp_path / "inl.png", scale)
    img = _read(path)
    assert img.shape == (round(150 * scale), round(200 * scale), 3)
    colours = figures.kind_colours(list(kp))
    assert colours["sift"] != colours["r2d2"]
    for kind, points in kp.items():
        found = _blobs(img, colours[kind])
        assert len(found) == len(points), (kind, found)
        for p in points * scale:
            d = np.linalg.norm(found - p, axis=1).min()
            assert d <= 0.1, (kind, p, found)
            x, y = np.floor(p).astype(int)
            assert tuple(img[y, x]) == colours[kind]
    far = np.ones(img.shape[:2], bool)
    yy, xx = np.mgrid[: img.shape[0], : img.shape[1]]
    for p in np.concatenate(list(kp.values())) * scale:
        far &= np.hypot(xx + 0.5 - p[0], yy + 0.5 - p[1]) > figures.MARKER_RADIUS + 2
    assert np.all(img[far] == 120)


def test_semantic_projection_and_its_picture_by_hand(tmp_path):
    """Four map points in front of an identity camera (f = 100, principal point (50, 40)): the score counts
    (0, 0, 10) -> (50, 40), a building on building (agrees), and (1, 0, 10) -> (60, 40), vegetation on
    building (disagrees); (0, -2, 10) -> (50, 20) lands on void and (2, 1, 10) is beyond its d_max: neither
    counts. The picture shows the first green, the second red, the segmentation 55 % over the image."""
    xyz = np.array([[0, 0, 10], [1, 0, 10], [0, -2, 10], [2, 1, 10]], float)
    n = len(xyz)
    z = np.tile([0.0, 0.0, 1.0], (n, 1))
    pts = SemanticPoints(xyz, np.array([2, 8, 2, 2], np.uint8), np.full(n, 5.0), np.array([20.0, 20.0, 20.0, 5.0]),
                         z, np.full(n, 0.5), np.full(n, 2), z, np.full(n, np.pi / 2))
    cam = Camera("PINHOLE", 100, 80, np.array([100.0, 100.0, 50.0, 40.0]))
    pose = Pose(np.array([1.0, 0, 0, 0]), np.zeros(3))
    labels = np.full((80, 100), 2, np.uint8)          # building everywhere
    labels[15:25, 45:55] = 255                        # void around (50, 20)
    proj = semantic_projection(pts, pose, cam, labels)
    assert proj.index.tolist() == [0, 1]
    np.testing.assert_allclose(proj.uv, [[50, 40], [60, 40]], atol=1e-9)
    assert proj.agree.tolist() == [True, False] and proj.query_labels.tolist() == [2, 2]
    s = semantic_score(pts, pose, cam, labels)
    assert (s.score, s.projected) == (1, 2)
    img = _read(figures.semantic_picture(np.full((80, 100, 3), 200, np.uint8), labels, proj.uv, proj.agree,
                                         tmp_path / "sem.png"))
    assert tuple(img[40, 50]) == figures.AGREE and tuple(img[40, 60]) == figures.DISAGREE
    assert np.abs(img[70, 10] - (0.55 * 70 + 0.45 * 200)).max() <= 1      # Cityscapes building (70, 70, 70)
    assert np.abs(img[20, 50] - 0.45 * 200).max() <= 1                   # void: black under the image


def test_border_point_and_map_box_by_hand():
    lo, hi = np.array([0.0, 0.0]), np.array([10.0, 10.0])
    assert figures.border_point([5, 5], [6, 7], lo, hi) is None                          # inside: drawn as is
    assert np.allclose(figures.border_point([5, 5], [5, 1.6e9], lo, hi), [5, 10])        # straight up
    assert np.allclose(figures.border_point([5, 5], [25, 15], lo, hi), [10, 7.5])        # leaves by x first (t = 1/4)
    assert np.allclose(figures.border_point([5, 5], [-15, -5], lo, hi), [0, 2.5])
    pts = np.concatenate([np.tile([[0.0, 0.0], [10.0, 20.0]], (50, 1)), [[1e6, 1e6]]])  # one stray point
    lo, hi = figures.map_box(pts, np.array([[-10.0, 5.0]]), np.array([3.0, 30.0]), None, margin=0.1)
    # points 0..10 x 0..20 (the stray one past the 99th percentile), a camera at x = -10, a query at y = 30:
    # box -10..10 x 0..30, 10 % of its larger side (30) on each side
    assert np.allclose(lo, [-13, -3]) and np.allclose(hi, [13, 33])


def test_map_view_keeps_the_map_in_view_with_a_far_off_estimate(tmp_path):
    """A pose 1.6e9 m off (the demo's) leaves the map filling the plot: its points span most of the
    picture, as they do without that query, and the estimate is an arrow at the border."""
    from semloc.core.labels import ids_of

    rng = np.random.default_rng(0)
    xyz = np.concatenate([rng.uniform(0, 100, (5000, 2)), np.zeros((5000, 1))], 1)
    labels = np.full(5000, ids_of(["building"])[0], np.uint8)
    building = tuple(int(v) for v in figures.colorize(labels[:1])[0])
    spans = []
    for est in ([50.0, 50.0, 0.0], [50.0, 1.6e9, 0.0]):
        path = figures.map_view(xyz, labels, np.array([0.0, 0.0, 1.0]), tmp_path / "m.png",
                                queries={"q": (np.array([50.0, 40.0, 0.0]), np.array(est))})
        ys, xs = np.nonzero((np.abs(_read(path) - np.array(building)).max(axis=2) <= 2))
        spans.append((xs.max() - xs.min(), ys.max() - ys.min()))
    w = _read(path).shape[1]
    assert min(spans[1]) > 0.6 * w and np.allclose(spans[1], spans[0], atol=0.05 * w)   # (legends differ)
