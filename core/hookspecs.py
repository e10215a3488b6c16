"""The plugin contract: one hook per kind of component.

A plugin is a module (or object) with functions marked `@hookimpl` named after these specs. Each
receives `register(name, cls)`; calling it files `cls` under `name` in that kind, and files
`cls.Conf` in Hydra's ConfigStore so that `features=[sift,<name>]` composes with no YAML.

Built-in components register through these same hooks. Third-party packages declare their plugin
module in the entry-point group `semloc`::

    [project.entry-points.semloc]
    myplugin = "my_pkg.plugin"

`register` raises `DuplicateComponentError` when the name is taken in that kind, and
`ComponentTypeError` when `cls` does not implement the kind's interface (core.interfaces.KINDS).
"""
from __future__ import annotations

from typing import Callable

import pluggy

PROJECT = "semloc"
hookspec = pluggy.HookspecMarker(PROJECT)
hookimpl = pluggy.HookimplMarker(PROJECT)

Register = Callable[[str, type], None]


@hookspec
def semloc_register_features(register: Register) -> None:
    """Register local feature extractors (subclasses of `FeatureExtractor`), config group `features`."""


@hookspec
def semloc_register_matcher(register: Register) -> None:
    """Register local feature matchers (subclasses of `Matcher`), config group `matcher`."""


@hookspec
def semloc_register_retrieval(register: Register) -> None:
    """Register image retrieval methods (subclasses of `GlobalDescriptor`/`Retriever`), group `retrieval`."""


@hookspec
def semloc_register_segmentation(register: Register) -> None:
    """Register semantic segmenters (subclasses of `Segmenter`), config group `segmentation`."""


@hookspec
def semloc_register_map(register: Register) -> None:
    """Register map builders (subclasses of `MapBuilder`), config group `map`."""


@hookspec
def semloc_register_solver(register: Register) -> None:
    """Register absolute pose solvers (subclasses of `PoseSolver`), config group `solver`."""


@hookspec
def semloc_register_scorer(register: Register) -> None:
    """Register semantic match scorers (subclasses of `SemanticScorer`), config group `scorer`."""
