"""Sceaux castle leave-one-out: each of the 11 photos localized against a map of the other ten, with the
3D points from map=mvs's depth maps (lifting by depth lookup) or from triangulation with the known poses
(pycolmap's point triangulator + PnP, what hloc does). The model's poses are the ground truth.

    python benchmarks/sceaux_loo.py [scales=0.125,0.25] [folds=0,1,...] [near=0.5] [work=DIR]

Per fold, on the ten database images: COLMAP SIFT (max side 1600, 4096 features) and exhaustive matching,
the point triangulator with the model's poses held fixed (`core.io.colmap.triangulate_known_poses`; the
held-out photo gets features from the same extractor and takes no part). Those points choose the
PatchMatch sources and depth ranges, as map=mvs does with a dataset's points; each depth map is computed as
map=mvs computes it (`PatchMatchConf(scale=S)` defaults: photometric + geometric rounds, the paper's
filter N = 1, tau = 0.01 against its first 5 sources' maps) and resampled to the camera grid. One
deviation, shared with benchmarks/mvs.py: the sources' maps are cost-masked before the comparison, where
map=mvs compares with their unmasked depths.

The query is matched with all ten database images (mutual nearest neighbours, ratio 0.8); the same
matches give every variant its 2D-3D correspondences:
    triangulated      the database keypoint's triangulated point (hloc)
    mvs@S             its depth in the map=mvs depth map at scale S (core.localization.lift.lift)
    mvs@S+triangulated   the triangulated point where there is one, the MVS depth elsewhere
Pose: pycolmap LO-RANSAC P3P + refinement, 12 px threshold. Prints per variant the queries localized
(>= 12 inliers), the median position error (scene units) and rotation error over all queries (a
failure counts as infinite); fold results are cached in
WORK (default /tmp/sceaux_loo). `near` is PatchMatchConf.depth_near (default map=mvs's; 0 = COLMAP's
depth range rule alone).
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[2] / "shared" / "data" / "sceaux_castle"
MIN_INLIERS = 12


def fold_model(full, held_out: int):
    from semloc.core.io import colmap_model

    images = {iid: colmap_model.ColmapImage(im.name, im.camera_id, im.cam_from_world)
              for iid, im in full.images.items() if iid != held_out}
    return colmap_model.ColmapModel(dict(full.cameras), images)


def features(database: Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """name -> (keypoints (N, 2) in COLMAP's pixel convention, L2-normalized float descriptors (N, 128))."""
    import pycolmap

    db = pycolmap.Database.open(str(database))
    out = {}
    for im in db.read_all_images():
        kp = np.asarray(db.read_keypoints(im.image_id))[:, :2].astype(np.float64)
        d = np.asarray(db.read_descriptors(im.image_id).data, np.float32)
        out[im.name] = (kp, d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9))
    db.close()
    return out


def mutual_ratio_matches(a: np.ndarray, b: np.ndarray, ratio: float = 0.8) -> np.ndarray:
    """(M, 2) indices of mutual nearest neighbours passing Lowe's ratio test (descriptors unit-norm)."""
    sim = torch.from_numpy(a) @ torch.from_numpy(b).T
    dist = torch.sqrt(torch.clamp(2 - 2 * sim, min=0))
    top = torch.topk(dist, 2, dim=1, largest=False)
    back = torch.argmin(dist, dim=0)
    i = torch.arange(len(a))
    ok = (top.values[:, 0] < ratio * top.values[:, 1]) & (back[top.indices[:, 0]] == i)
    return torch.stack([i[ok], top.indices[ok, 0]], 1).numpy()


