"""The sparse semantic map (the paper's sparse-vs-dense comparison): the triangulated SfM points of the
dataset's COLMAP model, each labelled by majority vote of the label maps at its track's observations,
with visibility statistics from the cameras of its track and dynamic classes removed."""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from semloc.core.errors import DatasetError
from semloc.core.hookspecs import hookimpl
from semloc.core.interfaces import MapBuilder
from semloc.core.io.mapdir import MapDir, SemanticPoints, store_depths, write_semantic_points
from semloc.core.labels import DEFAULT_DYNAMIC, NUM_CLASSES, VOID, ids_of, vote_labels
from semloc.core.semantic import visibility_statistics
from semloc.core.types import MapHandle

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class SparseMapConf:
    min_track_length: int = 2          # points seen in fewer images are dropped
    min_cone_deg: float = 5.0
    depth_dtype: str = "float16"       # depth maps (when the dataset has them) are still stored for 2D-3D lifting
    dynamic_classes: list[str] = field(default_factory=lambda: list(DEFAULT_DYNAMIC))
    void_vote: str = "majority"        # as map=depth's: majority (void is a vote) | ignore (the argmax of class votes)

    def __post_init__(self) -> None:
        if self.min_track_length < 1:
            raise ValueError("min_track_length must be >= 1")
        if self.void_vote not in ("majority", "ignore"):
            raise ValueError(f"void_vote must be 'majority' or 'ignore', got {self.void_vote!r}")
        ids_of(list(self.dynamic_classes))


class SparseSemanticMap(MapBuilder):
    """`map=sparse`: semantic labels on the SfM points instead of a dense cloud."""

    Conf = SparseMapConf

    def build(self, dataset, out_dir: Path) -> MapHandle:
        c = self.conf
        model = dataset.model
        if len(model.point_ids) == 0:
            raise DatasetError(f"{dataset.root / 'sparse'} has no 3D points: map=sparse needs a triangulated model "
                               "(run SfM on the database first, or use map=depth)")
        md = MapDir(out_dir)
        # depth maps are still what lifts query matches to 3D
        store_depths(md, dataset.database, lambda r: _dataset_depth(dataset, r), c.depth_dtype)
        db_index = {iid: k for k, (iid, _) in enumerate(sorted(model.images.items()))}
        names = [im.name for _, im in sorted(model.images.items())]
        votes = np.zeros((len(model.point_ids), NUM_CLASSES + 1), np.int32)
        obs_pt, obs_img = [], []
        with md.h5("semantics.h5") as fs:
            labels = {n: md.get_array(fs, "", n) for n in names}
        for p, track in enumerate(model.tracks):
            for iid, p2d in track:
                im = model.images.get(int(iid))
                if im is None or int(p2d) >= len(im.points2d):
                    continue
                x, y = im.points2d[int(p2d)]
                lab = labels[im.name]
                col, row = int(np.floor(x)), int(np.floor(y))
                if 0 <= row < lab.shape[0] and 0 <= col < lab.shape[1]:
                    l = int(lab[row, col])
                    votes[p, NUM_CLASSES if l == VOID else l] += 1
                obs_pt.append(p)
                obs_img.append(db_index[int(iid)])
        obs_pt, obs_img = np.array(obs_pt, np.int64), np.array(obs_img, np.int64)
        lab = vote_labels(votes, c.void_vote)
        track_len = np.bincount(obs_pt, minlength=len(lab))
        keep = (track_len >= c.min_track_length) & (self.unlabelled | ((lab != VOID) & ~np.isin(lab, ids_of(list(c.dynamic_classes)))))
        remap = np.full(len(lab), -1, np.int64)
        remap[keep] = np.arange(keep.sum())
        sel = keep[obs_pt]
        obs_pt, obs_img = remap[obs_pt[sel]], obs_img[sel]
        xyz = model.xyz[keep]
        centers = np.array([model.images[iid].cam_from_world.center for iid, _ in sorted(model.images.items())])
        stats = visibility_statistics(xyz, obs_pt, centers[obs_img], np.radians(c.min_cone_deg))
        points = SemanticPoints(xyz, lab[keep], *stats)
        write_semantic_points(md, points, obs_pt, obs_img, names)
        logger.info("sparse semantic map: %d of %d SfM points kept", len(points), len(lab))
        return MapHandle(md.path, "sparse", ("depth", "points", "visibility"))


def _dataset_depth(dataset, rec) -> np.ndarray:
    depth = dataset.depth(rec.name)
    if depth is None:
        raise DatasetError(f"no depth map for database image {rec.name!r} in {dataset.root / 'depth'}: matches are "
                           "lifted to 3D by depth; build the map from the images with map=mvs (the default), or give "
                           "DATASET/depth/ (or import a COLMAP dense workspace)")
    return depth


@hookimpl
def semloc_register_map(register):
    register("sparse", SparseSemanticMap)
