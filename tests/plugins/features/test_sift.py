"""SIFT/RootSIFT: keypoint convention, descriptor normalization, cardinality, matching a warped image."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

import semloc
from semloc.core.types import Image


@pytest.fixture(scope="module")
def graf(shared) -> np.ndarray:
    img = cv2.imread(str(shared / "data" / "opencv_doc_samples" / "graf1.png"))
    assert img is not None, "graf1.png missing from ../shared/data/opencv_doc_samples"
    return cv2.cvtColor(cv2.resize(img, (400, 320)), cv2.COLOR_BGR2RGB)


def test_sift_shapes_and_normalization(graf):
    f = semloc.create("features", "sift", max_keypoints=500).extract(Image("g.png", graf))
    assert f.kind == "sift" and len(f) == 500 and f.descriptors.shape == (500, 128)
    assert np.allclose(np.linalg.norm(f.descriptors, axis=1), 1, atol=1e-5)
    assert np.all(np.diff(f.scores) <= 0)  # strongest first
    assert f.keypoints.min() >= 0 and f.keypoints[:, 0].max() <= 400


def test_keypoints_are_in_colmap_convention():
    # A bright square whose centre is at OpenCV (20, 20) = COLMAP (20.5, 20.5): the blob keypoint sits there.
    img = np.zeros((41, 41, 3), np.uint8)
    cv2.circle(img, (20, 20), 6, (255, 255, 255), -1)
    f = semloc.create("features", "sift", contrast_threshold=0.01).extract(Image("c.png", img))
    best = f.keypoints[np.argmin(np.linalg.norm(f.keypoints - 20.5, axis=1))]
    assert np.allclose(best, [20.5, 20.5], atol=0.3)


def test_rootsift_is_hellinger_of_sift(graf):
    im = Image("g.png", graf)
    s = semloc.create("features", "sift", max_keypoints=200).extract(im)
    r = semloc.create("features", "rootsift", max_keypoints=200).extract(im)
    assert r.kind == "rootsift" and np.allclose(s.keypoints, r.keypoints)
    assert np.allclose(np.linalg.norm(r.descriptors, axis=1), 1, atol=1e-5)
    assert np.allclose(r.descriptors**2 / (r.descriptors**2).sum(1, keepdims=True),
                       s.descriptors / s.descriptors.sum(1, keepdims=True), atol=1e-5)


def test_blank_image_gives_empty_features():
    f = semloc.create("features", "sift").extract(Image("b.png", np.zeros((64, 64, 3), np.uint8)))
    assert len(f) == 0 and f.descriptors.shape == (0, 128)


def test_matches_follow_a_known_homography(graf):
    H = np.array([[0.9, 0.1, 20], [-0.05, 0.95, 10], [0, 0, 1.0]])
    warped = cv2.warpPerspective(graf, H, (400, 320))
    sift = semloc.create("features", "sift", max_keypoints=1000)
    fa, fb = sift.extract(Image("a", graf)), sift.extract(Image("b", warped))
    m = semloc.create("matcher", "nearest_neighbor", ratio_test=0.8).match(fa, fb)
    assert len(m) > 100
    # COLMAP coords -> OpenCV coords for the homography, then back.
    pa = fa.keypoints[m.indices[:, 0]] - 0.5
    proj = cv2.perspectiveTransform(pa[None].astype(np.float64), H)[0] + 0.5
    err = np.linalg.norm(proj - fb.keypoints[m.indices[:, 1]], axis=1)
    assert np.mean(err < 2.0) > 0.9, f"only {np.mean(err < 2):.2f} of matches within 2 px"
