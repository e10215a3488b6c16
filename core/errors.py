"""Errors semloc raises on bad configuration or input. Each message says what was wrong and how to fix it."""
from __future__ import annotations


class SemlocError(Exception):
    """Base of semloc's errors; the CLI prints their message as a one-line reason."""


class ConfigError(SemlocError, ValueError):
    """An option is unknown, has the wrong type, or fails its component's validation."""


class UnknownComponentError(SemlocError, KeyError):
    """No component of that kind is registered under that name."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class DuplicateComponentError(SemlocError):
    """A component name is registered twice in one kind."""


class ComponentTypeError(SemlocError, TypeError):
    """A registered class does not implement its kind's interface."""


class MissingWeightsError(SemlocError, FileNotFoundError):
    """A learned component's weight file is not configured or not found."""


class DatasetError(SemlocError):
    """A dataset on disk is missing a piece or is inconsistent."""
