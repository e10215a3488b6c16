"""Visibility statistics of map points (eq. 1-2) and the semantic consistency score of a pose.

A map point X seen from database cameras C_m has d_min/d_max = min/max |C_m - X| and two viewing cones,
chosen per run by `visibility`:

- `paper` (Shi et al., eq. 2): v_l and v_u are the two extreme lines of sight (C_m -> X) of the point's
  database views, the pair with the largest angle between them; the cone's axis is their bisector
  v_m = (v_l + v_u) / |v_l + v_u| and its half-angle theta is the angle between v_l and v_u. A point
  seen from a single direction has theta = 0 and is visible from nowhere; one seen along exactly opposite
  lines of sight has no bisector and theta = 180 degrees: it is visible from every direction (the
  limit of the paper's cone, which keeps both lines of sight inside).
- `mean_cone` (semloc's earlier form): the axis is the unit mean of all lines of sight and the
  half-angle the largest angle between that mean and one of them, at least the map's `min_cone_deg`:
  about half as wide as the paper's cone.

A point counts as visible from a query camera at C_Q when d_min < |C_Q - X| < d_max (eq. 1) and
angle((X - C_Q)/|X - C_Q|, axis) < theta (eq. 2).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from semloc.core.labels import VOID
from semloc.core.types import Camera, Pose, SemanticPoints

VISIBILITY = ("paper", "mean_cone")


def visibility_statistics(xyz: np.ndarray, point_idx: np.ndarray, centers: np.ndarray, min_cone: float):
    """(d_min, d_max, view, theta, n_obs, bisector, spread) of points (N, 3) from observations (point
    index, camera centre): the distances of eq. (1), the mean cone (view, theta >= min_cone) and the
    paper's cone (bisector of the two extreme lines of sight, spread = the angle between them).

    Args:
        xyz: (N, 3) points.
        point_idx: (M,) index of the observed point of each observation.
        centers: (M, 3) centre of the observing camera of each observation.
        min_cone: smallest half-angle of the mean cone in radians (a point seen once still has a cone
            there; the paper's cone has no floor).
    """
    n = len(xyz)
    order = np.argsort(point_idx, kind="stable")  # group observations by point; reduceat instead of ufunc.at
    pidx = np.asarray(point_idx)[order]
    rel = xyz[pidx] - np.asarray(centers)[order]
    dist = np.linalg.norm(rel, axis=1)
    unit = rel / np.maximum(dist, 1e-12)[:, None]
    d_min, d_max = np.zeros(n), np.zeros(n)
    acc = np.zeros((n, 3))
    theta = np.full(n, float(min_cone))
    n_obs = np.bincount(pidx, minlength=n)
    bisector, spread = np.zeros((n, 3)), np.zeros(n)
    if len(pidx):
        starts = np.flatnonzero(np.r_[True, pidx[1:] != pidx[:-1]])
        pts = pidx[starts]
        d_min[pts] = np.minimum.reduceat(dist, starts)
        d_max[pts] = np.maximum.reduceat(dist, starts)
        acc[pts] = np.add.reduceat(unit, starts, axis=0)
        bisector[pts], spread[pts] = extreme_lines_of_sight(unit, starts)
    view = acc / np.maximum(np.linalg.norm(acc, axis=1), 1e-12)[:, None]
    if len(pidx):
        ang = np.arccos(np.clip(np.sum(unit * view[pidx], 1), -1, 1))
        theta[pts] = np.maximum(theta[pts], np.maximum.reduceat(ang, starts))
    return d_min, d_max, view, theta, n_obs, bisector, spread


def extreme_lines_of_sight(unit: np.ndarray, starts: np.ndarray, budget: int = 4_000_000):
    """(bisector (G, 3), angle (G,)) of the two unit directions with the largest angle between them, per
    group of rows unit[starts[g]:starts[g + 1]] (exact: every pair is compared). Groups are processed in
    buckets of similar size, padded, `budget` pair entries at a time."""
    counts = np.diff(np.r_[starts, len(unit)])
    bis, ang = unit[starts].copy(), np.zeros(len(starts))
    multi = np.flatnonzero(counts > 1)
    if not len(multi):
        return bis, ang
    bucket = np.ceil(np.log2(counts[multi])).astype(int)
    for b in np.unique(bucket):
        groups = multi[bucket == b]
        m = int(counts[groups].max())
        step = max(1, budget // (m * m))
        for lo in range(0, len(groups), step):
            g = groups[lo : lo + step]
            offs = np.arange(m)
            valid = offs[None] < counts[g][:, None]                                       # (G, m)
            rows = np.where(valid, starts[g][:, None] + offs[None], starts[g][:, None])  # pad with the first
            u = unit[rows]                                                                # (G, m, 3)
            dots = np.einsum("gik,gjk->gij", u, u)
            flat = dots.reshape(len(g), -1).argmin(1)                                     # padding repeats a real row
            i, j = np.divmod(flat, m)
            ul, uu = u[np.arange(len(g)), i], u[np.arange(len(g)), j]
            s = ul + uu
            norm = np.linalg.norm(s, axis=1, keepdims=True)
            opposite = norm[:, 0] <= 1e-9
            bis[g] = np.where(opposite[:, None], ul, s / np.maximum(norm, 1e-12))          # opposite views: any axis,
            ang[g] = np.where(opposite, np.pi, np.arccos(np.clip(np.sum(ul * uu, 1), -1, 1)))  # the whole sphere
    return bis, ang


def visible_from(points: SemanticPoints, center: np.ndarray, distance_margin: float = 0.0, cone_margin: float = 0.0,
                 visibility: str = "paper") -> np.ndarray:
    """Mask (N,) of points passing eq. (1)-(2) for a camera at `center`, with the `visibility` cone
    (module doc); margins widen the tests (relative distance margin, extra cone angle in radians). Zero
    margins and visibility="paper" are the paper's tests."""
    return _visible(points, points.xyz - np.asarray(center, np.float64), distance_margin, cone_margin, visibility)


def _visible(points: SemanticPoints, rel: np.ndarray, distance_margin: float, cone_margin: float,
             visibility: str) -> np.ndarray:
    """Eq. (1)-(2) for camera-centre-to-point vectors rel (..., N, 3): the mask (..., N)."""
    if visibility == "paper":
        axis, angle = points.bisector, points.spread
    elif visibility == "mean_cone":
        axis, angle = points.view, points.theta
    else:
        raise ValueError(f"visibility must be one of {VISIBILITY}, got {visibility!r}")
    dist = np.linalg.norm(rel, axis=-1)
    in_range = (dist > points.d_min * (1 - distance_margin)) & (dist < points.d_max * (1 + distance_margin))
    half = angle + cone_margin
    in_cone = np.einsum("...k,...k->...", rel, axis) > np.cos(np.minimum(half, np.pi)) * dist
    in_cone |= half >= np.pi          # lines of sight 180 degrees apart: no bisector, every direction passes
    return in_range & in_cone


class PointIndex:
    """Exact candidates for the visibility test (eq. 1): a point can be visible from a camera centre C only
    if |C - X| < d_max (1 + margin). The points are bucketed by tier of d_max and by cell of a 3D grid; a
    cell whose box is within its tier's largest d_max of C holds every point of that tier and cell that can
    pass eq. (1), so the candidates are a superset of the visible points and the score equals the score over
    every point (the paper's `projected_points: all`), at a cost that follows the points around the camera
    (plus one distance per occupied cell, a small term linear in the map's extent). Where most of the map is
    within reach (a small map) every point is tested, as before."""

    def __init__(self, points: SemanticPoints, tiers: int = 4) -> None:
        self.size = len(points)
        if not self.size:
            self.counts = np.zeros(0, np.int64)
            return
        d_max = np.asarray(points.d_max, np.float64)
        edges = np.quantile(d_max, np.linspace(0, 1, tiers + 1)[1:-1])
        tier = np.searchsorted(edges, d_max, side="right")
        self.cell = max(1e-6, float(np.median(d_max)) / 2)
        key = np.floor(points.xyz / self.cell).astype(np.int64)
        self.order = np.lexsort((key[:, 2], key[:, 1], key[:, 0], tier))
        groups = np.column_stack([tier, key])[self.order]
        first = np.ones(self.size, bool)
        first[1:] = np.any(groups[1:] != groups[:-1], axis=1)
        self.starts = np.nonzero(first)[0]
        self.counts = np.diff(np.append(self.starts, self.size))
        self.lo = groups[self.starts, 1:] * self.cell                      # each cell's lower corner
        # a point whose d_max is not finite (not in a map semloc writes) is in reach everywhere
        tier_r = np.array([np.max(np.where(np.isfinite(d_max[tier == t]), d_max[tier == t], np.inf))
                           if np.any(tier == t) else 0.0 for t in range(tiers)])
        self.reach = tier_r[groups[self.starts, 0]]                        # the largest d_max of its tier

    def candidates(self, center: np.ndarray, distance_margin: float) -> np.ndarray | None:
        """Sorted indices of the points within reach of `center`, or None where that is most of the map."""
        if not self.size:
            return None
        gap = np.maximum(0.0, np.maximum(self.lo - center, center - (self.lo + self.cell)))
        # closed and a hair larger: a point on the boundary is kept, and eq. (1) decides
        near = np.linalg.norm(gap, axis=1) <= self.reach * (1 + distance_margin) * (1 + 1e-9) + 1e-9
        total = int(self.counts[near].sum())
        if total > 0.6 * self.size:
            return None
        starts, counts = self.starts[near], self.counts[near]
        pos = np.repeat(starts - np.cumsum(np.append(0, counts[:-1])), counts) + np.arange(total)
        return np.sort(self.order[pos])


@dataclass(frozen=True)
class SemanticScore:
    """Agreements between projected visible map labels and the query's segmentation."""

    score: int          # number of agreeing labels
    projected: int      # visible points that land in the image (and on a non-void query label)

    @property
    def ratio(self) -> float:
        return self.score / self.projected if self.projected else 0.0


def semantic_score(
    points: SemanticPoints,
    cam_from_world: Pose,
    camera: Camera,
    query_labels: np.ndarray,
    distance_margin: float = 0.0,
    cone_margin: float = 0.0,
    visibility: str = "paper",
) -> SemanticScore:
    """Project the points visible from the pose into the query label map and count label agreements.

    Cost is linear in len(points): the paper passes the whole map; localize.projected_points=
    retrieved_image passes the points the retrieved database image sees (the map's visibility index).
    """
    score, projected = semantic_scores(points, cam_from_world.R[None], cam_from_world.center[None], camera,
                                       query_labels, distance_margin, cone_margin, visibility)
    return SemanticScore(int(score[0]), int(projected[0]))


def semantic_scores(
    points: SemanticPoints,
    R: np.ndarray,
    centers: np.ndarray,
    camera: Camera,
    query_labels: np.ndarray,
    distance_margin: float = 0.0,
    cone_margin: float = 0.0,
    visibility: str = "paper",
) -> tuple[np.ndarray, np.ndarray]:
    """(agreements, projected) (P,) of P poses at once: rotations R (P, 3, 3) (cam_from_world) and camera
    centres (P, 3). A point counts when it is visible from the pose's centre (eq. 1-2), in front of the
    camera, inside the image and on a non-void query label; it agrees when its label is the query's there."""
    R, centers = np.asarray(R, np.float64).reshape(-1, 3, 3), np.asarray(centers, np.float64).reshape(-1, 3)
    n_poses = len(R)
    if len(points) == 0 or n_poses == 0:
        return np.zeros(n_poses, np.int64), np.zeros(n_poses, np.int64)
    _, q = _project(points, R, centers, camera, query_labels, distance_margin, cone_margin, visibility)
    known = q != VOID
    return np.sum(known & (q == points.labels[None]), axis=1), np.sum(known, axis=1)


@dataclass(frozen=True)
class SemanticProjection:
    """The points a pose's semantic score counts, for pictures (the report): index (K,) into the points
    given, their pixel positions uv (K, 2) (COLMAP convention), map labels (K,) and the query's labels
    there (K,); `agree` is the score's per-point term, so agree.sum() is semantic_score's score."""

    index: np.ndarray
    uv: np.ndarray
    labels: np.ndarray
    query_labels: np.ndarray

    @property
    def agree(self) -> np.ndarray:
        return self.labels == self.query_labels


def semantic_projection(points: SemanticPoints, cam_from_world: Pose, camera: Camera, query_labels: np.ndarray,
                        distance_margin: float = 0.0, cone_margin: float = 0.0, visibility: str = "paper") -> SemanticProjection:
    """semantic_score's points one by one: the visible points that land on a non-void query label."""
    if len(points) == 0:
        e = np.zeros(0, np.int64)
        return SemanticProjection(e, np.zeros((0, 2)), e.astype(np.uint8), e.astype(np.uint8))
    uv, q = _project(points, cam_from_world.R[None], cam_from_world.center[None], camera, query_labels,
                     distance_margin, cone_margin, visibility)
    idx = np.flatnonzero(q[0] != VOID)
    return SemanticProjection(idx, uv[0, idx], points.labels[idx], q[0, idx].astype(np.uint8))


def _project(points: SemanticPoints, R: np.ndarray, centers: np.ndarray, camera: Camera, query_labels: np.ndarray,
             distance_margin: float, cone_margin: float, visibility: str) -> tuple[np.ndarray, np.ndarray]:
    """(uv (P, M, 2), query label under each point (P, M), VOID where the point does not count) of P poses."""
    n_poses = len(R)
    rel = points.xyz[None] - centers[:, None]                       # (P, M, 3) camera centre -> point
    ok = _visible(points, rel, distance_margin, cone_margin, visibility)
    cam = rel @ R.transpose(0, 2, 1)                                # (P, M, 3); matmul, not einsum: 10x faster
    ok &= cam[..., 2] > 1e-6
    cam[..., 2] = np.where(ok, cam[..., 2], 1.0)                    # project everything; masked below
    uv = camera.project(cam.reshape(-1, 3)).reshape(n_poses, -1, 2)
    h, w = query_labels.shape
    col = np.floor(uv[..., 0]).astype(np.int64)  # COLMAP pixel convention: pixel j spans [j, j+1)
    row = np.floor(uv[..., 1]).astype(np.int64)
    ok &= (col >= 0) & (row >= 0) & (col < w) & (row < h)
    return uv, np.where(ok, query_labels[np.clip(row, 0, h - 1), np.clip(col, 0, w - 1)], VOID)
