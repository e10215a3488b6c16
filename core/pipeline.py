"""The method, stage by stage: build the map of the database, then localize each query.

    build_map:  features per kind -> retrieval index -> database segmentation -> dense semantic map
    localize:   query features, global descriptor, segmentation -> top-k database images ->
                per image: match per kind, lift to 2D-3D by depth, temporary pose, semantic score ->
                every match weighted by its image's score -> weighted RANSAC PnP

Each stage reads and writes the map directory (core.mapdir); the components come in through
`Components`, built from the config by the registry (semloc.api), so this module sees only interfaces.
The query side, one function per step of the paper, is core.localizer; this module is the entry point.
"""
from __future__ import annotations

import logging
import time

import numpy as np
from omegaconf import DictConfig
from tqdm import tqdm

from .components import Components, part_hashes
from .dataset import Dataset
from .localizer import Localizer, hull_area, map_up
from .mapdir import MapDir
from .results import QueryResult, write_results

__all__ = ["Components", "Localizer", "QueryResult", "build_map", "hull_area", "map_up", "part_hashes", "write_results"]

logger = logging.getLogger(__name__)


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
