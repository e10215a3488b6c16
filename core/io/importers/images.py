"""An image folder without poses: COLMAP's incremental SfM gives them."""
from __future__ import annotations

import logging
from pathlib import Path

from semloc.core.errors import DatasetError
from semloc.core.io.importers.layout import image_files, image_size, write_layout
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
                  prefix: tuple[str, str] = ("", ""), work: str | Path | None = None, **sfm) -> Path:
    """Database images with unknown poses: COLMAP's incremental SfM (core.io.colmap.incremental_sfm, `sfm`
    are its options) gives poses and points, and the registered images become the database. Images it
    cannot register are left out (logged). `query` images get the database camera when the model has one
    camera of their size; otherwise write their intrinsics into queries_with_intrinsics.txt."""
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
        query = Path(query)
        for name in image_files(query):
            w, h = image_size(query / name)
            same = [c for c in model.cameras.values() if (c.width, c.height) == (w, h)]
            if len(model.cameras) != 1 or not same:
                raise DatasetError(f"query {name} ({w}x{h}): no single database camera of its size to lend it; import "
                                   "without query= and write queries_with_intrinsics.txt yourself")
            qs.append((prefix[1] + name, query / name, same[0], None))
    logger.info("images: %d of %d registered by SfM, %d queries; COLMAP database and model kept in %s", len(db), len(names),
                len(qs), work)
    return write_layout(out, db, qs, model=model, source=images)
