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


def part_hashes(cfg: DictConfig) -> dict[str, str]:
    """Config hash of each map part; a part depends on the parts it reads. An option that is the dataset's
    own folder (label_files' root) is hashed as `<dataset>`: the data a part read is in its data digest
    (core.fingerprint), so the same dataset in another folder gives the same map."""
    root = str(cfg.dataset.path) if cfg.get("dataset") and cfg.dataset.get("path") else None

    def portable(v):
        if isinstance(v, dict):
            return {k: portable(x) for k, x in v.items()}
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

