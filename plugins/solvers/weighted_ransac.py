"""Weighted RANSAC PnP: minimal samples drawn with per-match probabilities (the paper's final solver).

Each match carries a weight (its retrieved image's semantic score); weights are normalized to sampling
probabilities, so matches from semantically consistent images are drawn more often (Shi et al., section
3.5). P3P on each sample; candidates scored in batches by `score`: `count`, the paper's usual
inlier count (MSAC cost breaks ties), or `weighted`, the summed sampling probability of the inliers (a
semloc option: a hypothesis supported by semantically consistent images wins over one with more inliers
from inconsistent ones). Adaptive termination from the probability mass of the inliers, and a final
robust refinement on the winner's inliers; `local_optimization` (off: not in the paper) also refines each
new best (LO-RANSAC). `depth_range` (per match, from localize.max_scale_change; not in the paper) makes a
match an inlier only at a plausible depth, which rejects the far-away camera that explains matches
crowded in a few pixels. Deterministic under `seed`.

The inner loop (P3P on a batch of samples, preemptive and full scoring) is compiled with numba
(`kernel: compiled`, plugins/solvers/kernels.py, Lambda Twist P3P); `kernel: python` is the same loop in
numpy calling PoseLib's P3P once per sample, kept as the reference the compiled one is tested against
(same samples, same poses) and measured against in benchmarks/pnp.py.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from semloc.core.hookspecs import hookimpl
from semloc.core.interfaces import PoseSolver
from semloc.core.types import Camera, Pose, PoseEstimate

from .baselines import RansacConf, _checked, camera_dict


@dataclass(frozen=True)
class WeightedRansacConf(RansacConf):
    batch: int = 32                  # samples drawn and scored together (vectorized scoring)
    preemptive: int = 100            # candidates are first scored on this many random matches; the best few in full
                                     # (0 = every candidate in full: slower, finds more at > 90 % outliers; docs/paper.md)
    local_optimization: bool = False # refine each new best on its inliers (LO-RANSAC; not in the paper)
    final_refinement: bool = True    # robust non-linear refinement of the winner on all its inliers
    score: str = "count"             # hypothesis score: count = inlier count (the paper); weighted = sum of inlier weights
    kernel: str = "compiled"         # compiled: numba inner loop | python: numpy + PoseLib's P3P per sample (reference)
    refinement_accept: str = "support"  # the refined winner replaces it when: support = its inlier support does not
                                     # drop | msac = its MSAC cost does not rise (PoseLib's rule; docs/paper.md measures both)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.score not in ("weighted", "count"):
            raise ValueError("score must be 'weighted' or 'count'")
        if self.refinement_accept not in ("support", "msac"):
            raise ValueError("refinement_accept must be 'support' or 'msac'")
        if self.kernel not in ("compiled", "python"):
            raise ValueError("kernel must be 'compiled' or 'python'")


def _to_poselib(pose: Pose):
    import poselib

    p = poselib.CameraPose()
    p.q, p.t = pose.qvec, pose.tvec
    return p


def _score(Rs: np.ndarray, ts: np.ndarray, X: np.ndarray, xy: np.ndarray, f: np.ndarray, thr2: float,
           zlo: np.ndarray | float = 1e-9, zhi: np.ndarray | float = np.inf):
    """Inlier masks (P, N) and MSAC costs (P,) of candidate poses, errors in pixels; a match whose depth
    in the candidate's camera is not inside (zlo, zhi) is an outlier (default: behind the camera)."""
    cam = np.matmul(X[None], np.transpose(Rs, (0, 2, 1))) + ts[:, None, :]
    z = cam[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        e2 = np.sum(((cam[..., :2] / z[..., None] - xy[None]) * f) ** 2, -1)
    e2 = np.where((z > zlo) & (z < zhi), e2, np.inf)
    return e2 < thr2, np.minimum(e2, thr2).sum(1)


def iterations_needed(mass: float, success_prob: float, max_iterations: int) -> int:
    """Samples for `success_prob` of drawing three inliers at least once, when the inliers hold `mass` of
    the sampling probability: log(1 - p) / log(1 - mass^3), at most max_iterations. log1p, because
    1 - mass^3 rounds to 1 (a zero denominator) once mass is below about 4e-6."""
    if mass >= 1:
        return 0
    if mass**3 <= 0:
        return max_iterations
    return int(min(max_iterations, np.ceil(np.log(1.0 - success_prob) / np.log1p(-mass**3))))


def _degenerate(X: np.ndarray) -> bool:
    """All inlier 3D points (nearly) on a line: the pose is not determined."""
    if len(X) < 4:
        return True
    s = np.linalg.svd(X - X.mean(0), compute_uv=False)
    return s[1] < 1e-6 * max(s[0], 1e-12) * np.sqrt(len(X))


class WeightedRansac(PoseSolver):
    Conf = WeightedRansacConf

    def solve(self, points2d, points3d, camera: Camera, weights=None, depth_range=None) -> PoseEstimate | None:
        """As PoseSolver.solve; `depth_range` (N, 2): each match is an inlier only where its point's depth
        in the candidate camera lies inside (low, high) (localize.max_scale_change); None: in front."""
        import poselib

        c = self.conf
        p2, X = _checked(points2d, points3d, weights)
        n = len(p2)
        if n < 4:
            return None
        if depth_range is None:
            zlo, zhi = np.full(n, 1e-9), np.full(n, np.inf)
        else:
            dr = np.asarray(depth_range, np.float64)
            if dr.shape != (n, 2) or np.isnan(dr).any():
                raise ValueError(f"depth_range must be ({n}, 2) (low, high) depths without NaN, got {dr.shape}")
            zlo, zhi = np.ascontiguousarray(np.maximum(dr[:, 0], 1e-9)), np.ascontiguousarray(dr[:, 1])
        w = np.ones(n) if weights is None else np.asarray(weights, np.float64)
        if not np.all(np.isfinite(w)) or w.min() < 0:
            raise ValueError("weights must be finite and >= 0")
        if w.sum() <= 0:
            w = np.ones(n)
        prob = w / w.sum()
        cdf = np.cumsum(prob)
        xy = camera.pixel_rays(p2)
        bearings = np.concatenate([xy, np.ones((n, 1))], 1)
        bearings /= np.linalg.norm(bearings, axis=1, keepdims=True)
        f = camera.focal_lengths
        thr2 = c.max_reproj_error**2
        cam_d = camera_dict(camera)
        rng = np.random.default_rng(c.seed)
        sub = rng.choice(n, min(n, c.preemptive), replace=False)
        best_mask, best_count, best_cost, best_pose = None, 0, np.inf, None
        best_support = -1.0
        support_w = prob if c.score == "weighted" else np.ones(n)  # what a hypothesis' inliers are worth
        needed, it = c.max_iterations, 0
        compiled = c.kernel == "compiled"
        if compiled:
            from . import kernels

            use_sub = bool(c.preemptive) and n > 2 * c.preemptive
            R_b, t_b, mask_b = np.empty((3, 3)), np.empty(3), np.empty(n, bool)
            f_c, sub_c, sw_c = np.ascontiguousarray(f, np.float64), sub.astype(np.int64), np.ascontiguousarray(support_w)
            xy_c, X_c = np.ascontiguousarray(xy), np.ascontiguousarray(X)
        while it < c.min_iterations or it < min(needed, c.max_iterations):
            u = rng.random((c.batch, 3))
            it += c.batch
            if compiled:
                k, sup_j, cost_j = kernels.batch_best(u, cdf, bearings, X_c, xy_c, f_c, thr2, zlo, zhi, sub_c, use_sub,
                                                      sw_c, R_b, t_b)
                if k == 0 or (sup_j, -cost_j) <= (best_support, -best_cost):
                    continue
                kernels.inliers(R_b, t_b, X_c, xy_c, f_c, thr2, zlo, zhi, sw_c, mask_b)
                if mask_b.sum() < 3:
                    continue
                pose, mask, cost = Pose.from_Rt(R_b.copy(), t_b.copy()), mask_b.copy(), cost_j
            else:
                found = self._python_batch(u, cdf, bearings, X, xy, f, thr2, sub, support_w, zlo, zhi)
                if found is None or found[1].sum() < 3 or (found[3], -found[2]) <= (best_support, -best_cost):
                    continue
                pose, mask, cost = found[0], found[1], found[2]
            if c.local_optimization and mask.sum() >= 4:
                refined, _ = poselib.refine_absolute_pose(p2[mask], X[mask], _to_poselib(pose), cam_d,
                                                          {"max_iterations": 25, "loss_type": "TRUNCATED",
                                                           "loss_scale": c.max_reproj_error})
                lo_pose = Pose.from_Rt(np.asarray(refined.R), np.asarray(refined.t))
                lo_mask, lo_cost = _score(lo_pose.R[None], lo_pose.tvec[None], X, xy, f, thr2, zlo, zhi)
                if (lo_mask[0] @ support_w, -lo_cost[0]) > (mask @ support_w, -cost):
                    pose, mask, cost = lo_pose, lo_mask[0], lo_cost[0]
            best_pose, best_mask, best_count, best_cost = pose, mask, int(mask.sum()), float(cost)
            best_support = float(mask @ support_w)
            needed = iterations_needed(float(prob[best_mask].sum()), c.success_prob, c.max_iterations)
        if best_pose is None or best_count < c.min_inliers or _degenerate(X[best_mask]):
            return None
        if c.final_refinement:
            refined, _ = poselib.refine_absolute_pose(p2[best_mask], X[best_mask], _to_poselib(best_pose), cam_d,
                                                      {"loss_type": "CAUCHY", "loss_scale": 0.5 * c.max_reproj_error})
            pose = Pose.from_Rt(np.asarray(refined.R), np.asarray(refined.t))
            mask, cost = _score(pose.R[None], pose.tvec[None], X, xy, f, thr2, zlo, zhi)
            if c.refinement_accept == "msac":
                keep = cost[0] <= best_cost and mask[0].sum() >= c.min_inliers
            else:
                keep = mask[0] @ support_w >= best_support
            if keep:
                best_pose, best_mask = pose, mask[0]
        return PoseEstimate(best_pose, best_mask, it, "weighted_ransac")

    def _python_batch(self, u, cdf, bearings, X, xy, f, thr2, sub, support_w, zlo, zhi):
        """One batch in numpy with PoseLib's P3P per sample (kernel: python): (pose, mask, cost, support)
        of the batch's best candidate, None when no sample gave a pose."""
        import poselib

        c, n = self.conf, len(X)
        idx = np.searchsorted(cdf, u * cdf[-1]).clip(0, n - 1)
        distinct = (idx[:, 0] != idx[:, 1]) & (idx[:, 0] != idx[:, 2]) & (idx[:, 1] != idx[:, 2])
        Rs, ts = [], []
        for s in idx[distinct]:
            for cand in poselib.p3p(bearings[s], X[s]):
                Rs.append(cand.R)
                ts.append(cand.t)
        if not Rs:
            return None
        Rs, ts = np.array(Rs), np.array(ts)
        if c.preemptive and len(Rs) > 4 and n > 2 * c.preemptive:
            sub_mask, sub_cost = _score(Rs, ts, X[sub], xy[sub], f, thr2, zlo[sub], zhi[sub])
            top = np.lexsort((sub_cost, -sub_mask.sum(1)))[:4]
            Rs, ts = Rs[top], ts[top]
        masks, costs = _score(Rs, ts, X, xy, f, thr2, zlo, zhi)
        support = masks @ support_w
        j = int(np.lexsort((costs, -support))[0])
        return Pose.from_Rt(Rs[j], ts[j]), masks[j], float(costs[j]), float(support[j])


@hookimpl
def semloc_register_solver(register):
    register("weighted_ransac", WeightedRansac)
