"""PatchMatch MVS: time per depth map, and accuracy / completeness against ground-truth depth for N = 1, 2, 3.

    python benchmarks/mvs.py WORLD [num_refs] [--kernels torch,numba] [key=value PatchMatchConf overrides ...]
    python benchmarks/mvs.py WORLD --cost
    python benchmarks/mvs.py WORLD --profile [key=value ...]

--cost times one full-resolution cost evaluation (the middle database image's planes from its true depth,
5 sources) per kernel and thread count, the unit the search repeats: 80 evaluations per photometric map
(34 at quarter, 34 at half, 12 at full resolution), 24 at full resolution per geometric pass.

--profile runs one photometric depth map of the middle database image under cProfile (after one run to
compile and warm) and prints where the time goes, by function's own time.

--kernels runs the whole measurement once per cost kernel (PatchMatchConf.kernel) in this one process and
prints the speed table side by side (torch = the tensor code, the CUDA path and the CPU path before the
compiled kernel; numba = the CPU default).

WORLD is a synthetic world (`semloc synth preset=tiny|default ...`): its database has ground-truth depth.
Depth maps are computed for the `num_refs` database images (default 8) nearest the middle one and facing
its way, and for their source views; each reference is filtered against its sources' maps, as map=mvs does
(with geom_iterations > 0, every map is first refined against the photometric maps of those of its sources
computed here). Source views and depth ranges come from the world's sparse/ points, which are ground
truth and reach the near road (map=mvs triangulates its own from the images, which do not:
benchmarks/mvs_coverage.py measures a built map); accuracy = median relative error of kept pixels, completeness = share of textured
static pixels (ground truth > 0, not sky/dynamic, local grey std > 0.02) kept AND within 1% of the truth;
keypoint coverage = share of the database SIFT keypoints (conf/features/sift.yaml) with a true depth that
get a depth within 5% of it by the lookup lifting uses (core.localization.lift.sample_depth), the issue-16 target;
"of observable" restricts that to pixels where a 1% depth change moves the projection by >= 0.5 px in some
source view (P.depth_sensitivity), the ones where 1% is resolvable at all.
"""
from __future__ import annotations

import sys
import time

import numpy as np
import torch


def textured_static(gray: np.ndarray, gt: np.ndarray, labels: np.ndarray) -> np.ndarray:
    import cv2

    from semloc.core.labels import DEFAULT_DYNAMIC, ids_of

    g = gray.astype(np.float32) / 255
    m = cv2.blur(g, (9, 9))
    std = np.sqrt(np.maximum(cv2.blur(g * g, (9, 9)) - m * m, 0))
    return (gt > 0) & ~np.isin(labels, ids_of(list(DEFAULT_DYNAMIC))) & (std > 0.02)


