"""The Python API: the same components and configs as the CLI, for notebooks and scripts.

    >>> import semloc
    >>> sift = semloc.create("features", "sift", max_keypoints=4096)
    >>> cfg = semloc.compose("localize", ["dataset.path=data/world", "map_dir=maps/world", "out=res"])
"""
from __future__ import annotations

import threading
from pathlib import Path
from typing import Any, Sequence

from omegaconf import DictConfig, OmegaConf

from semloc import overrides as ov
from semloc.core.components import (  # noqa: F401 (re-exported: the Python API)
    Components,
    build,
    build_features,
    components,
    create,
    matcher_options,
    registry,
)
from semloc.core.mapping.parts import MAP_NODES, part_hashes  # noqa: F401 (re-exported)

_lock = threading.Lock()   # Hydra's global state: one composition at a time

#: CLI command -> name of its top config in semloc.conf.
COMMAND_CONFIGS: dict[str, str] = {
    "demo": "demo",
    "synth": "synth",
    "build-map": "build_map",
    "train-segmenter": "train_segmenter",
    "train-retrieval": "train_retrieval",
    "train-features": "train_features",
    "localize": "localize",
    "evaluate": "evaluate",
    "compare": "compare",
    "import": "import",
    "report": "report",
    "export-map": "export_map",
    "weights": "weights",
}


def _store_core_nodes() -> None:
    """The config nodes whose defaults live in core dataclasses (`localize:`: core.localization.conf)."""
    from hydra.core.config_store import ConfigStore

    from semloc.core.localization.conf import default_node

    ConfigStore.instance().store(name="localize_defaults", node=default_node(), provider="semloc")


def compose(command: str, overrides: Sequence[str] = ()) -> DictConfig:
    """The config `semloc <command> <overrides...>` composes (the CLI then adds two things: a build-map
    that uses no label gets segmentation=none, and localize takes the map's build options;
    `command_config` does all of it).

    Args:
        command: a CLI command (demo, synth, build-map, localize, evaluate, compare) or a top config name.
        overrides: Hydra overrides, e.g. ["pipeline=hybrid", "features=[sift,r2d2]"].
    """
    from hydra import compose as hydra_compose
    from hydra import initialize_config_module
    from hydra.core.global_hydra import GlobalHydra

    registry()  # plugins file their Conf nodes in the ConfigStore before composition
    _store_core_nodes()
    config_name = COMMAND_CONFIGS.get(command, command)
    with _lock:
        GlobalHydra.instance().clear()
        with initialize_config_module(config_module="semloc.conf", version_base=None):
            # `+key=value` adds a key a node did not have; every option of a component's Conf is in its node now,
            # so such a key (+map.patchmatch.geom_weight=0.5, written for the older nodes) is set as `++` does
            overrides = [f"+{o}" if o.startswith("+") and not o.startswith("++") and "." in ov.key(o) else o for o in overrides]
            # the keys of a group that may be `auto` (segmentation.weights=...) exist only once it is resolved
            inner = [o for o in overrides if "." in ov.key(o) and ov.key(o).split(".", 1)[0] in AUTO_OPTIONS]
            cfg = hydra_compose(config_name=config_name, overrides=[o for o in overrides if o not in inner])
            picks = auto_choices(cfg)
            if picks:     # the `auto` groups composed again as the option they stand for, the user's keys over it
                groups = [f"{g}={o}" for g, o in picks.items() if g != "weights"]
                rest = ov.without(overrides, picks)   # e.g. segmentation=auto
                cfg = hydra_compose(config_name=config_name, overrides=[*rest, *groups])
                OmegaConf.update(cfg, "auto_picked", picks, force_add=True)
                if "weights" in picks:
                    cfg.weights = picks["weights"]
            elif inner:
                cfg = hydra_compose(config_name=config_name, overrides=list(overrides))
            return apply_weight_set(cfg)


#: group -> (its option on a synthetic world, on real photos) when the group is `auto` (conf/<group>/auto.yaml)
AUTO_OPTIONS: dict[str, tuple[str, str]] = {"segmentation": ("synth", "espnetv2"), "retrieval": ("netvlad_synth", "densevlad")}


