"""Aachen Day-Night v1.0 (NVM) and v1.1 (COLMAP)."""
from __future__ import annotations

import logging
from pathlib import Path

from semloc.core.errors import DatasetError
from semloc.core.io import colmap_model, dataset, nvm
from semloc.core.io.importers.layout import condition_queries, image_size, write_layout

logger = logging.getLogger(__name__)


def import_aachen(root: str | Path, out: str | Path, version: str = "auto", nvm_model: int = 0) -> Path:
    """Aachen Day-Night as published: v1.0's NVM database model (intrinsics from
    3D-models/database_intrinsics.txt when present, else the NVM's focal and distortion with the image's
    size) or v1.1's COLMAP model; images from images_upright/; queries (with their intrinsics and their
    condition, day or night) from queries/*_time_queries_with_intrinsics.txt. Names stay the dataset's
    (db/1045.jpg, query/night/nexus5x/IMG_....jpg); `submission=aachen` writes the basenames the
    benchmark wants."""
    root = Path(root)
    images = root / "images_upright"
    v11, v10 = root / "3D-models" / "aachen_v_1_1", root / "3D-models" / "aachen_cvpr2018_db.nvm"
    if version == "auto":
        version = "1.1" if v11.is_dir() else "1.0"
    if version == "1.1":
        if not v11.is_dir():
            raise DatasetError(f"{v11} is missing: Aachen v1.1 ships its COLMAP model there (aachen_v1_1.zip)")
        model = colmap_model.read_model(v11)
    elif version == "1.0":
        models = nvm.read_nvm(v10)
        if not 0 <= nvm_model < len(models):
            raise DatasetError(f"{v10} holds {len(models)} model(s); nvm_model={nvm_model} does not exist")
        if len(models) > 1:
            logger.warning("%s holds %d models; importing model %d (%d images), the others are in other frames",
                           v10, len(models), nvm_model, len(models[nvm_model].cameras))
        m = models[nvm_model]
        known = root / "3D-models" / "database_intrinsics.txt"
        if known.is_file():
            cams = {r.name: r.camera for r in dataset.read_queries(known)}
        else:
            cams = {c.name: nvm.nvm_camera(c, *image_size(images / c.name)) for c in m.cameras}
        model = nvm.to_colmap(m, cams, source=f"{v10} (intrinsics from {known if known.is_file() else images})")
    else:
        raise DatasetError(f"unknown Aachen version {version!r}; versions: 1.0, 1.1 (or auto)")
    lists = sorted((root / "queries").glob("*_time_queries_with_intrinsics.txt"))
    if not lists:
        logger.warning("no queries/*_time_queries_with_intrinsics.txt in %s: importing the database only", root)
    queries, conditions = condition_queries(lists)
    db = [(im.name, images / im.name, model.cameras[im.camera_id], im.cam_from_world) for _, im in sorted(model.images.items())]
    qs = [(q.name, images / q.name, q.camera, None) for q in queries]
    logger.info("Aachen v%s: %d database images, %d points, %d queries", version, len(db), len(model.xyz), len(qs))
    return write_layout(Path(out), db, qs, conditions, model=model, benchmark="aachen", source=root)