def run(world: str, num_refs: int, overrides: dict) -> dict:
    from semloc.core.io.dataset import Dataset
    from semloc.plugins.mapping.mvs import patchmatch as P

    ds = Dataset.open(world)
    db, model = ds.database, ds.model
    conf = P.PatchMatchConf(**overrides)
    dev = torch.device(conf.device)
    pm = P.PatchMatch(conf, dev)
    _, tracks, centers, axes = P.sparse_neighbourhood(model)   # dataset order = image-id order
    views = [P.undistorted(ds.image(r.name).pixels, r.camera) + (r.cam_from_world.R, r.cam_from_world.tvec) for r in db]
    mid = len(db) // 2
    same = [k for k in range(len(db)) if axes[k] @ axes[mid] > 0.8 and np.linalg.norm(centers[k] - centers[mid]) < 40]
    refs = sorted(same, key=lambda k: np.linalg.norm(centers[k] - centers[mid]))[:num_refs]   # nearest, facing one way
    gts = {k: ds.depth(db[k].name) for k in refs}
    srcs = {k: P.select_sources(centers, axes, tracks, model.xyz, k, conf.num_sources, conf.min_tri_angle_deg)
            for k in set(refs) | {j for k in refs for j in P.select_sources(centers, axes, tracks, model.xyz, k,
                                                                          conf.num_sources, conf.min_tri_angle_deg)}}
    need = sorted(srcs)                       # the references and their sources: each is filtered as the map does
    raw, normals, costs, times, gtimes, sens = {}, {}, {}, [], [], {}
    for k in need:
        r = db[k]
        z = (model.xyz[list(tracks[k])] @ r.cam_from_world.R.T + r.cam_from_world.tvec)[:, 2] if tracks[k] else np.zeros(0)
        t = time.perf_counter()
        raw[k], normals[k], costs[k] = P.estimate(pm, views[k], [views[j] for j in srcs[k]],
                                                    P.depth_range(z, conf.depth_margin, (0.5, 200.0), conf.depth_near))
        times.append(time.perf_counter() - t)
    depths = dict(raw)
    if conf.geom_iterations > 0:              # sources without a map here (outside `need`) are left out of the pass
        for k in need:
            have = [j for j in srcs[k] if j in raw]
            t = time.perf_counter()
            depths[k], _, costs[k] = P.refine_geometric(conf, dev, views[k], [views[j] for j in have], raw[k], normals[k],
                                                        [raw[j] for j in have])
            gtimes.append(time.perf_counter() - t)
    depths = {k: P.cost_cut(depths[k], costs[k], conf.max_cost) for k in need}
    for k in refs:
        r = db[k]
        sens[k] = P.depth_sensitivity(gts[k], views[k][1], r.cam_from_world.R, r.cam_from_world.tvec,
                                      [(views[j][1], db[j].cam_from_world.R, db[j].cam_from_world.tvec, views[j][0].shape)
                                       for j in srcs[k]])
    out = {"seconds_per_map": float(np.median(times)), "seconds_geometric": float(np.median(gtimes)) if gtimes else 0.0,
           "maps": len(need), "size": views[refs[0]][0].shape[::-1], "rows": []}
    from semloc.core.localization.lift import sample_depth
    from semloc.plugins.features.sift import SIFT, SIFTConf

    sift = SIFT(SIFTConf(max_keypoints=4096, contrast_threshold=0.01))
    kps = {k: sift.extract(ds.image(db[k].name)).keypoints for k in refs}
    masks = {k: textured_static(views[k][0], gts[k], ds.semantics(db[k].name)) for k in refs}
    s = np.concatenate([sens[k][masks[k]] for k in refs])
    out["sensitivity"] = {"median_px": float(np.median(s)), "share_ge_0.5px": float(np.mean(s >= 0.5))}
    for n, tau in ((1, conf.tau), (2, conf.tau), (3, conf.tau), (1, 0.02), (1, 0.05)):
        errs, complete, total, complete_obs, total_obs, kp_ok, kp_all = [], 0, 0, 0, 0, 0, 0
        for k in refs:
            r = db[k]
            neigh = [(depths[j], views[j][1], db[j].cam_from_world.R, db[j].cam_from_world.tvec) for j in srcs[k]]
            agree = P.consistent_views(depths[k], views[k][1], r.cam_from_world.R, r.cam_from_world.tvec, neigh, tau)
            kept = (agree >= n) & (depths[k] > 0)
            gt = gts[k]
            mask = masks[k]
            rel = np.abs(depths[k] - gt) / np.maximum(gt, 1e-6)
            errs.append(rel[kept & (gt > 0)])
            complete += int(np.sum(kept & mask & (rel < 0.01)))
            total += int(mask.sum())
            obs = mask & (sens[k] >= 0.5)
            complete_obs += int(np.sum(kept & obs & (rel < 0.01)))
            total_obs += int(obs.sum())
            z_true = sample_depth(gt, kps[k])
            z_mvs = sample_depth(np.where(kept, depths[k], 0), kps[k])
            has = z_true > 0
            kp_ok += int(np.sum(has & (np.abs(z_mvs - z_true) < 0.05 * np.maximum(z_true, 1e-6))))
            kp_all += int(has.sum())
        e = np.concatenate(errs)
        out["rows"].append({"N": n, "tau": tau, "median_rel_error": float(np.median(e)) if len(e) else float("nan"),
                            "kept_within_1pct": float(np.mean(e < 0.01)) if len(e) else float("nan"),
                            "completeness": complete / max(total, 1),
                            "completeness_observable": complete_obs / max(total_obs, 1),
                            "keypoint_coverage": kp_ok / max(kp_all, 1)})
    return out


def _middle(world: str, conf) -> tuple:
    """(name, ref, sources, depth range, true depth) of the middle database image, as run() and map=mvs set
    them up: (grey, K, R, t) views, sources and range from the world's sparse points."""
    from semloc.core.io.dataset import Dataset
    from semloc.plugins.mapping.mvs import patchmatch as P

    ds = Dataset.open(world)
    db, model = ds.database, ds.model
    _, tracks, centers, axes = P.sparse_neighbourhood(model)
    k = len(db) // 2
    view = lambda j: P.undistorted(ds.image(db[j].name).pixels, db[j].camera) + (db[j].cam_from_world.R, db[j].cam_from_world.tvec)  # noqa: E731
    src = [view(j) for j in P.select_sources(centers, axes, tracks, model.xyz, k, conf.num_sources, conf.min_tri_angle_deg)]
    r = db[k]
    z = (model.xyz[list(tracks[k])] @ r.cam_from_world.R.T + r.cam_from_world.tvec)[:, 2]
    return r.name, view(k), src, P.depth_range(z, conf.depth_margin, (0.5, 200.0), conf.depth_near), ds.depth(r.name)


