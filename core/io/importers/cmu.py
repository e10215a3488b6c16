"""Extended CMU Seasons, one slice."""
from __future__ import annotations

import logging
import re
from pathlib import Path

import numpy as np

from semloc.core.errors import DatasetError, parsing, text_lines
from semloc.core.io import dataset
from semloc.core.io.importers.layout import write_layout
from semloc.core.types import Camera, Pose

logger = logging.getLogger(__name__)


CMU_IMAGE = re.compile(r"img_(\d+)_(c\d+)_(\d+)us\.jpg$")

def cmu_region(slice_n: int) -> str:
    """The benchmark's split of Extended CMU Seasons: urban (slices 2-8), suburban (9-17), park (18-25)."""
    return "urban" if slice_n <= 8 else "suburban" if slice_n <= 17 else "park"

def _cmu_poses(path: Path) -> dict[str, Pose | None]:
    """`name [qw qx qy qz cx cy cz]` lines: R rotates world to camera, c is the camera centre."""
    out: dict[str, Pose | None] = {}
    for k, line in enumerate(text_lines(path), 1):
        el = line.split()
        if not el or el[0].startswith("#"):
            continue
        if len(el) not in (1, 8):
            raise DatasetError(f"{path}:{k}: expected `name [qw qx qy qz cx cy cz]`, got {line!r}")
        if len(el) == 8:
            with parsing(f"{path}:{k}", "`name qw qx qy qz cx cy cz` with a non-zero quaternion, all finite"):
                rot = Pose(np.array(el[1:5], float), np.zeros(3))
                out[el[0]] = Pose(rot.qvec, -rot.R @ np.array(el[5:8], float))
        else:
            out[el[0]] = None
    return out

def import_cmu(root: str | Path, slice_n: int, out: str | Path) -> Path:
    """One slice of Extended CMU Seasons: database poses from the ground-truth list, the two cameras'
    OPENCV intrinsics, the slice's query list, and query ground truth from camera-poses/ where the slice
    publishes it. Every query's condition is the slice's region (urban, suburban, park)."""
    root = Path(root)
    sl = root / f"slice{slice_n}"
    cams = {r.name: r.camera for r in dataset.read_queries(root / "intrinsics.txt")}

    def camera_of(name: str) -> Camera:
        m = CMU_IMAGE.search(name)
        if not m or m.group(2) not in cams:
            raise DatasetError(f"image {name!r} does not name a camera of {root / 'intrinsics.txt'} ({sorted(cams)})")
        return cams[m.group(2)]

    db = []
    db_list = sl / f"ground-truth-database-images-slice{slice_n}.txt"
    for name, pose in _cmu_poses(db_list).items():
        if pose is None:
            raise DatasetError(f"{db_list}: database image {name!r} of slice {slice_n} has no pose")
        db.append(("database/" + name, sl / "database" / name, camera_of(name), pose))
    gt: dict[str, Pose | None] = {}
    for f in sorted((sl / "camera-poses").glob("*.txt")) if (sl / "camera-poses").is_dir() else []:
        gt.update(_cmu_poses(f))
    qnames = list(_cmu_poses(sl / f"test-images-slice{slice_n}.txt"))
    qs = [("query/" + n, sl / "query" / n, camera_of(n), gt.get(n)) for n in qnames]
    conditions = {n: cmu_region(slice_n) for n, *_ in qs}
    logger.info("Extended CMU Seasons slice %d: %d database images, %d queries (%d with ground truth)",
                slice_n, len(db), len(qs), sum(p is not None for *_, p in qs))
    return write_layout(Path(out), db, qs, conditions, benchmark="cmu", source=root)
