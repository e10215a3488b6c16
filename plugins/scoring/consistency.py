"""Semantic weights of 2D-3D matches for the final weighted RANSAC.

image_consistency   the paper: each match inherits its retrieved image's score, the label agreements of
                    the map points that image sees, projected from the temporary pose of its matches.
match_consistency   Toft et al., "Semantic Match Consistency for Long-Term Visual Localization", ECCV 2018:
                    a score per match. Given the gravity direction and the camera height, one match leaves a
                    one-parameter family of poses (the rotation about the vertical); each pose of the family
                    projects the map points around the match's 3D point into the query segmentation, and the
                    match scores the best label agreement over the family (and a few heights).

Toft et al. take gravity and height from sensors. A query here has no sensors, so they come from the
query's strongest temporary pose (most inliers), which the localizer computes anyway: its gravity
direction in the camera frame and its height above the map's ground plane; the family spans
`yaw_range_deg` about that pose's heading and `height_range` about its height. A query without any
temporary pose gets no semantic weights (uniform RANSAC), as in the paper's pipeline.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from semloc.core.hookspecs import hookimpl
from semloc.core.interfaces import ScoringInput, SemanticScorer
from semloc.core.semantic import semantic_scores


class ImageConsistency(SemanticScorer):
    """Every match inherits the score of the retrieved image it came from (the paper, step 4)."""

    def score(self, inp: ScoringInput) -> np.ndarray:
        if not len(inp.images):
            return np.zeros(len(inp.corr))
        return np.array([im.score for im in inp.images], np.float64)[inp.corr.db_ids]


def rotation_about(axis: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """(A, 3, 3) rotations by `angles` (radians) about the unit `axis` (Rodrigues)."""
    k = np.asarray(axis, np.float64) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    a = np.asarray(angles, np.float64)[:, None, None]
    return np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * (K @ K)


class MatchConsistency(SemanticScorer):
    """Toft et al. 2018: per-match semantic consistency over the poses that match allows (module doc)."""

    @dataclass(frozen=True)
    class Conf:
        yaw_range_deg: float = 20.0      # the family spans +- this about the prior heading
        yaw_steps: int = 9
        height_range: float = 0.5        # +- metres (map units) about the prior camera height
        height_steps: int = 3
        max_points: int = 500            # map points (of the match's database image) projected per pose
        max_matches_per_image: int = 150  # matches scored per retrieved image; the others get the median
        seed: int = 0

        def __post_init__(self) -> None:
            if self.yaw_steps < 1 or self.height_steps < 1 or self.max_points < 1 or self.max_matches_per_image < 1:
                raise ValueError("yaw_steps, height_steps, max_points and max_matches_per_image must be >= 1")
            if self.yaw_range_deg < 0 or self.height_range < 0:
                raise ValueError("yaw_range_deg and height_range must be >= 0")

    def score(self, inp: ScoringInput) -> np.ndarray:
        corr, c = inp.corr, self.conf
        out = np.zeros(len(corr))
        priors = [im for im in inp.images if im.temp_pose is not None]
        if not len(corr) or not priors:
            return out
        prior = max(priors, key=lambda im: im.temp_inliers).temp_pose
        up = np.asarray(inp.up, np.float64) / np.linalg.norm(inp.up)
        # the family: R = R0 Rot(up, psi) keeps the prior's gravity direction in the camera (R0 up)
        yaws = np.radians(np.linspace(-c.yaw_range_deg, c.yaw_range_deg, c.yaw_steps))
        R = prior.R[None] @ rotation_about(up, yaws)                                    # (Y, 3, 3)
        heights = prior.center @ up + np.linspace(-c.height_range, c.height_range, c.height_steps)
        R_family = np.repeat(R, len(heights), axis=0)                                   # (Y * H, 3, 3)
        prior_dist = np.linalg.norm(corr.points3d - prior.center, axis=1)
        rays = np.c_[inp.camera.pixel_rays(corr.points2d), np.ones(len(corr))]
        rays /= np.linalg.norm(rays, axis=1, keepdims=True)
        rng = np.random.default_rng(c.seed)
        for j, im in enumerate(inp.images):
            members = np.flatnonzero(corr.db_ids == j)
            if not len(members) or not len(im.visible):
                continue
            idx = im.visible if len(im.visible) <= c.max_points else np.sort(rng.choice(im.visible, c.max_points, replace=False))
            pts = inp.points.subset(idx)
            scored = members if len(members) <= c.max_matches_per_image else \
                np.sort(rng.choice(members, c.max_matches_per_image, replace=False))
            for i in scored:
                d = np.einsum("yji,j->yi", R, rays[i])                                   # world ray per yaw
                du = d @ up
                s = (corr.points3d[i] @ up - heights[None]) / np.where(np.abs(du) > 1e-3, du, np.nan)[:, None]
                # a ray too close to horizontal (or a height behind the camera) leaves the prior distance
                bad = ~np.isfinite(s) | (s < 0.2 * prior_dist[i]) | (s > 5 * prior_dist[i])
                s = np.where(bad, prior_dist[i], s)                                      # (Y, H)
                C = corr.points3d[i][None, None] - s[..., None] * d[:, None]             # (Y, H, 3)
                agree, _ = semantic_scores(pts, R_family, C.reshape(-1, 3), inp.camera,
                                           inp.labels, inp.distance_margin, inp.cone_margin, inp.visibility)
                out[i] = agree.max()
            rest = np.setdiff1d(members, scored)
            if len(rest):
                out[rest] = np.median(out[scored])
        return out


@hookimpl
def semloc_register_scorer(register):
    register("image_consistency", ImageConsistency)
    register("match_consistency", MatchConsistency)
