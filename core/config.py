"""Strict merge of user options into a component's Conf dataclass."""
from __future__ import annotations

import dataclasses
from typing import Any, Mapping

from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException

from semloc.core.errors import ConfigError


def conf_from_options(conf_cls: type, options: Mapping[str, Any], where: str) -> Any:
    """Build `conf_cls` from `options`; unknown keys, wrong types and failed checks are ConfigErrors.

    Args:
        conf_cls: the component's Conf dataclass.
        options: option values (plain or OmegaConf containers).
        where: the component, e.g. "features 'sift'", used in messages.
    """
    if OmegaConf.is_config(options):
        options = OmegaConf.to_container(options, resolve=True)
    known = [f.name for f in dataclasses.fields(conf_cls)]
    unknown = sorted(set(options) - set(known))
    if unknown:
        raise ConfigError(
            f"unknown option{'s' if len(unknown) > 1 else ''} {', '.join(map(repr, unknown))} for {where}; "
            f"valid options: {', '.join(known) or '(none)'}"
        )
    try:
        base = OmegaConf.structured(conf_cls)
        _writable(base)  # frozen dataclasses make (nested) read-only nodes; to_object freezes the result again
        merged = OmegaConf.merge(base, options)
        return OmegaConf.to_object(merged)
    except OmegaConfBaseException as exc:   # a wrong type: name the key (`top_k`, `accept.min_inliers`)
        key = getattr(exc, "full_key", None)
        raise ConfigError(f"invalid option for {where}{f' ({key})' if key else ''}: {_first_line(exc)}") from None
    except (ValueError, TypeError) as exc:  # raised by the Conf's own __post_init__ checks
        raise ConfigError(f"invalid option for {where}: {exc}") from None


def _writable(node: Any) -> None:
    from omegaconf import DictConfig

    node._set_flag("readonly", False)
    if isinstance(node, DictConfig):
        for key in node.keys():
            child = node._get_node(key)
            if isinstance(child, DictConfig):
                _writable(child)


def _first_line(exc: Exception) -> str:
    return str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
