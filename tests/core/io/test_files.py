"""Files written whole or not at all (core/io/files.py): the target appears only when the write finished,
a failed write leaves the previous file and no temporary one, and the content digest is hashlib's."""
from __future__ import annotations

import hashlib
import os

import numpy as np
import pytest

from semloc.core.io import files
from semloc.core.io.files import atomic_path, file_digest


def _leftovers(folder, keep) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name not in keep)


def test_the_target_appears_only_when_the_block_ends(tmp_path):
    target = tmp_path / "out.txt"
    with atomic_path(target) as tmp:
        assert tmp == tmp_path / "out.txt.tmp"          # beside the target, its name + ".tmp"
        tmp.write_bytes(b"whole")
        assert not target.exists()                      # a reader sees nothing before the block ends
    assert target.read_bytes() == b"whole"
    assert _leftovers(tmp_path, {"out.txt"}) == []


def test_a_reader_sees_the_previous_file_until_the_new_one_is_complete(tmp_path):
    target = tmp_path / "out.txt"
    target.write_bytes(b"old")
    with atomic_path(target) as tmp:
        tmp.write_bytes(b"new, half")
        assert target.read_bytes() == b"old"
        with open(tmp, "ab") as fh:
            fh.write(b" and the rest")
    assert target.read_bytes() == b"new, half and the rest"


@pytest.mark.parametrize("exc", [RuntimeError("disk full"), KeyboardInterrupt()])
def test_a_failed_write_leaves_the_previous_target_and_no_temporary_file(tmp_path, exc):
    target = tmp_path / "out.bin"
    target.write_bytes(b"previous")
    with pytest.raises(type(exc)):
        with atomic_path(target) as tmp:
            tmp.write_bytes(b"half of the")
            raise exc
    assert target.read_bytes() == b"previous"
    assert _leftovers(tmp_path, {"out.bin"}) == []


def test_a_failure_before_anything_was_written_is_passed_on_unchanged(tmp_path):
    target = tmp_path / "never.txt"
    with pytest.raises(ValueError, match="before writing"):
        with atomic_path(target):
            raise ValueError("before writing")
    assert list(tmp_path.iterdir()) == []


def test_the_suffix_keeps_the_extension_a_writer_needs(tmp_path):
    """np.save appends .npy to a name without it: with suffix .tmp.npy it writes the temporary file itself."""
    target = tmp_path / "depth.npy"
    a = np.arange(12, dtype=np.float32).reshape(3, 4)
    with atomic_path(target, ".tmp.npy") as tmp:
        assert tmp.name == "depth.npy.tmp.npy"
        np.save(tmp, a)
    assert _leftovers(tmp_path, {"depth.npy"}) == []
    back = np.load(target)
    assert back.dtype == np.float32 and back.shape == (3, 4)
    assert back.tolist() == [[0, 1, 2, 3], [4, 5, 6, 7], [8, 9, 10, 11]]


def test_a_per_process_suffix_names_the_temporary_file(tmp_path):
    suffix = f".{os.getpid()}.tmp"
    with atomic_path(tmp_path / "w.pt", suffix) as tmp:
        assert tmp.name == f"w.pt.{os.getpid()}.tmp"
        tmp.write_bytes(b"x")
    assert (tmp_path / "w.pt").read_bytes() == b"x"


def test_parent_folders_are_created(tmp_path):
    target = tmp_path / "a" / "b" / "c" / "file.txt"
    with atomic_path(target) as tmp:
        assert tmp.parent.is_dir()
        tmp.write_text("deep")
    assert target.read_text() == "deep"
    files.write_bytes(tmp_path / "x" / "y.bin", b"\x00\x01")
    assert (tmp_path / "x" / "y.bin").read_bytes() == b"\x00\x01"


def test_write_text_is_utf8_and_write_bytes_replaces(tmp_path):
    path = tmp_path / "t.txt"
    files.write_text(path, "é€\n")
    assert path.read_bytes() == b"\xc3\xa9\xe2\x82\xac\n"      # UTF-8 of U+00E9, U+20AC, whatever the locale
    files.write_bytes(path, b"\xff\x00binary")
    assert path.read_bytes() == b"\xff\x00binary"
    assert _leftovers(tmp_path, {"t.txt"}) == []


def test_write_bytes_that_fails_keeps_the_previous_file(tmp_path):
    path = tmp_path / "keep.txt"
    path.write_bytes(b"kept")
    with pytest.raises(TypeError):
        files.write_bytes(path, "a str is not bytes")
    assert path.read_bytes() == b"kept" and _leftovers(tmp_path, {"keep.txt"}) == []


@pytest.mark.parametrize("algorithm, data, expected", [
    ("sha1", b"abc", "a9993e364706816aba3e25717850c26c9cd0d89d"),             # FIPS 180 test vectors
    ("sha1", b"", "da39a3ee5e6b4b0d3255bfef95601890afd80709"),
    ("sha256", b"abc", "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"),
    ("md5", b"abc", "900150983cd24fb0d6963f7d28e17f72"),                     # RFC 1321
])
def test_file_digest_of_known_bytes(tmp_path, algorithm, data, expected):
    path = tmp_path / "f"
    path.write_bytes(data)
    assert file_digest(path, algorithm) == expected
    if algorithm == "sha1":
        assert file_digest(str(path)) == expected                       # sha1 is the default, str paths too


def test_file_digest_of_a_file_over_several_blocks(tmp_path):
    """Read in 1 MiB blocks: a file of 2.5 MiB hashes as its bytes in one piece."""
    data = np.random.default_rng(0).integers(0, 256, (5 << 20) // 2 + 7, dtype=np.uint8).tobytes()
    path = tmp_path / "big"
    path.write_bytes(data)
    assert file_digest(path) == hashlib.sha1(data).hexdigest()
    assert file_digest(path, "sha256") == hashlib.sha256(data).hexdigest()
    path.write_bytes(data[:-1] + bytes([data[-1] ^ 1]))               # the last byte, past the first blocks
    assert file_digest(path) != hashlib.sha1(data).hexdigest()
