"""An image folder without poses: COLMAP's incremental SfM gives them."""
from __future__ import annotations

import logging
from pathlib import Path

from semloc.core.errors import DatasetError
from semloc.core.io.importers.layout import image_files, query_entries, write_layout
from semloc.core.types import Camera

logger = logging.getLogger(__name__)


def parse_camera(text: str) -> Camera:
    """A camera from COLMAP's cameras.txt line without the id: "MODEL WIDTH HEIGHT PARAMS..."."""
    parts = str(text).replace(",", " ").split()
    try:
        return Camera(parts[0], int(parts[1]), int(parts[2]), [float(x) for x in parts[3:]])
    except (IndexError, ValueError) as exc:
        raise DatasetError(f"camera {text!r}: {exc}; write it as in COLMAP's cameras.txt without the id, "
                           "e.g. 'PINHOLE 640 480 500 500 320 240'") from None

def import_images(images: str | Path, out: str | Path, camera: Camera | None = None, query: str | Path | None = None,
                  prefix: tuple[str, str] = ("", ""), work: str | Path | None = None, query_camera: Camera | None = None,
                  query_list: str | Path | None = None, **sfm) -> Path:
    """Database images with unknown poses: COLMAP's incremental SfM (core.io.colmap.incremental_sfm, `sfm`
    are its options) gives poses and points, and the registered images become the database. Images it
    cannot register are left out (logged). `query` images get their intrinsics from `query_list`,
    `query_camera`, their EXIF focal length or the model's one camera of their size
    (layout.query_entries). (No ground truth: the SfM model's frame is its own.)"""
    from semloc.core.io import colmap

    images, out = Path(images), Path(out)
    names = image_files(images)
    work = Path(work) if work is not None else out.with_name(f".{out.name}.sfm")
    model = colmap.incremental_sfm(images, names, work, camera=camera, **sfm)
    left = sorted(set(names) - {im.name for im in model.images.values()})
    if left:
        logger.warning("SfM left %d of %d images unregistered (not in the database): %s", len(left), len(names), ", ".join(left[:10]))
    db = [(prefix[0] + im.name, images / im.name, model.cameras[im.camera_id], im.cam_from_world)
          for _, im in sorted(model.images.items())]
    for im in model.images.values():
        im.name = prefix[0] + im.name
    qs = []
    if query is not None:
        qs = query_entries(Path(query), image_files(Path(query)), query_camera, query_list, None,
                           list(model.cameras.values()), prefix[1])
    logger.info("images: %d of %d registered by SfM, %d queries; COLMAP database and model kept in %s", len(db), len(names),
                len(qs), work)
    return write_layout(out, db, qs, model=model, source=images)
