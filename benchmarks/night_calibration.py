"""The synthetic night against real day-night pairs: the statistics benchmarks/wxbs.py measures on the real
WxBS pairs, measured on synthetic day-night pairs (a world's night queries against their nearest database
image by day), per night condition, so that a condition can be calibrated until they agree.

    python benchmarks/night_calibration.py [--preset default] [--seed 0] [--conditions night] [--rows sift,disk]
        [--variant NAME=BASE:key=value,...]      # a candidate condition, BASE's options with these changed

Each synthetic pair: a night query of the world (its pose, rendered under the condition named, with the night
session's dynamic objects) and the database image nearest to it (rendered by day as the world renders it, with
its depth). Ground truth: every database pixel with a depth, lifted and projected into the query, where the
query's own depth agrees (visible); a match is correct when its database keypoint lands within 5 px of the
query keypoint; 200 such visible pixels per pair play WxBS's hand-labelled correspondences (solved: the
median symmetric epipolar distance of them under the F estimated from the matches < 3 px, MAGSAC++ as in
wxbs.py, averaged over the seeds). Columns: pairs solved, correct matches (mean), inlier ratio (correct /
matches, mean over pairs), epipolar inlier ratio (matches within 3 px of the epipolar lines of the F the 200
correspondences give: wxbs.py's inlier ratio, comparable with the real pairs), keypoints (mean).
"""
from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import cv2
import numpy as np
import wxbs  # noqa: E402  (benchmarks/ is the script's folder)
from wxbs import magsac, symmetric_epipolar  # noqa: E402

import semloc
from semloc.core.synth import render as R
from semloc.core.synth import world as W
from semloc.core.types import Image

ROWS = {"r2d2 N16 single scale": ("[r2d2]", ["+features.r2d2.min_scale=1.0"]),
        **{k: wxbs.ROWS[k] for k in ("sift", "superpoint", "disk", "aliked n16", "xfeat", "disk + lightglue",
                                     "aliked + lightglue")}}


_DAY: dict = {}   # (preset, seed, db name) -> (rgb, depth): the database side is the same for every condition


def partner(q, db: list, baseline: float):
    """The database image facing within 60 degrees of the query whose centre is nearest to `baseline` metres
    from it (0: the nearest one, as the world's synthetic.json pairs them)."""
    zq = q.pose.R[2]
    facing = [d for d in db if d.pose.R[2] @ zq >= 0.5]
    return min(facing, key=lambda d: abs(np.linalg.norm(d.pose.center - q.pose.center) - baseline))


def render_pairs(preset: str, seed: int, condition: str, jpeg: bool = True, baseline: float = 0.0):
    """[(query Image, query depth, query camera, query pose, db Image, db depth, db camera, db pose)] for the
    world's night queries under `condition`."""
    world = W.make_world(preset, seed)
    nights = [q for q in world.queries if q.condition == "night"]
    qcam, dcam = W.query_camera(world.preset), W.db_camera(world.preset)
    night_r, day_r = world.renderer("night"), world.renderer("db")
    cond = R.CONDITIONS[condition] if isinstance(condition, str) else condition
    out = []
    for q in nights:
        d = partner(q, world.db, baseline)
        rgb_q, depth_q, _ = night_r.render(qcam, q.pose, cond, seed=W._image_seed(seed, q.name), supersample=world.preset.supersample)
        if (preset, seed, d.name) not in _DAY:
            _DAY[preset, seed, d.name] = day_r.render(dcam, d.pose, R.CONDITIONS["db"], seed=W._image_seed(seed, d.name),
                                                      supersample=world.preset.supersample)[:2]
        rgb_d, depth_d = _DAY[preset, seed, d.name]
        if jpeg:   # as the world writes them
            jpeg = cv2.imencode(".jpg", rgb_q[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, cond.jpeg_quality])[1]
            rgb_q = cv2.imdecode(jpeg, 1)[..., ::-1].copy()
            rgb_d = cv2.imdecode(cv2.imencode(".jpg", rgb_d[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 95])[1], 1)[..., ::-1].copy()
        out.append((Image(q.name, rgb_q), depth_q, qcam, q.pose, Image(d.name, rgb_d), depth_d, dcam, d.pose))
    return out


