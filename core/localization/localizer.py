"""Localize queries against a built map, one function per step of the paper (section 3):

    retrieve            top-k database images by global descriptor (k per condition: 20 day, 30 night)
    match_and_lift      per retrieved image and feature kind: match, lift the database keypoints to 3D
                        through that image's depth map
    temporary_pose      PnP on one retrieved image's 2D-3D matches
    image_score         the map points visible from that pose (eq. 1-2) projected into the query's
                        segmentation; the label agreements are the image's score (section 3.4)
    match_weights       each match inherits its image's score (or a scorer plugin's per-match weight)
    final_pose          weighted RANSAC PnP drawing matches with the normalized weights (section 3.5)

`Localizer._localize` calls them in this order; each returns plain data (core.types) and fills the
query's diagnostics on the way.
"""
from __future__ import annotations

import collections
import contextlib
import functools
import inspect
import json
import logging
import time
from pathlib import Path

import numpy as np
from omegaconf import DictConfig
from tqdm import tqdm

from semloc.core import executors as executor
from semloc.core.components import Components
from semloc.core.config import conf_from_options
from semloc.core.errors import ConfigError, SemlocError
from semloc.core.interfaces import RetrievedImage, ScoringInput
from semloc.core.io.dataset import Dataset, condition_matches
from semloc.core.io.mapdir import ImageStore, MapDir, read_points_ply
from semloc.core.io.results import QueryResult
from semloc.core.labels import DEFAULT_DYNAMIC, ids_of
from semloc.core.localization import lift
from semloc.core.localization.conf import AcceptConf, LocalizeConf
from semloc.core.mapping import fingerprint
from semloc.core.mapping.parts import part_hashes
from semloc.core.semantic import PointIndex, semantic_score
from semloc.core.types import Camera, Correspondences2D3D, ImageRecord, LocalFeatures, Pose, PoseEstimate

logger = logging.getLogger(__name__)


class _Timer:
    """`with timer("stage"):` adds the block's wall time to timings["stage"]."""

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


def _localizer_from_config(cfg: dict) -> "Localizer":
    """A remote worker's Localizer (executor=ray): its components built from the config by the registry."""
    from omegaconf import OmegaConf

    from semloc.core.components import components

    c = OmegaConf.create(cfg)
    return Localizer(c, components(c))


def _localize_item(loc: "Localizer", item) -> dict:
    """One query's work in an executor's worker: (query, variants) -> {variant: QueryResult}."""
    q, variants = item
    return loc._localize_safe(q, variants)


#: a map built without segmentation serves only runs that use no label
NO_LABELS = ("segmentation=none: the map's points have no labels, so neither the semantic score nor the dynamic-class "
             "filter can run; localize it with semantic=false localize.drop_dynamic_matches=false, or rebuild the map "
             "with a segmentation (segmentation=label_files, synth or deeplabv3plus)")


