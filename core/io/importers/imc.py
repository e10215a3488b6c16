"""The Image Matching Challenge's calibration files (K, R, T per image)."""
from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from semloc.core.errors import DatasetError
from semloc.core.io.importers.layout import image_files, image_size, split_holdout, write_layout
from semloc.core.types import Camera, Pose

logger = logging.getLogger(__name__)


def read_imc_calibration(path: Path, image: Path) -> tuple[Camera, Pose]:
    """One Image Matching Challenge ground-truth file (calibration_<image>.h5: K 3x3, R 3x3, T 3, x_cam =
    R X + T; scale arbitrary) as a PINHOLE camera of the image's size and its cam_from_world."""
    import h5py

    with h5py.File(path, "r") as f:
        missing = [k for k in ("K", "R", "T") if k not in f]
        if missing:
            raise DatasetError(f"{path}: no {', '.join(missing)} dataset; an IMC calibration file holds K, R and T")
        K, R, T = np.asarray(f["K"][()], float), np.asarray(f["R"][()], float), np.asarray(f["T"][()], float).ravel()
    w, h = image_size(image)
    return Camera("PINHOLE", w, h, [K[0, 0], K[1, 1], K[0, 2], K[1, 2]]), Pose.from_Rt(R, T)

def read_imc(calibration: str | Path, images: str | Path) -> list[tuple[str, Path, Camera, Pose]]:
    """(name, file, camera, cam_from_world) of every image of `images` with an Image Matching Challenge
    calibration file calibration_<image stem>.h5 in `calibration`."""
    calibration, images = Path(calibration), Path(images)
    files = sorted(calibration.glob("calibration_*.h5"))
    if not files:
        raise DatasetError(f"{calibration} holds no calibration_<image>.h5 files (the IMC ground-truth layout)")
    stems = {Path(n).stem: n for n in image_files(images)}
    posed = []
    for f in files:
        stem = f.stem[len("calibration_"):]
        if stem not in stems:
            raise DatasetError(f"{f.name}: no image {stem}.* in {images}")
        posed.append((stems[stem], images / stems[stem], *read_imc_calibration(f, images / stems[stem])))
    return posed

def import_imc(calibration: str | Path, images: str | Path, out: str | Path, holdout: list[str] | None = None) -> Path:
    """Photos with Image Matching Challenge ground truth (a folder of calibration_<image name>.h5, e.g.
    hloc's Sacre Coeur): every image with a calibration file joins the database at its pose; `holdout`
    names become queries with their poses as ground truth (import_colmap's holdout)."""
    db, held = split_holdout(read_imc(calibration, images), holdout, calibration)
    logger.info("imc: %d database images, %d held out", len(db), len(held))
    return write_layout(Path(out), db, held, source=calibration)
