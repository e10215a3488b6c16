"""PatchMatch MVS: a textured plane with exact geometry, real images against their SfM points, the
consistency filter, and the synthetic world against its ground-truth depth."""
from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from semloc.core.io import colmap_model
from semloc.plugins.mapping.mvs import patchmatch as P

K = np.array([[100.0, 0, 64], [0, 100.0, 48], [0, 0, 1]])
H, W = 96, 128


def _plane_views():
    """A random-texture plane (tilted, 5 m away) seen by a reference and four translated cameras."""
    rng = np.random.default_rng(0)
    tex = cv2.GaussianBlur(rng.random((2 * H, 2 * W)).astype(np.float32), (0, 0), 1.5)
    tex = (tex - tex.min()) / (tex.max() - tex.min())
    n = np.array([0.3, -0.2, -1.0]) / np.linalg.norm([0.3, -0.2, -1.0])
    c = n @ np.array([0, 0, 5.0])

    def render(R, t):
        v, u = np.mgrid[0:H, 0:W]
        rays = np.stack([u + 0.5, v + 0.5, np.ones_like(u)], -1) @ np.linalg.inv(K).T @ R
        C = -R.T @ t
        X = C + ((c - n @ C) / (rays @ n))[..., None] * rays
        img = cv2.remap(tex, (X[..., 0] * 40 + W).astype(np.float32), (X[..., 1] * 40 + H).astype(np.float32), cv2.INTER_LINEAR)
        return (img * 255).astype(np.uint8), (X @ R.T + t)[..., 2]

    ref_img, ref_depth = render(np.eye(3), np.zeros(3))
    views = [(ref_img, K, np.eye(3), np.zeros(3))]
    depths = [ref_depth]
    for tx, ty in ((-0.5, 0), (0.5, 0), (0, 0.4), (0.3, -0.3)):
        R = cv2.Rodrigues(np.array([0, 0.03 * np.sign(tx or 1), 0]))[0]
        t = -R @ np.array([tx, ty, 0.0])
        img, d = render(R, t)
        views.append((img, K, R, t))
        depths.append(d)
    _plane_views.depths, _plane_views.plane = depths, (n, c)   # every view's true depth, the plane n.X = c
    return views, ref_depth, n


def test_recovers_a_textured_plane_and_its_normal():
    torch.manual_seed(0)
    views, gt, normal = _plane_views()
    pm = P.PatchMatch(P.PatchMatchConf(levels=2), torch.device("cpu"))
    depth, normals, cost = P.estimate(pm, views[0], views[1:], (2.0, 10.0))
    inner = (slice(8, -8), slice(8, -8))
    rel = np.abs(depth - gt)[inner] / gt[inner]
    assert np.median(rel) < 0.003 and np.mean(rel < 0.01) > 0.9
    assert np.median(normals[inner].reshape(-1, 3) @ normal) > 0.99
    assert np.median(cost[inner]) < 0.3


def test_depth_range_is_colmaps_rule_reaching_down_to_half_the_nearest_point():
    z = np.r_[4.0, np.linspace(8.0, 40.0, 199)]   # steps of 32/198 m after the 4 m point
    # COLMAP: 1st..99th percentile (linear, positions 1.99 and 197.01 of 0..199), widened 25 %:
    # 0.75 (8 + 0.99 * 32/198) = 6.12 and 1.25 (8 + 196.01 * 32/198) = 49.598
    assert P.depth_range(z, 0.25, (0.5, 200)) == pytest.approx((6.12, 49.598), abs=1e-3)
    assert P.depth_range(z, 0.25, (0.5, 200), near=0.5) == pytest.approx((2.0, 49.598), abs=1e-3)
    tight = np.linspace(10.0, 11.0, 200)          # 0.75 (10 + 1.99 / 199) = 7.5075 is nearer than 0.9 x 10 m
    assert P.depth_range(np.r_[tight, -1.0], 0.25, (0.5, 200), near=0.9)[0] == pytest.approx(7.5075)
    assert P.depth_range(np.r_[0.3, z], 0.25, (0.5, 200), near=0.5)[0] == 0.5   # never nearer than the fallback's
    assert P.depth_range(z[:5], 0.25, (0.5, 200), near=0.5) == (0.5, 200)                          # too few points


