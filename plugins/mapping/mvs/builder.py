"""`map=mvs`: the dense semantic map from images alone: SfM points -> PatchMatch depth maps -> the
paper's consistency filter -> the same semantic fusion as `map=depth`.

Parts inside the map directory, each resumable:
    MAP/sfm/            3D points of the database (the dataset's own model when it has points, else
                        SIFT + COLMAP's triangulator with the known poses)
    MAP/mvs_raw/        <image>.npz {depth, normal, cost}: PatchMatch output per database image, one file
                        each, written under a temporary name and renamed (a killed build loses at most the
                        image in flight; skipped when present); geometric/ the same for the geometric pass
    MAP/depth.h5        filtered depth maps at each camera's resolution (then fused like map=depth)
    MAP/lift_depth.h5   map.lift_fill=neighbours only: the depth the localizer lifts database keypoints by
                        (the filtered map with its holes filled from neighbour views); the fused points,
                        their visibility and labels still come from depth.h5 alone
"""
from __future__ import annotations

import json
import logging
import shutil
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Iterable

import numpy as np
import torch
from tqdm import tqdm

from semloc.core import executors as executor
from semloc.core.devices import resolve_device
from semloc.core.errors import DatasetError
from semloc.core.hookspecs import hookimpl
from semloc.core.io import colmap, colmap_model
from semloc.core.io.mapdir import ImageStore, MapDir, pack_arrays
from semloc.core.provenance import mvs_scale, mvs_uses_dataset_points
from semloc.core.types import MapHandle
from semloc.plugins.mapping.depth_map import DepthMapConf, DepthSemanticMap
from semloc.plugins.mapping.mvs import patchmatch as P

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class MVSMapConf(DepthMapConf):
    patchmatch: P.PatchMatchConf = field(default_factory=P.PatchMatchConf)
    sfm: str = "auto"                 # auto: the dataset's points if it has real ones, else triangulate; triangulate; dataset
    sfm_max_features: int = 4096
    sfm_pairs: int = 20               # triangulate: match each image with its 20 nearest cameras facing its way (0 = all pairs)
    sfm_threads: int = 1              # COLMAP's threads for the triangulation: 1 gives the same points on every run;
                                      # with 2 the extraction order varies and so do the points (tiny world: 3 runs,
                                      # 3 different point sets), and with them every depth map. (Each image's
                                      # features are the same on 1 or 2 threads; the order they reach the database
                                      # in, and with it the image ids, is not; the matching's RANSAC is not either)
    filter_neighbours: int = 5        # neighbour depth maps the consistency filter compares with
    lift_fill: str = "none"           # none: keypoints lift by the filtered depth (the paper); neighbours: a
                                      # lift-only fill of its holes from neighbour views (lift_fill_depth)
    lift_fill_views: int = 16         # lift_fill=neighbours: the nearest database cameras facing the same way

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.sfm not in ("auto", "triangulate", "dataset"):
            raise ValueError(f"sfm must be auto, triangulate or dataset, got {self.sfm!r}")
        if self.lift_fill not in ("none", "neighbours"):
            raise ValueError(f"lift_fill must be none or neighbours, got {self.lift_fill!r}")
        if self.lift_fill_views < 1:
            raise ValueError(f"lift_fill_views must be >= 1, got {self.lift_fill_views}")


FILTER_OPTIONS = ("max_cost", "min_views", "tau", "filter_sample", "upsample", "device", "kernel")
GEOM_OPTIONS = ("geom_iterations", "geom_weight", "geom_max_error")


def capped_scale(pc: P.PatchMatchConf, database) -> float:
    """The scale PatchMatch runs at (core.provenance.mvs_scale: `scale`, capped by `max_image_size`)."""
    return mvs_scale(pc.scale, pc.max_image_size, database)