def auto_choices(cfg: DictConfig) -> dict[str, str]:
    """What the `auto` choices of a composed config stand for: {group: option}, and `weights`: synth or default.
    On a synthetic world: semloc's models trained on synthetic worlds (the shipped segmenter and NetVLAD,
    `weights=synth`); elsewhere: what a user with only real photos can run (ESPNetv2 for Cityscapes labels,
    DenseVLAD, each component's own weights). Ground truth is never among them."""
    from semloc.core.provenance import is_synthetic_root

    path = cfg.dataset.get("path") if OmegaConf.is_dict(cfg.get("dataset")) else None
    synthetic = bool(path) and is_synthetic_root(path)
    picks = {g: opts[0 if synthetic else 1] for g, opts in AUTO_OPTIONS.items()
             if OmegaConf.is_dict(cfg.get(g)) and cfg[g].get("name") == "auto"}
    if cfg.get("weights") == "auto":
        picks["weights"] = "synth" if synthetic else "default"
    return picks


def group_options(group: str) -> list[str]:
    """The options of a config group (`semloc localize GROUP=...`): semloc's files and the plugins' nodes."""
    from hydra import initialize_config_module
    from hydra.core.global_hydra import GlobalHydra

    registry()
    with _lock:
        GlobalHydra.instance().clear()
        with initialize_config_module(config_module="semloc.conf", version_base=None):
            return sorted(GlobalHydra.instance().config_loader().get_group_options(group))


def command_config(command: str, overrides: Sequence[str] = ()) -> DictConfig:
    """The config the CLI runs `semloc <command> <overrides>` with: `compose`, then for build-map
    segmentation=none when the run uses no label (segmentation_when_needed), and for localize the map's
    own build options where the command line leaves them alone (adopt_map_options)."""
    cfg = compose(command, overrides)
    if command in ("build-map", "build_map"):
        cfg = segmentation_when_needed(cfg, overrides)
    if command == "localize":
        cfg = adopt_map_options(cfg, overrides)
    return cfg


def _named(overrides: Sequence[str]) -> tuple[set[str], list[str]]:
    """(top-level nodes the overrides set, the features.LABEL.matcher.* keys among them: matcher options
    only, which no map part depends on)."""
    keys = [ov.key(o) for o in overrides]
    matcher = [k for k in keys if k.startswith("features.") and ".matcher" in k]
    named = {k.split(".", 1)[0] for k in keys if k not in matcher}
    if "weights" in named:
        named |= {"features", "retrieval"}
    return named, matcher


def _pipeline_sets(command: str, pipeline: str) -> set[str]:
    """The MAP_NODES (and segmentation) a pipeline file changes from the defaults."""
    from omegaconf import OmegaConf

    base, piped = compose(command, []), compose(command, [f"pipeline={pipeline}"])
    return {n for n in MAP_NODES if OmegaConf.to_container(base.get(n)) != OmegaConf.to_container(piped.get(n))}


def segmentation_when_needed(cfg: DictConfig, overrides: Sequence[str] = ()) -> DictConfig:
    """build-map for a run that uses no label (semantic=false and localize.drop_dynamic_matches=false)
    gets segmentation=none when neither the command line nor the pipeline file chose a segmentation: no
    segmenter runs and no label file is read. It is recorded (`segmentation_auto`: the provenance block and
    results.json say so) and logged."""
    from omegaconf import OmegaConf

    if cfg.get("semantic", True) or cfg.localize.get("drop_dynamic_matches", True) or cfg.segmentation.get("name") == "none":
        return cfg
    named, _ = _named(overrides)
    pipelines = ov.values(overrides, "pipeline")
    if "segmentation" in named or (pipelines and "segmentation" in _pipeline_sets("build_map", pipelines[-1])):
        return cfg
    import logging

    logging.getLogger(__name__).info("segmentation=none (instead of %s): semantic=false with localize.drop_dynamic_matches=false "
                                     "uses no label, so no segmenter runs and no label file is read; set segmentation= "
                                     "to build the labels anyway", cfg.segmentation.get("name"))
    cfg = cfg.copy()
    cfg.segmentation = OmegaConf.create({"name": "none"})
    OmegaConf.update(cfg, "segmentation_auto", True, force_add=True)
    return cfg


