"""The method, stage by stage: build the map of the database, then localize each query.

    build_map:  features per kind -> retrieval index -> database segmentation -> dense semantic map
    localize:   query features, global descriptor, segmentation -> top-k database images ->
                per image: match per kind, lift to 2D-3D by depth, temporary pose, semantic score ->
                every match weighted by its image's score -> weighted RANSAC PnP

Each stage reads and writes the map directory (core.io.mapdir); the components come in through
`Components`, built from the config by the registry (semloc.api), so this module sees only interfaces.
The query side, one function per step of the paper, is core.localization.localizer; this module is the entry point.
"""
from __future__ import annotations

import logging
import shutil
import time

import numpy as np
from omegaconf import DictConfig
from tqdm import tqdm

from semloc.core import executors as executor
from semloc.core.components import Components
from semloc.core.errors import DatasetError
from semloc.core.io import files
from semloc.core.io.dataset import Dataset
from semloc.core.io.mapdir import ImageStore, MapDir, StageClock, pack_arrays, pack_features
from semloc.core.mapping import fingerprint
from semloc.core.mapping.parts import map_build_config, part_hashes

logger = logging.getLogger(__name__)


def build_map(cfg: DictConfig, comps: Components) -> MapDir:
    """Build (or resume, or bring up to date) the map of `cfg.dataset.path` in `cfg.map_dir`.

    One writer at a time (MapDir.lock). A part is rebuilt when its config or the data it reads changed
    (core.mapping.fingerprint); per-image parts (features per kind, the database's segmentation) are computed on
    the executor's workers (`executor=local`: one process per core) and go one image at a time into
    MAP/staging/, packed into their files at the end, so a killed build resumes where it stopped and
    finishes with the same map."""
    ds = Dataset.open(cfg.dataset.path)
    _preflight(cfg, ds, comps)
    md = MapDir(cfg.map_dir)
    if str(cfg.segmentation.name) == "none" and (cfg.get("semantic", True) or cfg.localize.get("drop_dynamic_matches", True)):
        logger.warning("segmentation=none: this map's points get no labels; it serves only runs with semantic=false "
                       "localize.drop_dynamic_matches=false (the config here has semantic=%s, drop_dynamic_matches=%s)",
                       cfg.get("semantic", True), cfg.localize.get("drop_dynamic_matches", True))
    with md.lock():
        for line in md.drop_damaged():
            logger.warning("damaged map file, its part is rebuilt: %s", line)
        fp = fingerprint.of_components(ds, comps, fingerprint.read(md.path / "database.json"))
        fingerprint.write(md.path / "database.json", fp)
        hashes = part_hashes(cfg)
        data = {part: fingerprint.digest(fp, part) for part in hashes}
        _build_parts(cfg, ds, md, comps, hashes, data, executor.make(cfg.get("executor")))
        md.meta["build_config"] = map_build_config(cfg)    # `semloc localize` reads it (api.adopt_map_options)
        md._save()
        if not any(p.is_file() for p in (md.path / "staging").rglob("*")):
            shutil.rmtree(md.path / "staging", ignore_errors=True)   # only the empty folders of finished parts
    return md


def _preflight(cfg: DictConfig, ds: Dataset, comps: Components) -> None:
    """The dataset files the config reads, checked on the first database image before any part is computed
    (instead of failing after the features): depth files for map=depth|sparse from the dataset, label files
    for segmentation=label_files; each error names the options that need no such file."""
    if not ds.database:
        return
    first = ds.database[0].name
    m = cfg.map
    if str(m.name) in ("depth", "sparse") and m.get("depth_source", "dataset") == "dataset" and ds.depth(first) is None:
        raise DatasetError(f"map={m.name} reads the dataset's depth files and {ds.root / 'depth'} has none for {first!r}: "
                           "build the depth from the images with map=mvs (the default), or give DATASET/depth/<name>.npy "
                           "(or a COLMAP workspace: map.depth_source=colmap)")
    path_for = getattr(comps.segmentation, "path_for", None)        # segmentation=label_files
    if str(cfg.segmentation.name) == "label_files" and path_for is not None and not path_for(first).is_file():
        raise DatasetError(f"segmentation=label_files reads label maps and {path_for(first)} is missing: segment the "
                           "images with a model (segmentation=auto, the default), or build without labels for runs "
                           "without semantics (semantic=false localize.drop_dynamic_matches=false)")


