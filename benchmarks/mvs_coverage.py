"""Keypoint coverage of a built map=mvs map against a synthetic world's true depth, where it counts.

    python benchmarks/mvs_coverage.py WORLD MAP_DIR [step]

MAP_DIR was built by `semloc build-map dataset.path=WORLD map=mvs ...` (SfM points triangulated from the
images, every database image's PatchMatch map). For every `step`-th database image (default 8), the map's
own database keypoints (features.h5: SIFT, else its first kind) with a true depth count as covered when the depth the localizer
lifts them by (depth.h5 through core.localization.lift.sample_depth) is within 5 % of the truth: the issue-16 target, on
the map itself rather than on benchmarks/mvs.py's six references with ground-truth sparse points. Rows:
the filtered map (what lifts), and the raw geometric-round PatchMatch maps with only the cost threshold
(the ceiling any filter or lift-only tolerance could reach), and "filled": the filtered map where each
empty pixel takes the nearest depth the 8 nearest database cameras facing its way put there (their filtered
depths projected, z-buffered, no consistency check): what filling keypoints' missing depth from the fused
cloud for lifting only would give at most this simply; then the split by class and by true depth, the
PatchMatch depth range of each image against its true nearest depth, and whether the filtered map's misses
are missing depth or wrong depth. A map built with map.lift_fill=neighbours gets a "lift_fill" column: the
depth its keypoints lift by (lift_depth.h5).
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np


def main() -> None:
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    from semloc.core.io import colmap_model
    from semloc.core.io.dataset import Dataset
    from semloc.core.io.mapdir import MapDir
    from semloc.core.labels import NAMES
    from semloc.core.localization.lift import sample_depth
    from semloc.plugins.mapping.mvs import patchmatch as P
    from semloc.plugins.mapping.mvs.builder import fill_neighbours, reprojected_depth

    ds, md = Dataset.open(sys.argv[1]), MapDir.open_existing(sys.argv[2])
    step = int(sys.argv[3]) if len(sys.argv) > 3 else 8
    import json

    from semloc.core.io.mapdir import ImageStore

    # the PatchMatch options the raw maps were made with (maps older than depth_near used COLMAP's range: 0)
    raw_conf = json.loads((md.path / "mvs_raw" / "conf.json").read_text())["patchmatch"]
    geometric = (md.path / "mvs_raw" / "geometric" / "conf.json").exists()
    fr = ImageStore(md.path / "mvs_raw" / "geometric") if geometric else ImageStore(md.path / "mvs_raw")
    conf = P.PatchMatchConf(**{"depth_near": 0.0, **{k: v for k, v in raw_conf.items() if k in P.PatchMatchConf.__dataclass_fields__}})
    model = colmap_model.read_text(Path(sys.argv[2]) / "sfm" / "triangulated")
    names, tracks, _, _ = P.sparse_neighbourhood(model)
    recs = {r.name: r for r in ds.database}
    lift_file = md.path / "lift_depth.h5"   # a map built with map.lift_fill=neighbours: what its keypoints lift by
    kinds = ("filtered", "raw", "filled") + (("lift_fill",) if lift_file.exists() else ())
    ok = {k: [] for k in kinds}
    cls, zt_all, below, missing = [], [], 0, []
    db = list(ds.database)
    centers = np.array([r.cam_from_world.center for r in db])
    axes = np.array([r.cam_from_world.R[2] for r in db])
    with md.h5("depth.h5") as fd, md.h5("features.h5") as ff:
        def filled(rec, depth):   # the 8 nearest cameras facing its way: map.lift_fill's step 2 alone
            k = next(i for i, r in enumerate(db) if r.name == rec.name)
            near = [db[j] for j in fill_neighbours(centers, axes, k, 8)]
            zb = reprojected_depth(rec.camera, rec.cam_from_world,
                                   ((MapDir.get_array(fd, "", r.name).astype(np.float32), r.camera, r.cam_from_world) for r in near))
            return np.where(depth > 0, depth, zb)

        fkind = "sift" if "sift" in ff else next(iter(ff.keys()))     # the map's (first) feature kind: rootsift by default
        for kidx in range(0, len(names), step):
            n = names[kidx]
            rec = recs[n]
            kp = MapDir.get_features(ff, fkind, n).keypoints
            gt, lab = ds.depth(n), ds.semantics(n)
            zt = sample_depth(gt, kp)
            has = zt > 0
            r = fr.get(n)
            raw = P.cost_cut(r["depth"].astype(np.float32), r["cost"].astype(np.float32), conf.max_cost)
            raw = P.depth_to_camera_grid(raw, P.scaled_K(rec.camera, conf.scale), rec.camera)   # as load_depth
            filt = MapDir.get_array(fd, "", n).astype(np.float32)
            maps = [("filtered", filt), ("raw", raw), ("filled", filled(rec, filt))]
            if lift_file.exists():
                with md.h5("lift_depth.h5") as fl:
                    maps.append(("lift_fill", MapDir.get_array(fl, "", n).astype(np.float32)))
            for kind, dmap in maps:
                z = sample_depth(dmap, kp)[has]
                ok[kind].append(np.abs(z - zt[has]) < 0.05 * zt[has])
            missing.append(sample_depth(filt, kp)[has] <= 0)
            u = np.clip(kp[has, 0].astype(int), 0, gt.shape[1] - 1)
            v = np.clip(kp[has, 1].astype(int), 0, gt.shape[0] - 1)
            cls.append(lab[v, u])
            zt_all.append(zt[has])
            z = (model.xyz[list(tracks[kidx])] @ rec.cam_from_world.R.T + rec.cam_from_world.tvec)[:, 2]
            lo = P.depth_range(z, conf.depth_margin, (0.5, 200.0), conf.depth_near)[0]
            below += int(np.sum(zt[has] < lo))
    ok = {k: np.concatenate(v) for k, v in ok.items()}
    missing = np.concatenate(missing)
    cls, zt_all = np.concatenate(cls), np.concatenate(zt_all)
    n_img = len(names[::step])
    print(f"{sys.argv[2]} (depth_near={conf.depth_near:g}): {n_img} database images, {len(zt_all)} SIFT keypoints with a "
          f"true depth; {100 * below / len(zt_all):.1f} % of them nearer than their image's PatchMatch depth range")
    print(f"{'keypoints':<22} {'share':>7} " + " ".join(f"{k + ' within 5%':>18}" for k in kinds))
    print(f"{'all':<22} {100.0:>6.1f}% " + " ".join(f"{100 * ok[k].mean():>17.1f}%" for k in kinds))
    for c in np.unique(cls):
        m = cls == c
        if m.mean() >= 0.01:
            name = NAMES[c] if c < len(NAMES) else "void"
            print(f"{'  ' + name:<22} {100 * m.mean():>6.1f}% " + " ".join(f"{100 * ok[k][m].mean():>17.1f}%" for k in kinds))
    for lo, hi in ((0, 5), (5, 10), (10, 30), (30, 1e9)):
        m = (zt_all >= lo) & (zt_all < hi)
        label = f"  true depth {lo:g}-{hi:g} m" if hi < 1e9 else f"  true depth >= {lo:g} m"
        print(f"{label:<22} {100 * m.mean():>6.1f}% " + " ".join(f"{100 * ok[k][m].mean():>17.1f}%" for k in kinds))
    print(f"filtered map, keypoints not within 5 %: {100 * missing.mean():.1f} % have no depth, "
          f"{100 * (~missing & ~ok['filtered']).mean():.1f} % a wrong one")


if __name__ == "__main__":
    main()
