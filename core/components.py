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
    """Config hash of each map part; a part depends on the parts it reads."""
    feats = {label: config_hash({k: v for k, v in OmegaConf.to_container(node, resolve=True).items() if k != "matcher"})
             for label, node in cfg.features.items()}
    sem = config_hash(cfg.segmentation)
    out = {f"features/{label}": h for label, h in feats.items()}
    out["retrieval"] = config_hash(cfg.retrieval)
    out["semantics"] = sem
    out["map"] = config_hash({"map": OmegaConf.to_container(cfg.map, resolve=True), "semantics": sem,
                              "points_version": POINTS_VERSION})
    return out

