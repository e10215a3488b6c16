"""Weighted RANSAC PnP: minimal samples drawn with per-match probabilities (the paper's final solver).

Each match carries a weight (its retrieved image's semantic score); weights are normalized to sampling
probabilities, so matches from semantically consistent images are drawn more often (Shi et al., section
3.5). P3P on each sample; candidates scored in batches by `score`: `count`, the paper's usual
inlier count (MSAC cost breaks ties), or `weighted`, the summed sampling probability of the inliers (a
semloc option: a hypothesis supported by semantically consistent images wins over one with more inliers
from inconsistent ones). With several feature kinds, `kind_score: log` (a semloc option) scores a hypothesis
by the sum over kinds of log(1 + the kind's count or weight), so two kinds agreeing on a place outvote one
kind's larger crowd at a place only it aliases; `kind_sampling: stratified` (also a semloc option) draws
each batch's samples from one kind's matches in turn. Adaptive termination from the probability mass of
the inliers, and a final robust refinement on the winner's inliers; `local_optimization` (off: not in the
paper) also refines each new best (LO-RANSAC). `depth_range` (per match, from localize.max_scale_change;
not in the paper) makes a match an inlier only at a plausible depth, which rejects the far-away camera that explains matches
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
from semloc.plugins.solvers.baselines import RansacConf, _checked, camera_dict


@dataclass(frozen=True)
class WeightedRansacConf(RansacConf):
    batch: int = 32                  # samples drawn and scored together (vectorized scoring)
    preemptive: int = 0              # 0 = every candidate scored on every match (the paper); N = first on N random
                                     # matches, only the best few in full (faster; loses poses at > 90 % outliers)
    local_optimization: bool = False # refine each new best on its inliers (LO-RANSAC; not in the paper)
    final_refinement: bool = True    # robust non-linear refinement of the winner on all its inliers
    score: str = "count"             # hypothesis score: count = inlier count (the paper); weighted = sum of inlier weights
    kind_score: str = "sum"          # with several feature kinds: sum = one score over all matches (the paper) | log =
                                     # the sum over kinds of log(1 + the kind's score): two kinds agreeing outvote one
                                     # kind's larger crowd (not in the paper; docs/features.md measures it)
    kind_sampling: str = "pooled"    # pooled = each minimal sample drawn from all matches (the paper) | stratified =
                                     # the batches take turns over the kinds, each sample from one kind's matches (by
                                     # their weights): every member's own hypotheses are tried (not in the paper)
    kernel: str = "compiled"         # compiled: numba inner loop | python: numpy + PoseLib's P3P per sample (reference)
    refinement_accept: str = "msac"  # the refined winner replaces it when: msac = its MSAC cost does not rise (PoseLib's
                                     # rule) | support = its inlier support does not drop (docs/paper.md measures both)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.score not in ("weighted", "count"):
            raise ValueError("score must be 'weighted' or 'count'")
        if self.kind_score not in ("sum", "log"):
            raise ValueError("kind_score must be 'sum' or 'log'")
        if self.kind_sampling not in ("pooled", "stratified"):
            raise ValueError("kind_sampling must be 'pooled' or 'stratified'")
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


def _support(masks: np.ndarray, support_w: np.ndarray, group: np.ndarray, ngroups: int) -> np.ndarray:
    """Support of inlier masks (P, N): the summed support_w of the inliers, or with ngroups > 1 the sum
    over groups of log(1 + the group's summed support_w) (kind_score: log), as kernels.inliers."""
    if ngroups <= 1:
        return masks @ support_w
    per = np.stack([masks[:, group == g] @ support_w[group == g] for g in range(ngroups)], 1)
    return np.log1p(per).sum(1)


def _sampling_segments(prob: np.ndarray, group: np.ndarray, ngroups: int) -> tuple[np.ndarray, np.ndarray, list[tuple]]:
    """The order the matches are sampled in, the cdf of their probabilities in that order, and its
    segments (c0, c1, i_lo, i_hi): the batches take turns
    over the segments, each sample drawn within one (the cdf of the ordered probabilities from c0 to c1).
    One segment of all matches (kind_sampling: pooled), or one per kind with at least three matches and
    some weight (stratified; none qualifying: all matches)."""
    n = len(prob)
    perm = np.arange(n, dtype=np.int64) if ngroups <= 1 else np.argsort(group, kind="stable").astype(np.int64)
    cdf = np.cumsum(prob[perm])
    if ngroups <= 1:
        return perm, cdf, [(0.0, float(cdf[-1]), 0, n)]
    ends = np.searchsorted(group[perm], np.arange(ngroups + 1))
    segments = []
    for lo, hi in zip(ends[:-1], ends[1:]):
        c0 = float(cdf[lo - 1]) if lo else 0.0
        if hi - lo >= 3 and cdf[hi - 1] > c0:
            segments.append((c0, float(cdf[hi - 1]), int(lo), int(hi)))
    return perm, cdf, segments or [(0.0, float(cdf[-1]), 0, n)]


def _inlier_mass(prob: np.ndarray, mask: np.ndarray, perm: np.ndarray, segments: list[tuple]) -> float:
    """The sampling mass m of a hypothesis' inliers such that m^3 is the chance that a sample is three
    inliers: its inliers' probability (one segment), or the cube root of the mean over the segments, which
    the batches take in turn, of (the inliers' share of the segment's mass)^3."""
    if len(segments) == 1 and segments[0][2] == 0 and segments[0][3] == len(prob):
        return float(prob[mask].sum())
    p, m = prob[perm], mask[perm]
    cubes = [(p[lo:hi][m[lo:hi]].sum() / (c1 - c0)) ** 3 for c0, c1, lo, hi in segments]
    return float(np.mean(cubes)) ** (1 / 3)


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

    def solve(self, points2d, points3d, camera: Camera, weights=None, depth_range=None,
              kinds=None) -> PoseEstimate | None:
        """As PoseSolver.solve; `depth_range` (N, 2): each match is an inlier only where its point's depth
        in the candidate camera lies inside (low, high) (localize.max_scale_change); None: in front.
        `kinds` (N,) ints: each match's feature kind, for kind_score: log and kind_sampling: stratified
        (None: one kind)."""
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
        group, nkinds = np.zeros(n, np.int64), 1
        if kinds is not None:
            kid = np.asarray(kinds)
            if kid.shape != (n,):
                raise ValueError(f"kinds must be ({n},) ints, got {kid.shape}")
            _, group = np.unique(kid, return_inverse=True)
            group, nkinds = group.astype(np.int64), int(group.max()) + 1
        ngroups = nkinds if c.kind_score == "log" else 1        # the groups the score sums over
        if c.kind_score == "log":
            support_w = support_w * (n / support_w.sum())    # in inlier units (the weighted score's mean is 1)
        perm, cdf, segments = _sampling_segments(prob, group, nkinds if c.kind_sampling == "stratified" else 1)
        needed, it = c.max_iterations, 0
        compiled = c.kernel == "compiled"
        if compiled:
            from semloc.plugins.solvers import kernels

            use_sub = bool(c.preemptive) and n > 2 * c.preemptive
            R_b, t_b, mask_b, acc_b = np.empty((3, 3)), np.empty(3), np.empty(n, bool), np.empty(ngroups)
            # one signature per kernel, the one install's warm-up compiles (kernels.warm): C-contiguous, writeable
            # float64 and int64 arrays, whatever the caller passed (a read-only map array made numba compile again)
            f_c, sub_c, sw_c, xy_c, X_c, zlo, zhi, bearings, group = (
                kernels.kernel_array(a, t) for a, t in ((f, np.float64), (sub, np.int64), (support_w, np.float64),
                                                        (xy, np.float64), (X, np.float64), (zlo, np.float64),
                                                        (zhi, np.float64), (bearings, np.float64), (group, np.int64)))
            Xt, xyt = np.ascontiguousarray(X_c.T), np.ascontiguousarray(xy_c.T)    # by coordinate: count_inliers
            counts_support = c.score == "count" and ngroups == 1      # support = inlier count: candidates below the best skip
        while it < c.min_iterations or it < min(needed, c.max_iterations):
            u = rng.random((c.batch, 3))
            seg = segments[(it // c.batch) % len(segments)]      # (c0, c1, i_lo, i_hi): whose turn it is
            it += c.batch
            if compiled:
                k, sup_j, cost_j = kernels.batch_best(u, cdf, perm, *seg, bearings, X_c, xy_c, f_c, thr2, zlo, zhi, sub_c,
                                                      use_sub, sw_c, group, ngroups, R_b, t_b, Xt, xyt,
                                                      best_support if counts_support else -1.0)
                if k == 0 or (sup_j, -cost_j) <= (best_support, -best_cost):
                    continue
                kernels.inliers(R_b, t_b, X_c, xy_c, f_c, thr2, zlo, zhi, sw_c, group, acc_b, mask_b)
                if mask_b.sum() < 3:
                    continue
                pose, mask, cost = Pose.from_Rt(R_b.copy(), t_b.copy()), mask_b.copy(), cost_j
            else:
                found = self._python_batch(u, cdf, perm, seg, bearings, X, xy, f, thr2, sub, support_w, zlo, zhi, group,
                                           ngroups)
                if found is None or found[1].sum() < 3 or (found[3], -found[2]) <= (best_support, -best_cost):
                    continue
                pose, mask, cost = found[0], found[1], found[2]
            if c.local_optimization and mask.sum() >= 4:
                refined, _ = poselib.refine_absolute_pose(p2[mask], X[mask], _to_poselib(pose), cam_d,
                                                          {"max_iterations": 25, "loss_type": "TRUNCATED",
                                                           "loss_scale": c.max_reproj_error})
                lo_pose = Pose.from_Rt(np.asarray(refined.R), np.asarray(refined.t))
                lo_mask, lo_cost = _score(lo_pose.R[None], lo_pose.tvec[None], X, xy, f, thr2, zlo, zhi)
                if (_support(lo_mask, support_w, group, ngroups)[0], -lo_cost[0]) > \
                        (_support(mask[None], support_w, group, ngroups)[0], -cost):
                    pose, mask, cost = lo_pose, lo_mask[0], lo_cost[0]
            best_pose, best_mask, best_count, best_cost = pose, mask, int(mask.sum()), float(cost)
            best_support = float(_support(mask[None], support_w, group, ngroups)[0])
            needed = iterations_needed(_inlier_mass(prob, best_mask, perm, segments), c.success_prob, c.max_iterations)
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
                keep = _support(mask, support_w, group, ngroups)[0] >= best_support
            if keep:
                best_pose, best_mask = pose, mask[0]
        return PoseEstimate(best_pose, best_mask, it, "weighted_ransac")

    def _python_batch(self, u, cdf, perm, seg, bearings, X, xy, f, thr2, sub, support_w, zlo, zhi, group, ngroups):
        """One batch in numpy with PoseLib's P3P per sample (kernel: python): (pose, mask, cost, support)
        of the batch's best candidate, None when no sample gave a pose."""
        import poselib

        c, n = self.conf, len(X)
        c0, c1, i_lo, i_hi = seg
        idx = perm[np.searchsorted(cdf, c0 + u * (c1 - c0)).clip(i_lo, i_hi - 1)]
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
        support = _support(masks, support_w, group, ngroups)
        j = int(np.lexsort((costs, -support))[0])
        return Pose.from_Rt(Rs[j], ts[j]), masks[j], float(costs[j]), float(support[j])


@hookimpl
def semloc_register_solver(register):
    register("weighted_ransac", WeightedRansac)