def time_cost(world: str, repeats: int = 3) -> None:
    from semloc.plugins.mapping.mvs import patchmatch as P

    name, ref_view, src, _, gt = _middle(world, P.PatchMatchConf())
    cpu = torch.device("cpu")
    depth = torch.tensor(np.where(gt > 0, gt, 50.0), dtype=torch.float32)
    normal = torch.zeros(*gt.shape, 3)
    normal[..., 2] = -1
    print(f"one cost evaluation of {name} ({gt.shape[1]}x{gt.shape[0]}, {len(src)} sources), best of {repeats}:")
    print("| kernel | warp | threads | seconds |\n|---|---|---:|---:|")
    threads = torch.get_num_threads()
    for kernel in ("numba", "torch"):
        for warp in ("exact", "first_order"):
            pm = P.PatchMatch(P.PatchMatchConf(kernel=kernel, warp=warp), cpu)
            ref = P.make_view(*ref_view, cpu, 1.0, pm.c.blur)
            svs = [P.make_view(*v, cpu, 1.0, pm.c.blur) for v in src]
            pm._prepare(ref)
            pm.cost(ref, svs, depth, normal)   # compile / warm
            for th in sorted({1, threads}):
                torch.set_num_threads(th)
                best = float("inf")
                for _ in range(repeats):
                    t = time.perf_counter()
                    pm.cost(ref, svs, depth, normal)
                    best = min(best, time.perf_counter() - t)
                print(f"| {kernel} | {warp} | {th} | {best:.3f} |")
            torch.set_num_threads(threads)


def profile(world: str, overrides: dict) -> None:
    import cProfile
    import pstats

    from semloc.plugins.mapping.mvs import patchmatch as P

    conf = P.PatchMatchConf(**overrides)
    pm = P.PatchMatch(conf, torch.device(conf.device))
    name, ref, src, rng, _ = _middle(world, conf)
    P.estimate(pm, ref, src, rng)   # compile / warm
    prof = cProfile.Profile()
    t = time.perf_counter()
    prof.enable()
    P.estimate(pm, ref, src, rng)
    prof.disable()
    print(f"{name}: {time.perf_counter() - t:.2f} s per photometric map ({overrides or 'defaults'})")
    pstats.Stats(prof).sort_stats("tottime").print_stats(12)


def main() -> None:
    args = sys.argv[1:]
    if "--profile" in args:
        args.remove("--profile")
        over = dict(a.split("=", 1) for a in args[1:] if "=" in a)
        return profile(args[0], over)
    if "--cost" in args:
        args.remove("--cost")
        return time_cost(args[0])
    kernels = None
    if "--kernels" in args:
        i = args.index("--kernels")
        kernels = args[i + 1].split(",")
        del args[i: i + 2]
    if not args:
        sys.exit(__doc__)
    num = int(args[1]) if len(args) > 1 and "=" not in args[1] else 8
    over = dict(a.split("=", 1) for a in args[1:] if "=" in a)
    over = {k: (int(v) if v.lstrip("-").isdigit() else float(v) if v.replace(".", "", 1).isdigit() else v) for k, v in over.items()}
    if kernels:
        table = []
        for k in kernels:
            res = run(args[0], num, {**over, "kernel": k})
            report(args[0], res, {**over, "kernel": k})
            table.append((k, res))
        print("\n| kernel | photometric s / map | geometric s / map | keypoints within 5 % (N = 1) |")
        print("|---|---:|---:|---:|")
        for k, res in table:
            print(f"| {k} | {res['seconds_per_map']:.2f} | {res['seconds_geometric']:.2f} | "
                  f"{100 * res['rows'][0]['keypoint_coverage']:.1f} % |")
        return
    report(args[0], run(args[0], num, over), over)


def report(world: str, res: dict, over: dict) -> None:
    print(f"PatchMatch on {world}: {res['seconds_per_map']:.1f} s per {res['size'][0]}x{res['size'][1]} depth map "
          f"+ {res['seconds_geometric']:.1f} s geometric ({res['maps']} maps, {torch.get_num_threads()} threads, {over or 'defaults'})")
    sens = res["sensitivity"]
    print(f"a 1% depth change moves a textured pixel by {sens['median_px']:.2f} px (median, in its best source view); "
          f"{100 * sens['share_ge_0.5px']:.1f}% of them move >= 0.5 px ('observable')")
    print(f"{'N':>2} {'tau':>5} {'median rel err':>15} {'kept within 1%':>15} {'completeness':>13} {'of observable':>14} "
          f"{'keypoints 5%':>13}")
    for r in res["rows"]:
        print(f"{r['N']:>2} {r['tau']:>5} {100 * r['median_rel_error']:>14.2f}% {100 * r['kept_within_1pct']:>14.1f}% "
              f"{100 * r['completeness']:>12.1f}%"
              f" {100 * r['completeness_observable']:>13.1f}% {100 * r['keypoint_coverage']:>12.1f}%")


if __name__ == "__main__":
    main()
