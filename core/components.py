"""Components from a config: the registry of built-in and third-party plugins, and the one builder that
turns a composed config into the ready components of a pipeline (`components`). The CLI, the Python API
and every executor's workers build through it."""
from __future__ import annotations

import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from semloc.core.errors import MissingWeightsError
from semloc.core.interfaces import (
    Component,
    FeatureExtractor,
    MapBuilder,
    Matcher,
    PoseSolver,
    Retriever,
    Segmenter,
    SemanticScorer,
)
from semloc.core.registry import Registry, load_registry

#: Module names of the built-in plugins. They load through the same hooks as third-party plugins,
#: whether or not entry-point autoloading is on (as pytest's default plugins do).
BUILTIN_PLUGINS: tuple[str, ...] = (
    "semloc.plugins.features.sift",
    "semloc.plugins.features.matchers",
    "semloc.plugins.features.r2d2",
    "semloc.plugins.features.superpoint",
    "semloc.plugins.features.d2net",
    "semloc.plugins.features.disk",
    "semloc.plugins.features.aliked",
    "semloc.plugins.features.xfeat",
    "semloc.plugins.features.lightglue",
    "semloc.plugins.segmentation.label_files",
    "semloc.plugins.segmentation.deeplab",
    "semloc.plugins.segmentation.espnetv2",
    "semloc.plugins.solvers.baselines",
    "semloc.plugins.solvers.weighted_ransac",
    "semloc.plugins.retrieval.densevlad",
    "semloc.plugins.retrieval.netvlad",
    "semloc.plugins.retrieval.hybrid",
    "semloc.plugins.retrieval.vocab_tree",
    "semloc.plugins.mapping.depth_map",
    "semloc.plugins.mapping.sparse_map",
    "semloc.plugins.mapping.mvs.builder",
    "semloc.plugins.scoring.consistency",
)

_lock = threading.Lock()
_registry: Registry | None = None


def registry(reload: bool = False) -> Registry:
    """The registry of built-in and (unless SEMLOC_DISABLE_PLUGIN_AUTOLOAD=1) third-party components.

    Plugins load on the first call, once; `reload=True` loads them again (after installing a plugin).
    """
    global _registry
    with _lock:
        if _registry is None or reload:
            _registry = load_registry(BUILTIN_PLUGINS)
        return _registry


def create(kind: str, name: str, **options: Any) -> Component:
    """A configured component, e.g. `create("features", "sift", max_keypoints=4096)`.

    Args:
        kind: a config group: features, matcher, retrieval, segmentation, map, solver.
        name: a registered component name (`semloc plugins` lists them).
        **options: options of the component's Conf; unknown keys are errors.
    """
    return registry().create(kind, name, options)


def build(kind: str, node: Any) -> Component:
    """A component from a composed config node (`{name: ..., <options>}`), e.g. `build("solver", cfg.solver)`."""
    return registry().build(kind, node)


def build_features(nodes: Any) -> dict[str, Component]:
    """Feature extractors of a composed `features` group: {label: extractor}, label = the option key."""
    out = {}
    for label, node in nodes.items():
        node = dict(node)
        node.pop("matcher", None)  # this kind's matcher options (see `components`)
        node.setdefault("name", label)
        try:
            out[str(label)] = registry().build("features", node)
        except MissingWeightsError as exc:  # name the key of this config entry, e.g. features.r2d2_paper.weights
            raise MissingWeightsError(str(exc).replace(f"features.{node['name']}.weights", f"features.{label}.weights")) from None
    return out