def _ground_views():
    """A street's road: the reference camera 1.7 m above a textured ground plane, pitched 35 degrees down,
    four source views up to 3 m behind it on the same road, as a forward-moving capture has them."""
    rng = np.random.default_rng(1)
    tex = cv2.GaussianBlur(rng.random((1200, 400)).astype(np.float32), (0, 0), 2.0)
    tex = (tex - tex.min()) / (tex.max() - tex.min())
    a = np.radians(35)
    n, c = np.array([0.0, -np.cos(a), -np.sin(a)]), -1.7            # n.X = c in the reference frame
    fwd = np.array([0.0, -np.sin(a), np.cos(a)])                     # the road's forward direction

    def render(C):
        t = -C                                                      # same orientation as the reference
        v, u = np.mgrid[0:H, 0:W]
        rays = np.stack([u + 0.5, v + 0.5, np.ones_like(u)], -1) @ np.linalg.inv(K).T
        X = C + ((c - n @ C) / (rays @ n))[..., None] * rays
        img = cv2.remap(tex, (X[..., 0] * 50 + 200).astype(np.float32), ((X @ fwd) * 50 + 100).astype(np.float32), cv2.INTER_LINEAR)
        return (img * 255).astype(np.uint8), (X + t)[..., 2]

    views, depths = [], []
    for back, side in ((0, 0), (0.8, 0.1), (1.6, -0.1), (2.3, 0.1), (3.0, 0)):
        img, d = render(-back * fwd + np.array([side, 0, 0]))
        views.append((img, K, np.eye(3), back * fwd - np.array([side, 0, 0])))
        depths.append(d)
    return views, depths[0]