class _ImageWork:
    """What a per-image part of build-map computes for one database image: `features/<kind>` (keypoints,
    scores, float16 descriptors) or `semantics` (the label map). A remote executor's worker rebuilds it
    from the config (remote_recipe), so its models load there through the registry."""

    def __init__(self, cfg: DictConfig, comps: Components, part: str, ds: Dataset | None = None) -> None:
        self.cfg, self.part = cfg, part
        self.ds = ds or Dataset.open(cfg.dataset.path)
        self.component = comps.segmentation if part == "semantics" else comps.features[part.split("/", 1)[1]]

    def __call__(self, rec) -> dict:
        if self.part == "semantics" and str(self.cfg.segmentation.name) == "none":   # no image to read
            from semloc.core.labels import VOID

            return {"labels": np.full((rec.camera.height, rec.camera.width), VOID, np.uint8)}
        image = self.ds.image(rec.name)
        if self.part == "semantics":
            return {"labels": self.component.segment(image).labels}
        f = self.component.extract(image)
        out = {"keypoints": f.keypoints, "scores": f.scores, "descriptors": f.descriptors.astype(np.float16)}
        if f.image_size is not None:
            out["image_size"] = np.asarray(f.image_size, np.int64)
        return out

    def remote_recipe(self):
        from omegaconf import OmegaConf

        return executor.Recipe(_image_work_from_config, executor.absolute_paths(OmegaConf.to_container(self.cfg, resolve=True)),
                               self.part)


def _image_work_from_config(cfg: dict, part: str) -> _ImageWork:
    from omegaconf import OmegaConf

    from semloc.core.components import components

    c = OmegaConf.create(cfg)
    return _ImageWork(c, components(c, only=("segmentation",) if part == "semantics" else ("features",)), part)


class _RetrievalWork:
    """One database image's step of the retrieval part: `describe` (a descriptor that learns nothing from
    the database), or the split fit's `sample` / `unfinished` (core.interfaces.GlobalDescriptor). A remote
    worker rebuilds the retriever from the config and the state fitted so far."""

    def __init__(self, cfg: DictConfig, retrieval, step: str, ds: Dataset | None = None) -> None:
        self.cfg, self.retrieval, self.step = cfg, retrieval, step
        self.ds = ds or Dataset.open(cfg.dataset.path)
        self.index = {r.name: i for i, r in enumerate(self.ds.database)}

    def __call__(self, rec) -> np.ndarray:
        image = self.ds.image(rec.name)
        if self.step == "sample":
            return self.retrieval.fit_sample(image, self.index[rec.name], len(self.index))
        return self.retrieval.describe(image) if self.step == "describe" else self.retrieval.describe_unfinished(image)

    def remote_recipe(self):
        from omegaconf import OmegaConf

        state = self.retrieval.state() if self.step == "unfinished" else {}
        return executor.Recipe(_retrieval_work_from_config, executor.absolute_paths(OmegaConf.to_container(self.cfg, resolve=True)),
                               self.step, {k: v for k, v in state.items() if v is not None})


def _retrieval_work_from_config(cfg: dict, step: str, state: dict) -> _RetrievalWork:
    from omegaconf import OmegaConf

    from semloc.core.components import build

    c = OmegaConf.create(cfg)
    retrieval = build("retrieval", c.retrieval)
    if state:
        retrieval.load_state({**{k: None for k in retrieval.state()}, **state})
    return _RetrievalWork(c, retrieval, step)


def _database_descriptors(cfg: DictConfig, ds: Dataset, comps: Components, ex) -> np.ndarray:
    """The (N, D) retrieval descriptors of the database, fitting the retriever on it first. Per image on the
    executor's workers when the retriever allows it (core.interfaces.GlobalDescriptor: nothing to fit, or
    a split fit); otherwise its fit_describe in this process."""
    r, db = comps.retrieval, ds.database

    def each(step: str, desc: str) -> list:
        done = ex.map(_compute_item, db, _RetrievalWork(cfg, r, step, ds))
        return [out for _, out in tqdm(done, desc=desc, unit="img", total=len(db))]

    if r.fits_nothing():
        return np.stack(each("describe", "describe database"))
    if r.split_fit:
        r.fit_from_samples(each("sample", "retrieval: fit samples"))
        return r.finish_fit(np.stack(each("unfinished", "describe database")))
    images = [ds.image(rec.name) for rec in tqdm(db, desc="load database", unit="img")]
    return r.fit_describe(images)


