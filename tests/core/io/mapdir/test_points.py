"""MAP/points.ply: a binary little-endian PLY (http://paulbourke.net/dataformats/ply/) whose vertex properties
are the fields of core.types.SemanticPoints. The references here are the PLY spec (type names and sizes:
float = 4 bytes, uchar = 1, ushort = 2) and records packed by hand with `struct`."""
from __future__ import annotations

import struct

import numpy as np
import pytest

from semloc.core.errors import SemlocError
from semloc.core.io.mapdir import FORMAT_VERSION, POINT_FIELDS, SemanticPoints, read_points_ply, write_points_ply
from semloc.core.io.mapdir.points import ply_header

#: the module's docstring order (core/io/mapdir/__init__.py): x y z label d_min d_max vx vy vz theta n_obs bx by bz spread
NAMES = "x y z label d_min d_max vx vy vz theta n_obs bx by bz spread".split()
#: PLY type of each property: the label is one byte, the observation count two, the rest 4-byte floats
PLY_TYPES = {name: "float" for name in NAMES} | {"label": "uchar", "n_obs": "ushort"}
#: one vertex record, little-endian, in that order: 13 floats, 1 uchar, 1 ushort = 55 bytes
RECORD = struct.Struct("<3fB6fH4f")


def _f32(rng, *shape) -> np.ndarray:
    """Random values that are exact in float32 (so a float32 file reads them back unchanged)."""
    return rng.normal(size=shape).astype(np.float32).astype(np.float64)


def _points(n: int, seed: int = 0) -> SemanticPoints:
    rng = np.random.default_rng(seed)
    return SemanticPoints(_f32(rng, n, 3), rng.integers(0, 256, n).astype(np.uint8), _f32(rng, n), _f32(rng, n), _f32(rng, n, 3),
                          _f32(rng, n), rng.integers(0, 65536, n), _f32(rng, n, 3), _f32(rng, n))


def _record(pts: SemanticPoints, i: int) -> tuple:
    return (*pts.xyz[i], int(pts.labels[i]), pts.d_min[i], pts.d_max[i], *pts.view[i], pts.theta[i], int(pts.n_obs[i]),
            *pts.bisector[i], pts.spread[i])


def _header(n: int, fmt: str = "binary_little_endian", types: dict | None = None, names=NAMES) -> bytes:
    types = {**PLY_TYPES, **(types or {})}
    lines = ["ply", f"format {fmt} 1.0", f"element vertex {n}"] + [f"property {types.get(k, 'float')} {k}" for k in names]
    return ("\n".join(lines + ["end_header"]) + "\n").encode()


def _split(raw: bytes) -> tuple[list[str], bytes]:
    end = raw.index(b"end_header\n") + len(b"end_header\n")
    return raw[:end].decode("ascii").split("\n")[:-1], raw[end:]


def test_point_fields_are_the_documented_ones_with_their_ply_sizes():
    assert [name for name, _ in POINT_FIELDS] == NAMES
    assert np.dtype(POINT_FIELDS).itemsize == RECORD.size == 13 * 4 + 1 + 2


def test_a_written_file_reads_back_field_by_field(tmp_path):
    pts = _points(7)
    write_points_ply(tmp_path / "points.ply", pts)
    back = read_points_ply(tmp_path / "points.ply")
    assert len(back) == 7
    for field in ("xyz", "labels", "d_min", "d_max", "view", "theta", "n_obs", "bisector", "spread"):
        assert np.array_equal(getattr(back, field), getattr(pts, field)), field
    assert back.xyz.dtype == np.float64 and back.xyz.shape == (7, 3) and back.labels.dtype == np.uint8   # core.types' dtypes


def test_the_header_names_the_fields_in_order_with_their_ply_types_and_the_vertex_count(tmp_path):
    pts = _points(3)
    write_points_ply(tmp_path / "points.ply", pts)
    raw = (tmp_path / "points.ply").read_bytes()
    lines, body = _split(raw)
    assert lines[:4] == ["ply", "format binary_little_endian 1.0", f"comment semloc semantic points v{FORMAT_VERSION}",
                         "element vertex 3"]
    assert lines[-1] == "end_header"
    assert [ln.split() for ln in lines[4:-1]] == [["property", PLY_TYPES[k], k] for k in NAMES]
    assert ply_header(tmp_path / "points.ply") == (len(raw) - len(body), 3)
    assert len(body) == 3 * 55


def test_the_vertex_records_are_little_endian_in_field_order(tmp_path):
    """Decoded with struct (not numpy), record by record."""
    pts = _points(4, seed=1)
    write_points_ply(tmp_path / "points.ply", pts)
    _, body = _split((tmp_path / "points.ply").read_bytes())
    for i in range(4):
        got = RECORD.unpack_from(body, i * RECORD.size)
        assert got == _record(pts, i), i


def test_a_file_packed_by_hand_is_read(tmp_path):
    rec = [(1.5, -2.0, 3.25, 7, 0.5, 9.0, 0.0, 0.0, 1.0, 0.125, 65535, 0.0, 1.0, 0.0, 0.75),
           (0.0, 0.0, -1.0, 255, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1, -1.0, 0.0, 0.0, 0.0)]
    (tmp_path / "p.ply").write_bytes(_header(2) + b"".join(RECORD.pack(*r) for r in rec))
    pts = read_points_ply(tmp_path / "p.ply")
    assert pts.xyz.tolist() == [[1.5, -2.0, 3.25], [0.0, 0.0, -1.0]]
    assert pts.labels.tolist() == [7, 255] and pts.n_obs.tolist() == [65535, 1]
    assert pts.d_min.tolist() == [0.5, 1.0] and pts.d_max.tolist() == [9.0, 1.0]
    assert pts.view.tolist() == [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]] and pts.theta.tolist() == [0.125, 0.0]
    assert pts.bisector.tolist() == [[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]] and pts.spread.tolist() == [0.75, 0.0]


