"""Where a map's recall is lost: a copy of map A whose depth at the database keypoints is map B's.

    python benchmarks/mvs_swap.py MAP_A MAP_B OUT [values|all]
    python benchmarks/mvs_swap.py compare WORLD MAP_A MAP_B [step]

OUT is a copy of MAP_A (same points, labels, visibility, retrieval and features) whose depth.h5 takes MAP_B's
depth at the 4 pixels around each of MAP_A's database keypoints (the pixels core.localization.lift.sample_depth
reads for it): `values` where both maps have a depth there (B's precision, A's coverage), `all` everywhere
(B's precision and coverage, holes included). Both maps must be of the same dataset at the same image size.
Localize OUT like any map (`semloc localize dataset.path=... map_dir=OUT`): with A = `map=mvs_fast` and B =
`map=mvs`, the recall that comes back is the share of the gap that the keypoints' depth explains; the rest is
the map's points (semantic scoring) and its depth elsewhere. docs/speed.md has the run.

`compare` (a synthetic world's true depth): for every `step`-th database image (default 4), MAP_A's keypoints
with a true depth split by which map has a depth there (both, A only, B only), and the relative error of the
depth each lifts them by (sample_depth, as the localizer): the share, median error, share over 2 % and 5 %.
"""
from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np


def compare(world: str, map_a: str, map_b: str, step: int) -> None:
    import h5py

    from semloc.core.io.dataset import Dataset
    from semloc.core.io.mapdir import MapDir
    from semloc.core.localization.lift import sample_depth

    ds, md = Dataset.open(world), MapDir.open_existing(map_a)
    rows: dict[str, list] = {"both (A's depth)": [], "both (B's depth)": [], "A only": [], "B only": []}
    with_truth = 0
    with h5py.File(Path(map_a) / "depth.h5") as fa, h5py.File(Path(map_b) / "depth.h5") as fb, md.h5("features.h5") as ff:
        kind = next(iter(ff.keys()))
        for rec in list(ds.database)[::step]:
            key = rec.name.replace("/", "|")
            kp = MapDir.get_features(ff, kind, rec.name).keypoints
            zt = sample_depth(ds.depth(rec.name), kp)
            za, zb = (sample_depth(f[key][()].astype(np.float32), kp) for f in (fa, fb))
            has = zt > 0
            with_truth += int(has.sum())
            for name, m, z in (("both (A's depth)", (za > 0) & (zb > 0), za), ("both (B's depth)", (za > 0) & (zb > 0), zb),
                               ("A only", (za > 0) & (zb == 0), za), ("B only", (za == 0) & (zb > 0), zb)):
                m &= has
                rows[name].append(np.abs(z[m] - zt[m]) / zt[m])
    print(f"{kind} keypoints of every {step}th database image with a true depth: {with_truth}")
    print(f"{'':18s} {'share':>6s} {'median':>7s} {'> 2 %':>6s} {'> 5 %':>6s}")
    for name, parts in rows.items():
        e = np.concatenate(parts)
        print(f"{name:18s} {len(e) / with_truth:6.3f} {np.median(e):7.4f} {np.mean(e > 0.02):6.3f} {np.mean(e > 0.05):6.3f}")


def main() -> None:
    if len(sys.argv) >= 5 and sys.argv[1] == "compare":
        return compare(sys.argv[2], sys.argv[3], sys.argv[4], int(sys.argv[5]) if len(sys.argv) > 5 else 4)
    if len(sys.argv) < 4 or (len(sys.argv) > 4 and sys.argv[4] not in ("values", "all")):
        sys.exit(__doc__)
    import h5py

    from semloc.core.io.mapdir import MapDir

    a, b, out = Path(sys.argv[1]), Path(sys.argv[2]), Path(sys.argv[3])
    mode = sys.argv[4] if len(sys.argv) > 4 else "values"
    if out.exists():
        sys.exit(f"{out} exists: give a new folder")
    shutil.copytree(a, out)
    md = MapDir.open_existing(out)
    replaced = total = 0
    with h5py.File(b / "depth.h5", "r") as fb, h5py.File(out / "depth.h5", "r+") as fo, md.h5("features.h5") as ff:
        kind = next(iter(ff.keys()))
        for key in fo.keys():
            if key not in fb:
                sys.exit(f"{b / 'depth.h5'} has no {key!r}: the maps are of different datasets")
            d, other = fo[key][()], fb[key][()]
            if d.shape != other.shape:
                sys.exit(f"{key!r}: depth {d.shape} in {a}, {other.shape} in {b}")
            kp = MapDir.get_features(ff, kind, key.replace("|", "/")).keypoints - 0.5
            h, w = d.shape
            u0 = np.clip(np.floor(kp[:, 0]).astype(np.int64), 0, w - 2)
            v0 = np.clip(np.floor(kp[:, 1]).astype(np.int64), 0, h - 2)
            mask = np.zeros(d.shape, bool)
            for du in (0, 1):
                for dv in (0, 1):
                    mask[v0 + dv, u0 + du] = True
            if mode == "values":
                mask &= (d > 0) & (other > 0)
            d[mask] = other[mask]
            fo[key][...] = d
            replaced += int(mask.sum())
            total += int(d.size)
    print(f"{out}: {replaced} of {total} depth pixels ({100 * replaced / total:.1f} %) from {b} ({mode}, {kind} keypoints)")


if __name__ == "__main__":
    main()