def mvs_depths(model, tri, scale: float, cache: Path, near: float) -> dict[str, np.ndarray]:
    """Filtered depth per database image on its camera grid, computed as map=mvs does."""
    import cv2

    from semloc.plugins.mapping.mvs import patchmatch as P

    if cache.exists():
        z = np.load(cache)
        return {k: z[k] for k in z.files}
    conf = P.PatchMatchConf(scale=scale, depth_near=near)
    dev = torch.device("cpu")
    pm = P.PatchMatch(conf, dev)
    names, tracks, centers, axes = P.sparse_neighbourhood(tri)
    by_name = {im.name: im for im in model.images.values()}
    views = []
    for n in names:
        im = by_name[n]
        rgb = cv2.cvtColor(cv2.imread(str(ROOT / "images" / n)), cv2.COLOR_BGR2RGB)
        views.append(P.undistorted(rgb, model.cameras[im.camera_id]) + (im.cam_from_world.R, im.cam_from_world.tvec))
    srcs, raw, normals, costs = {}, {}, {}, {}
    for k, n in enumerate(names):
        srcs[k] = P.select_sources(centers, axes, tracks, tri.xyz, k, conf.num_sources, conf.min_tri_angle_deg)
        R, t = views[k][2], views[k][3]
        z = (tri.xyz[list(tracks[k])] @ R.T + t)[:, 2] if tracks[k] else np.zeros(0)
        with torch.no_grad():
            raw[k], normals[k], costs[k] = P.estimate(pm, views[k], [views[j] for j in srcs[k]],
                                                      P.depth_range(z, conf.depth_margin, (0.1, 100.0), conf.depth_near))
    depths = dict(raw)
    if conf.geom_iterations > 0:
        for k in range(len(names)):
            with torch.no_grad():
                depths[k], _, costs[k] = P.refine_geometric(conf, dev, views[k], [views[j] for j in srcs[k]], raw[k],
                                                            normals[k], [raw[j] for j in srcs[k]])
    out = {}
    for k, n in enumerate(names):
        im = by_name[n]
        cam = model.cameras[im.camera_id]
        K = P.scaled_K(cam, scale)
        d = P.cost_cut(depths[k], costs[k], conf.max_cost)
        neigh = []
        for j in srcs[k][:5]:
            o = by_name[names[j]]
            neigh.append((P.cost_cut(depths[j], costs[j], conf.max_cost), P.scaled_K(model.cameras[o.camera_id], scale),
                          o.cam_from_world.R, o.cam_from_world.tvec))
        agree = P.consistent_views(d, K, im.cam_from_world.R, im.cam_from_world.tvec, neigh, conf.tau)
        d = np.where(agree >= conf.min_views, d, 0).astype(np.float32)
        out[n] = P.depth_to_camera_grid(d, K, cam).astype(np.float16)
    np.savez(cache, **out)
    return out


def localize(q2d: np.ndarray, X: np.ndarray, camera, seed: int = 0):
    from semloc.core.io.colmap import estimate_absolute_pose

    if len(X) < 4:
        return None, 0
    res = estimate_absolute_pose(q2d, X, camera, 12.0, 10000, 100, 0.9999, seed)
    if res is None:
        return None, 0
    return res[0], int(res[1].sum())


