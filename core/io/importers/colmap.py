"""A COLMAP sparse model and its image folder."""
from __future__ import annotations

import logging
from pathlib import Path

from semloc.core.errors import DatasetError
from semloc.core.io import colmap_model, dataset
from semloc.core.io.importers.layout import image_files, query_entries, split_holdout, write_layout
from semloc.core.types import Camera, ImageRecord

logger = logging.getLogger(__name__)


def import_colmap(model_dir: str | Path, images: str | Path, out: str | Path,
                  queries: list[ImageRecord] | None = None, holdout: list[str] | None = None,
                  query: str | Path | None = None, query_camera: Camera | None = None,
                  query_list: str | Path | None = None, query_gt: str | Path | None = None,
                  prefix: str = "") -> Path:
    """A COLMAP sparse model (text or binary, points kept) and its image folder as the database.
    `holdout`: names of model images that become queries instead, their model poses the ground truth
    (a held-out or leave-one-out check); the model's points are then dropped, since they were
    triangulated with the held-out images' help (map=mvs triangulates the database's own).
    `query`: a folder of query images (named `prefix` + their path in it; without it, `query_list` names
    images under `images`, as hloc lays a dataset out), their intrinsics from
    `query_list` (`name MODEL W H params`), `query_camera`, EXIF or the model's one camera of their size
    (layout.query_entries), their ground truth from `query_gt` when given; `queries`: records of images
    in `images` (the Python API)."""
    model = colmap_model.read_model(Path(model_dir))
    posed = [(im.name, Path(images) / im.name, model.cameras[im.camera_id], im.cam_from_world) for _, im in sorted(model.images.items())]
    db, held = split_holdout(posed, holdout, model_dir)
    qs = [(q.name, Path(images) / q.name, q.camera, None) for q in (queries or [])] + held
    if query is not None:
        qs += query_entries(Path(query), image_files(Path(query)), query_camera, query_list, query_gt,
                            list(model.cameras.values()), prefix)
    elif query_list is not None:            # hloc's layout: the listed queries are images of `images` too
        names = [r.name for r in dataset.read_queries(Path(query_list))]
        qs += query_entries(Path(images), names, query_camera, query_list, query_gt, list(model.cameras.values()), prefix)
    elif query_gt is not None or query_camera is not None:
        raise DatasetError("query_camera and query_gt describe query images: give their folder (query=DIR) or their "
                           "list (queries=FILE, names as paths under images=)")
    return write_layout(Path(out), db, qs, model=None if held else model, source=model_dir)