def raw_options(pc: P.PatchMatchConf) -> dict:
    """The PatchMatch options the photometric depth maps depend on: the filter's (N, tau, max cost), the
    device, the cost's kernel (torch or numba: the same cost, to float rounding) and the geometric pass's do not, so sweeping N
    (the paper's trade-off), filtering on CPU what a
    GPU computed or trying geometric rounds reuses mvs_raw/'s photometric maps."""
    out = {k: v for k, v in asdict(pc).items() if k not in FILTER_OPTIONS + GEOM_OPTIONS + ("max_image_size",)}  # (scale says it)
    if not out.get("depth_near"):   # 0 is the range before the option existed: those maps stay valid
        out.pop("depth_near", None)
    return out


class MVSSemanticMap(DepthSemanticMap):
    Conf = MVSMapConf

    def build(self, dataset, out_dir: Path) -> MapHandle:
        pc = self._asked = getattr(self, "_asked", None) or self.conf.patchmatch    # the options as given
        scale = capped_scale(pc, dataset.database)
        if scale < pc.scale:
            logger.info("PatchMatch at scale %.3g: the database images' longest side is %d px and "
                        "map.patchmatch.max_image_size=%d (null: no cap; map.patchmatch.scale=%g asked)", scale,
                        round(pc.max_image_size / scale), pc.max_image_size, pc.scale)
        self.conf = replace(self.conf, patchmatch=replace(pc, scale=scale))
        md = MapDir(out_dir)
        with self.stage("sfm") as st:
            self._model = self._sparse(dataset, md, st)
        self._compute_raw(dataset, md)
        self._md = md
        handle = super().build(dataset, out_dir)
        parts = handle.parts
        if self.conf.lift_fill != "none":
            with self.stage("lift fill") as st:
                self._lift_fill(dataset, md, st)
            parts = parts + ("lift_depth",)
        return MapHandle(handle.path, "mvs", parts)

    # -- SfM points ------------------------------------------------------------------------------------
    def _sparse(self, dataset, md: MapDir, st) -> colmap_model.ColmapModel:
        c = self.conf
        if mvs_uses_dataset_points(c.sfm, dataset):
            if not len(dataset.model.point_ids):
                raise DatasetError(f"{dataset.root / 'sparse'} has no 3D points; use map.sfm=triangulate")
            st.reused()                       # the dataset's own SfM points
            return dataset.model
        done = md.path / "sfm" / "triangulated" / "points3D.txt"
        key = json.dumps({"max_features": c.sfm_max_features, "pairs": c.sfm_pairs, "images": len(dataset.database),
                          "data": _geometry_digest(md)})
        stamp = md.path / "sfm" / "conf.json"
        if done.exists() and stamp.exists() and stamp.read_text() == key:
            st.reused()
            return colmap_model.read_text(done.parent)
        shutil.rmtree(md.path / "sfm", ignore_errors=True)   # other options (or an interrupted run): triangulated anew
        db = dataset.database
        pairs = None
        if c.sfm_pairs > 0:
            pairs = colmap.pairs_from_poses([r.name for r in db], np.array([r.cam_from_world.center for r in db]),
                                            np.array([r.cam_from_world.R[2] for r in db]), c.sfm_pairs)
        logger.info("triangulating SfM points of %d database images with their known poses (%s pairs)", len(db),
                    len(pairs) if pairs is not None else "all")
        model = colmap.triangulate_known_poses(dataset.model, dataset.root / "images", md.path / "sfm", pairs=pairs,
                                               max_features=c.sfm_max_features, threads=c.sfm_threads)
        stamp.write_text(key)
        return model

    def _compute_raw(self, dataset, md: MapDir) -> None:
        c, pc = self.conf, self.conf.patchmatch
        names, tracks, centers, axes = P.sparse_neighbourhood(self._model)
        recs = {r.name: r for r in dataset.database}
        missing = [n for n in names if n not in recs]
        if missing:
            raise DatasetError(f"SfM model images not in the dataset's database: {missing[:3]}")
        device = resolve_device(pc.device)
        pm = P.PatchMatch(pc, device)
        cache: dict[str, tuple] = {}

        def view(k: int) -> tuple:
            name = names[k]
            if name not in cache:
                rec = recs[name]
                gray, K = P.undistorted(dataset.image(name).pixels, rec.camera)
                cache[name] = (gray, K, rec.cam_from_world.R, rec.cam_from_world.tvec)
            return cache[name]

        key = json.dumps({"patchmatch": raw_options(pc), "sfm": c.sfm, "points": len(self._model.xyz),
                          "data": _geometry_digest(md)}, sort_keys=True)
        store, gstore = ImageStore(md.path / "mvs_raw"), ImageStore(md.path / "mvs_raw" / "geometric")
        _keyed(store, key)                    # other PatchMatch options or data: the raw depths are redone
        srcs_of = [P.select_sources(centers, axes, tracks, self._model.xyz, k, pc.num_sources, pc.min_tri_angle_deg)
                   for k in range(len(names))]
        self._sources = {name: [names[j] for j in srcs_of[k]] for k, name in enumerate(names)}
        todo = [k for k, name in enumerate(names) if not store.has(name)]
        for k in todo:
            if not srcs_of[k]:
                raise DatasetError(f"no source view for {names[k]!r}: no other database image shares its points or view")

        def photometric_map(_, k: int):
            name, rec = names[k], recs[names[k]]
            pts = self._model.xyz[list(tracks[k])] if tracks[k] else np.zeros((0, 3))
            z = (pts @ rec.cam_from_world.R.T + rec.cam_from_world.tvec)[:, 2]
            rng = P.depth_range(z, pc.depth_margin, (0.5, 200.0), pc.depth_near)
            with torch.no_grad():
                depth, normal, cost = P.estimate(pm, view(k), [view(j) for j in srcs_of[k]], rng)
            if len(cache) > 4 * (pc.num_sources + 1):
                cache.pop(next(iter(cache)))
            return name, {"depth": depth.astype(c.depth_dtype), "normal": normal.astype(np.float16),
                          "cost": cost.astype(np.float16)}

        with self.stage("patchmatch photometric") as st:
            if not todo:
                st.reused()
            done = self._on_workers(device, photometric_map, todo)
            for name, arrays in tqdm(done, desc="patchmatch", unit="img", total=len(names), initial=len(names) - len(todo)):
                store.put(name, **arrays)
                st.tick()
        if pc.geom_iterations > 0:
            gkey = json.dumps({k: getattr(pc, k) for k in GEOM_OPTIONS}, sort_keys=True)
            _keyed(gstore, gkey)   # other geometric options: those maps are redone, the photometric kept
            self._geometric_pass(store, gstore, pm, names, view, cache, device)

    def _on_workers(self, device: str, fn, items: list):
        """fn(None, item) for each item, in order: on build-map's executor (self.executor: each depth map in a
        worker process with one torch thread), or in this process on a GPU (CUDA does not survive a fork)."""
        ex = self.executor if self.executor is not None and device.type == "cpu" else executor.LocalExecutor(1)
        return ex.map(fn, items, None)

    def _geometric_pass(self, store: ImageStore, gstore: ImageStore, pm: P.PatchMatch, names: list[str], view,
                        images: dict, device: str) -> None:
        """Geometric-consistency rounds at full resolution (COLMAP's geom_consistency): each depth map is
        refined with the forward-backward reprojection error through its sources' photometric depth maps.
        Stored beside the photometric maps (group `geometric`), so an interrupted pass resumes where it stopped
        and always reads photometric sources."""
        pc = self.conf.patchmatch
        index = {n: k for k, n in enumerate(names)}
        raw: dict[str, np.ndarray] = {}

        def photometric(n: str) -> np.ndarray:
            if n not in raw:
                raw[n] = store.get(n)["depth"].astype(np.float32)
            return raw[n]

        def geometric_map(_, name: str):
            srcs = self._sources[name]
            normal = store.get(name)["normal"].astype(np.float32)
            with torch.no_grad():
                depth, _, cost = P.refine_geometric(pc, pm.device, view(index[name]), [view(index[s]) for s in srcs],
                                                    photometric(name), normal, [photometric(s) for s in srcs])
            for cache in (images, raw):   # neighbours come in order: keep the recent ones only
                while len(cache) > 4 * (pc.num_sources + 1):
                    cache.pop(next(iter(cache)))
            return name, {"depth": depth.astype(self.conf.depth_dtype), "cost": cost.astype(np.float16)}

        todo = [name for name in names if not gstore.has(name)]
        with self.stage("patchmatch geometric") as st:
            if not todo:
                st.reused()
            done = self._on_workers(device, geometric_map, todo)
            for name, arrays in tqdm(done, desc="patchmatch geometric", unit="img", total=len(names),
                                     initial=len(names) - len(todo)):
                gstore.put(name, **arrays)
                st.tick()

    # -- filtered depth, read by DepthSemanticMap.build ------------------------------------------------------
    def _raw_store(self) -> ImageStore:
        """The PatchMatch maps the filter reads: the geometric round's when there is one."""
        root = self._md.path / "mvs_raw"
        return ImageStore(root / "geometric") if self.conf.patchmatch.geom_iterations > 0 else ImageStore(root)

    def load_depth(self, dataset, name: str, shape: tuple[int, int]) -> np.ndarray:
        c, pc = self.conf, self.conf.patchmatch
        rec = dataset.record(name)
        store = self._raw_store()
        raw = store.get(name)
        depth, cost = raw["depth"].astype(np.float32), raw["cost"].astype(np.float32)
        neigh = []
        for other in self._sources.get(name, [])[: c.filter_neighbours]:
            o = dataset.record(other)
            Ko = P.scaled_K(o.camera, pc.scale)
            neigh.append((store.get(other)["depth"].astype(np.float32), Ko, o.cam_from_world.R, o.cam_from_world.tvec))
        K = P.scaled_K(rec.camera, pc.scale)
        depth = P.cost_cut(depth, cost, pc.max_cost)
        agree = P.consistent_views(depth, K, rec.cam_from_world.R, rec.cam_from_world.tvec, neigh, pc.tau, pc.filter_sample)
        depth = np.where(agree >= pc.min_views, depth, 0).astype(np.float32)
        return P.depth_to_camera_grid(depth, K, rec.camera, pc.upsample)

    # -- lift-only fill (map.lift_fill=neighbours) -------------------------------------------------------------
    def _lift_fill(self, dataset, md: MapDir, st) -> None:
        """lift_depth.h5: every database image's depth for lifting, per image in the staging store (a killed
        build redoes at most the images in flight), then packed."""
        db = list(dataset.database)
        centers = np.array([r.cam_from_world.center for r in db])
        axes = np.array([r.cam_from_world.R[2] for r in db])
        store = md.staging("map/lift")
        todo = [k for k, r in enumerate(db) if not store.has(r.name)]
        raw_store, pc = self._raw_store(), self.conf.patchmatch

        def fill(_, k: int):
            rec = db[k]
            others = [db[j] for j in fill_neighbours(centers, axes, k, self.conf.lift_fill_views)]

            def raw(r):
                a = raw_store.get(r.name)
                d = P.cost_cut(a["depth"].astype(np.float32), a["cost"].astype(np.float32), pc.max_cost)
                return d, P.scaled_K(r.camera, pc.scale), r.cam_from_world.R, r.cam_from_world.tvec

            with md.h5("depth.h5") as fd:   # neighbours are read one at a time (generators): memory for one map
                depth = lift_fill_depth(md.get_array(fd, "", rec.name).astype(np.float32), raw(rec),
                                        (raw(r) for r in others), rec.camera, rec.cam_from_world,
                                        ((md.get_array(fd, "", r.name).astype(np.float32), r.camera, r.cam_from_world)
                                         for r in others), pc.tau, pc.min_views, pc.filter_sample, pc.upsample)
            return rec.name, depth

        for name, depth in tqdm(self._on_workers(torch.device("cpu"), fill, todo), desc="lift fill", unit="img",
                                total=len(db), initial=len(db) - len(todo)):
            store.put(name, depth=depth.astype(self.conf.depth_dtype))
            st.tick()
        pack_arrays(md, "lift_depth.h5", [r.name for r in db], store, "depth")


