"""The dense semantic map from database poses, per-image depth maps and label maps.

Depth maps come from the dataset (`DATASET/depth/`, e.g. ground truth or a previous MVS run) or from a
COLMAP dense workspace (`stereo/depth_maps/<name>.<type>.bin`). Pixels sampled on a grid are lifted to
3D and fused in a voxel grid; every fused point is then projected into every database image and counts
as seen by those whose depth agrees (the visibility index). Its label is the majority vote over those
images' label maps; dynamic classes are removed; d_min, d_max and the viewing cone follow eq. (1)-(2).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from semloc.core.errors import DatasetError
from semloc.core.hookspecs import hookimpl
from semloc.core.interfaces import MapBuilder
from semloc.core.io import colmap_model
from semloc.core.io.mapdir import MapDir, SemanticPoints, store_depths, write_semantic_points
from semloc.core.labels import DEFAULT_DYNAMIC, NUM_CLASSES, VOID, ids_of, vote_labels
from semloc.core.labels import NAMES as L_NAMES
from semloc.core.localization import lift
from semloc.core.semantic import visibility_statistics
from semloc.core.types import MapHandle

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class DepthMapConf:
    depth_source: str = "dataset"          # dataset: DATASET/depth/*.npy; colmap: a COLMAP dense workspace
    colmap_workspace: str | None = None    # folder holding stereo/depth_maps/ (depth_source=colmap)
    colmap_depth_type: str = "geometric"   # geometric | photometric (COLMAP's file suffix)
    depth_dtype: str = "float16"           # storage of depth maps in the map: float16 (half the size) or float32
    stride: int = 4                        # pixel step of the samples lifted to 3D
    voxel_size: float = 0.25               # fusion grid in map units (metres)
    depth_tolerance: float = 0.02          # relative depth agreement for "image m sees point X"
    min_cone_deg: float = 5.0              # smallest half-angle of the mean cone (localize.visibility=mean_cone)
    dynamic_classes: list[str] = field(default_factory=lambda: list(DEFAULT_DYNAMIC))  # removed from the map
    void_vote: str = "majority"            # majority: void is a vote like any class, a point voted mostly void is void
                                           # (removed; the paper's majority vote) | ignore: the argmax of its class votes

    def __post_init__(self) -> None:
        if self.depth_source not in ("dataset", "colmap"):
            raise ValueError(f"depth_source must be 'dataset' or 'colmap', got {self.depth_source!r}")
        if self.depth_source == "colmap" and not self.colmap_workspace:
            raise ValueError("depth_source=colmap needs map.colmap_workspace=PATH (the folder with stereo/depth_maps/)")
        if self.depth_dtype not in ("float16", "float32"):
            raise ValueError("depth_dtype must be float16 or float32")
        if self.stride < 1 or self.voxel_size <= 0 or self.depth_tolerance <= 0:
            raise ValueError("stride >= 1, voxel_size > 0 and depth_tolerance > 0 are required")
        ids_of(list(self.dynamic_classes))
        if self.void_vote not in ("majority", "ignore"):
            raise ValueError(f"void_vote must be 'majority' or 'ignore', got {self.void_vote!r}")


class DepthSemanticMap(MapBuilder):
    """`map=depth`: the dense semantic map of the paper, from depth maps instead of triangulation."""

    Conf = DepthMapConf

    def depth_path_for(self, name: str) -> Path | None:
        """The COLMAP depth file of a database image (depth_source=colmap; the map's fingerprint covers it),
        None for the dataset's own DATASET/depth/<name>.npy."""
        c = self.conf
        if c.depth_source == "dataset":
            return None
        folder = Path(c.colmap_workspace) / "stereo" / "depth_maps"
        nested = folder / f"{name}.{c.colmap_depth_type}.bin"
        return nested if nested.exists() else folder / f"{Path(name).name}.{c.colmap_depth_type}.bin"

    def load_depth(self, dataset, name: str, shape: tuple[int, int]) -> np.ndarray:
        c = self.conf
        if c.depth_source == "dataset":
            depth = dataset.depth(name)
            if depth is None:
                raise DatasetError(f"no depth map for database image {name!r} in {dataset.root / 'depth'}: map=depth reads "
                                   "the dataset's depth files; build the depth from the images with map=mvs (the "
                                   "default), or give DATASET/depth/<name>.npy, or a COLMAP workspace (map.depth_source=colmap)")
        else:
            path = self.depth_path_for(name)
            if not path.exists():
                raise DatasetError(f"no COLMAP depth map for {name!r}: expected "
                                   f"{Path(c.colmap_workspace) / 'stereo' / 'depth_maps' / (name + '.' + c.colmap_depth_type + '.bin')}")
            depth = colmap_model.read_array(path)
        if depth.shape != shape:
            raise DatasetError(f"depth map of {name!r} is {depth.shape[::-1]} but its camera is {shape[::-1]}")
        depth = np.where(np.isfinite(depth) & (depth > 0), depth, 0).astype(np.float32)
        return depth

    def build(self, dataset, out_dir: Path) -> MapHandle:
        c = self.conf
        md = MapDir(out_dir)
        db = dataset.database
        with self.stage("depth maps"):    # map=mvs: the filtered PatchMatch depths
            store_depths(md, db, lambda r: self.load_depth(dataset, r.name, (r.camera.height, r.camera.width)), c.depth_dtype)
        with self.stage("points"):        # fusion, visibility, label votes
            return self._points(md, db)

    def _points(self, md: MapDir, db) -> MapHandle:
        c = self.conf
        samples, sample_img = [], []
        with md.h5("depth.h5") as fd:
            for k, rec in enumerate(tqdm(db, desc="lift samples", unit="img")):
                depth = md.get_array(fd, "", rec.name).astype(np.float32)
                v, u = np.mgrid[c.stride // 2 : depth.shape[0] : c.stride, c.stride // 2 : depth.shape[1] : c.stride]
                v, u = v.ravel(), u.ravel()
                z = depth[v, u]
                ok = z > 0
                pts = lift.backproject(np.stack([u[ok] + 0.5, v[ok] + 0.5], 1), z[ok], rec.camera, rec.cam_from_world)
                samples.append(pts)
                sample_img.append(np.full(len(pts), k, np.int32))
        xyz = self._fuse(np.concatenate(samples))
        logger.info("fused %d samples into %d voxels of %.2f m", sum(map(len, samples)), len(xyz), c.voxel_size)
        obs_pt, obs_img, votes = self._observe(md, db, xyz)
        labels = vote_labels(votes, c.void_vote)
        seen = np.bincount(obs_pt, minlength=len(xyz)) > 0
        keep = seen & (self.unlabelled | ((labels != VOID) & ~np.isin(labels, ids_of(list(c.dynamic_classes)))))
        remap = np.full(len(xyz), -1, np.int64)
        remap[keep] = np.arange(keep.sum())
        sel = keep[obs_pt]
        obs_pt, obs_img = remap[obs_pt[sel]], obs_img[sel]
        raw = labels                 # every voxel's label, for the log of what was removed
        xyz, labels = xyz[keep], labels[keep]
        centers = np.array([r.cam_from_world.center for r in db])
        points = SemanticPoints(xyz, labels, *visibility_statistics(xyz, obs_pt, centers[obs_img], np.radians(c.min_cone_deg)))
        write_semantic_points(md, points, obs_pt, obs_img, [r.name for r in db])
        if self.unlabelled:
            logger.info("semantic map: %d points (%d removed as unseen; unlabelled: segmentation=none)", len(points),
                        int((~keep).sum()))
        else:
            dyn = seen & np.isin(raw, ids_of(list(c.dynamic_classes)))
            per = {L_NAMES[k]: int(v) for k, v in enumerate(np.bincount(raw[dyn], minlength=NUM_CLASSES)) if v}
            logger.info("semantic map: %d points; removed %d unseen, %d void, %d dynamic %s", len(points), int((~seen).sum()),
                        int((seen & (raw == VOID)).sum()), int(dyn.sum()), per)
        return MapHandle(md.path, "depth", ("depth", "points", "visibility"))

    def _fuse(self, pts: np.ndarray) -> np.ndarray:
        key = np.floor(pts / self.conf.voxel_size).astype(np.int64)
        key -= key.min(0)
        code = (key[:, 0] << 42) | (key[:, 1] << 21) | key[:, 2]
        uniq, inv = np.unique(code, return_inverse=True)
        count = np.bincount(inv, minlength=len(uniq)).astype(np.float64)
        return np.stack([np.bincount(inv, weights=pts[:, i], minlength=len(uniq)) / count for i in range(3)], 1)

    def _observe(self, md: MapDir, db, xyz: np.ndarray):
        """Which database images see each point (depth agrees), and the label votes of those images."""
        votes = np.zeros((len(xyz), NUM_CLASSES + 1), np.int32)
        obs_pt, obs_img = [], []
        tol = self.conf.depth_tolerance
        with md.h5("depth.h5") as fd, md.h5("semantics.h5") as fs:
            for k, rec in enumerate(tqdm(db, desc="visibility", unit="img")):
                depth = md.get_array(fd, "", rec.name).astype(np.float32)
                lab = md.get_array(fs, "", rec.name)
                cam = rec.cam_from_world.transform(xyz)
                front = np.nonzero(cam[:, 2] > 0.05)[0]
                uv = rec.camera.project(cam[front])
                col, row = np.floor(uv[:, 0]).astype(np.int64), np.floor(uv[:, 1]).astype(np.int64)
                inside = (col >= 0) & (row >= 0) & (col < rec.camera.width) & (row < rec.camera.height)
                idx, col, row = front[inside], col[inside], row[inside]
                d = depth[row, col]
                seen = (d > 0) & (np.abs(cam[idx, 2] - d) <= tol * d)
                idx, col, row = idx[seen], col[seen], row[seen]
                l = lab[row, col].astype(np.int64)
                flat = idx * (NUM_CLASSES + 1) + np.where(l == VOID, NUM_CLASSES, l)
                votes += np.bincount(flat, minlength=votes.size).reshape(votes.shape).astype(np.int32)
                obs_pt.append(idx)
                obs_img.append(np.full(len(idx), k, np.int64))
        return np.concatenate(obs_pt), np.concatenate(obs_img), votes


@hookimpl
def semloc_register_map(register):
    register("depth", DepthSemanticMap)