class Localizer:
    """Localizes queries of a dataset against a built map."""

    def __init__(self, cfg: DictConfig, comps: Components) -> None:
        self.cfg, self.c = cfg, comps
        self.ds = Dataset.open(cfg.dataset.path)
        self.md = MapDir.open_existing(cfg.map_dir)
        with self.md.reading():     # no build writes while the map is checked and read
            self.md.reload()
            recorded = fingerprint.read(self.md.path / "database.json")
            fp = fingerprint.of_components(self.ds, comps, recorded)
            if recorded and fingerprint.same_content(recorded, fp) and recorded != fp:
                fingerprint.write(self.md.path / "database.json", fp)   # new file times, same content: hash once
            self._feature_digests = part_hashes(cfg)      # every part's config hash (the query cache keys by them)
            for part, digest in self._feature_digests.items():
                info = self.md.require(part)
                if info["hash"] != digest:
                    raise SemlocError(f"map part {part!r} in {cfg.map_dir} was built with another config or other "
                                      "weight files; rerun `semloc build-map` with the same pipeline")
                if info.get("data") != fingerprint.digest(fp, part):
                    raise SemlocError(f"map part {part!r} in {cfg.map_dir} was built from other data than "
                                      f"{cfg.dataset.path}: {fingerprint.explain(recorded, fp, part)}; rerun `semloc build-map` "
                                      "with this dataset.path (it rebuilds that part), or use another map_dir")
            path = self.md.path / "retrieval.npz"
            if not path.exists():
                raise SemlocError(f"{path} is missing; rerun `semloc build-map` with map_dir={cfg.map_dir} (it rebuilds it)")
            try:
                with np.load(path) as data:
                    arrays = {k: data[k] for k in data.files}
                names, descriptors = arrays["names"], arrays["descriptors"]
            except Exception as exc:  # truncated zip, damaged member, missing array: all the same to the user
                raise SemlocError(f"{path} is damaged ({type(exc).__name__}: {exc}); rerun `semloc build-map` with "
                                  f"map_dir={cfg.map_dir} (it rebuilds the damaged part)") from None
            comps.retrieval.load_state({k[6:]: v for k, v in arrays.items() if k.startswith("state_")})
            comps.retrieval.index([str(n) for n in names], descriptors)
            self.points = read_points_ply(self.md.path / "points.ply")
        self._parts = json.dumps(self.md.meta["parts"], sort_keys=True)
        self.db = {r.name: r for r in self.ds.database}
        self.lc: LocalizeConf = conf_from_options(LocalizeConf, cfg.localize, "localize")
        self.up = map_up(self.ds.database)
        self.db_centers = np.array([r.cam_from_world.center for r in self.ds.database if r.cam_from_world is not None])
        self.extent = scene_extent(self.db_centers, self.points.xyz)
        self._cache: collections.OrderedDict[str, tuple] = collections.OrderedDict()
        if self.lc.max_scale_change is not None:
            if "depth_range" not in inspect.signature(comps.solver.solve).parameters:
                raise ConfigError(f"localize.max_scale_change needs a solver that takes depth_range (weighted_ransac); "
                                  f"solver {cfg.solver.name!r} does not: set solver=weighted_ransac or "
                                  "localize.max_scale_change=null")
        #: the solver takes each match's feature kind (weighted_ransac's kind_score; PoseSolver.solve)
        self._solver_takes_kinds = "kinds" in inspect.signature(comps.solver.solve).parameters
        #: {database image: (2D observations with a triangulated point, their 3D points)} for lift=sfm(_then_depth)
        self._sfm_obs = self._sfm_observations() if self.lc.lift != "depth" else None
        #: database pixels of these classes give no 2D-3D match (the paper removes them from the map)
        self.dynamic = ids_of(list(cfg.map.get("dynamic_classes", DEFAULT_DYNAMIC))) \
            if self.lc.drop_dynamic_matches else np.zeros(0, np.uint8)
        self.unlabelled = str(cfg.segmentation.name) == "none"
        if self.unlabelled and len(self.dynamic):
            raise ConfigError(NO_LABELS)

    # -- the run --------------------------------------------------------------------------------------
    def run(self, variants: dict[str, bool]) -> dict[str, list[QueryResult]]:
        """Localize every query once per variant ({name: semantic?}); matching and scoring are shared."""
        results: dict[str, list[QueryResult]] = {v: [] for v in variants}
        if self.unlabelled and any(variants.values()):
            raise ConfigError(NO_LABELS)
        queries = list(self.ds.queries)
        if self.lc.conditions:
            want, have = [str(c) for c in self.lc.conditions], {q.condition for q in queries}
            unknown = sorted(k for k in want if not any(condition_matches(c, k) for c in have))
            if unknown:
                raise ConfigError(f"localize.conditions={unknown}: {self.ds.root} has queries of {sorted(have)} only")
            queries = [q for q in queries if any(condition_matches(q.condition, k) for k in want)]
        if self.lc.max_queries:
            queries = queries[: int(self.lc.max_queries)]
        ex = executor.make(self.cfg.get("executor"))
        self.workers = ex.workers_for(len(queries))
        with self._reading(), contextlib.ExitStack() as stack:
            if self.workers > 1:        # each worker opens the map's files itself (worker_setup)
                with self._open_stores():               # a damaged file: the error here, before any worker
                    pass
                if any(variants.values()) and self.lc.projected_points == "all":
                    self.point_index                    # built once here, inherited by forked workers
                done = ex.map(_localize_item, [(q, variants) for q in queries], self)
            else:
                stack.enter_context(self._open_stores())
                done = (self._localize_safe(q, variants) for q in queries)
            for out in tqdm(done, total=len(queries), desc="localize", unit="query"):
                for name, res in out.items():
                    results[name].append(res)
        return results

    @functools.cached_property
    def point_index(self) -> PointIndex:
        """The map's points by position (the paper's all-points semantic score tests only those in reach)."""
        return PointIndex(self.points)

    def remote_recipe(self):
        """How a remote executor's worker rebuilds this localizer: from its config (core.executors.Recipe)."""
        from omegaconf import OmegaConf

        return executor.Recipe(_localizer_from_config, executor.absolute_paths(OmegaConf.to_container(self.cfg, resolve=True)))

    def worker_setup(self) -> None:
        """In a worker process forked from this localizer (core.executors): its own handles on the map."""
        self._worker_files = contextlib.ExitStack()
        self._worker_files.enter_context(self._open_stores())

    @contextlib.contextmanager
    def _reading(self):
        """The map under its shared lock, as this localizer read it (a map rebuilt since is an error, not a mix)."""
        with self.md.reading():
            self.md.reload()
            if json.dumps(self.md.meta["parts"], sort_keys=True) != self._parts:
                raise SemlocError(f"{self.md.path} was rebuilt since this localizer opened it; start localize again")
            yield

    @contextlib.contextmanager
    def stores(self):
        """The map's per-image stores (features, depth, visibility, database labels), open for reading,
        under the map's shared lock."""
        with self._reading(), self._open_stores():
            yield self

    def _lift_file(self) -> str:
        """The depth file database keypoints lift by: depth.h5 (the paper's filtered map), or lift_depth.h5
        for a map=mvs map built with map.lift_fill=neighbours (its holes filled from neighbour views)."""
        if str(self.cfg.map.get("lift_fill", "none")) == "none":
            return "depth.h5"
        if not (self.md.path / "lift_depth.h5").exists():
            raise SemlocError(f"{self.md.path} has no lift_depth.h5 although map.lift_fill={self.cfg.map.lift_fill}: "
                              "rebuild the map with semloc build-map (the fill is part of the map)")
        return "lift_depth.h5"

    @contextlib.contextmanager
    def _open_stores(self):
        with self.md.h5("features.h5") as ff, self.md.h5(self._lift_file()) as fd, self.md.h5("visibility.h5") as fv, \
                self.md.h5("semantics.h5") as fs:
            self._stores = (ff, fd, fv, fs)
            try:
                yield self
            finally:
                del self._stores

    def _localize_safe(self, q: ImageRecord, variants: dict[str, bool]) -> dict[str, QueryResult]:
        try:
            return self._localize(q, variants)
        except Exception as exc:  # a failing query is recorded, the run goes on
            logger.warning("query %s failed: %s: %s", q.name, type(exc).__name__, exc)
            return {v: QueryResult(q.name, q.condition, reason=f"{type(exc).__name__}: {exc}", error=True) for v in variants}

    def _localize(self, q: ImageRecord, variants: dict[str, bool]) -> dict[str, QueryResult]:
        """The paper's steps for one query, shared by the variants ({name: semantic?}) up to the final pose."""
        timings: dict[str, float] = {}
        timer = _Timer(timings)
        t0 = time.perf_counter()
        with timer("load"):
            image = self.ds.image(q.name, q.camera)
        with timer("features"):
            feats_q, cached_seconds = self._query_features(q.name, image)
        timings["features"] += cached_seconds   # a cache hit still reports what the extraction cost (and so does total)
        with timer("retrieval"):
            retrieved = self.retrieve(image, q.condition)
        need_semantic = any(variants.values())
        labels_q = None
        if need_semantic:
            with timer("segmentation"):
                labels_q = self.c.segmentation.segment(image).labels
        parts, diag, images = [], [], []
        for db_name, sim in retrieved:
            entry = {"name": db_name, "similarity": round(float(sim), 5), "matches": 0, "dynamic_dropped": 0,
                     "temp_inliers": 0, "semantic_score": 0, "projected": 0}
            with timer("matching"):
                corr = self.match_and_lift(feats_q, db_name, entry)
            entry["matches"] = len(corr)
            if need_semantic:
                images.append(self.score_image(corr, q.camera, labels_q, db_name, entry, timer))
            diag.append(entry)
            parts.append(corr)
        corr = Correspondences2D3D.concatenate(parts)
        weights = None
        if need_semantic and len(corr):
            with timer("semantic_weights"):
                weights = self.match_weights(corr, q.camera, labels_q, images)
        clusters = self._clusters([d["name"] for d in diag]) if self.lc.clustering == "covisibility" else None
        shared = time.perf_counter() - t0 + cached_seconds
        seg_png = encode_labels(labels_q) if labels_q is not None else None   # the report's figures; untimed
        out = {variant: self._result(q, semantic, corr, weights if semantic else None, clusters, diag, timings, shared)
               for variant, semantic in variants.items()}
        for res in out.values():
            res.segmentation_png = seg_png
        return out

    def _result(self, q: ImageRecord, semantic: bool, corr: Correspondences2D3D, weights: np.ndarray | None,
                clusters, diag: list[dict], timings: dict[str, float], shared: float) -> QueryResult:
        """Step 5 for one variant, and its result: the final pose with its confidence and acceptance."""
        # a variant without semantics is timed without the semantic stages it did not need
        own = dict(timings) if semantic else {k: v for k, v in timings.items() if k not in SEMANTIC_STAGES}
        res = QueryResult(q.name, q.condition, retrieved=diag, timings=own, num_matches=len(corr))
        if len(corr) < 4:
            res.reason = "no 2D-3D matches" if len(corr) == 0 else f"only {len(corr)} 2D-3D matches"
        else:
            t = time.perf_counter()
            est, used, uniform, rejected = self.final_pose(corr, q.camera, weights, clusters)
            res.timings["final_pose"] = time.perf_counter() - t
            if uniform:
                res.fallback = "uniform sampling: every semantic weight was zero"
            if est is None and rejected:
                res.reason, res.num_inliers = f"implausible pose: {rejected[0]}", rejected[1]
            elif est is None:
                res.reason = "no pose supported by enough inliers (or degenerate correspondences)"
            else:
                res.localized, res.cam_from_world, res.num_inliers = True, est.cam_from_world, est.num_inliers
                res.inliers_by_kind = {k: int(np.sum(est.inlier_mask & (used.kind_ids == i))) for i, k in enumerate(used.kinds)}
                res.inlier_hull_area = hull_area(used.points2d[est.inlier_mask])
                res.inliers = {k: used.points2d[est.inlier_mask & (used.kind_ids == i)] for i, k in enumerate(used.kinds)}
                res.confidence = confidence(est, used, q.camera, diag if semantic else None)
                res.accepted = accepted(res.confidence, self.lc.accept)
        skipped = 0.0 if semantic else sum(v for k, v in timings.items() if k in SEMANTIC_STAGES)
        res.timings["total"] = shared - skipped + res.timings.get("final_pose", 0.0)
        return res

    # -- the paper's steps ----------------------------------------------------------------------------
    def top_k(self, condition: str | None) -> int:
        return k_for_condition(condition, int(self.lc.top_k), self.lc.top_k_by_condition)

    def retrieve(self, image, condition: str | None) -> list[tuple[str, float]]:
        """Step 1: the top-k database images [(name, similarity)], k by the query's condition."""
        return self.c.retrieval.query_image(image, self.top_k(condition))

    def match_and_lift(self, feats_q: dict, db_name: str, entry: dict | None = None) -> Correspondences2D3D:
        """Step 2: the query's 2D-3D matches through one database image: per feature kind, match, then
        lift the database keypoints by that image's depth map. Keypoints without a depth are dropped, and
        (localize.drop_dynamic_matches) those on a dynamic class of the database image's segmentation:
        the paper's map holds no dynamic object. entry["dynamic_dropped"] counts the latter."""
        rec = self.db[db_name]
        depth, db_feats, _, db_labels = self._db_data(db_name)
        p2s, p3s, kinds = [], [], []
        for label, fq in feats_q.items():
            fdb = db_feats[label]
            m = self.c.matchers[label].match(fq, fdb)
            kp = fdb.keypoints[m.indices[:, 1]]
            X, valid = lift.lift(kp, depth, rec.camera, rec.cam_from_world, float(self.lc.depth_tolerance))
            if self._sfm_obs is not None:                     # lift=sfm_then_depth, or sfm (triangulated points only)
                obs = self._sfm_obs.get(db_name, (np.zeros((0, 2)), np.zeros((0, 3))))
                Xs, found = lift.snap(kp, *obs, float(self.lc.lift_radius))
                if self.lc.lift == "sfm":
                    X, valid = Xs, found
                else:
                    X, valid = np.where(found[:, None], Xs, X), valid | found
                if entry is not None:
                    entry["sfm_lifted"] = entry.get("sfm_lifted", 0) + int(found.sum())
            if len(self.dynamic) and len(kp):
                if db_labels.shape != depth.shape:
                    raise SemlocError(f"the map's label map of {db_name!r} is {db_labels.shape[::-1]}, its depth map "
                                      f"{depth.shape[::-1]}: rebuild the map's semantics part")
                h, w = db_labels.shape
                col = np.clip(np.floor(kp[:, 0]).astype(np.int64), 0, w - 1)   # COLMAP: pixel j spans [j, j+1)
                row = np.clip(np.floor(kp[:, 1]).astype(np.int64), 0, h - 1)
                dyn = valid & np.isin(db_labels[row, col], self.dynamic)
                valid &= ~dyn
                if entry is not None:
                    entry["dynamic_dropped"] += int(dyn.sum())
            p2s.append(fq.keypoints[m.indices[valid, 0]])
            p3s.append(X[valid])
            kinds.append(np.full(int(valid.sum()), list(feats_q).index(label)))
        p2, p3, kid = np.concatenate(p2s), np.concatenate(p3s), np.concatenate(kinds)
        return Correspondences2D3D(p2, p3, np.ones(len(p2)), kid, np.zeros(len(p2)), tuple(feats_q), (db_name,))

    def temporary_pose(self, corr: Correspondences2D3D, camera: Camera) -> PoseEstimate | None:
        """Step 3a: the temporary pose of one retrieved image's matches (None: fewer than
        localize.min_matches matches, or no pose found)."""
        if len(corr) < int(self.lc.min_matches):
            return None
        return self.c.temp_solver.solve(corr.points2d, corr.points3d, camera)

    def score_image(self, corr: Correspondences2D3D, camera: Camera, labels_q: np.ndarray, db_name: str,
                    entry: dict, timer: _Timer) -> RetrievedImage:
        """Steps 3a-3b for one retrieved image: its temporary pose and semantic score (0 without a pose,
        or with one of fewer than localize.min_temp_inliers inliers, too weak to judge its semantics);
        the image's diagnostics go into `entry`."""
        visible = self._db_data(db_name)[2]
        temp, score = None, 0
        if len(corr) >= int(self.lc.min_matches):
            with timer("temporary_poses"):
                temp = self.temporary_pose(corr, camera)
        if temp is not None:
            entry["temp_inliers"] = temp.num_inliers
            if temp.num_inliers < int(self.lc.min_temp_inliers):
                temp = None      # too weak a pose to judge its semantics: score 0
        if temp is not None:
            entry["temp_pose"] = [*temp.cam_from_world.qvec.tolist(), *temp.cam_from_world.tvec.tolist()]
            with timer("semantic_scoring"):
                s = self.image_score(temp.cam_from_world, camera, labels_q, visible)
            score = s.score
            entry["semantic_score"], entry["projected"] = s.score, s.projected
        return RetrievedImage(db_name, visible, temp.cam_from_world if temp is not None else None,
                              temp.num_inliers if temp is not None else 0, score)

    def image_score(self, pose: Pose, camera: Camera, labels_q: np.ndarray, visible: np.ndarray):
        """Step 3b: label agreements of the map points visible from `pose` (eq. 1-2 with
        localize.visibility), projected into the query's segmentation (core.semantic.semantic_score).
        localize.projected_points: `all` map points (the paper) or only those the retrieved image sees."""
        if self.lc.projected_points == "all":
            cand = self.point_index.candidates(pose.center, float(self.lc.distance_margin))
            points = self.points if cand is None else self.points.subset(cand)   # the same score: core.semantic.PointIndex
        else:
            points = self.points.subset(visible)
        return semantic_score(points, pose, camera, labels_q, float(self.lc.distance_margin),
                              np.radians(float(self.lc.cone_margin_deg)), str(self.lc.visibility))

    def match_weights(self, corr: Correspondences2D3D, camera: Camera, labels_q: np.ndarray,
                      images: list[RetrievedImage]) -> np.ndarray:
        """Step 4: one non-negative weight per match from the scorer (the paper: its image's score)."""
        w = np.asarray(self.c.scorer.score(ScoringInput(
            corr, camera, labels_q, self.points, images, self.up, float(self.lc.distance_margin),
            np.radians(float(self.lc.cone_margin_deg)), str(self.lc.visibility))), np.float64)
        if w.shape != (len(corr),) or not np.all(np.isfinite(w)) or (w < 0).any():
            raise SemlocError(f"scorer {type(self.c.scorer).__name__} returned weights of shape {w.shape}; "
                              f"expected {len(corr)} finite non-negative values, one per match")
        return w

    def final_pose(self, corr: Correspondences2D3D, camera: Camera, weights: np.ndarray | None,
                   clusters: list[list[int]] | None) -> tuple[PoseEstimate | None, Correspondences2D3D, bool, tuple | None]:
        """Step 5: weighted RANSAC PnP on all matches (weights normalized to sampling probabilities;
        None: uniform), or once per covisibility cluster keeping the most inliers. Returns the estimate,
        the matches it was computed on, whether the winner's weights were given but all zero (then its
        sampling was uniform: the fallback every output reports), and (why, inliers) of the best pose
        left out as implausible (localize.reject_implausible; a cluster's implausible pose gives way to
        another cluster's plausible one) when no plausible pose remains, else None."""
        est, used, uniform, rejected = None, corr, False, None
        bounds = self.depth_bounds(corr)
        for members in clusters or [None]:
            sel = slice(None) if members is None else np.isin(corr.db_ids, members)
            sub = corr if members is None else corr.subset(sel)
            if len(sub) < 4:
                continue
            extra = {} if bounds is None else {"depth_range": bounds[sel]}
            if self._solver_takes_kinds:
                extra["kinds"] = sub.kind_ids
            w = None
            if weights is not None:
                w = weights[sel]
                w = w / w.sum() if w.sum() > 0 else None
            fell_back = weights is not None and w is None
            e = self.c.solver.solve(sub.points2d, sub.points3d, camera, w, **extra)
            why = None if e is None or not self.lc.reject_implausible else implausible(e, sub, self.db_centers, self.extent)
            if why:
                if rejected is None or e.num_inliers > rejected[1]:
                    rejected = (why, e.num_inliers)
                e = None
            if e is not None and (est is None or e.num_inliers > est.num_inliers):
                est, used, uniform = e, sub, fell_back
            elif est is None and members is None:
                uniform = fell_back          # one run without a pose: its sampling was still uniform
        return est, used, uniform, (rejected if est is None else None)

    def depth_bounds(self, corr: Correspondences2D3D) -> np.ndarray | None:
        """(N, 2) depths each match may have in the query camera (localize.max_scale_change = s): its
        point's depth in the database camera it was lifted from, / s and x s. A local feature matches
        across a limited change of scale, and depth is scale: a pose that puts the query s times nearer
        or farther than the database image saw the point is not one that match supports. None: off
        (the paper: any depth in front of the camera)."""
        s = self.lc.max_scale_change
        if s is None:
            return None
        z = np.empty(len(corr))
        for j, name in enumerate(corr.db_names):
            sel = corr.db_ids == j
            pose = self.db[name].cam_from_world
            z[sel] = corr.points3d[sel] @ pose.R[2] + pose.tvec[2]
        return np.stack([z / float(s), z * float(s)], 1)

    def provenance(self, semantic: bool) -> dict:
        """The static provenance block of this run (core.provenance)."""
        from semloc.core import provenance

        # per-query timings were measured with this many queries running at once (core.executors)
        return {**provenance.of_components(self.cfg, self.c, self.ds, semantic), "workers": getattr(self, "workers", 1)}

    # -- data of the map and the queries --------------------------------------------------------------
    def _sfm_observations(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """The SfM points map=mvs built on (MAP/sfm/triangulated, or the dataset's sparse/ model when it
        used those), as {database image: (observations (M, 2) px, their 3D points (M, 3))}."""
        from semloc.core.io import colmap_model
        from semloc.core.provenance import mvs_uses_dataset_points

        m = self.cfg.map
        if m.name != "mvs":
            raise SemlocError(f"localize.lift={self.lc.lift} needs a map=mvs map (its SfM points); this one is map={m.name}")
        if mvs_uses_dataset_points(m.get("sfm", "auto"), self.ds):
            model = self.ds.model
        else:
            folder = self.md.path / "sfm" / "triangulated"
            if not (folder / "points3D.txt").exists():
                raise SemlocError(f"localize.lift={self.lc.lift}: {folder} has no SfM points; rebuild the map with "
                                  "`semloc build-map ... map=mvs`")
            model = colmap_model.read_text(folder)
        order = np.argsort(model.point_ids)
        ids = np.asarray(model.point_ids)[order]
        out = {}
        for im in model.images.values():
            pid = np.asarray(im.point3d_ids, np.int64)
            pos = np.clip(np.searchsorted(ids, pid), 0, max(len(ids) - 1, 0))
            has = (ids[pos] == pid) & (pid >= 0) if len(ids) else np.zeros(len(pid), bool)   # -1: no point
            out[im.name] = (np.asarray(im.points2d)[has], model.xyz[order[pos[has]]])
        logger.info("lift=%s: %d SfM points observed %d times", self.lc.lift, len(model.xyz), sum(len(v[0]) for v in out.values()))
        return out

    def _db_data(self, name: str) -> tuple[np.ndarray, dict, np.ndarray, np.ndarray | None]:
        """(depth, {kind: features}, visible point indices, label map or None when the dynamic-class
        filter is off) of a database image, LRU-cached: retrieved images repeat across queries."""
        if name in self._cache:
            self._cache.move_to_end(name)
            return self._cache[name]
        ff, fd, fv, fs = self._stores
        item = (self.md.get_array(fd, "", name).astype(np.float32),
                {label: self.md.get_features(ff, label, name) for label in self.c.features},
                self.md.get_array(fv, "", name),
                self.md.get_array(fs, "", name) if len(self.dynamic) else None)   # labels only for the filter
        self._cache[name] = item
        if len(self._cache) > int(self.lc.cache_images):
            self._cache.popitem(last=False)
        return item

    def _query_features(self, name: str, image) -> tuple[dict, float]:
        """({kind: features} of a query, seconds of the cached extractions). With localize.query_cache=DIR
        the features are kept in DIR/<feature config hash>/<query>.npz (keyed by the query and its file's
        size and mtime), so pipelines of a study that share a feature config extract each query once. Each
        entry is written under a temporary name and renamed (a killed run leaves no half entry); an entry
        that does not read is extracted again."""
        cache = self.lc.query_cache
        if not cache:
            return {label: ext.extract(image) for label, ext in self.c.features.items()}, 0.0
        path = self.ds.root / "images" / name
        stamp = f"{path.stat().st_size}:{path.stat().st_mtime_ns}" if path.exists() else ""
        out, cached = {}, 0.0
        for label, ext in self.c.features.items():
            store = ImageStore(Path(cache) / self._feature_digests[f"features/{label}"])
            if store.has(name):
                try:
                    e = store.get(name)
                    if str(e["stamp"]) == stamp:
                        size = tuple(e["image_size"]) if "image_size" in e and e["image_size"].size == 2 else None
                        out[label] = LocalFeatures(label, e["keypoints"], e["scores"], e["descriptors"], size)
                        cached += float(e["seconds"])
                        continue
                except (SemlocError, KeyError) as exc:
                    logger.warning("query cache entry of %s unreadable, extracted again: %s", name, exc)
            t = time.perf_counter()
            f = out[label] = ext.extract(image)
            store.put(name, keypoints=f.keypoints, scores=f.scores, descriptors=f.descriptors, stamp=np.array(stamp),
                      image_size=np.asarray(f.image_size or (), np.int64),
                      seconds=np.array(time.perf_counter() - t))           # a hit gives the same result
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


#: stages only the semantic variant needs; a variant without semantics is timed without them
SEMANTIC_STAGES = ("segmentation", "temporary_poses", "semantic_scoring", "semantic_weights")


def confidence(est: PoseEstimate, used: Correspondences2D3D, camera: Camera, diag: list[dict] | None) -> dict[str, float]:
    """What the run knows of a pose: its final inliers, their share of the matches, the share of the
    query image their convex hull covers, and (semantic runs) the semantic score of the retrieved image
    that gave the most inliers."""
    inl = est.inlier_mask
    out = {"inliers": int(inl.sum()), "inlier_ratio": round(float(inl.mean()), 4) if len(inl) else 0.0,
           "hull_fraction": round(hull_area(used.points2d[inl]) / float(camera.width * camera.height), 4)}
    if diag is not None and inl.any():
        best = used.db_names[int(np.bincount(used.db_ids[inl]).argmax())]
        out["image_score"] = int(next(d["semantic_score"] for d in diag if d["name"] == best))
    return out


def accepted(conf: dict[str, float], rule: AcceptConf) -> bool:
    """The acceptance rule (localize.accept): at least min_inliers final inliers spread over at least
    min_hull_fraction of the image and, in a semantic run, a semantic score of at least min_image_score
    for the retrieved image that gave most of them (a pose from images whose temporary poses all failed
    the semantic check is not trusted). The share of inliers among the matches is reported, not used:
    pooled over 20-30 retrieved images it is small for right poses too."""
    return (conf.get("inliers", 0) >= rule.min_inliers and conf.get("hull_fraction", 0.0) >= rule.min_hull_fraction
            and conf.get("image_score", rule.min_image_score) >= rule.min_image_score)


def k_for_condition(condition: str | None, default: int, by_condition) -> int:
    """Retrieved images for a query of `condition` (localize.top_k_by_condition): the entry named exactly
    as the condition, else the longest entry that is a prefix of it up to a `-` or `_` (RobotCar's
    `night-rain` takes `night`'s k), else `default`."""
    if not condition:
        return default
    keys = [k for k in by_condition if condition_matches(condition, k)]
    return int(by_condition[max(keys, key=lambda k: (k == condition, len(k)))]) if keys else default


def scene_extent(centers: np.ndarray, points: np.ndarray) -> float:
    """The diagonal of the box around the database camera centres and the map's points (per axis from the
    points' 1st to 99th percentile, so that a few stray points do not stretch it); 0 with neither."""
    points = np.asarray(points)[np.isfinite(points).all(1)] if len(points) else np.zeros((0, 3))
    parts = [c for c in (centers, np.percentile(points, [1, 99], axis=0) if len(points) else None)
             if c is not None and len(c)]
    if not parts:
        return 0.0
    allp = np.concatenate(parts)
    return float(np.linalg.norm(allp.max(0) - allp.min(0)))


def implausible(est: PoseEstimate, used: Correspondences2D3D, db_centers: np.ndarray, extent: float) -> str | None:
    """Why a solver's pose cannot be the query's (None: it can): most of its inliers lie behind the camera,
    or the camera is farther from every database camera than the scene's extent
    (localize.reject_implausible). A right pose fails only where the query stands farther from every
    database camera than the whole scene is wide."""
    pose = est.cam_from_world
    z = used.points3d[est.inlier_mask] @ pose.R[2] + pose.tvec[2]
    if len(z) and np.sum(z <= 0) > len(z) / 2:
        return f"{int(np.sum(z <= 0))} of its {len(z)} inliers lie behind the camera"
    if len(db_centers) and extent > 0:
        d = float(np.min(np.linalg.norm(db_centers - pose.center, axis=1)))
        if d > extent:
            return f"{d:.4g} m from the nearest database camera, beyond the scene's extent ({extent:.4g} m)"
    return None


def map_up(database) -> np.ndarray:
    """The map's up direction: the mean of the database cameras' up axes (-y of a COLMAP camera) — the
    cameras of a mapping run are held upright, whatever the world frame's convention."""
    ups = [-r.cam_from_world.R[1] for r in database if r.cam_from_world is not None]
    if not ups:
        return np.array([0.0, 0.0, 1.0])
    m = np.mean(ups, axis=0)
    return m / np.linalg.norm(m) if np.linalg.norm(m) > 1e-9 else np.array([0.0, 0.0, 1.0])


def encode_labels(labels: np.ndarray) -> bytes:
    """PNG bytes of a (H, W) uint8 train-id map (DESIGN's label-map format), small enough to send back
    from a worker and keep for every query."""
    import cv2

    ok, buf = cv2.imencode(".png", np.ascontiguousarray(labels, np.uint8))
    if not ok:
        raise SemlocError(f"could not encode a {labels.shape} label map as PNG")
    return buf.tobytes()


def hull_area(points: np.ndarray) -> float:
    """Area in px^2 of the convex hull of 2D points (0 for fewer than 3)."""
    import cv2

    if len(points) < 3:
        return 0.0
    return float(cv2.contourArea(cv2.convexHull(np.asarray(points, np.float32))))
