"""The component registry, filled through pluggy hooks by built-in and third-party plugins.

Loading happens once, explicitly (`load_registry`), never at import. Third-party plugins come from
the entry-point group `semloc`; `SEMLOC_DISABLE_PLUGIN_AUTOLOAD=1` switches them off. A plugin that
raises while importing or registering is recorded in `Registry.load_errors` (and logged) by name;
the others still load.
"""
from __future__ import annotations

import dataclasses
import importlib
import logging
import os
from dataclasses import dataclass
from importlib import metadata, resources
from typing import Any, Iterable, Mapping

import pluggy

from semloc.core import hookspecs
from semloc.core.config import conf_from_options
from semloc.core.errors import ComponentTypeError, DuplicateComponentError, UnknownComponentError
from semloc.core.interfaces import KINDS, Component

logger = logging.getLogger(__name__)

ENTRY_POINT_GROUP = "semloc"
AUTOLOAD_ENV = "SEMLOC_DISABLE_PLUGIN_AUTOLOAD"
#: Kinds whose config group selects a list of options (`features=[sift,r2d2]`).
LIST_KINDS = frozenset({"features"})


@dataclass(frozen=True)
class ComponentEntry:
    """One registered component: its kind (config group), name, class and the plugin it came from."""

    kind: str
    name: str
    cls: type
    source: str


@dataclass(frozen=True)
class PluginLoadError:
    """A plugin that failed to import or register, with the reason."""

    plugin: str
    source: str
    error: str


class Registry:
    """Components by kind and name."""

    def __init__(self) -> None:
        self._entries: dict[str, dict[str, ComponentEntry]] = {kind: {} for kind in KINDS}
        self.load_errors: list[PluginLoadError] = []

    def register(self, kind: str, name: str, cls: type, source: str = "<direct>") -> None:
        """File `cls` under `name` in `kind`, and its Conf in Hydra's ConfigStore."""
        if kind not in KINDS:
            raise UnknownComponentError(f"unknown component kind {kind!r}; kinds are {sorted(KINDS)}")
        interface = KINDS[kind]
        if not (isinstance(cls, type) and issubclass(cls, interface)):
            raise ComponentTypeError(f"{source}: {kind} {name!r} must be a subclass of {interface.__name__}, got {cls!r}")
        if not dataclasses.is_dataclass(getattr(cls, "Conf", None)):
            raise ComponentTypeError(f"{source}: {kind} {name!r}: {cls.__name__}.Conf must be a dataclass")
        if not name or not name.replace("_", "").replace("-", "").isalnum():
            raise ComponentTypeError(f"{source}: component names are letters, digits, '_' or '-', got {name!r}")
        existing = self._entries[kind].get(name)
        if existing is not None:
            raise DuplicateComponentError(
                f"{kind} {name!r} is already registered by {existing.source} ({existing.cls.__module__}."
                f"{existing.cls.__name__}); {source} must choose another name"
            )
        self._entries[kind][name] = ComponentEntry(kind, name, cls, source)
        _store_conf(kind, name, cls)

    def names(self, kind: str) -> list[str]:
        self._check_kind(kind)
        return sorted(self._entries[kind])

    def entries(self) -> list[ComponentEntry]:
        return [e for kind in KINDS for e in sorted(self._entries[kind].values(), key=lambda e: e.name)]

    def get(self, kind: str, name: str) -> ComponentEntry:
        self._check_kind(kind)
        try:
            return self._entries[kind][name]
        except KeyError:
            raise UnknownComponentError(
                f"unknown {kind} component {name!r}; registered: {', '.join(self.names(kind)) or '(none)'}. "
                "Run `semloc plugins` to list every component and the package it comes from."
            ) from None

    def create(self, kind: str, name: str, options: Mapping[str, Any] | None = None) -> Component:
        """Instantiate `name` of `kind` with options merged strictly into its Conf."""
        entry = self.get(kind, name)
        conf = conf_from_options(entry.cls.Conf, dict(options or {}), f"{kind} {name!r}")
        return entry.cls(conf)

    def build(self, kind: str, node: Mapping[str, Any]) -> Component:
        """Instantiate from a composed config node `{name: ..., <options>}`."""
        from omegaconf import OmegaConf

        # resolve interpolations (e.g. ${seed}) against the whole config before the node is taken apart
        options = OmegaConf.to_container(node, resolve=True) if OmegaConf.is_config(node) else dict(node)
        try:
            name = options.pop("name")
        except KeyError:
            raise UnknownComponentError(f"the {kind} config has no `name:`; set it to one of {self.names(kind)}") from None
        return self.create(kind, name, options)

    def _check_kind(self, kind: str) -> None:
        if kind not in KINDS:
            raise UnknownComponentError(f"unknown component kind {kind!r}; kinds are {sorted(KINDS)}")


