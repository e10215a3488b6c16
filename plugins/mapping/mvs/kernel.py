"""PatchMatch's matching cost as one compiled pass per pixel (numba), for the CPU.

`PatchMatch.cost` in torch (patchmatch.py) builds every patch sample's source position for all pixels at
once ((samples, H, W, 2) floats per source view), samples them with grid_sample and reduces them with three
einsums: on a CPU that is memory traffic, not arithmetic (docs/mvs_log.md, cProfile of one depth map: 46 % building
the grids, 27 % the einsums, 8 % grid_sample). This module computes the same quantity pixel by pixel: the plane's homography
(first-order or exact, as `PatchMatchConf.warp`), bilinear samples with border padding at grid_sample's
`align_corners=False` pixel convention, the bilateral NCC, the geometric term, and the mean of the best views,
all in registers. It is the same definition, not another method: tests/plugins/mapping/mvs/test_patchmatch.py
compares both kernels' costs pixel by pixel on random planes. On CUDA the torch code runs (one code path for
the search itself: propagation, refinement and the random hypotheses stay torch in patchmatch.py).

Rows are split over threads of this process (numba releases the GIL: `nogil=True`), not numba's own
threading layer: a forked build-map worker runs one thread and no thread pool survives a fork.
"""
from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, error_model="numpy", fastmath={"nsz", "arcp", "contract", "afn"})
def _cost_rows(r0, r1, depth, normal, rays, fxr, fyr, wts, wref, ref_mean, ref_var, ox, oy,
               A, b, images, sizes, exact, best, geom, src_depths, src_Kinv, R, t, Kr, geom_weight, geom_max, out):
    """out[r0:r1] = aggregated cost of the planes (depth, normal) of rows r0..r1 (see PatchMatch.cost)."""
    S = A.shape[0]
    K = ox.shape[0]
    w = depth.shape[1]
    costs = np.empty(S)
    px = np.empty(K)
    py = np.empty(K)
    for yy in range(r0, r1):
        pv = yy + 0.5
        for xx in range(w):
            pu = xx + 0.5
            d = depth[yy, xx]
            n0, n1, n2 = normal[yy, xx, 0], normal[yy, xx, 1], normal[yy, xx, 2]
            cpl = d * (n0 * rays[yy, xx, 0] + n1 * rays[yy, xx, 1] + n2 * rays[yy, xx, 2])
            m0 = n0 / (fxr * cpl)
            m1 = n1 / (fyr * cpl)
            inv_d = 1.0 / d
            rvar = ref_var[yy, xx]
            rmean = ref_mean[yy, xx]
            seen = 0
            if not (d > 0 and math.isfinite(m0) and math.isfinite(m1)):
                out[yy, xx] = 2.0   # no plane at a positive depth that the pixel's ray meets: no view sees it
                continue
            for s in range(S):
                hs, ws = sizes[s, 0], sizes[s, 1]
                y0 = d * (A[s, 0, 0] * pu + A[s, 0, 1] * pv + A[s, 0, 2] + b[s, 0] * inv_d)
                y1 = d * (A[s, 1, 0] * pu + A[s, 1, 1] * pv + A[s, 1, 2] + b[s, 1] * inv_d)
                y2 = d * (A[s, 2, 0] * pu + A[s, 2, 1] * pv + A[s, 2, 2] + b[s, 2] * inv_d)
                z = max(y2, 1e-6)
                u = y0 / z
                v = y1 / z
                if not (y2 > 1e-3 and u >= 0 and u < ws and v >= 0 and v < hs and rvar > 1e-6):
                    continue
                c00 = A[s, 0, 0] + b[s, 0] * m0
                c01 = A[s, 1, 0] + b[s, 1] * m0
                c02 = A[s, 2, 0] + b[s, 2] * m0
                c10 = A[s, 0, 1] + b[s, 0] * m1
                c11 = A[s, 1, 1] + b[s, 1] * m1
                c12 = A[s, 2, 1] + b[s, 2] * m1
                # each sample's source position, minus grid_sample's half pixel (align_corners=False)
                if exact:
                    for k in range(K):
                        Y2 = max(y2 + ox[k] * d * c02 + oy[k] * d * c12, 1e-6)
                        px[k] = (y0 + ox[k] * d * c00 + oy[k] * d * c10) / Y2 - 0.5
                        py[k] = (y1 + ox[k] * d * c01 + oy[k] * d * c11) / Y2 - 0.5
                else:
                    hz = z * inv_d
                    jx0 = (c00 - u * c02) / hz
                    jx1 = (c01 - v * c02) / hz
                    jy0 = (c10 - u * c12) / hz
                    jy1 = (c11 - v * c12) / hz
                    for k in range(K):
                        px[k] = u - 0.5 + ox[k] * jx0 + oy[k] * jy0
                        py[k] = v - 0.5 + ox[k] * jx1 + oy[k] * jy1
                lo_x, hi_x, lo_y, hi_y = px.min(), px.max(), py.min(), py.max()
                s1 = 0.0
                s2 = 0.0
                s3 = 0.0
                if lo_x >= 0 and lo_y >= 0 and hi_x < ws - 1 and hi_y < hs - 1:
                    for k in range(K):   # the whole patch inside: no border clipping
                        ix, iy = px[k], py[k]
                        x0, y0i = int(ix), int(iy)
                        fx, fy = ix - x0, iy - y0i
                        top = images[s, y0i, x0] + fx * (images[s, y0i, x0 + 1] - images[s, y0i, x0])
                        bot = images[s, y0i + 1, x0] + fx * (images[s, y0i + 1, x0 + 1] - images[s, y0i + 1, x0])
                        val = top + fy * (bot - top)
                        wk = wts[yy, xx, k]
                        s1 += wk * val
                        s2 += wk * val * val
                        s3 += wref[yy, xx, k] * val
                else:
                    for k in range(K):   # border padding: the coordinate clipped to [0, size - 1] (NaN to 0)
                        ix = px[k] if px[k] >= 0.0 else 0.0
                        iy = py[k] if py[k] >= 0.0 else 0.0
                        ix = min(ix, ws - 1.0)
                        iy = min(iy, hs - 1.0)
                        x0, y0i = int(ix), int(iy)
                        fx, fy = ix - x0, iy - y0i
                        x1, y1i = min(x0 + 1, ws - 1), min(y0i + 1, hs - 1)
                        top = images[s, y0i, x0] + fx * (images[s, y0i, x1] - images[s, y0i, x0])
                        bot = images[s, y1i, x0] + fx * (images[s, y1i, x1] - images[s, y1i, x0])
                        val = top + fy * (bot - top)
                        wk = wts[yy, xx, k]
                        s1 += wk * val
                        s2 += wk * val * val
                        s3 += wref[yy, xx, k] * val
                var = s2 - s1 * s1
                if not var > 1e-6:
                    continue
                ncc = (s3 - s1 * rmean) / math.sqrt(max(var * rvar, 1e-10))
                c = 1.0 - min(max(ncc, -1.0), 1.0)
                if geom:
                    # forward-backward reprojection through the source's depth map (PatchMatch._reprojection)
                    col = min(max(int(u), 0), ws - 1)
                    row = min(max(int(v), 0), hs - 1)
                    ds = src_depths[s, row, col]
                    err = geom_max
                    if ds > 0:
                        Ki = src_Kinv[s]
                        X0 = (Ki[0, 0] * u + Ki[0, 1] * v + Ki[0, 2]) * ds - t[s, 0]
                        X1 = (Ki[1, 0] * u + Ki[1, 1] * v + Ki[1, 2]) * ds - t[s, 1]
                        X2 = (Ki[2, 0] * u + Ki[2, 1] * v + Ki[2, 2]) * ds - t[s, 2]
                        xr0 = R[s, 0, 0] * X0 + R[s, 1, 0] * X1 + R[s, 2, 0] * X2   # R^T (Xs - t)
                        xr1 = R[s, 0, 1] * X0 + R[s, 1, 1] * X1 + R[s, 2, 1] * X2
                        xr2 = max(R[s, 0, 2] * X0 + R[s, 1, 2] * X1 + R[s, 2, 2] * X2, 1e-6)
                        ur = Kr[0, 0] * xr0 / xr2 + Kr[0, 2]
                        vr = Kr[1, 1] * xr1 / xr2 + Kr[1, 2]
                        err = min(math.sqrt((ur - pu) ** 2 + (vr - pv) ** 2), geom_max)
                    c += geom_weight * err / geom_max
                # insertion into the ascending list of the views seen so far
                j = seen
                while j > 0 and costs[j - 1] > c:
                    costs[j] = costs[j - 1]
                    j -= 1
                costs[j] = c
                seen += 1
            # mean of the `best` lowest costs among the views that see the plane; 2 where none does
            cnt = min(best, seen)
            total = 0.0
            for j in range(cnt):
                total += costs[j]
            out[yy, xx] = total / cnt if cnt > 0 else 2.0


