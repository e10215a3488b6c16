"""The method, stage by stage: build the map of the database, then localize each query.

    build_map:  features per kind -> retrieval index -> database segmentation -> dense semantic map
    localize:   query features, global descriptor, segmentation -> top-k database images ->
                per image: match per kind, lift to 2D-3D by depth, temporary pose, semantic score ->
                every match weighted by its image's score -> weighted RANSAC PnP

Each stage reads and writes the map directory (core.mapdir); the components come in through
`Components`, built from the config by the registry (semloc.api), so this module sees only interfaces.
"""
from __future__ import annotations

import collections
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf
from tqdm import tqdm

from . import lift
from .dataset import Dataset
from .errors import SemlocError
from .interfaces import (FeatureExtractor, MapBuilder, Matcher, PoseSolver, RetrievedImage, Retriever, ScoringInput,
                         Segmenter, SemanticScorer)
from .mapdir import MapDir, config_hash, h5_key, read_points_ply
from .semantic import semantic_score
from .types import Correspondences2D3D, ImageRecord, Pose

logger = logging.getLogger(__name__)


@dataclass
class Components:
    """Everything a pipeline config selects, built and ready."""

    features: dict[str, FeatureExtractor]
    matchers: dict[str, Matcher]
    retrieval: Retriever
    segmentation: Segmenter
    map: MapBuilder
    solver: PoseSolver
    temp_solver: PoseSolver
    scorer: SemanticScorer


def part_hashes(cfg: DictConfig) -> dict[str, str]:
    """Config hash of each map part; a part depends on the parts it reads."""
    feats = {label: config_hash({k: v for k, v in OmegaConf.to_container(node, resolve=True).items() if k != "matcher"})
             for label, node in cfg.features.items()}
    sem = config_hash(cfg.segmentation)
    out = {f"features/{label}": h for label, h in feats.items()}
    out["retrieval"] = config_hash(cfg.retrieval)
    out["semantics"] = sem
    out["map"] = config_hash({"map": OmegaConf.to_container(cfg.map, resolve=True), "semantics": sem})
    return out


def build_map(cfg: DictConfig, comps: Components) -> MapDir:
    ds = Dataset.open(cfg.dataset.path)
    md = MapDir(cfg.map_dir)
    hashes = part_hashes(cfg)
    db = ds.database
    for label, extractor in comps.features.items():
        part = f"features/{label}"
        if md.part_done(part, hashes[part]):
            continue
        t0 = time.time()
        if not md.begin_part(part, hashes[part]):
            with md.h5("features.h5", "a") as f:
                if label in f:
                    del f[label]
        with md.h5("features.h5", "a") as f:
            for rec in tqdm(db, desc=f"features {label}", unit="img"):
                if not md.has_features(f, label, rec.name):
                    md.put_features(f, label, rec.name, extractor.extract(ds.image(rec.name)))
        md.finish_part(part, {"seconds": round(time.time() - t0, 2)})
    if not md.part_done("retrieval", hashes["retrieval"]):
        md.begin_part("retrieval", hashes["retrieval"])
        t0 = time.time()
        images = [ds.image(r.name) for r in tqdm(db, desc="load database", unit="img")]
        descs = comps.retrieval.fit_describe(images)
        state = {f"state_{k}": v for k, v in comps.retrieval.state().items()}
        path = md.path / "retrieval.npz"
        np.savez(path.with_name("retrieval.tmp.npz"), names=np.array([r.name for r in db]), descriptors=descs, **state)
        path.with_name("retrieval.tmp.npz").replace(path)
        md.finish_part("retrieval", {"seconds": round(time.time() - t0, 2)})
    if not md.part_done("semantics", hashes["semantics"]):
        if not md.begin_part("semantics", hashes["semantics"]):
            md.reset_file("semantics.h5")
        t0 = time.time()
        with md.h5("semantics.h5", "a") as f:
            for rec in tqdm(db, desc="segment database", unit="img"):
                if not md.has(f, "", rec.name):
                    md.put_array(f, "", rec.name, comps.segmentation.segment(ds.image(rec.name)).labels)
        md.finish_part("semantics", {"seconds": round(time.time() - t0, 2)})
    if not md.part_done("map", hashes["map"]):
        if not md.begin_part("map", hashes["map"]):
            for name in ("depth.h5", "points.ply", "visibility.h5"):
                md.reset_file(name)
        t0 = time.time()
        handle = comps.map.build(ds, md.path)
        md.finish_part("map", {"builder": handle.builder, "seconds": round(time.time() - t0, 2)})
    return md