def _compute_item(compute, rec):
    return rec.name, compute(rec)


def _per_image(md: MapDir, part: str, hashes: dict, data: dict, db, desc: str, compute, ex) -> ImageStore | None:
    """Resume or start a per-image part: `compute(record) -> {array name: array}` for each image not stored
    yet, on the executor's workers; this process alone writes the results, in the database's order.
    Returns the store to pack, or None when the part is already done."""
    if md.part_done(part, hashes[part], data[part]):
        logger.info("build-map: %s is up to date in %s: reused", part, md.path)
        return None
    store = md.staging(part)
    if not md.begin_part(part, hashes[part], data[part]):
        store.clear()                       # other config or data: earlier per-image results are not reused
    todo = [rec for rec in db if not store.has(rec.name)]
    with StageClock(md, part)("compute") as st:
        done = ex.map(_compute_item, todo, compute)
        for name, arrays in tqdm(done, desc=desc, unit="img", total=len(db), initial=len(db) - len(todo)):
            store.put(name, **arrays)
            st.tick()
    return store


def _build_parts(cfg: DictConfig, ds: Dataset, md: MapDir, comps: Components, hashes: dict, data: dict, ex) -> None:
    db = ds.database
    names = [r.name for r in db]
    for label in comps.features:
        part = f"features/{label}"
        store = _per_image(md, part, hashes, data, db, f"features {label}", _ImageWork(cfg, comps, part, ds), ex)
        if store is not None:
            with StageClock(md, part)("pack"):
                pack_features(md, label, names, store)
            md.finish_part(part, {"seconds": StageClock(md, part).total()})
    for part in ("retrieval", "map"):
        if md.part_done(part, hashes[part], data[part]):
            logger.info("build-map: %s is up to date in %s: reused", part, md.path)
    if not md.part_done("retrieval", hashes["retrieval"], data["retrieval"]):
        md.begin_part("retrieval", hashes["retrieval"], data["retrieval"])
        with StageClock(md, "retrieval")("describe"):
            descs = _database_descriptors(cfg, ds, comps, ex)
        state = {f"state_{k}": v for k, v in comps.retrieval.state().items()}
        path = md.path / "retrieval.npz"
        with files.atomic_path(path, ".tmp.npz") as tmp:
            np.savez(tmp, names=np.array(names), descriptors=descs, **state)
        md.finish_part("retrieval", {"seconds": StageClock(md, "retrieval").total()})
    store = _per_image(md, "semantics", hashes, data, db, "segment database", _ImageWork(cfg, comps, "semantics", ds), ex)
    if store is not None:
        with StageClock(md, "semantics")("pack"):
            pack_arrays(md, "semantics.h5", names, store, "labels")
        md.finish_part("semantics", {"seconds": StageClock(md, "semantics").total()})
    if not md.part_done("map", hashes["map"], data["map"]):
        if not md.begin_part("map", hashes["map"], data["map"]):
            md.staging("map").clear()
            for name in ("depth.h5", "points.ply", "visibility.h5", "lift_depth.h5"):
                md.reset_file(name)
        comps.map.executor = ex           # map=mvs: PatchMatch's depth maps on the workers
        comps.map.unlabelled = str(cfg.segmentation.name) == "none"
        comps.map.clock = StageClock(md, "map")   # map.json: the time of each of the builder's stages
        t0, before = time.time(), comps.map.clock.total()
        handle = comps.map.build(ds, md.path)
        with comps.map.clock("other") as st:      # what the builder's own stages leave out (all of it: no stages)
            st.base += max(0.0, time.time() - t0 - (comps.map.clock.total() - before))
        md.finish_part("map", {"builder": handle.builder, "parts": list(handle.parts),
                               "seconds": StageClock(md, "map").total()})