def _f32(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float32)


class Reference:
    """The reference view's per-pixel data the kernel reads, laid out per pixel (H, W, samples)."""

    def __init__(self, rays, K, wts, wref, ref_mean, ref_var, offsets) -> None:
        self.rays = _f32(rays)
        self.K = np.asarray(K, np.float64)
        self.wts, self.wref = _f32(np.moveaxis(wts, 0, -1)), _f32(np.moveaxis(wref, 0, -1))
        self.mean, self.var = _f32(ref_mean), _f32(ref_var)
        self.ox, self.oy = np.asarray(offsets[:, 0], np.float64), np.asarray(offsets[:, 1], np.float64)


class Sources:
    """The source views of one reference, stacked (padded to the largest), with the reference-to-source
    homography parts A = Ks R Kr^-1 and b = Ks t, and optionally their depth maps (geometric rounds)."""

    def __init__(self, ref_K, ref_R, ref_t, sources, src_depths=None) -> None:
        Kinv = np.linalg.inv(ref_K)
        hmax = max(s[0].shape[0] for s in sources)
        wmax = max(s[0].shape[1] for s in sources)
        S = len(sources)
        self.images = np.zeros((S, hmax, wmax), np.float32)
        self.sizes = np.zeros((S, 2), np.int64)
        self.A, self.b = np.zeros((S, 3, 3)), np.zeros((S, 3))
        self.R, self.t, self.Kinv = np.zeros((S, 3, 3)), np.zeros((S, 3)), np.zeros((S, 3, 3))
        for i, (gray, K, R, t) in enumerate(sources):
            h, w = gray.shape
            self.images[i, :h, :w] = gray
            self.sizes[i] = (h, w)
            Rr = R @ ref_R.T
            tr = t - Rr @ ref_t
            self.A[i], self.b[i] = K @ Rr @ Kinv, K @ tr
            self.R[i], self.t[i], self.Kinv[i] = Rr, tr, np.linalg.inv(K)
        self.geom = src_depths is not None
        self.depths = np.zeros((S, hmax, wmax) if self.geom else (S, 1, 1), np.float32)
        for i, sd in enumerate(src_depths or ()):
            if sd.shape != sources[i][0].shape:   # the kernel reads it at the image's pixel (as estimate resizes it)
                raise ValueError(f"source depth map {i} is {sd.shape}, its image {sources[i][0].shape}")
            self.depths[i, :sd.shape[0], :sd.shape[1]] = sd


