"""Where a dense map's sky points come from: in the sky, or on silhouettes against it.

    python benchmarks/sky_points.py DATASET MAP_DIR [class=sky]

MAP_DIR is a built dense map (map=mvs or map=depth) of DATASET. Its voxels are fused again from depth.h5 as
build-map fuses them (the map's own stride, voxel size and depth tolerance; core's DepthSemanticMap), and each
voxel's label voted by the images that see it (semantics.h5). For the voxels voted `class` (removed from the
map as dynamic), every view that sees one is measured: how far its projection lies from the nearest pixel that
image labels otherwise (a distance transform of the label map; in pixels and in % of the image width), and how
far the voxel is from that camera against the median distance of the map's kept voxels seen from it. A point
on a silhouette (a roof edge the segmenter's mask overshoots, or PatchMatch's window fattening a foreground
edge) projects within a few pixels of a non-sky pixel at a building's distance; a point in the sky projects
deep inside the sky.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np


def main() -> None:
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    import cv2

    from semloc.core.io.dataset import Dataset
    from semloc.core.io.mapdir import MapDir
    from semloc.core.labels import DEFAULT_DYNAMIC, NAMES, VOID, ids_of, vote_labels
    from semloc.core.localization import lift
    from semloc.plugins.mapping.depth_map import DepthMapConf, DepthSemanticMap

    opts = dict(a.split("=", 1) for a in sys.argv[3:])
    cls = ids_of([opts.get("class", "sky")])[0]
    ds, md = Dataset.open(sys.argv[1]), MapDir.open_existing(sys.argv[2])
    m = md.meta["build_config"]["map"]
    conf = DepthMapConf(**{k: m[k] for k in ("stride", "voxel_size", "depth_tolerance") if k in m})
    builder = DepthSemanticMap(conf)
    db = list(ds.database)
    samples = []
    with md.h5("depth.h5") as fd:
        for rec in db:
            depth = md.get_array(fd, "", rec.name).astype(np.float32)
            v, u = np.mgrid[conf.stride // 2: depth.shape[0]: conf.stride, conf.stride // 2: depth.shape[1]: conf.stride]
            z = depth[v.ravel(), u.ravel()]
            ok = z > 0
            samples.append(lift.backproject(np.stack([u.ravel()[ok] + 0.5, v.ravel()[ok] + 0.5], 1), z[ok], rec.camera,
                                            rec.cam_from_world))
    xyz = builder._fuse(np.concatenate(samples))
    obs_pt, obs_img, votes = builder._observe(md, db, xyz)
    labels = vote_labels(votes, m.get("void_vote", "majority"))        # the map's own vote and dynamic classes
    seen = np.bincount(obs_pt, minlength=len(xyz)) > 0
    target = seen & (labels == cls)
    kept = seen & (labels != VOID) & ~np.isin(labels, ids_of(list(m.get("dynamic_classes", DEFAULT_DYNAMIC))))
    print(f"{Path(sys.argv[2])}: {len(xyz)} voxels, {int(seen.sum())} seen, {int(kept.sum())} kept, "
          f"{int(target.sum())} voted {NAMES[cls]}")
    dist_px, dist_rel, far = [], [], []
    with md.h5("semantics.h5") as fs:
        for k, rec in enumerate(db):
            lab = md.get_array(fs, "", rec.name)
            other = (lab != cls).astype(np.uint8)
            to_other = cv2.distanceTransform(1 - other, cv2.DIST_L2, 5)   # 0 on non-class pixels
            sel = obs_img == k
            pts = obs_pt[sel]
            cam = rec.cam_from_world.transform(xyz)
            kept_here = pts[kept[pts]]
            if not len(kept_here):
                continue
            ref = np.median(np.linalg.norm(xyz[kept_here] - rec.cam_from_world.center, axis=1))
            mine = pts[target[pts]]
            if not len(mine):
                continue
            uv = rec.camera.project(cam[mine])
            col = np.clip(np.floor(uv[:, 0]).astype(np.int64), 0, rec.camera.width - 1)
            row = np.clip(np.floor(uv[:, 1]).astype(np.int64), 0, rec.camera.height - 1)
            d = to_other[row, col]
            dist_px.append(d)
            dist_rel.append(100 * d / rec.camera.width)
            far.append(np.linalg.norm(xyz[mine] - rec.cam_from_world.center, axis=1) / ref)
    if not dist_px:
        print("no view sees such a voxel")
        return
    d, r, f = np.concatenate(dist_px), np.concatenate(dist_rel), np.concatenate(far)
    print(f"{len(d)} views of the {NAMES[cls]} voxels: distance of the projection to the nearest non-{NAMES[cls]} pixel")
    for lo, hi in ((0, 3), (3, 10), (10, 30), (30, 1e9)):
        s = (d >= lo) & (d < hi)
        print(f"  {lo:>3g}-{hi if hi < 1e9 else 'inf':>3} px  {100 * s.mean():5.1f} %   distance / the kept voxels' median "
              f"from that camera: median {np.median(f[s]) if s.any() else float('nan'):.2f}")
    print(f"  median {np.median(d):.1f} px ({np.median(r):.2f} % of the width); distance ratio median {np.median(f):.2f}")


if __name__ == "__main__":
    main()
