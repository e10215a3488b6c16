"""RobotCar Seasons."""
from __future__ import annotations

import logging
from pathlib import Path

from semloc.core.errors import DatasetError, parsing, text_lines
from semloc.core.io import nvm
from semloc.core.io.importers.layout import write_layout
from semloc.core.types import Camera

logger = logging.getLogger(__name__)


ROBOTCAR_CAMERAS = ("left", "right", "rear")

ROBOTCAR_REFERENCE = "overcast-reference"

def _robotcar_intrinsics(root: Path) -> dict[str, Camera]:
    """intrinsics/<camera>_intrinsics.txt: `fx V`, `fy V`, `cx V`, `cy V` lines (undistorted 1024x1024)."""
    cams = {}
    for side in ROBOTCAR_CAMERAS:
        path = root / "intrinsics" / f"{side}_intrinsics.txt"
        vals = {}
        for k, line in enumerate(text_lines(path), 1) if path.is_file() else []:
            el = line.replace(":", " ").split()
            if len(el) >= 2 and el[0].lower() in ("fx", "fy", "cx", "cy"):
                with parsing(f"{path}:{k}", "`fx V`, `fy V`, `cx V`, `cy V` lines"):
                    vals[el[0].lower()] = float(el[1])
        if not {"fx", "fy", "cx", "cy"} <= set(vals):
            raise DatasetError(f"{path}: expected fx, fy, cx, cy lines (RobotCar Seasons intrinsics/)")
        try:
            cams[side] = Camera("PINHOLE", 1024, 1024, [vals["fx"], vals["fy"], vals["cx"], vals["cy"]])
        except ValueError as exc:
            raise DatasetError(f"{path}: the {side} camera: {exc}") from None
    return cams

def import_robotcar(root: str | Path, out: str | Path) -> Path:
    """RobotCar Seasons: the overcast-reference database from the merged NVM model (names ending .png
    there are the .jpg files of images/), the three cameras' intrinsics, and every other folder of
    images/ as a query condition (images/<condition>/<camera>/*.jpg). Query poses are not published."""
    root = Path(root)
    images = root / "images"
    path = root / "3D-models" / "all-merged" / "all.nvm"
    if not path.is_file() and (root / "3D-models" / "all.nvm").is_file():
        path = root / "3D-models" / "all.nvm"
    models = nvm.read_nvm(path)
    cams = _robotcar_intrinsics(root)

    def rename(name: str) -> str:
        if not (images / name).is_file() and name.endswith(".png") and (images / name[:-4]).with_suffix(".jpg").is_file():
            return name[:-4] + ".jpg"
        return name

    def camera_of(name: str) -> Camera:
        side = Path(name).parent.name
        if side not in cams:
            raise DatasetError(f"{path}: image {name!r} is not under a {'/'.join(ROBOTCAR_CAMERAS)} folder")
        return cams[side]

    m = models[0]
    model = nvm.to_colmap(m, {c.name: camera_of(c.name) for c in m.cameras}, rename)
    qs, conditions = [], {}
    for cond in sorted(p.name for p in images.iterdir() if p.is_dir() and p.name != ROBOTCAR_REFERENCE):
        for f in sorted((images / cond).glob("*/*.jpg")):
            name = f.relative_to(images).as_posix()
            qs.append((name, f, camera_of(name), None))
            conditions[name] = cond
    db = [(im.name, images / im.name, model.cameras[im.camera_id], im.cam_from_world) for _, im in sorted(model.images.items())]
    logger.info("RobotCar Seasons: %d database images, %d points, %d queries in %d conditions",
                len(db), len(model.xyz), len(qs), len(set(conditions.values())))
    return write_layout(Path(out), db, qs, conditions, model=model, benchmark="robotcar", source=root)
