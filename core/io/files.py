"""Files written whole or not at all: every file semloc writes goes through `atomic_path` (a temporary
name beside the target, renamed onto it when the write finished), so a killed or failed run never leaves
a half-written file where a reader looks. Also the content digest the fingerprints and weight checks use."""
from __future__ import annotations

import hashlib
import os
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator


@contextmanager
def atomic_path(path: str | Path, suffix: str = ".tmp") -> Iterator[Path]:
    """A temporary path beside `path` (its name + `suffix`) to write to; renamed onto `path` when the block
    ends, removed when it raises. The parent folder is created.

    Args:
        path: the file to write.
        suffix: of the temporary name: keep the extension a writer needs (`.tmp.npy` for np.save, `.tmp.png`
            for savefig), or make it unique per process where several may write the same file.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + suffix)
    try:
        yield tmp
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    os.replace(tmp, path)


def write_bytes(path: str | Path, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def write_text(path: str | Path, text: str) -> None:
    """UTF-8 text, whole or not at all."""
    write_bytes(path, text.encode("utf-8"))


def file_digest(path: str | Path, algorithm: str = "sha1") -> str:
    """Hex digest of a file's bytes, read in 1 MiB blocks."""
    h = hashlib.new(algorithm)
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()