def run_fold(full, held_out: int, scales: list[float], work: Path, near: float) -> dict:
    from semloc.core.io import colmap, colmap_model
    from semloc.core.localization.lift import lift

    q = full.images[held_out]
    fdir = work / f"fold_{held_out}"
    model = fold_model(full, held_out)
    t0 = time.perf_counter()
    if not (fdir / "triangulated" / "points3D.txt").exists():
        colmap.triangulate_known_poses(model, ROOT / "images", fdir, extra_images=[q.name])
    tri = colmap_model.read_text(fdir / "triangulated")
    t_tri = time.perf_counter() - t0
    feats = features(fdir / "database.db")
    qkp, qdesc = feats[q.name]
    tri_by_name = {im.name: im for im in tri.images.values()}
    id_index = {int(p): i for i, p in enumerate(tri.point_ids)}
    matches = {}
    for im in model.images.values():
        kp, desc = feats[im.name]
        t_im = tri_by_name[im.name]
        if len(t_im.points2d) != len(kp) or not np.allclose(t_im.points2d, kp, atol=1e-3):
            raise RuntimeError(f"{im.name}: the triangulated model's 2D points are not the database keypoints")
        matches[im.name] = mutual_ratio_matches(qdesc, desc)
    out = {"query": q.name, "triangulation_s": t_tri, "rows": {}}
    gt = q.cam_from_world
    camera = full.cameras[q.camera_id]

    def corr(lifter):
        q2d, X = [], []
        for im in model.images.values():
            m = matches[im.name]
            kp = feats[im.name][0][m[:, 1]]
            pts, ok = lifter(im, m[:, 1], kp)
            q2d.append(qkp[m[ok, 0]])
            X.append(pts[ok])
        return np.concatenate(q2d), np.concatenate(X)

    def triangulated(im, idx, kp):
        pid = tri_by_name[im.name].point3d_ids[idx]
        ok = pid >= 0
        pts = np.zeros((len(idx), 3))
        pts[ok] = tri.xyz[[id_index[int(p)] for p in pid[ok]]]
        return pts, ok

    def row(name, q2d, X, extra=None):
        pose, inl = localize(q2d, X, camera)
        r = {"correspondences": len(X), "inliers": inl, "localized": bool(pose is not None and inl >= MIN_INLIERS)}
        if pose is not None:
            r["position_error"], r["rotation_error_deg"] = pose.errors_to(gt)
        out["rows"][name] = r | (extra or {})

    row("triangulated", *corr(triangulated))
    for s in scales:
        t0 = time.perf_counter()
        depth = mvs_depths(model, tri, s, fdir / f"mvs_{s}_near{near:g}.npz", near)
        t_mvs = time.perf_counter() - t0

        def by_depth(im, idx, kp):
            return lift(kp, depth[im.name].astype(np.float32), model.cameras[im.camera_id], im.cam_from_world)

        def hybrid(im, idx, kp):
            pt, okt = triangulated(im, idx, kp)
            pm, okm = by_depth(im, idx, kp)
            return np.where(okt[:, None], pt, pm), okt | okm

        row(f"mvs@{s}", *corr(by_depth), {"mvs_s": t_mvs})
        row(f"mvs@{s}+triangulated", *corr(hybrid))
    return out


def main() -> None:
    from semloc.core.io import colmap_model

    args = dict(a.split("=", 1) for a in sys.argv[1:])
    scales = [float(s) for s in args.get("scales", "0.125,0.25").split(",")]
    work = Path(args.get("work", "/tmp/sceaux_loo"))
    from semloc.plugins.mapping.mvs.patchmatch import PatchMatchConf

    near = float(args.get("near", PatchMatchConf().depth_near))   # 0: COLMAP's depth range rule alone
    work.mkdir(parents=True, exist_ok=True)
    if not ROOT.exists():
        sys.exit(f"{ROOT} is missing: the study needs ../shared/data/sceaux_castle beside the clone")
    full = colmap_model.read_model(ROOT / "reconstructions_sbcv" / "colmap_example_model_bin")
    ids = sorted(full.images)
    folds = [ids[int(i)] for i in args["folds"].split(",")] if "folds" in args else ids
    results = []
    for iid in folds:
        path = work / f"fold_{iid}_near{near:g}.json"
        if path.exists():
            res = json.loads(path.read_text())
        else:
            res = run_fold(full, iid, scales, work, near)
            tmp = path.with_suffix(".tmp")
            tmp.write_text(json.dumps(res, indent=1))
            tmp.replace(path)
        results.append(res)
        print(f"{res['query']}: " + ", ".join(f"{k} {v.get('position_error', float('nan')):.4f} ({v['inliers']} inl)"
                                          for k, v in res["rows"].items()), flush=True)
    names = list(results[0]["rows"])
    print(f"\nSceaux castle, leave-one-out over {len(results)} photos, depth_near={near:g} (position error in model units; "
          f"the model spans {np.ptp(full.xyz, axis=0).max():.1f})")
    print(f"{'3D points from':<26} {'localized':>9} {'median pos. err':>16} {'median rot. err':>16} {'median inliers':>15}")
    for n in names:
        rows = [r["rows"][n] for r in results]
        ok = [r for r in rows if r["localized"]]
        pos = np.median([r["position_error"] if r["localized"] else np.inf for r in rows])   # a failure counts as inf
        rot = np.median([r["rotation_error_deg"] if r["localized"] else np.inf for r in rows])
        print(f"{n:<26} {len(ok):>5}/{len(rows):<3} {pos:>16.4f} {rot:>15.3f}° {np.median([r['inliers'] for r in rows]):>15.0f}")


if __name__ == "__main__":
    main()
