"""Which map part a config builds: each part's config hash (a part depends on the parts it reads) and the
build options build-map records in map.json for `semloc localize`."""
from __future__ import annotations

from omegaconf import DictConfig, OmegaConf

from semloc.core.errors import SemlocError
from semloc.core.io.mapdir import POINTS_VERSION, config_hash

_WEIGHTS_SHA1: dict[tuple, str] = {}


def weights_digest(spec) -> str | None:
    """SHA-1 of the weights file a component option names (`semloc:NAME` = a model shipped in
    semloc/models/NAME.pt, `official:NAME` = an official file in the weights cache, else a path), cached by
    path, size and mtime; None when it names no file."""
    from pathlib import Path

    if not isinstance(spec, str) or not spec:
        return None
    if spec.startswith("official:"):
        from semloc.core.io import weights as official_weights

        try:
            path = official_weights.cached_path(spec[len("official:"):])
        except SemlocError:          # not in the catalogue: building the component says so
            return None
    elif spec.startswith("semloc:"):
        from semloc.core.io.weights import shipped_model_path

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
        from semloc.core.mapping.fingerprint import file_digest

        _WEIGHTS_SHA1[key] = file_digest(path)
    return _WEIGHTS_SHA1[key]


def _dataset_root(cfg: DictConfig) -> str | None:
    return str(cfg.dataset.path).rstrip("/") if cfg.get("dataset") and cfg.dataset.get("path") else None


def _portable(v, root: str | None, token: str, hash_weights: bool = False):
    """A config value with the dataset's own folder written as `token` (and, with hash_weights, a weights
    file as its content hash), so the same data and weights elsewhere give the same value."""
    if isinstance(v, dict):
        return {k: (f"<weights sha1 {weights_digest(x)}>" if hash_weights and k == "weights" and weights_digest(x)
                    else _portable(x, root, token, hash_weights)) for k, x in v.items()}
    if isinstance(v, list):
        return [_portable(x, root, token, hash_weights) for x in v]
    return token if root is not None and isinstance(v, str) and v.rstrip("/") == root else v


#: the config nodes a map is built from; `semloc localize` takes them from the map unless told otherwise
MAP_NODES = ("features", "retrieval", "segmentation", "map")


def map_build_config(cfg: DictConfig) -> dict:
    """What build-map records in map.json for `semloc localize` (semloc.api.adopt_map_options): the pipeline
    and the MAP_NODES, resolved, with the dataset folder written as ${dataset.path} (the same data in
    another folder is the same map)."""
    root = _dataset_root(cfg)
    out = {n: _portable(OmegaConf.to_container(cfg[n], resolve=True), root, "${dataset.path}") for n in MAP_NODES if n in cfg}
    return {"pipeline": str(cfg.method.get("name", "")) if cfg.get("method") else None,
            "segmentation_auto": bool(cfg.get("segmentation_auto", False)), **out}


def part_hashes(cfg: DictConfig) -> dict[str, str]:
    """Config hash of each map part; a part depends on the parts it reads. An option that is the dataset's
    own folder (label_files' root) is hashed as `<dataset>`: the data a part read is in its data digest
    (core.mapping.fingerprint), so the same dataset in another folder gives the same map. A `weights` option that
    names a file is hashed with the file's content: retrained weights under the same name are another
    config (and the same weights moved elsewhere are not)."""
    root = _dataset_root(cfg)

    def portable(v):
        return _portable(v, root, "<dataset>", hash_weights=True)

    feats = {label: config_hash(portable({k: v for k, v in OmegaConf.to_container(node, resolve=True).items() if k != "matcher"}))
             for label, node in cfg.features.items()}
    sem = config_hash(portable(OmegaConf.to_container(cfg.segmentation, resolve=True)))
    out = {f"features/{label}": h for label, h in feats.items()}
    out["retrieval"] = config_hash(portable(OmegaConf.to_container(cfg.retrieval, resolve=True)))
    out["semantics"] = sem
    out["map"] = config_hash({"map": portable(OmegaConf.to_container(cfg.map, resolve=True)), "semantics": sem,
                              "points_version": POINTS_VERSION})
    return out

