"""Hydra override strings (`key=value`, `+key=value`, `++key=value`, `~key`), read in one place."""
from __future__ import annotations

from typing import Sequence


def key(override: str) -> str:
    """The dotted key an override sets: `+features.sift.top_k=5` -> `features.sift.top_k`."""
    return override.lstrip("+~").split("=", 1)[0]


def value(override: str) -> str | None:
    """What an override sets the key to (None for a deletion `~key` without a value)."""
    return override.split("=", 1)[1] if "=" in override else None


def values(overrides: Sequence[str], name: str) -> list[str]:
    """The values given to key `name`, in order: `values(o, "pipeline")` -> ["hybrid"]."""
    return [v for o in overrides if key(o) == name and (v := value(o)) is not None]


def without(overrides: Sequence[str], names) -> list[str]:
    """The overrides whose key is not among `names` (a key or a collection of keys)."""
    names = {names} if isinstance(names, str) else set(names)
    return [o for o in overrides if key(o) not in names]


def top_level(overrides: Sequence[str]) -> set[str]:
    """The top-level config nodes the overrides set: `features.sift.x=1 map=mvs` -> {features, map}."""
    return {key(o).split(".", 1)[0] for o in overrides}
