"""Errors semloc raises on bad configuration or input. Each message says what was wrong and how to fix it."""
from __future__ import annotations

import struct
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator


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


# -- reading outside files: every fault in one becomes a DatasetError naming the file (and line) ----------
def text_lines(path: str | Path) -> list[str]:
    """The lines of a UTF-8 text file (split at "\\n" only, so that numbers match an editor's); bytes that
    are not UTF-8 are a DatasetError naming the file and line."""
    if not Path(path).is_file():
        raise DatasetError(f"{path} is missing")
    data = Path(path).read_bytes()
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise DatasetError(f"{path}:{line}: not UTF-8 text (byte {exc.start}: {exc.reason})") from None
    return [line.rstrip("\r") for line in text.split("\n")]


#: What a malformed field raises while it is parsed (int("x"), a short row, a number too big for its type).
PARSE_ERRORS = (ValueError, IndexError, KeyError, TypeError, OverflowError, ZeroDivisionError, struct.error)


@contextmanager
def parsing(where: str | Callable[[], str], expected: str = "") -> Iterator[None]:
    """Turn a parse failure inside the block into a DatasetError at `where` (`path:line` or `path, byte N`;
    a callable is asked when the failure happens, so one block can cover a loop over lines); `expected`
    describes the layout that was expected there. semloc's own errors pass unchanged."""
    try:
        yield
    except SemlocError:
        raise
    except PARSE_ERRORS as exc:
        hint = f"; expected {expected}" if expected else ""
        raise DatasetError(f"{where() if callable(where) else where}: {exc}{hint}") from None