def conf_node(kind: str, name: str, cls: type) -> dict[str, Any]:
    """The config node a registered component contributes to its group (name + default options)."""
    from omegaconf import OmegaConf

    defaults = OmegaConf.to_container(OmegaConf.structured(cls.Conf), resolve=False)
    node = {"name": name, **defaults}
    return {name: node} if kind in LIST_KINDS else node


def _has_packaged_yaml(kind: str, name: str) -> bool:
    try:
        return (resources.files("semloc.conf") / kind / f"{name}.yaml").is_file()
    except ModuleNotFoundError:
        return False


#: ConfigStore group of every component's default node: a packaged YAML starts from it
#: (`defaults: [/_defaults/map/mvs@_here_, _self_]`) and lists only what it changes.
DEFAULTS_GROUP = "_defaults"


def _store_conf(kind: str, name: str, cls: type) -> None:
    """File the component's default node in Hydra's ConfigStore, so that `kind=name` composes without
    YAML, and under `_defaults/<kind>/<name>` for the packaged YAML files that start from it. A component
    with a packaged YAML of the same group/name is left to it (Hydra would otherwise merge the two by its
    deprecated automatic schema matching)."""
    from hydra.core.config_store import ConfigStore

    node = conf_node(kind, name, cls)
    ConfigStore.instance().store(group=f"{DEFAULTS_GROUP}/{kind}", name=name,
                                 node=node[name] if kind in LIST_KINDS else node, provider="semloc")
    if not _has_packaged_yaml(kind, name):
        ConfigStore.instance().store(group=kind, name=name, node=node, provider="semloc")


def _autoload_enabled() -> bool:
    return os.environ.get(AUTOLOAD_ENV, "").strip().lower() not in ("1", "true", "yes", "on")


def _entry_points() -> Iterable[metadata.EntryPoint]:
    return metadata.entry_points(group=ENTRY_POINT_GROUP)


def load_registry(builtin_modules: Iterable[str], autoload: bool | None = None) -> Registry:
    """Import the built-in plugin modules and (unless disabled) third-party entry points, then call
    every plugin's registration hooks.

    Args:
        builtin_modules: module names of the built-in plugins, loaded whatever `autoload` says.
        autoload: load entry points of group `semloc`; None = unless SEMLOC_DISABLE_PLUGIN_AUTOLOAD is set.
    """
    registry = Registry()
    pm = pluggy.PluginManager(hookspecs.PROJECT)
    pm.add_hookspecs(hookspecs)
    sources: dict[str, str] = {}

    def add(plugin_name: str, source: str, load: Any) -> None:
        try:
            module = load()
            pm.register(module, name=plugin_name)
        except Exception as exc:  # a broken plugin must not take the others down
            _record(registry, plugin_name, source, f"failed to load: {type(exc).__name__}: {exc}")
            return
        sources[plugin_name] = source

    for modname in builtin_modules:
        add(modname, "semloc", lambda m=modname: importlib.import_module(m))
    if autoload is None:
        autoload = _autoload_enabled()
    if autoload:
        for ep in _entry_points():
            dist = ep.dist.name if ep.dist is not None else "unknown distribution"
            add(f"{ep.name} ({ep.value})", dist, ep.load)

    _report_unknown_hooks(pm, registry, sources)
    for kind in KINDS:
        hook = getattr(pm.hook, f"semloc_register_{kind}")
        for impl in hook.get_hookimpls():
            source = sources.get(impl.plugin_name, impl.plugin_name)

            def register(name: str, cls: type, _kind: str = kind, _source: str = source) -> None:
                registry.register(_kind, name, cls, source=_source)

            try:
                impl.function(register=register)
            except Exception as exc:
                _record(registry, impl.plugin_name, source, f"semloc_register_{kind} raised {type(exc).__name__}: {exc}")
    return registry


def _report_unknown_hooks(pm: pluggy.PluginManager, registry: Registry, sources: dict[str, str]) -> None:
    """A hookimpl with no spec (a typo such as `semloc_register_feature`) would silently do nothing."""
    for name, caller in vars(pm.hook).items():
        if name.startswith("semloc_") and not caller.has_spec():
            for impl in caller.get_hookimpls():
                valid = ", ".join(f"semloc_register_{k}" for k in KINDS)
                _record(registry, impl.plugin_name, sources.get(impl.plugin_name, "?"),
                        f"implements unknown hook {name!r}; hooks are {valid}")


def _record(registry: Registry, plugin: str, source: str, error: str) -> None:
    logger.warning("plugin %s from %s %s", plugin, source, error)
    registry.load_errors.append(PluginLoadError(plugin, source, error))
