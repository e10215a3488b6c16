"""A COLMAP sparse model and its image folder."""
from __future__ import annotations

import logging
from pathlib import Path

from semloc.core.io import colmap_model
from semloc.core.io.importers.layout import split_holdout, write_layout
from semloc.core.types import ImageRecord

logger = logging.getLogger(__name__)


def import_colmap(model_dir: str | Path, images: str | Path, out: str | Path,
                  queries: list[ImageRecord] | None = None, holdout: list[str] | None = None) -> Path:
    """A COLMAP sparse model (text or binary, points kept) and its image folder as the database.
    `holdout`: names of model images that become queries instead, their model poses the ground truth
    (a held-out or leave-one-out check); the model's points are then dropped, since they were
    triangulated with the held-out images' help (map=mvs triangulates the database's own)."""
    model = colmap_model.read_model(Path(model_dir))
    posed = [(im.name, Path(images) / im.name, model.cameras[im.camera_id], im.cam_from_world) for _, im in sorted(model.images.items())]
    db, held = split_holdout(posed, holdout, model_dir)
    qs = [(q.name, Path(images) / q.name, q.camera, None) for q in (queries or [])] + held
    return write_layout(Path(out), db, qs, model=None if held else model, source=model_dir)
