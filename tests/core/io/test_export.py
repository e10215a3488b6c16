"""core.io.export.write_coloured_ply: the header and the binary little-endian vertex records parsed by hand
(the PLY spec: `ply`, `format`, comments, `element vertex N`, one `property` per field, `end_header`, then N
packed records), colours the official Cityscapes palette of each label (void black), the train id as `label`."""
from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest

from semloc.core.io import export
from semloc.core.labels import NAMES, colorize
from semloc.core.types import SemanticPoints

# cityscapesScripts helpers/labels.py, trainId -> color
OFFICIAL = {0: (128, 64, 128), 2: (70, 70, 70), 7: (220, 220, 0), 8: (107, 142, 35), 13: (0, 0, 142), 18: (119, 11, 32)}


def points(xyz, labels) -> SemanticPoints:
    xyz = np.asarray(xyz, float).reshape(-1, 3)
    n = len(xyz)
    z, v = np.zeros(n), np.tile([0.0, 0, 1], (n, 1))
    return SemanticPoints(xyz, np.asarray(labels, np.uint8), z, z + 1, v, z, np.ones(n, np.int64), v, z)


def parse(data: bytes) -> tuple[list[str], list[tuple]]:
    head, sep, body = data.partition(b"end_header\n")
    assert sep, "no end_header line"
    lines = head.decode("ascii").split("\n")
    assert lines[-1] == ""
    lines = lines[:-1] + ["end_header"]
    n = int(next(line for line in lines if line.startswith("element vertex ")).split()[2])
    record = struct.Struct("<fffBBBB")          # float x y z, uchar red green blue label: 16 bytes
    assert len(body) == n * record.size, (len(body), n)
    return lines, [record.unpack_from(body, i * record.size) for i in range(n)]


def test_header_by_the_spec(tmp_path):
    out = export.write_coloured_ply(points([[0, 0, 0], [1, 2, 3]], [0, 13]), tmp_path / "map.ply")
    lines, _ = parse(out.read_bytes())
    assert lines[0] == "ply" and lines[1] == "format binary_little_endian 1.0"
    assert [line for line in lines if not line.startswith("comment")] == [
        "ply", "format binary_little_endian 1.0", "element vertex 2",
        "property float x", "property float y", "property float z",
        "property uchar red", "property uchar green", "property uchar blue", "property uchar label",
        "end_header"]
    comments = [line for line in lines if line.startswith("comment ")]
    assert comments and lines.index(comments[-1]) < lines.index("element vertex 2")
    legend = next(c for c in comments if c.startswith("comment label:"))
    assert "0 road" in legend and "13 car" in legend and "18 bicycle" in legend and "255 void" in legend
    assert all(f"{i} {n}" in legend for i, n in enumerate(NAMES))


def test_vertices_coordinates_colours_and_labels_by_hand(tmp_path):
    xyz = [[1.5, -2.25, 0.0], [100.0, 0.5, -0.125], [0.1, 0.2, 0.3], [-7, 8, 9], [3, 3, 3], [1e3, -1e3, 2.5], [0, 0, 1]]
    labels = [0, 13, 18, 2, 255, 7, 8]
    out = tmp_path / "sub" / "map.ply"
    assert export.write_coloured_ply(points(xyz, labels), out) == out
    _, rows = parse(out.read_bytes())
    assert len(rows) == 7
    for (x, y, z, r, g, b, lab), p, label in zip(rows, xyz, labels):
        np.testing.assert_array_equal([x, y, z], np.float32(p))        # float32 of each coordinate
        assert lab == label
        assert (r, g, b) == (OFFICIAL[label] if label != 255 else (0, 0, 0)), label
    assert rows[0][:3] == (1.5, -2.25, 0.0)                              # exactly representable ones exactly


def test_colours_are_the_labels_colorize_palette(tmp_path):
    labels = np.array(list(range(19)) + [255, 19, 254], np.uint8)        # every class, void, and two ids past the palette
    out = export.write_coloured_ply(points(np.arange(len(labels) * 3).reshape(-1, 3), labels), tmp_path / "m.ply")
    _, rows = parse(out.read_bytes())
    np.testing.assert_array_equal([r[3:6] for r in rows], colorize(labels))
    np.testing.assert_array_equal([r[6] for r in rows], labels)
    assert [r[3:6] for r in rows[-3:]] == [(0, 0, 0)] * 3                 # not a class: black


def test_first_record_starts_right_after_the_header_line(tmp_path):
    out = export.write_coloured_ply(points([[1.0, 2.0, 3.0]], [8]), tmp_path / "m.ply")
    data = out.read_bytes()
    start = data.index(b"end_header\n") + len(b"end_header\n")
    assert data[start:] == struct.pack("<fff", 1.0, 2.0, 3.0) + bytes([107, 142, 35, 8])


def test_an_empty_map_is_a_header_with_zero_vertices(tmp_path):
    out = export.write_coloured_ply(points(np.zeros((0, 3)), []), tmp_path / "empty.ply")
    lines, rows = parse(out.read_bytes())
    assert "element vertex 0" in lines and rows == []
    assert out.read_bytes().endswith(b"end_header\n")


def test_written_under_a_temporary_name_then_renamed(tmp_path, monkeypatch):
    out = tmp_path / "map.ply"
    out.write_bytes(b"old")
    real = Path.write_bytes

    def fail(self, data):
        real(self, data[:10])
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(Path, "write_bytes", fail)
    with pytest.raises(OSError):
        export.write_coloured_ply(points([[0, 0, 0]], [0]), out)
    monkeypatch.undo()
    assert out.read_bytes() == b"old" and [p.name for p in tmp_path.iterdir()] == ["map.ply"]
    export.write_coloured_ply(points([[0, 0, 0]], [0]), out)
    assert out.read_bytes().startswith(b"ply\n") and [p.name for p in tmp_path.iterdir()] == ["map.ply"]