@dataclass
class QueryResult:
    name: str
    condition: str | None
    localized: bool = False
    reason: str = ""
    cam_from_world: Pose | None = None
    num_matches: int = 0
    num_inliers: int = 0
    retrieved: list[dict] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)
    inliers_by_kind: dict[str, int] = field(default_factory=dict)
    inlier_hull_area: float = 0.0   # px^2: how much of the query image the inliers cover

    def to_json(self) -> dict[str, Any]:
        pose = None if self.cam_from_world is None else [*self.cam_from_world.qvec.tolist(), *self.cam_from_world.tvec.tolist()]
        return {"name": self.name, "condition": self.condition, "localized": self.localized, "reason": self.reason,
                "cam_from_world": pose, "num_matches": self.num_matches, "num_inliers": self.num_inliers,
                "inliers_by_kind": self.inliers_by_kind, "inlier_hull_area": round(self.inlier_hull_area, 1),
                "retrieved": self.retrieved, "timings": {k: round(v, 4) for k, v in self.timings.items()}}


class _Timer:
    def __init__(self, timings: dict[str, float]) -> None:
        self.timings = timings

    def __call__(self, stage: str):
        timer = self

        class _Ctx:
            def __enter__(self):
                self.t = time.perf_counter()

            def __exit__(self, *exc):
                timer.timings[stage] = timer.timings.get(stage, 0.0) + time.perf_counter() - self.t

        return _Ctx()