def fill_neighbours(centers: np.ndarray, axes: np.ndarray, k: int, n: int) -> list[int]:
    """The n database cameras nearest camera k whose optical axes are within 60 degrees of its own."""
    dist = np.linalg.norm(centers - centers[k], axis=1)
    dist[k] = np.inf
    return [int(j) for j in np.argsort(dist, kind="stable") if j != k and axes[j] @ axes[k] > 0.5][:n]


def lift_fill_depth(filtered: np.ndarray, raw: tuple, raw_neighbours: Iterable[tuple], camera, cam_from_world,
                    filtered_neighbours: Iterable[tuple], tau: float, min_views: int,
                    sample: str = "nearest", upsample: str = "nearest") -> np.ndarray:
    """The depth a database image's keypoints lift by under map.lift_fill=neighbours (camera grid, 0 = none).

    The filtered map (the paper's: raw depth kept when min_views of its source views agree within tau) is
    kept where it has a depth. Its holes are filled, in this order, by
      1. the raw PatchMatch depth where at least min_views of the wider neighbour set agree within tau (the
         paper's test against more views: a surface seen from the side views but not from the 5 sources);
      2. the nearest depth the neighbours' filtered maps put there (their pixels lifted to 3D and projected
         into this camera, z-buffered): a surface this image's own PatchMatch did not resolve.
    raw and raw_neighbours are (depth on the PatchMatch grid with the cost threshold applied, K, R, t);
    filtered_neighbours are (filtered depth, Camera, cam_from_world). The neighbours may come from
    generators: each is used once, so one neighbour map at a time needs to be in memory. `sample`: how the
    neighbours' depth is read at a projected point (consistent_views); `upsample`: how step 1's depth is
    resampled at the camera's pixels (depth_to_camera_grid).
    """
    d, K, R, t = raw
    agree = np.zeros(d.shape, np.int32)
    for neighbour in raw_neighbours:
        agree += P.consistent_views(d, K, R, t, [neighbour], tau, sample)
    extra = P.depth_to_camera_grid(np.where(agree >= min_views, d, 0).astype(np.float32), K, camera, upsample)
    out = np.where(filtered > 0, filtered, extra).astype(np.float32)
    return np.where(out > 0, out, reprojected_depth(camera, cam_from_world, filtered_neighbours)).astype(np.float32)