def test_the_near_road_without_sparse_points_is_recovered():
    """SIFT tracks stop short of a street capture's near road (in the default world the nearest sparse
    point of db/0030 is at 4.2 m, COLMAP's range starts at 6.9 m and the road reaches 3.4 m). Here the sparse
    points are the plane's upper rows only; the lower rows' true depths lie below COLMAP's range, and the
    range reaching down to half the nearest point recovers them (the truth is the plane, analytically)."""
    views, gt = _ground_views()
    sparse = gt[: 2 * H // 5].ravel()[::7]                           # points only in the upper 40 %
    rng0 = P.depth_range(sparse, 0.25, (0.5, 200))
    near = (gt < 0.9 * rng0[0])[8:-8, 8:-8]                          # rows the COLMAP range cannot hold
    assert near.mean() > 0.1
    out = {}
    for f in (0.0, 0.5):
        torch.manual_seed(0)
        pm = P.PatchMatch(P.PatchMatchConf(levels=2), torch.device("cpu"))
        depth, _, _ = P.estimate(pm, views[0], views[1:], P.depth_range(sparse, 0.25, (0.5, 200), near=f))
        rel = (np.abs(depth - gt) / gt)[8:-8, 8:-8]
        out[f] = (float(np.mean(rel[near] < 0.05)), float(np.mean(rel[~near] < 0.05)))
    print(f"\nwithin 5 % (near rows, other rows): COLMAP's range {out[0.0]}, down to half the nearest point {out[0.5]}")
    assert out[0.0][0] == 0.0   # sanity check of the scene: clamped to the range, these rows cannot be within 5 %
    assert out[0.5][0] > 0.8 and out[0.5][1] > 0.8


def _exact_positions(n: np.ndarray, c: float, R: np.ndarray, t: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """(K, H, W, 2) source pixels of p + o for every reference pixel p of a 128x96 view (calibration K,
    identity pose) on the plane n.X = c, by intersecting each sample's own ray with the plane."""
    v, u = np.mgrid[0:H, 0:W]
    out = []
    for ox, oy in offsets:
        ray = np.stack([u + 0.5 + ox, v + 0.5 + oy, np.ones_like(u, dtype=float)], -1) @ np.linalg.inv(K).T
        X = ray * (c / (ray @ n))[..., None]
        q = (X @ R.T + t) @ K.T
        out.append(q[..., :2] / q[..., 2:])
    return np.stack(out)


def test_patch_samples_land_where_the_exact_homography_puts_them():
    """Both warps against the exact plane-induced homography (each sample's ray intersected with the
    plane): a tilted plane 5 m away, and a road 1.7 m below a camera seen by a source 3.5 m ahead and one
    1 m aside (the grazing case of a street capture). warp=exact is exact everywhere; the first-order
    warp on the tilted plane only."""
    for warp in ("first_order", "exact"):
        _check_warp(warp)


def _check_warp(warp: str) -> None:
    dev = torch.device("cpu")
    pm = P.PatchMatch(P.PatchMatchConf(warp=warp), dev)
    offsets = pm.offsets.numpy()
    ref_img = np.zeros((H, W), np.uint8)
    cases = []
    n = np.array([0.3, -0.2, -1.0]) / np.linalg.norm([0.3, -0.2, -1.0])
    R = cv2.Rodrigues(np.array([0, 0.03, 0]))[0]
    cases.append(("tilted plane", n, float(n @ [0, 0, 5.0]), R, -R @ np.array([0.5, 0.0, 0.0]), slice(None)))
    road = np.array([0.0, -1.0, 0.0])
    rows = slice(60, H)          # pixels 12+ rows below the horizon: the road 2.4-14 m ahead
    cases.append(("road, source ahead", road, -1.7, np.eye(3), -np.array([0.0, 0.0, 3.5]), rows))
    cases.append(("road, source aside", road, -1.7, np.eye(3), -np.array([1.0, 0.0, 0.0]), rows))
    for name, nrm, c, Rs, ts, sel in cases:
        ref = P.make_view(ref_img, K, np.eye(3), np.zeros(3), dev)
        src = P.make_view(ref_img, K, Rs, ts, dev)
        pm._prepare(ref)
        rays = np.stack([*np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5), np.ones((H, W))], -1) @ np.linalg.inv(K).T
        depth = c / (rays @ nrm)
        depth = np.where(depth > 0, depth, 100.0)
        got = pm.sample_positions(ref, src, torch.tensor(depth, dtype=torch.float32),
                                  torch.tensor(np.broadcast_to(nrm, (H, W, 3)).copy(), dtype=torch.float32)).numpy()
        want = _exact_positions(nrm, c, Rs, ts, offsets)
        X = rays * depth[..., None]
        zs = (X @ Rs.T + ts)[..., 2]
        q = want[len(offsets) // 2]
        sees = (zs > 1.0) & (q[..., 0] >= 0) & (q[..., 0] < W) & (q[..., 1] >= 0) & (q[..., 1] < H)   # the cost's own test, 1 m margin
        sees[:sel.start or 0] = False
        err = np.linalg.norm(got - want, axis=-1)[:, sees]
        centre = len(offsets) // 2
        print(f"\n{warp}, {name} ({sees.sum()} pixels): off the exact homography by {np.median(err):.4f} px "
              f"(median), {np.quantile(err, 0.99):.3f} px (99%), {err.max():.3f} px (max); centre {err[centre].max():.5f} px")
        assert err[centre].max() < 0.01            # the pixel itself is projected exactly (float32)
        if warp == "exact":
            assert err.max() < 0.01
        elif name == "road, source ahead":           # first order: off where the source moves towards the plane
            assert np.median(err) > 0.1              # (measured 0.58 px median, 3.2 px at the 99th percentile)
        else:                                        # ... and exact enough facing it or moving sideways (affine there)
            assert err.max() < 0.05


def test_geometric_term_is_the_forward_backward_reprojection_error():
    """The geometric-consistency term against an analytic reference: a reference pixel's point at depth d
    projects into the source; the source's true depth there puts the point back on the plane (ray-plane
    intersection, computed here directly); its projection into the reference is off by the error. Zero on
    the true plane, and the computed value off it."""
    views, gt, normal = _plane_views()
    n, c = _plane_views.plane
    pm = P.PatchMatch(P.PatchMatchConf(geom_weight=1.0, geom_max_error=50.0), torch.device("cpu"))
    ref = P.make_view(*views[0], torch.device("cpu"))
    src = P.make_view(*views[1], torch.device("cpu"))
    pm._prepare(ref)
    normals = torch.tensor(np.broadcast_to(normal, (H, W, 3)).copy(), dtype=torch.float32)
    sd = torch.tensor(_plane_views.depths[1], dtype=torch.float32)
    Rs, ts = views[1][2], views[1][3]
    v, u = np.mgrid[20:76:7, 20:108:7]
    for scale in (1.0, 1.2):
        d = torch.tensor(gt * scale, dtype=torch.float32)
        geo = (pm._view_cost(ref, src, d, normals, sd) - pm._view_cost(ref, src, d, normals, None)).numpy()
        # the analytic reference, pixel by pixel
        rays = np.stack([u + 0.5, v + 0.5, np.ones_like(u)], -1).reshape(-1, 3) @ np.linalg.inv(K).T
        X = rays * (gt[v, u] * scale).reshape(-1, 1)
        q = (X @ Rs.T + ts) @ K.T
        q = q[:, :2] / q[:, 2:]
        back_exact = np.concatenate([q, np.ones((len(q), 1))], 1) @ np.linalg.inv(K).T @ Rs
        C = -Rs.T @ ts
        Y = C + ((c - n @ C) / (back_exact @ n))[:, None] * back_exact       # where the source's depth puts it
        p = Y @ K.T
        err = np.linalg.norm(p[:, :2] / p[:, 2:] - np.stack([u + 0.5, v + 0.5], -1).reshape(-1, 2), axis=1)
        got = geo[v, u].ravel() * 50.0
        # the code reads the source's depth at the pixel q falls in, the reference at q itself: 0.1 px allowed
        np.testing.assert_allclose(got, err, atol=0.1)
        if scale == 1.0:
            assert np.median(got) < 0.3
        else:
            assert np.median(err) > 1.0 and np.median(got) > 1.0


def test_geometric_refinement_keeps_the_plane_and_returns_the_photometric_cost():
    torch.manual_seed(0)
    views, gt, normal = _plane_views()
    conf = P.PatchMatchConf(levels=2, geom_iterations=2)
    pm = P.PatchMatch(conf, torch.device("cpu"))
    depth, normals, _ = P.estimate(pm, views[0], views[1:], (2.0, 10.0))
    d2, n2, c2 = P.refine_geometric(conf, torch.device("cpu"), views[0], views[1:], depth, normals, _plane_views.depths[1:])
    inner = (slice(8, -8), slice(8, -8))
    rel = np.abs(d2 - gt)[inner] / gt[inner]
    assert np.median(rel) < 0.003 and np.mean(rel < 0.01) > 0.9
    ref = P.make_view(*views[0], torch.device("cpu"), 1.0, conf.blur)
    pm._prepare(ref)
    photometric = pm.cost(ref, [P.make_view(*v, torch.device("cpu"), 1.0, conf.blur) for v in views[1:]],
                          torch.tensor(d2), torch.tensor(n2)).numpy()
    np.testing.assert_allclose(c2, photometric, atol=1e-5)
    with pytest.raises(ValueError, match="geom_iterations"):
        P.refine_geometric(P.PatchMatchConf(geom_iterations=0), torch.device("cpu"), views[0], views[1:], depth, normals,
                           _plane_views.depths[1:])


@pytest.mark.parametrize("kernel, tol", [("torch", 1e-6), ("numba", 2e-4)])
def test_a_pixel_seen_by_fewer_views_keeps_the_cost_of_those_that_see_it(kernel, tol):
    """Best-half aggregation over the views that see the plane: where only one source sees a pixel, its
    cost is that view's cost, not a penalty for the views that cannot see it (forward-moving capture).
    The per-view costs are the torch code's; the compiled kernel (float64) aggregates its own to 2e-4."""
    views, gt, normal = _plane_views()
    pm = P.PatchMatch(P.PatchMatchConf(best_views=2, kernel=kernel), torch.device("cpu"))
    ref = P.make_view(*views[0], torch.device("cpu"))
    src = [P.make_view(*v, torch.device("cpu")) for v in views[1:]]
    pm._prepare(ref)
    d = torch.tensor(gt, dtype=torch.float32)
    n = torch.tensor(np.broadcast_to(normal, (H, W, 3)).copy(), dtype=torch.float32)
    per_view = torch.stack([pm._view_cost(ref, s, d, n, None) for s in src]).numpy()
    agg = pm.cost(ref, src, d, n).numpy()
    seen = np.isfinite(per_view)
    one = seen.sum(0) == 1
    assert one.any() and (seen.sum(0) >= 2).any()
    np.testing.assert_allclose(agg[one], np.where(seen, per_view, 0).sum(0)[one], atol=tol)
    two = seen.all(0)
    np.testing.assert_allclose(agg[two], np.sort(per_view[:, two], 0)[:2].mean(0), atol=tol)
    far = torch.full((H, W), 1e4)   # a plane behind every source's field of view: no view sees it
    assert (pm.cost(ref, src, -far, n).numpy() == 2.0).all()


@pytest.mark.parametrize("warp", ["first_order", "exact"])
def test_the_compiled_cost_is_the_tensor_cost(warp):
    """kernel=numba (one compiled pass per pixel, the CPU default) against the torch tensor code (the CUDA
    path), both warps, with and without the geometric term: planes perturbed around the truth, source depth
    maps perturbed 2 %. The torch code computes in float32, the kernel in float64: they agree to 2e-4 and mark
    the same pixels unseen (cost 2)."""
    views, gt, normal = _plane_views()
    cpu = torch.device("cpu")
    rng = np.random.default_rng(1)
    d = torch.tensor(gt * np.exp(rng.normal(0, 0.05, gt.shape)), dtype=torch.float32)
    d[:4] = 1e4                                    # a band no source sees
    n = torch.tensor(normal + rng.normal(0, 0.1, (H, W, 3)), dtype=torch.float32)
    n = n / n.norm(dim=-1, keepdim=True)
    sd = [torch.tensor(x * np.exp(rng.normal(0, 0.02, x.shape)), dtype=torch.float32) for x in _plane_views.depths[1:]]
    sd[0][:, : W // 2] = 0                         # no depth there: the error term's maximum
    for src_depths in (None, sd):
        costs = {}
        for kernel in ("torch", "numba"):
            pm = P.PatchMatch(P.PatchMatchConf(kernel=kernel, warp=warp), cpu)
            assert pm.compiled == (kernel == "numba")
            ref = P.make_view(*views[0], cpu, 1.0, 0.8)
            pm._prepare(ref)
            costs[kernel] = pm.cost(ref, [P.make_view(*v, cpu, 1.0, 0.8) for v in views[1:]], d, n, src_depths).numpy()
        a, b = costs["torch"], costs["numba"]
        assert ((a == 2) == (b == 2)).all() and 0.01 < (a == 2).mean() < 0.2
        assert np.abs(a - b).max() < 2e-4 and a.std() > 0.05


def test_the_compiled_cost_reads_the_sources_it_is_given_and_survives_degenerate_planes():
    """The stacked sources are cached per call sequence, not by id(): a second call with other (temporary)
    source views gets their cost, as the torch code does. A zero or NaN depth and a plane along the ray cost 2
    (no view sees them) without an error or an out-of-bounds read."""
    views, gt, normal = _plane_views()
    cpu = torch.device("cpu")
    d = torch.tensor(gt, dtype=torch.float32)
    n = torch.tensor(np.broadcast_to(normal, (H, W, 3)).copy(), dtype=torch.float32)
    out = {}
    for kernel in ("torch", "numba"):
        pm = P.PatchMatch(P.PatchMatchConf(kernel=kernel), cpu)
        ref = P.make_view(*views[0], cpu)
        pm._prepare(ref)
        out[kernel] = [pm.cost(ref, [P.make_view(*views[i], cpu)], d, n).numpy() for i in (1, 2)]
    assert np.abs(out["numba"][0] - out["numba"][1]).max() > 0.05      # another source, another cost
    for a, b in zip(out["torch"], out["numba"]):
        assert ((a == 2) == (b == 2)).all() and np.abs(a - b).max() < 2e-4
    pm = P.PatchMatch(P.PatchMatchConf(), cpu)
    ref = P.make_view(*views[0], cpu)
    pm._prepare(ref)
    bad_d, bad_n = d.clone(), n.clone()
    bad_d[0, :3] = torch.tensor([0.0, float("nan"), -1.0])
    bad_n[1, 0] = torch.linalg.cross(pm.rays[1, 0], torch.tensor([0.0, 1.0, 0.0]))   # a plane along the ray
    c = pm.cost(ref, [P.make_view(*v, cpu) for v in views[1:]], bad_d, bad_n).numpy()
    assert (c[0, :3] == 2).all() and c[1, 0] == 2 and np.isfinite(c).all()
    from semloc.plugins.mapping.mvs import kernel as PK

    v = views[1]
    with pytest.raises(ValueError, match="source depth map 0"):   # read at the image's pixel: sizes must agree
        PK.Sources(K, np.eye(3), np.zeros(3), [(v[0].astype(np.float32), *v[1:])], [np.ones((H // 2, W), np.float32)])


def test_the_compiled_kernel_is_refused_on_cuda_and_auto_picks_by_device():
    assert P.PatchMatch(P.PatchMatchConf(), torch.device("cpu")).compiled
    assert not P.PatchMatch(P.PatchMatchConf(kernel="torch"), torch.device("cpu")).compiled
    with pytest.raises(ValueError, match="kernel=numba runs on the CPU"):
        P.PatchMatch(P.PatchMatchConf(kernel="numba"), torch.device("cuda"))
    with pytest.raises(ValueError, match="kernel must be"):
        P.PatchMatchConf(kernel="cuda")


def test_depth_sensitivity_is_the_pixel_shift_of_a_relative_depth_change():
    """Lateral baseline b at depth Z: a 1% change moves the projection by f b / Z (1 - 1/1.01) px; a camera
    moving straight forward cannot resolve depth at its principal point (shift 0)."""
    depth = np.full((H, W), 5.0)
    b = 0.4
    lateral = (K, np.eye(3), np.array([-b, 0, 0]), (H, W))
    s = P.depth_sensitivity(depth, K, np.eye(3), np.zeros(3), [lateral])
    inner = (slice(None), slice(10, None))           # the 8 left columns project outside the shifted source
    np.testing.assert_allclose(s[inner], 100.0 * b / 5.0 * (1 - 1 / 1.01), rtol=1e-6)
    assert (s[:, :8] == 0).all()
    forward = (K, np.eye(3), np.array([0, 0, -1.0]), (H, W))
    s = P.depth_sensitivity(depth, K, np.eye(3), np.zeros(3), [forward])
    assert s[48, 64] < 0.01 and 0.1 < s[48, 100] < 0.12 and s[0, 0] == 0   # at, 36 px from the epipole; leaves the view
    outside = (K, np.eye(3), np.array([-100.0, 0, 0]), (H, W))   # sees none of the reference
    assert (P.depth_sensitivity(depth, K, np.eye(3), np.zeros(3), [outside]) == 0).all()


def test_consistency_filter_counts_agreeing_neighbours():
    d = np.full((20, 30), 4.0)
    pose = (np.eye(3), np.zeros(3))
    same = (d, K, *pose)
    off = (d * 1.02, K, *pose)
    assert (P.consistent_views(d, K, *pose, [same, same], tau=0.01) == 2).all()
    assert (P.consistent_views(d, K, *pose, [same, off], tau=0.01) == 1).all()   # 2% > tau
    assert (P.consistent_views(d, K, *pose, [off], tau=0.03) == 1).all()
    assert (P.consistent_views(np.zeros_like(d), K, *pose, [same], tau=0.01) == 0).all()   # no depth, no vote


def test_bilinear_filter_reads_a_slanted_neighbour_between_its_pixel_centres():
    """A surface whose depth grows by 2 % per neighbour pixel (a road at a coarse scale), seen by a reference
    whose pixel centres project exactly halfway between the neighbour's (same pose, principal point shifted
    by half a pixel): the point's depth is the mean of the two pixels it falls between, so the nearest pixel
    is half a step (about 1 %) off, over tau = 0.8 %, and the interpolated depth is exact. Where one of
    the 4 pixels around the point has no depth, bilinear falls back to the nearest."""
    h, w = 6, 12
    kn = np.array([[20.0, 0, 6], [0, 20.0, 3], [0, 0, 1]])
    kr = kn.copy()
    kr[0, 2] += 0.5                          # reference u = neighbour u + 0.5: centre j + 0.5 lands on j
    pose = (np.eye(3), np.zeros(3))
    dn = np.tile(10.0 * 1.02 ** np.arange(w), (h, 1))          # the neighbour's depth, pixel by pixel
    d = np.zeros((h, w))
    d[:, 1:] = (dn[:, :-1] + dn[:, 1:]) / 2                      # the reference's pixel j sees between j - 1 and j
    # (a ramp in depth along u is not a plane in 3D, but the test is of the lookup: z is the same in both views)
    inner = (slice(1, h - 1), slice(2, w - 1))
    assert (P.consistent_views(d, kr, *pose, [(dn, kn, *pose)], 0.008)[inner] == 0).all()
    assert (P.consistent_views(d, kr, *pose, [(dn, kn, *pose)], 0.008, "bilinear")[inner] == 1).all()
    hole = dn.copy()
    hole[2:4, 5] = 0                                               # pixels 5 of rows 2-3 lose their depth
    got = P.consistent_views(d, kr, *pose, [(hole, kn, *pose)], 0.008, "bilinear")
    assert (got[2:4, 5:7] == 0).all() and (got[2:4, 3] == 1).all()
    with pytest.raises(ValueError, match="nearest or bilinear"):
        P.consistent_views(d, kr, *pose, [(dn, kn, *pose)], 0.008, "cubic")


def test_bilinear_upsampling_keeps_a_slanted_plane_and_never_mixes_two_surfaces():
    """A half-resolution depth map of a tilted plane (a road seen at a grazing angle), resampled at the
    camera's pixels: inverse depth is affine in the image on a plane, so the bilinear resampling is exact
    (by hand: z = c / (n . K^-1 [u, v, 1])) wherever 4 coarse pixel centres surround the pixel, and the
    nearest resampling is a staircase up to half a coarse pixel's depth change off. Across an occlusion
    edge (a wall at 2 in front of the plane at 5-15) no resampled depth lies between the two surfaces."""
    from semloc.core.types import Camera

    W, H = 64, 48
    cam = Camera("PINHOLE", W, H, [60.0, 60.0, 32.0, 24.0])
    n, c = np.array([0.0, -0.5, -0.4]), -3.0            # the plane n . X = c: depth grows towards the image top

    def plane_depth(K, w, h):
        v, u = np.mgrid[0:h, 0:w] + 0.5
        rays = np.linalg.inv(K) @ np.stack([u.ravel(), v.ravel(), np.ones(u.size)])
        return (c / (n @ rays)).reshape(h, w)

    Kh = P.scaled_K(cam, 0.5)
    coarse = plane_depth(Kh, W // 2, H // 2)
    truth = plane_depth(cam.K, W, H)
    assert (coarse > 0).all() and truth.max() / truth.min() > 2           # a strongly slanted plane, in front
    inner = (slice(1, H - 1), slice(1, W - 1))                          # surrounded by 4 coarse centres
    bil = P.depth_to_camera_grid(coarse, Kh, cam, "bilinear")
    near = P.depth_to_camera_grid(coarse, Kh, cam)
    np.testing.assert_allclose(bil[inner], truth[inner], rtol=1e-5)
    assert np.abs(near[inner] / truth[inner] - 1).max() > 0.01          # the staircase
    wall = coarse.copy()
    wall[:, 10:] = 2.0                                   # a fronto-parallel wall in front (over sample_depth's 10 %)
    got = P.depth_to_camera_grid(wall, Kh, cam, "bilinear")
    on_plane = np.abs(got / truth - 1) < 1e-4
    on_wall = np.abs(got - 2.0) < 1e-4
    assert (on_plane | on_wall)[inner].all() and on_plane[inner].any() and on_wall[inner].any()
    with pytest.raises(ValueError, match="nearest or bilinear"):
        P.depth_to_camera_grid(coarse, Kh, cam, "cubic")


def test_real_images_agree_with_their_sfm_points(shared):
    """Sceaux castle (11 photos, COLMAP model): downscaled to 226x170, undistorted; the MVS depth at the
    projections of the model's 3D points equals their depth (median 2% allowed; measured ~0.2%), and
    depth maps of neighbouring views agree with each other."""
    root = shared / "data" / "sceaux_castle"
    m = colmap_model.read_model(root / "reconstructions_sbcv" / "colmap_example_model_bin")
    items = sorted(m.images.items())
    _, tracks, centers, axes = P.sparse_neighbourhood(m)
    views = []
    for _, im in items:
        rgb = cv2.cvtColor(cv2.imread(str(root / "images" / im.name)), cv2.COLOR_BGR2RGB)
        views.append(P.undistorted(rgb, m.cameras[im.camera_id], 0.08) + (im.cam_from_world.R, im.cam_from_world.tvec))
    conf = P.PatchMatchConf(levels=2, iterations=3)
    pm = P.PatchMatch(conf, torch.device("cpu"))
    depths = {}
    for k in (5, 6):
        srcs = P.select_sources(centers, axes, tracks, m.xyz, k, 4)
        im = items[k][1]
        X = m.xyz[list(tracks[k])] @ im.cam_from_world.R.T + im.cam_from_world.tvec
        d, _, c = P.estimate(pm, views[k], [views[j] for j in srcs], P.depth_range(X[:, 2], 0.25, (0.1, 100), conf.depth_near))
        d = np.where(c < 0.7, d, 0)
        depths[k] = d
        Kk = views[k][1]
        u, v = Kk[0, 0] * X[:, 0] / X[:, 2] + Kk[0, 2], Kk[1, 1] * X[:, 1] / X[:, 2] + Kk[1, 2]
        inside = (u >= 0) & (v >= 0) & (u < d.shape[1]) & (v < d.shape[0])
        dd = d[v[inside].astype(int), u[inside].astype(int)]
        rel = np.abs(dd[dd > 0] - X[inside, 2][dd > 0]) / X[inside, 2][dd > 0]
        print(f"\nsceaux image {k}: {len(rel)} SfM points with an MVS depth, median relative error {np.median(rel):.4f}")
        assert len(rel) > 0.8 * inside.sum() and np.median(rel) <= 0.02
    a = P.consistent_views(depths[5], views[5][1], views[5][2], views[5][3], [(depths[6], *views[6][1:])], 0.01)
    assert np.mean(a[depths[5] > 0]) > 0.4   # neighbouring depth maps agree within 1% on most of the overlap


def _textured_static(gray, gt, labels):
    from semloc.core.labels import DEFAULT_DYNAMIC, ids_of

    g = gray.astype(np.float32) / 255
    m = cv2.blur(g, (9, 9))
    std = np.sqrt(np.maximum(cv2.blur(g * g, (9, 9)) - m * m, 0))
    return (gt > 0) & ~np.isin(labels, ids_of(list(DEFAULT_DYNAMIC))) & (std > 0.02)


@pytest.mark.slow
def test_synthetic_world_depth_and_the_filter_trade_off(tiny_world):
    """Accuracy and completeness against ground truth on four database images of the tiny world facing the
    same way; a stricter N keeps fewer but more accurate depths. Numbers are printed; the bounds are what
    this implementation reaches on these renderings, with map=mvs's photometric + geometric rounds, with a
    margin (measured with the exact warp and every candidate in every round, the defaults since issue 16's
    compiled cost: N=1 1.13% / 15.8%, N=2 0.76%; with the linearized warp and local fine rounds before it
    1.72% / 9.1%, N=2 1.06%; before the aggregation over seeing views and the coverage-aware view selection
    161% / 0.9%). Bounds: N=1 below 1.5% and above 12% complete, N=2 below 1%. Issue 8 asks for 1% / 70%:
    the forward-moving capture cannot give it, see the median depth sensitivity asserted below."""
    from semloc.core.io.dataset import Dataset

    ds = Dataset.open(tiny_world)
    db, model = ds.database, ds.model
    _, tracks, centers, axes = P.sparse_neighbourhood(model)   # dataset order = image-id order
    views = [P.undistorted(ds.image(r.name).pixels, r.camera) + (r.cam_from_world.R, r.cam_from_world.tvec) for r in db]
    refs = [k for k in range(len(db)) if axes[k] @ axes[4] > 0.9][1:5]   # four views facing the same way
    conf = P.PatchMatchConf(levels=2)   # map=mvs's rounds: photometric, then geometric consistency
    pm = P.PatchMatch(conf, torch.device("cpu"))
    srcs = {k: P.select_sources(centers, axes, tracks, model.xyz, k, 4) for k in refs}
    raw = {}
    for k in sorted(set(refs) | {j for k in refs for j in srcs[k]}):
        r = db[k]
        z = (model.xyz[list(tracks[k])] @ r.cam_from_world.R.T + r.cam_from_world.tvec)[:, 2]
        raw[k] = P.estimate(pm, views[k], [views[j] for j in P.select_sources(centers, axes, tracks, model.xyz, k, 4)],
                            P.depth_range(z, 0.25, (0.5, 200), conf.depth_near))
    depths = {}
    for k in refs:
        d, _, c = P.refine_geometric(conf, torch.device("cpu"), views[k], [views[j] for j in srcs[k]], raw[k][0], raw[k][1],
                                     [raw[j][0] for j in srcs[k]])
        depths[k] = np.where(c <= 0.7, d, 0)
    rows = {}
    for n in (1, 2):
        errs, hit, total = [], 0, 0
        for k in refs:
            neigh = [(depths[j], *views[j][1:]) for j in refs if j != k]
            kept = (P.consistent_views(depths[k], *views[k][1:], neigh, 0.01) >= n) & (depths[k] > 0)
            gt = ds.depth(db[k].name)
            rel = np.abs(depths[k] - gt) / np.maximum(gt, 1e-6)
            mask = _textured_static(views[k][0], gt, ds.semantics(db[k].name))
            errs.append(rel[kept & (gt > 0)])
            hit += int(np.sum(kept & mask & (rel < 0.01)))
            total += int(mask.sum())
        e = np.concatenate(errs)
        rows[n] = (float(np.median(e)), hit / total, len(e))
        print(f"\nN={n}: median relative error {rows[n][0]:.4f}, completeness {rows[n][1]:.3f}, kept {rows[n][2]} px")
    assert rows[2][0] < rows[1][0] and rows[2][1] <= rows[1][1] and 0 < rows[2][2] < rows[1][2]
    assert rows[1][0] < 0.015 and rows[1][1] > 0.12 and rows[2][0] < 0.01
    # most textured pixels move by less than half a pixel when their depth changes by 1%
    k = refs[0]
    srcs = [(views[j][1], views[j][2], views[j][3], views[j][0].shape) for j in P.select_sources(centers, axes, tracks, model.xyz, k, 4)]
    gt = ds.depth(db[k].name)
    sens = P.depth_sensitivity(gt, *views[k][1:], srcs)[_textured_static(views[k][0], gt, ds.semantics(db[k].name))]
    print(f"1% depth moves a textured pixel by {np.median(sens):.2f} px (median); {np.mean(sens >= 0.5):.2f} of them by >= 0.5 px")
    assert np.median(sens) < 0.5


def test_scaled_K_equals_the_calibration_of_the_resampled_image():
    from semloc.core.types import Camera

    cam = Camera("SIMPLE_RADIAL", 331, 217, [300.0, 165.5, 108.5, -0.1])
    for scale in (1.0, 0.5, 0.125):
        _, K = P.undistorted(np.zeros((217, 331), np.uint8), cam, scale)
        np.testing.assert_allclose(P.scaled_K(cam, scale), K)