def adopt_map_options(cfg: DictConfig, overrides: Sequence[str], command: str = "localize") -> DictConfig:
    """The map's own build options (MAP/map.json `build_config`, written by build-map): its pipeline when
    the command line names none, and each of MAP_NODES that the command line leaves alone (no override
    names it, matcher options aside: `features.sift.matcher.ratio_test=...` keeps the map's features; no
    `pipeline=` sets it). The config records the nodes taken (`adopted_from_map`, in the provenance block).
    A node set on the command line stays as given, and the Localizer still refuses a map built otherwise."""
    import json
    import logging

    from omegaconf import OmegaConf

    path = Path(str(cfg.get("map_dir", ""))) / "map.json"
    try:
        recorded = json.loads(path.read_text()).get("build_config") if path.is_file() else None
    except ValueError:
        recorded = None                   # a damaged map.json: the Localizer says so
    if not recorded:
        return cfg
    named, matcher = _named(overrides)
    taken = []
    pipelines = ov.values(overrides, "pipeline")
    built_with = recorded.get("pipeline")
    if not pipelines and built_with and built_with != cfg.method.get("name") and built_with in group_options("pipeline"):
        composed = compose(command, [f"pipeline={built_with}", *overrides])
        pipelines, taken = [built_with], ["pipeline"]
    else:
        composed = cfg
    if pipelines and not taken:           # a pipeline= of the command line: what its file sets is the user's
        named |= _pipeline_sets(command, pipelines[-1])
    cfg = composed.copy()
    for n in MAP_NODES:
        if n in recorded and n not in named:
            cfg[n] = OmegaConf.create(recorded[n])
            taken.append(n)
            if n == "segmentation" and recorded.get("segmentation_auto"):
                OmegaConf.update(cfg, "segmentation_auto", True, force_add=True)
    for key in matcher:                   # the command line's matcher options, on the map's features
        value = OmegaConf.select(composed, key)
        if value is not None:
            OmegaConf.update(cfg, key, value, force_add=True)
    if taken:
        OmegaConf.update(cfg, "adopted_from_map", taken, force_add=True)
        logging.getLogger(__name__).info("localize: %s as the map was built (%s); set them on the command line to change "
                                         "them", ", ".join(taken), path)
    return cfg


#: weights=synth: (kind, component name) -> the options of semloc's model trained on synthetic worlds.
SYNTH_WEIGHTS: dict[tuple[str, str], dict[str, Any]] = {
    ("retrieval", "netvlad"): {"weights": "semloc:netvlad_synth", "resize_max": 320},
}


def apply_weight_set(cfg: DictConfig) -> DictConfig:
    """`weights=synth`: every learned component that semloc ships a synthetic-world model for uses it
    (NetVLAD, also inside retrieval=hybrid); `weights=default` (the default) leaves each component's own
    `weights` option. Components without a shipped model (R2D2: the official weights) are left alone."""
    from omegaconf import OmegaConf, open_dict

    from semloc.core.errors import ConfigError, MissingWeightsError
    from semloc.core.io.weights import shipped_model_path

    choice = cfg.get("weights", "default") if OmegaConf.is_dict(cfg) else "default"
    if choice in (None, "default", "auto"):   # auto without a dataset to tell (synth, before the world exists)
        return cfg
    if choice != "synth":
        raise ConfigError(f"weights={choice!r}: choose weights=auto (synth on a synthetic world, else default), "
                          "weights=default (each component's own weights option) or weights=synth (the models "
                          "semloc trained on synthetic worlds)")

    def patch(kind: str, node, label: str | None = None) -> None:
        if not OmegaConf.is_dict(node):
            return
        opts = SYNTH_WEIGHTS.get((kind, str(node.get("name", label))))
        if opts:
            path = shipped_model_path(opts["weights"].split(":", 1)[1])
            if not path.is_file():
                raise MissingWeightsError(f"weights=synth: the shipped model {path} is missing (reinstall semloc)")
            with open_dict(node):
                node.update(opts)
        for key in ("first", "second"):   # retrieval=hybrid's members
            if kind == "retrieval" and key in node:
                patch(kind, node[key])

    if "retrieval" in cfg:
        patch("retrieval", cfg.retrieval)
    for label, node in (cfg.get("features") or {}).items():
        patch("features", node, str(label))
    return cfg


def build_components(cfg: DictConfig) -> dict[str, Any]:
    """`components(cfg)` as a dict {field: component} (features and matchers as {label: ...}), without the
    nodes the config does not have."""
    return {k: v for k, v in vars(components(cfg)).items() if v is not None}