def reprojected_depth(camera, cam_from_world, neighbours: Iterable[tuple]) -> np.ndarray:
    """(H, W) z-depth of this camera where the neighbours' depth maps put a surface (0 elsewhere): each
    neighbour's pixels (depth, Camera, cam_from_world) lifted to 3D, projected here, the nearest kept."""
    from semloc.core.localization import lift

    h, w = camera.height, camera.width
    zbuf = np.full(h * w, np.inf, np.float32)
    for dn, cam_n, pose_n in neighbours:
        v, u = np.nonzero(dn > 0)
        X = lift.backproject(np.stack([u + 0.5, v + 0.5], 1), dn[v, u], cam_n, pose_n)
        Y = cam_from_world.transform(X)
        front = Y[:, 2] > 1e-3
        uv = camera.project(Y[front])
        col, row = np.floor(uv[:, 0]).astype(np.int64), np.floor(uv[:, 1]).astype(np.int64)
        inside = (col >= 0) & (row >= 0) & (col < w) & (row < h)
        np.minimum.at(zbuf, row[inside] * w + col[inside], Y[front, 2][inside].astype(np.float32))
    return np.where(np.isfinite(zbuf), zbuf, 0).reshape(h, w)


def _geometry_digest(md: MapDir) -> str | None:
    """Digest of what triangulation and PatchMatch read (images, cameras, poses, the SfM model): label or
    ground-truth depth files changing does not redo them."""
    from semloc.core.mapping import fingerprint

    fp = fingerprint.read(md.path / "database.json")
    return fingerprint.digest(fp, "mvs") if fp else md.part_data("map")


def _keyed(store: ImageStore, key: str) -> None:
    """Empty `store` unless it was filled under `key` (its conf.json); then record `key`."""
    stamp = store.root / "conf.json"
    if not (stamp.exists() and stamp.read_text() == key):
        store.clear()
        store.root.mkdir(parents=True, exist_ok=True)
        stamp.write_text(key)


@hookimpl
def semloc_register_map(register):
    register("mvs", MVSSemanticMap)