def cost(ref: Reference, src: Sources, depth: np.ndarray, normal: np.ndarray, *, exact: bool, best: int,
         geom_weight: float, geom_max: float, threads: int = 1) -> np.ndarray:
    """(H, W) float32 aggregated cost of the planes (depth (H, W), normal (H, W, 3)) over the source views."""
    depth, normal = _f32(depth), _f32(normal)
    h = depth.shape[0]
    out = np.empty(depth.shape, np.float32)
    args = (depth, normal, ref.rays, float(ref.K[0, 0]), float(ref.K[1, 1]), ref.wts, ref.wref, ref.mean, ref.var,
            ref.ox, ref.oy, src.A, src.b, src.images, src.sizes, bool(exact), int(best), src.geom, src.depths, src.Kinv,
            src.R, src.t, ref.K, float(geom_weight), float(geom_max), out)
    threads = max(1, min(int(threads), h))
    if threads == 1:
        _cost_rows(0, h, *args)
        return out
    # interleaved blocks of rows: the near road (bottom rows) and the sky cost differently
    blocks = [(r, min(r + 8, h)) for r in range(0, h, 8)]
    with ThreadPoolExecutor(threads) as pool:
        for f in [pool.submit(_cost_rows, r0, r1, *args) for r0, r1 in blocks]:
            f.result()
    return out


def warm() -> None:
    """Compile (or load from numba's cache) the kernel with the types PatchMatch calls it with."""
    z = np.zeros
    ref = Reference(z((2, 2, 3)) + [0, 0, 1], np.eye(3), np.ones((1, 2, 2)), np.ones((1, 2, 2)), z((2, 2)), z((2, 2)) + 1,
                    z((1, 2)))
    gray = np.ones((2, 2), np.float32)
    for sd in (None, [np.ones((2, 2), np.float32)]):
        src = Sources(np.eye(3), np.eye(3), z(3), [(gray, np.eye(3), np.eye(3), np.array([0.1, 0, 0]))], sd)
        for exact in (False, True):
            cost(ref, src, np.ones((2, 2)), z((2, 2, 3)) + [0, 0, -1], exact=exact, best=1, geom_weight=0.3, geom_max=3.0)