class Localizer:
    """Localizes queries of a dataset against a built map."""

    def __init__(self, cfg: DictConfig, comps: Components) -> None:
        self.cfg, self.c = cfg, comps
        self.ds = Dataset.open(cfg.dataset.path)
        self.md = MapDir.open_existing(cfg.map_dir)
        for part, digest in part_hashes(cfg).items():
            info = self.md.require(part)
            if info["hash"] != digest:
                raise SemlocError(f"map part {part!r} in {cfg.map_dir} was built with another config; "
                                  "rerun `semloc build-map` with the same pipeline")
        data = np.load(self.md.path / "retrieval.npz")
        comps.retrieval.load_state({k[6:]: data[k] for k in data.files if k.startswith("state_")})
        comps.retrieval.index([str(n) for n in data["names"]], data["descriptors"])
        self.points = read_points_ply(self.md.path / "points.ply")
        self.db = {r.name: r for r in self.ds.database}
        self.lc = cfg.localize
        self.up = map_up(self.ds.database)
        self._feature_digests = part_hashes(cfg)
        self._cache: collections.OrderedDict[str, tuple] = collections.OrderedDict()

    def _db_data(self, name: str) -> tuple[np.ndarray, dict, np.ndarray]:
        """(depth, {kind: features}, visible point indices) of a database image, LRU-cached: retrieved
        images repeat across queries of the same place."""
        if name in self._cache:
            self._cache.move_to_end(name)
            return self._cache[name]
        ff, fd, fv = self._stores
        item = (self.md.get_array(fd, "", name).astype(np.float32),
                {label: self.md.get_features(ff, label, name) for label in self.c.features},
                self.md.get_array(fv, "", name))
        self._cache[name] = item
        if len(self._cache) > int(self.lc.get("cache_images", 64)):
            self._cache.popitem(last=False)
        return item

    def top_k(self, condition: str | None) -> int:
        by = self.lc.get("top_k_by_condition") or {}
        return int(by.get(condition, self.lc.top_k)) if condition else int(self.lc.top_k)

    def run(self, variants: dict[str, bool]) -> dict[str, list[QueryResult]]:
        """Localize every query once per variant ({name: semantic?}); matching and scoring are shared."""
        results: dict[str, list[QueryResult]] = {v: [] for v in variants}
        queries = list(self.ds.queries)
        if self.lc.get("max_queries"):
            queries = queries[: int(self.lc.max_queries)]
        with self.md.h5("features.h5") as ff, self.md.h5("depth.h5") as fd, self.md.h5("visibility.h5") as fv:
            self._stores = (ff, fd, fv)
            for q in tqdm(queries, desc="localize", unit="query"):
                for name, res in self._localize_safe(q, variants).items():
                    results[name].append(res)
        return results

    def _localize_safe(self, q: ImageRecord, variants: dict[str, bool]) -> dict[str, QueryResult]:
        try:
            return self._localize(q, variants)
        except Exception as exc:  # a failing query is recorded, the run goes on
            logger.warning("query %s failed: %s: %s", q.name, type(exc).__name__, exc)
            return {v: QueryResult(q.name, q.condition, reason=f"{type(exc).__name__}: {exc}") for v in variants}

    def _localize(self, q: ImageRecord, variants: dict[str, bool]) -> dict[str, QueryResult]:
        timings: dict[str, float] = {}
        timer = _Timer(timings)
        t0 = time.perf_counter()
        with timer("load"):
            image = self.ds.image(q.name, q.camera)
        with timer("features"):
            feats_q, cached_seconds = self._query_features(q.name, image)
        timings["features"] += cached_seconds   # a cache hit still reports what the extraction cost
        with timer("retrieval"):
            retrieved = self.c.retrieval.query_image(image, self.top_k(q.condition))
        need_semantic = any(variants.values())
        labels_q = None
        if need_semantic:
            with timer("segmentation"):
                labels_q = self.c.segmentation.segment(image).labels
        parts, diag, retrieved_images = [], [], []
        for db_name, sim in retrieved:
            rec = self.db[db_name]
            with timer("matching"):
                depth, db_feats, visible = self._db_data(db_name)
                p2s, p3s, kinds = [], [], []
                for label, fq in feats_q.items():
                    fdb = db_feats[label]
                    m = self.c.matchers[label].match(fq, fdb)
                    X, valid = lift.lift(fdb.keypoints[m.indices[:, 1]], depth, rec.camera, rec.cam_from_world,
                                         float(self.lc.depth_tolerance))
                    p2s.append(fq.keypoints[m.indices[valid, 0]])
                    p3s.append(X[valid])
                    kinds.append(np.full(int(valid.sum()), list(feats_q).index(label)))
                p2, p3, kid = np.concatenate(p2s), np.concatenate(p3s), np.concatenate(kinds)
            entry = {"name": db_name, "similarity": round(float(sim), 5), "matches": int(len(p2)),
                     "temp_inliers": 0, "semantic_score": 0, "projected": 0}
            score, temp = 0, None
            if need_semantic and len(p2) >= int(self.lc.min_matches):
                with timer("temporary_poses"):
                    temp = self.c.temp_solver.solve(p2, p3, q.camera)
                if temp is not None and temp.num_inliers < int(self.lc.get("min_temp_inliers", 0)):
                    entry["temp_inliers"] = temp.num_inliers  # too weak a pose to judge its semantics: score 0
                    temp = None
                if temp is not None:
                    entry["temp_inliers"] = temp.num_inliers
                    entry["temp_pose"] = [*temp.cam_from_world.qvec.tolist(), *temp.cam_from_world.tvec.tolist()]
                    with timer("semantic_scoring"):
                        s = semantic_score(self.points.subset(visible), temp.cam_from_world, q.camera, labels_q,
                                           float(self.lc.distance_margin), np.radians(float(self.lc.cone_margin_deg)))
                    score = s.score
                    entry["semantic_score"], entry["projected"] = s.score, s.projected
            diag.append(entry)
            if need_semantic:
                retrieved_images.append(RetrievedImage(db_name, visible, temp.cam_from_world if temp is not None else None,
                                                       temp.num_inliers if temp is not None else 0, score))
            parts.append(Correspondences2D3D(p2, p3, np.ones(len(p2)), kid, np.zeros(len(p2)), tuple(feats_q), (db_name,)))
        corr = Correspondences2D3D.concatenate(parts)
        match_weights = None
        if need_semantic and len(corr):
            with timer("semantic_weights"):
                match_weights = np.asarray(self.c.scorer.score(ScoringInput(
                    corr, q.camera, labels_q, self.points, retrieved_images, self.up, float(self.lc.distance_margin),
                    np.radians(float(self.lc.cone_margin_deg)))), np.float64)
            if match_weights.shape != (len(corr),) or not np.all(np.isfinite(match_weights)) or (match_weights < 0).any():
                raise SemlocError(f"scorer {type(self.c.scorer).__name__} returned weights of shape {match_weights.shape}; "
                                  f"expected {len(corr)} finite non-negative values, one per match")
        clusters = self._clusters([d["name"] for d in diag]) if self.lc.get("clustering", "none") == "covisibility" else None
        shared = time.perf_counter() - t0
        out = {}
        for variant, semantic in variants.items():
            res = QueryResult(q.name, q.condition, retrieved=diag, timings=dict(timings), num_matches=len(corr))
            if len(corr) < 4:
                res.reason = "no 2D-3D matches" if len(corr) == 0 else f"only {len(corr)} 2D-3D matches"
            else:
                t = time.perf_counter()
                est, used = None, corr
                for members in clusters or [None]:
                    sub = corr if members is None else corr.subset(np.isin(corr.db_ids, members))
                    if len(sub) < 4:
                        continue
                    weights = None
                    if semantic and match_weights is not None:
                        w = match_weights if members is None else match_weights[np.isin(corr.db_ids, members)]
                        weights = w / w.sum() if w.sum() > 0 else None
                    e = self.c.solver.solve(sub.points2d, sub.points3d, q.camera, weights)
                    if e is not None and (est is None or e.num_inliers > est.num_inliers):
                        est, used = e, sub
                res.timings["final_pose"] = time.perf_counter() - t
                if est is None:
                    res.reason = "no pose supported by enough inliers (or degenerate correspondences)"
                else:
                    res.localized, res.cam_from_world, res.num_inliers = True, est.cam_from_world, est.num_inliers
                    res.inliers_by_kind = {k: int(np.sum(est.inlier_mask & (used.kind_ids == i))) for i, k in enumerate(used.kinds)}
                    res.inlier_hull_area = hull_area(used.points2d[est.inlier_mask])
            res.timings["total"] = shared + res.timings.get("final_pose", 0.0)
            out[variant] = res
        return out

    def _query_features(self, name: str, image) -> tuple[dict, float]:
        """({kind: features} of a query, seconds of the cached extractions). With localize.query_cache=DIR
        the features are kept in DIR/<feature config hash>.h5 (keyed by the query and its file's size and
        mtime), so pipelines of a study that share a feature config extract each query once."""
        import h5py

        cache = self.lc.get("query_cache")
        if not cache:
            return {label: ext.extract(image) for label, ext in self.c.features.items()}, 0.0
        path = self.ds.root / "images" / name
        stamp = f"{path.stat().st_size}:{path.stat().st_mtime_ns}" if path.exists() else ""
        out, cached = {}, 0.0
        for label, ext in self.c.features.items():
            file = Path(cache) / f"{self._feature_digests[f'features/{label}']}.h5"
            file.parent.mkdir(parents=True, exist_ok=True)
            with h5py.File(file, "a") as f:
                if MapDir.has_features(f, label, name) and f[label][h5_key(name)].attrs.get("stamp") == stamp:
                    out[label] = MapDir.get_features(f, label, name)
                    cached += float(f[label][h5_key(name)].attrs.get("seconds", 0.0))
                    continue
                t = time.perf_counter()
                out[label] = ext.extract(image)
                MapDir.put_features(f, label, name, out[label], half=False)   # a hit gives the same result
                f[label][h5_key(name)].attrs.update({"stamp": stamp, "seconds": time.perf_counter() - t})
        return out, cached

    def _clusters(self, names: list[str]) -> list[list[int]]:
        """hloc-style covisibility clusters of the retrieved images (indices into `names`): two images are
        connected when they see a common map point; clusters in order of their best-ranked member."""
        seen = [set(self._db_data(n)[2].tolist()) for n in names]
        parent = list(range(len(names)))

        def find(i: int) -> int:
            while parent[i] != i:
                parent[i] = parent[parent[i]]
                i = parent[i]
            return i

        for i in range(len(names)):
            for j in range(i + 1, len(names)):
                if find(i) != find(j) and not seen[i].isdisjoint(seen[j]):
                    parent[find(j)] = find(i)
        groups: dict[int, list[int]] = {}
        for i in range(len(names)):
            groups.setdefault(find(i), []).append(i)
        return sorted(groups.values(), key=min)


