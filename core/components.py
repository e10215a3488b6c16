"""What a pipeline config selects, built and ready, and the config hash of each map part it reads."""
from __future__ import annotations

from dataclasses import dataclass

from omegaconf import DictConfig, OmegaConf

from .interfaces import FeatureExtractor, MapBuilder, Matcher, PoseSolver, Retriever, Segmenter, SemanticScorer
from .mapdir import POINTS_VERSION, config_hash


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


_WEIGHTS_SHA1: dict[tuple, str] = {}


def weights_digest(spec) -> str | None:
    """SHA-1 of the weights file a component option names (`semloc:NAME` = a model shipped in
    semloc/models/NAME.pt, else a path), cached by path, size and mtime; None when it names no file."""
    import hashlib
    from pathlib import Path

    if not isinstance(spec, str) or not spec:
        return None
    if spec.startswith("semloc:"):
        from semloc.plugins.segmentation.deeplab import shipped_model_path   # the loaders' own resolution

        path = shipped_model_path(spec[len("semloc:"):])
    else:
        path = Path(spec).expanduser()
    try:
        st = path.stat()
    except OSError:
        return None
    if not path.is_file():
        return None
    key = (str(path.resolve()), st.st_size, st.st_mtime_ns)
    if key not in _WEIGHTS_SHA1:
        h = hashlib.sha1()
        with open(path, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
        _WEIGHTS_SHA1[key] = h.hexdigest()
    return _WEIGHTS_SHA1[key]


def part_hashes(cfg: DictConfig) -> dict[str, str]:
    """Config hash of each map part; a part depends on the parts it reads. An option that is the dataset's
    own folder (label_files' root) is hashed as `<dataset>`: the data a part read is in its data digest
    (core.fingerprint), so the same dataset in another folder gives the same map. A `weights` option that
    names a file is hashed with the file's content: retrained weights under the same name are another
    config (and the same weights moved elsewhere are not)."""
    root = str(cfg.dataset.path) if cfg.get("dataset") and cfg.dataset.get("path") else None

    def portable(v):
        if isinstance(v, dict):
            return {k: (f"<weights sha1 {weights_digest(x)}>" if k == "weights" and weights_digest(x) else portable(x))
                    for k, x in v.items()}
        if isinstance(v, list):
            return [portable(x) for x in v]
        return "<dataset>" if root is not None and isinstance(v, str) and v.rstrip("/") == root.rstrip("/") else v

    feats = {label: config_hash(portable({k: v for k, v in OmegaConf.to_container(node, resolve=True).items() if k != "matcher"}))
             for label, node in cfg.features.items()}
    sem = config_hash(portable(OmegaConf.to_container(cfg.segmentation, resolve=True)))
    out = {f"features/{label}": h for label, h in feats.items()}
    out["retrieval"] = config_hash(portable(OmegaConf.to_container(cfg.retrieval, resolve=True)))
    out["semantics"] = sem
    out["map"] = config_hash({"map": portable(OmegaConf.to_container(cfg.map, resolve=True)), "semantics": sem,
                              "points_version": POINTS_VERSION})
    return out