def project(xy_db: np.ndarray, depth_db, dcam, dpose, depth_q, qcam, qpose):
    """Database pixels (COLMAP convention) -> (query pixels, visible mask) through the database depth."""
    h, w = depth_db.shape
    col = np.clip(np.floor(xy_db[:, 0]).astype(int), 0, w - 1)
    row = np.clip(np.floor(xy_db[:, 1]).astype(int), 0, h - 1)
    z = depth_db[row, col].astype(np.float64)
    rays = np.c_[dcam.pixel_rays(xy_db), np.ones(len(xy_db))] * z[:, None]
    X = (rays - dpose.tvec) @ dpose.R                   # world points
    Xq = X @ qpose.R.T + qpose.tvec
    ok = (z > 0) & (Xq[:, 2] > 0.1)
    uv = np.full((len(xy_db), 2), -1e9)
    uv[ok] = qcam.project(Xq[ok] / Xq[ok, 2:3])
    hq, wq = depth_q.shape
    inside = ok & (uv[:, 0] >= 0) & (uv[:, 0] < wq) & (uv[:, 1] >= 0) & (uv[:, 1] < hq)
    vis = np.zeros(len(xy_db), bool)
    ci, ri = np.floor(uv[inside, 0]).astype(int), np.floor(uv[inside, 1]).astype(int)
    vis[inside] = np.abs(depth_q[ri, ci] - Xq[inside, 2]) < 0.03 * Xq[inside, 2]
    return uv, vis


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--preset", default="default")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--conditions", default="night")
    ap.add_argument("--rows", default=None)
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--baseline", type=float, default=0.0, help="metres between the paired cameras (0: the nearest "
                    "database image); WxBS's pairs change the viewpoint far more than a nearest neighbour does")
    ap.add_argument("--variant", action="append", default=[],
                    help="a candidate condition: NAME=BASE:key=value,... (e.g. v3=night:blur=0.5,bloom=0.4)")
    ap.add_argument("--shared", type=Path, default=Path(__file__).resolve().parents[2] / "shared")
    args = ap.parse_args()
    w = args.shared / "reference" / "official_weights"
    weights = {"superpoint": w / "magicleap_superpoint/superpoint_v1.pth", "r2d2": w / "naver_r2d2/r2d2_WASF_N16.pt",
               "disk": w / "cvlab_disk/depth-save.pth", "aliked": w / "shiaoming_aliked/aliked-n16.pth",
               "xfeat": w / "verlab_xfeat/xfeat.pt"}
    rows = [r for r in ROWS if not args.rows or any(r.startswith(p.strip()) for p in args.rows.split(","))]
    conditions = [R.CONDITIONS[c] for c in args.conditions.split(",") if c]
    for v in args.variant:      # NAME=BASE:key=value,key=value (numbers, or tuples as a/b/c)
        name, rest = v.split("=", 1)
        base, _, opts = rest.partition(":")
        kw = {}
        for item in filter(None, opts.split(",")):
            k, val = item.split("=")
            kw[k] = tuple(float(x) for x in val.split("/")) if "/" in val else type(getattr(R.CONDITIONS[base], k))(float(val))
        conditions.append(dataclasses.replace(R.CONDITIONS[base], name=name, **kw))
    for condition in conditions:
        t = time.perf_counter()
        pairs = render_pairs(args.preset, args.seed, condition, baseline=args.baseline)
        dist = np.median([np.linalg.norm(p[3].center - p[7].center) for p in pairs])
        angle = np.median([np.degrees(np.arccos(np.clip(p[3].R[2] @ p[7].R[2], -1, 1))) for p in pairs])
        print(f"\n{condition.name}: {len(pairs)} synthetic day-night pairs of {args.preset} seed {args.seed}, median "
              f"{dist:.1f} m and {angle:.0f} deg apart "
              f"(rendered in {time.perf_counter() - t:.0f} s); night image mean grey "
              f"{np.mean([p[0].gray().mean() for p in pairs]):.3f}")
        print(f"{'features / matcher':<24} {'solved':>8} {'correct':>8} {'inl. ratio':>10} {'epi. ratio':>10} "
              f"{'kp night':>9} {'kp day':>7}")
        for row in rows:
            flist, extra = ROWS[row]
            kind = flist.strip("[]")
            ov = [f"features.{kind}.weights={weights[kind]}"] if kind in weights else []
            cfg = semloc.compose("localize", ["dataset.path=x", "map_dir=y", "out=z", f"features={flist}", *ov, *extra])
            ext = semloc.api.build_features(cfg.features)[kind]
            matcher = semloc.api.registry().build("matcher", semloc.api.matcher_options(cfg, kind))
            solved, correct, ratio, kpq, kpd, epi = [], [], [], [], [], []
            for q, dq, qcam, qpose, d, dd, dcam, dpose in pairs:
                fq, fd = ext.extract(q), ext.extract(d)
                m = matcher.match(fq, fd)
                uv, vis = project(fd.keypoints[m.indices[:, 1]], dd, dcam, dpose, dq, qcam, qpose)
                good = vis & (np.linalg.norm(uv - fq.keypoints[m.indices[:, 0]], axis=1) < 5)
                correct.append(int(good.sum()))
                ratio.append(good.sum() / max(len(m.indices), 1))
                kpq.append(len(fq))
                kpd.append(len(fd))
                ys, xs = np.nonzero(dd > 0)
                rng = np.random.default_rng(list(map(ord, q.name)))     # the same samples of a pair in every row
                pick = rng.choice(len(xs), min(len(xs), 4000), replace=False)
                px = np.c_[xs[pick], ys[pick]] + 0.5
                guv, gvis = project(px, dd, dcam, dpose, dq, qcam, qpose)
                sel = np.nonzero(gvis)[0][:200]
                gt = np.c_[guv[sel] - 0.5, px[sel] - 0.5]        # (query, database), pixel centres at integers
                p1 = fq.keypoints[m.indices[:, 0]].astype(np.float64) - 0.5
                p2 = fd.keypoints[m.indices[:, 1]].astype(np.float64) - 0.5
                F_gt, _ = cv2.findFundamentalMat(gt[:, :2], gt[:, 2:], cv2.FM_8POINT) if len(sel) >= 8 else (None, None)
                epi.append(float(np.mean(symmetric_epipolar(F_gt, p1, p2) < 3.0)) if F_gt is not None and len(p1) else 0.0)
                ok = 0.0
                if len(p1) >= 8 and len(sel) >= 20:
                    for s in range(args.seeds):
                        F, _ = cv2.findFundamentalMat(p1, p2, magsac(s))
                        if F is not None and F.shape == (3, 3):
                            ok += float(np.median(symmetric_epipolar(F, gt[:, :2], gt[:, 2:])) < 3.0)
                solved.append(ok / args.seeds)
            print(f"{row:<24} {sum(solved):>5.2f}/{len(pairs):<2} {np.mean(correct):>8.1f} {np.mean(ratio):>10.3f} "
                  f"{np.mean(epi):>10.3f} {np.mean(kpq):>9.0f} {np.mean(kpd):>7.0f}")


if __name__ == "__main__":
    main()