def map_up(database) -> np.ndarray:
    """The map's up direction: the mean of the database cameras' up axes (-y of a COLMAP camera) — the
    cameras of a mapping run are held upright, whatever the world frame's convention."""
    ups = [-r.cam_from_world.R[1] for r in database if r.cam_from_world is not None]
    if not ups:
        return np.array([0.0, 0.0, 1.0])
    m = np.mean(ups, axis=0)
    return m / np.linalg.norm(m) if np.linalg.norm(m) > 1e-9 else np.array([0.0, 0.0, 1.0])


def hull_area(points: np.ndarray) -> float:
    """Area in px^2 of the convex hull of 2D points (0 for fewer than 3)."""
    import cv2

    if len(points) < 3:
        return 0.0
    return float(cv2.contourArea(cv2.convexHull(np.asarray(points, np.float32))))


def write_results(out_dir, results: list[QueryResult], meta: dict, submission: str | None = None) -> None:
    """RESULTS/poses.txt (visuallocalization.net format with the dataset's names, localized queries only),
    results.json, and with `submission` (aachen | robotcar | cmu) submission_<benchmark>.txt, named as
    that benchmark's submission page expects."""
    import json
    import os
    from pathlib import Path

    from .dataset import write_poses, write_submission

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    poses = {r.name: r.cam_from_world for r in results if r.localized}
    write_poses(out / "poses.txt", poses)
    doc = {**meta, "num_queries": len(results), "num_localized": sum(r.localized for r in results),
           "queries": [r.to_json() for r in results]}
    tmp = out / "results.json.tmp"
    tmp.write_text(json.dumps(doc, indent=1))
    os.replace(tmp, out / "results.json")
    if submission:   # last: a name clash (raised) leaves poses.txt and results.json written
        write_submission(out / f"submission_{submission}.txt", poses, submission)