def matcher_options(cfg: DictConfig, label: str) -> dict:
    """The matcher of feature kind `label`: the `matcher` group's options under the kind's own `matcher:` keys;
    a kind whose `matcher:` names another matcher (`{name: lightglue, ...}`) takes that one with its own
    options alone, so `features=[sift,disk]` can match SIFT by mutual NN + ratio and DISK by LightGlue. A kind's
    keys for another matcher than its own node names are an error of that matcher's Conf, never dropped
    (`features=[sift,disk] matcher=lightglue` gives LightGlue SIFT's ratio_test: refused)."""
    options = OmegaConf.to_container(cfg.matcher, resolve=True)
    own = _own_matcher(cfg, label)
    if own.get("name", options.get("name")) != options.get("name"):
        return dict(own)
    options.update(own)
    return options


def _own_matcher(cfg: DictConfig, label: str) -> dict:
    """The `matcher:` node of feature kind `label` ({} without one)."""
    return OmegaConf.to_container(cfg.features[label], resolve=True).get("matcher") or {}


@dataclass
class Components:
    """Everything a pipeline config selects, built and ready (None: a node the config does not have, or
    a part a worker does not need)."""

    features: dict[str, FeatureExtractor]
    matchers: dict[str, Matcher]
    retrieval: Retriever | None
    segmentation: Segmenter | None
    map: MapBuilder | None
    solver: PoseSolver | None
    temp_solver: PoseSolver | None
    scorer: SemanticScorer | None


#: Components field -> (config node, registry kind), in the order they are built (as before: a component that
#: draws from torch's random state at build time draws the same numbers)
_SINGLE = {"segmentation": ("segmentation", "segmentation"), "retrieval": ("retrieval", "retrieval"),
           "map": ("map", "map"), "solver": ("solver", "solver"), "temp_solver": ("temp_solver", "solver"),
           "scorer": ("scorer", "scorer")}


def components(cfg: DictConfig, only: tuple[str, ...] | None = None) -> Components:
    """The pipeline's components for a composed build-map/localize config: the feature extractors, one
    matcher per feature kind (`matcher_options`), and each of retrieval, segmentation, map, solver,
    temp_solver and scorer the config has a node for. `only`: build just these fields (a worker's
    share), the others None (features and matchers: {}).

    Raises the component's error when one cannot be built (unknown option, missing weight file); a dataset
    folder an `auto` choice rested on that does not exist is named first."""
    want = set(only) if only is not None else {"features", "matchers", *_SINGLE}
    path = cfg.dataset.get("path") if OmegaConf.is_dict(cfg.get("dataset")) else None
    if cfg.get("auto_picked") and path and not Path(str(path)).is_dir():   # the auto picks rest on the folder
        from semloc.core.io.dataset import Dataset

        Dataset.open(path)   # raises: the folder does not exist
    feats = build_features(cfg.features) if "features" in want and cfg.get("features") else {}
    matchers = {}
    for label in (cfg.features if "matchers" in want and cfg.get("features") else ()):
        try:
            matchers[str(label)] = registry().build("matcher", matcher_options(cfg, label))
        except MissingWeightsError as exc:   # a matcher the kind names itself: name the key of that node
            if "name" not in _own_matcher(cfg, label):
                raise
            raise MissingWeightsError(str(exc).replace("matcher.weights", f"features.{label}.matcher.weights")) from None
    single: dict[str, Any] = {}
    for field, (node, kind) in _SINGLE.items():
        if field not in want or cfg.get(node) is None:
            single[field] = None
            continue
        try:
            single[field] = build(kind, cfg[node])
        except MissingWeightsError as exc:
            if field != "segmentation" or (cfg.get("auto_picked") or {}).get("segmentation") != "espnetv2":
                raise
            raise MissingWeightsError(
                f"segmentation=auto on real photos is the Cityscapes ESPNetv2, whose file is missing ({exc}). Or choose "
                "another segmenter: your own label maps (segmentation=label_files segmentation.oracle=false, in "
                "DATASET/semantics/), segmentation=deeplabv3plus segmentation.weights=FILE, or none for a run without "
                "labels (semantic=false localize.drop_dynamic_matches=false)") from None
    return Components(features=feats, matchers=matchers, **single)