def test_float64_values_are_stored_as_the_nearest_float32(tmp_path):
    pts = _points(1)
    pts.xyz = np.array([[0.1, 1 / 3, 1e-8]])
    write_points_ply(tmp_path / "points.ply", pts)
    nearest = [struct.unpack("<f", struct.pack("<f", v))[0] for v in (0.1, 1 / 3, 1e-8)]
    assert read_points_ply(tmp_path / "points.ply").xyz[0].tolist() == nearest


def test_an_empty_point_set_is_a_header_only_file(tmp_path):
    z = np.zeros(0)
    write_points_ply(tmp_path / "points.ply", SemanticPoints(np.zeros((0, 3)), z.astype(np.uint8), z, z, np.zeros((0, 3)), z,
                                                             z.astype(np.int64), np.zeros((0, 3)), z))
    lines, body = _split((tmp_path / "points.ply").read_bytes())
    assert "element vertex 0" in lines and body == b""
    back = read_points_ply(tmp_path / "points.ply")
    assert len(back) == 0 and back.xyz.shape == (0, 3) and back.bisector.shape == (0, 3)


def test_writing_leaves_no_temporary_file_and_replaces_an_older_file(tmp_path):
    write_points_ply(tmp_path / "points.ply", _points(5))
    write_points_ply(tmp_path / "points.ply", _points(2, seed=3))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["points.ply"]
    assert np.array_equal(read_points_ply(tmp_path / "points.ply").xyz, _points(2, seed=3).xyz)


@pytest.mark.parametrize("cut", [1, 55, 60])
def test_a_truncated_file_is_an_error_naming_it_and_the_missing_bytes(tmp_path, cut):
    path = tmp_path / "points.ply"
    write_points_ply(path, _points(3))
    path.write_bytes(path.read_bytes()[:-cut])
    with pytest.raises(SemlocError) as exc:
        read_points_ply(path)
    msg = str(exc.value)
    assert str(path) in msg and "truncated or damaged" in msg and "semloc build-map" in msg
    assert f"({3 * 55 - cut} bytes of points, 3 points need {3 * 55})" in msg


def test_bytes_after_the_last_point_are_refused(tmp_path):
    path = tmp_path / "points.ply"
    write_points_ply(path, _points(2))
    path.write_bytes(path.read_bytes() + b"\0")
    with pytest.raises(SemlocError, match=r"points\.ply is truncated or damaged \(111 bytes of points, 2 points need 110\)"):
        read_points_ply(path)


def test_a_missing_file_is_an_error_naming_it(tmp_path):
    with pytest.raises(SemlocError, match=r"points\.ply is missing; rerun `semloc build-map`"):
        read_points_ply(tmp_path / "points.ply")


@pytest.mark.parametrize("raw", [b"", b"ply\nformat binary_little_endian 1.0\n", b"\xff\xfe" * 100 + b"end_header\n",
                                 b"ply\nelement vertex many\nend_header\n", b"ply\nend_header\n" + bytes(10)],
                         ids=["empty", "header-cut", "not-text", "count-not-a-number", "no-vertex-element"])
def test_a_file_without_a_readable_header_is_damaged(tmp_path, raw):
    (tmp_path / "points.ply").write_bytes(raw)
    with pytest.raises(SemlocError, match=r"points\.ply is damaged \(no readable PLY header\)"):
        read_points_ply(tmp_path / "points.ply")


def test_a_ply_with_other_properties_is_not_a_semloc_point_file(tmp_path):
    """An ordinary xyz point cloud (what a viewer saves) is refused by name, not misread."""
    path = tmp_path / "points.ply"
    path.write_bytes(_header(1, names=["x", "y", "z"]) + struct.pack("<3f", 1, 2, 3))
    with pytest.raises(SemlocError, match=r"not a semloc semantic point file \(properties \['x', 'y', 'z'\]\)"):
        read_points_ply(path)
    swapped = NAMES[:]
    swapped[0], swapped[1] = "y", "x"                   # the right names in another order
    path.write_bytes(_header(1, names=swapped) + RECORD.pack(*range(15)))
    with pytest.raises(SemlocError, match="not a semloc semantic point file"):
        read_points_ply(path)


@pytest.mark.parametrize("how", ["big-endian", "int-typed"])
def test_a_ply_with_the_right_names_but_another_encoding_is_refused(tmp_path, how):
    path = tmp_path / "points.ply"
    if how == "big-endian":
        path.write_bytes(_header(1, fmt="binary_big_endian") + struct.pack(">3fB6fH4f", 1, 2, 3, 4, *[1.0] * 6, 5, *[1.0] * 4))
    else:
        path.write_bytes(_header(1, types={"x": "int", "y": "int", "z": "int"}) + struct.pack("<3iB6fH4f", 1, 2, 3, 4, *[1.0] * 6, 5,
                                                                                              *[1.0] * 4))
    with pytest.raises(SemlocError):
        read_points_ply(path)
