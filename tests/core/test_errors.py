"""The error types and the text-file helpers every reader uses (core.errors)."""
from __future__ import annotations

import pytest

from semloc.core.errors import (
    ConfigError,
    DatasetError,
    MissingWeightsError,
    SemlocError,
    UnknownComponentError,
    parsing,
    text_lines,
)


def test_each_error_is_also_the_builtin_a_caller_may_catch():
    assert issubclass(ConfigError, ValueError) and issubclass(MissingWeightsError, FileNotFoundError)
    assert all(issubclass(e, SemlocError) for e in (ConfigError, DatasetError, MissingWeightsError, UnknownComponentError))
    assert str(UnknownComponentError("no feature 'x'")) == "no feature 'x'"    # not KeyError's quoted repr


def test_text_lines_split_at_newlines_only(tmp_path):
    p = tmp_path / "a.txt"
    p.write_bytes(b"one\r\ntwo\x0bstill two\nthree")
    assert text_lines(p) == ["one", "two\x0bstill two", "three"]          # \r stripped, \v not a line break
    p.write_bytes(b"ok\nok\nbad \xff here\n")
    with pytest.raises(DatasetError, match=r"a\.txt:3: not UTF-8"):
        text_lines(p)
    with pytest.raises(DatasetError, match="missing"):
        text_lines(tmp_path / "none.txt")


def test_parsing_names_where_and_what_was_expected():
    with pytest.raises(DatasetError, match=r"^f\.txt:7: invalid literal .*; expected `ID X Y Z`$"):
        with parsing("f.txt:7", "`ID X Y Z`"):
            int("x")
    line = [3]
    with pytest.raises(DatasetError, match=r"^f\.txt:4: list index out of range$"):
        with parsing(lambda: f"f.txt:{line[0]}"):
            line[0] = 4
            [][0]
    with pytest.raises(ConfigError, match="own"):                              # semloc's own errors pass
        with parsing("f.txt:1"):
            raise ConfigError("own")
    with pytest.raises(RuntimeError):                                          # not a parse failure: untouched
        with parsing("f.txt:1"):
            raise RuntimeError("other")
