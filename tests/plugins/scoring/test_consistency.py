"""Semantic scorers: the paper's per-image score and Toft et al.'s per-match consistency."""
from __future__ import annotations

import numpy as np
import pytest

import semloc
from semloc.core.interfaces import RetrievedImage, ScoringInput
from semloc.core.io.mapdir import SemanticPoints
from semloc.core.types import Camera, Correspondences2D3D, Pose
from semloc.plugins.scoring.consistency import rotation_about

CAM = Camera("SIMPLE_PINHOLE", 160, 120, [100.0, 80.0, 60.0])
# camera at 1.5 m height looking along +y (x right, y down, z forward); world up is +z
GT = Pose.from_Rt(np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]), -np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]) @ [0, 0, 1.5])


def _street():
    """A facade at y = 10 in label stripes along x (building / vegetation / pole / building) over a road."""
    xs, zs = np.meshgrid(np.arange(-12, 12, 0.12), np.arange(0, 7, 0.12))
    wall = np.c_[xs.ravel(), np.full(xs.size, 10.0), zs.ravel()]
    stripes = np.select([wall[:, 0] < -4, wall[:, 0] < 0, wall[:, 0] < 3], [2, 8, 5], 2)
    xg, yg = np.meshgrid(np.arange(-12, 12, 0.12), np.arange(2, 10, 0.12))
    ground = np.c_[xg.ravel(), yg.ravel(), np.zeros(xg.size)]
    xyz = np.r_[wall, ground]
    labels = np.r_[stripes, np.zeros(len(ground), int)].astype(np.uint8)
    n = len(xyz)
    axis, cone = np.tile([0, 1.0, 0], (n, 1)), np.full(n, np.pi)
    return SemanticPoints(xyz, labels, np.zeros(n), np.full(n, np.inf), axis, cone, np.ones(n, int), axis, cone)


def _render(points, pose):
    lab = np.full((CAM.height, CAM.width), 255, np.uint8)
    cam = pose.transform(points.xyz)
    front = cam[:, 2] > 0.1
    uv = np.floor(CAM.project(cam[front])).astype(int)
    ok = (uv[:, 0] >= 0) & (uv[:, 1] >= 0) & (uv[:, 0] < CAM.width) & (uv[:, 1] < CAM.height)
    lab[uv[ok, 1], uv[ok, 0]] = points.labels[front][ok]
    return lab


def _input(points, prior):
    rng = np.random.default_rng(0)
    labels = _render(points, GT)
    cam = GT.transform(points.xyz)
    uv = CAM.project(cam)
    inside = np.flatnonzero((uv[:, 0] > 2) & (uv[:, 0] < 158) & (uv[:, 1] > 2) & (uv[:, 1] < 118))
    good = rng.choice(inside, 60, replace=False)
    bad3d = rng.choice(inside, 60, replace=False)
    p2 = np.r_[uv[good], rng.uniform([0, 0], [160, 120], (60, 2))]
    p3 = np.r_[points.xyz[good], points.xyz[bad3d]]
    n = len(p2)
    corr = Correspondences2D3D(p2, p3, np.ones(n), np.zeros(n, int), np.zeros(n, int), ("sift",), ("db.jpg",))
    im = RetrievedImage("db.jpg", np.arange(len(points)), prior, 40, 123)
    return ScoringInput(corr, CAM, labels, points, [im], np.array([0, 0, 1.0]))


def test_rotation_about_the_vertical_keeps_gravity():
    R = rotation_about(np.array([0, 0, 1.0]), np.radians([0, 30, 90]))
    assert np.allclose(R[0], np.eye(3)) and np.allclose(R[2] @ [1, 0, 0], [0, 1, 0])
    assert np.allclose(R @ [0, 0, 1.0], [0, 0, 1.0])


def test_image_consistency_gives_every_match_its_image_score():
    pts = _street()
    inp = _input(pts, GT)
    w = semloc.create("scorer", "image_consistency").score(inp)
    assert w.shape == (120,) and np.all(w == 123)


def test_match_consistency_scores_true_matches_above_false_ones():
    """With a prior 6 degrees and 0.3 m off the true pose, a true match's family of poses passes close to
    the true pose (high label agreement); a false match forces a ray through the wrong point."""
    pts = _street()
    off = Pose.from_Rt(GT.R @ rotation_about(np.array([0, 0, 1.0]), np.radians([6.0]))[0], np.zeros(3))
    prior = Pose.from_Rt(off.R, -off.R @ (GT.center + [0.3, -0.2, 0.1]))
    scorer = semloc.create("scorer", "match_consistency", max_points=800, max_matches_per_image=200)
    w = scorer.score(_input(pts, prior))
    good, bad = w[:60], w[60:]
    print(f"\nmatch consistency: true matches median {np.median(good):.0f}, false matches median {np.median(bad):.0f}")
    assert np.median(good) > 1.3 * np.median(bad)
    assert np.mean(good > np.percentile(bad, 75)) > 0.6
    # no temporary pose at all: no semantic information, uniform weights
    inp = _input(pts, None)
    assert not scorer.score(inp).any()


def test_match_consistency_options_are_validated():
    with pytest.raises(ValueError, match="yaw_steps"):
        semloc.create("scorer", "match_consistency", yaw_steps=0)
