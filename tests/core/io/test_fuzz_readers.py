"""Fuzzed input (hypothesis) for every reader of outside files: COLMAP text and binary models and dense
arrays, NVM, kapture, queries_with_intrinsics.txt, queries_gt.txt, conditions.txt, Dataset.open and the
Aachen / RobotCar Seasons / Extended CMU Seasons layouts.

Each reader starts from a small valid file written here, which is then truncated at any byte, has bytes
replaced, inserted or deleted, has a token replaced (by NaN, inf, a negative, zero, a huge or a
non-numeric value), deleted or repeated, or has a line deleted or repeated; the COLMAP binary files also
get one field (at its offset in the sample) overwritten with NaN, inf, a negative, zero or a huge value.
The property: the reader returns a valid result or raises DatasetError whose message names the file and,
for line-based text formats, `file:line` (binary formats name the byte offset). Any other exception, and
a result that is not valid, fails the test.

Valid camera (the rule Camera enforces at load): every parameter finite, focal lengths > 0, width and
height >= 1, principal point at most half an image outside the image (x in [-W/2, 3W/2], y in [-H/2, 3H/2]).
Valid pose: unit quaternion and finite translation. Valid model: every image names one of its cameras,
2D and 3D points are finite, ids and track entries are in range.
"""
from __future__ import annotations

import re
import struct
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from semloc.core.errors import DatasetError
from semloc.core.io import colmap_model, dataset, importers, nvm
from semloc.core.io.colmap_model import ColmapImage, ColmapModel
from semloc.core.io.dataset import Dataset
from semloc.core.types import Camera, ImageRecord, Pose

# deterministic (CI), no per-example deadline (2 slow cores); the numbers keep the file under ~40 s there
FUZZ = settings(max_examples=150, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
FUZZ_LAYOUT = settings(FUZZ, max_examples=60)
# bad input may overflow on its way to being refused (a 1e308 quaternion); those warnings are not faults
pytestmark = pytest.mark.filterwarnings("ignore::RuntimeWarning")

EVIL_TOKENS = [b"nan", b"NaN", b"inf", b"-inf", b"-1", b"0", b"-0.0", b"-250.5", b"1e308", b"1e309", b"-1e309",
               b"99999999999999999999", b"18446744073709551616", b"1.5", b"abc", b"", b"0x10", b"\xc3\xa9", b"#", b","]
EVIL_FIELDS = {"d": [float("nan"), float("inf"), -float("inf"), -1.0, 0.0, -0.0, 1e308, 5e-324, 1e6],
               "i": [0, -1, -2**31, 2**31 - 1, 7], "Q": [0, 1, 2**63, 2**64 - 1, 1000],
               "q": [-1, -2, 0, 2**63 - 1], "B": [0, 255]}
SPECIAL_BYTES = [b"\x00", b"\xff", b"\n", b" ", b"-", b"9", b"\x80"]
NUMBER = re.compile(rb"^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")


# -- mutations ------------------------------------------------------------------------------------------
@st.composite
def mutated(draw, data: bytes, fields: list[tuple[int, str]] | None = None, kinds: tuple[str, ...] | None = None) -> bytes:
    """`data` truncated, with random byte edits, token or line edits, or (binary: `fields` as (offset,
    struct format)) a field overwritten with an extreme value; `kinds` restricts the mutations."""
    kinds = kinds or ("truncate", "bytes") + (("field",) * 2 if fields else ("number", "number", "token", "line"))
    kind = draw(st.sampled_from(kinds))
    if kind == "truncate":
        return data[: draw(st.integers(0, max(len(data) - 1, 0)))]
    if kind == "bytes":
        b = bytearray(data)
        for _ in range(draw(st.integers(1, 3))):
            pos = draw(st.integers(0, len(b)))
            val = draw(st.sampled_from(SPECIAL_BYTES) | st.binary(min_size=1, max_size=3))
            op = draw(st.sampled_from("rid"))
            if op == "r":
                b[pos: pos + len(val)] = val
            elif op == "i":
                b[pos:pos] = val
            else:
                del b[pos: pos + len(val)]
        return bytes(b)
    if kind == "field":
        off, fmt = draw(st.sampled_from(fields))
        value = struct.pack("<" + fmt, draw(st.sampled_from(EVIL_FIELDS[fmt])))
        return data[:off] + value + data[off + len(value):]
    if kind == "line":
        lines = data.split(b"\n")
        k = draw(st.integers(0, len(lines) - 1))
        lines[k:k + 1] = draw(st.sampled_from([[], [lines[k], lines[k]], [lines[k] + b" " + lines[k]]]))
        return b"\n".join(lines)
    parts = re.split(rb"([\s,]+)", data)   # tokens at even indices
    tokens = [i for i in range(0, len(parts), 2) if parts[i] and (kind == "token" or NUMBER.match(parts[i]))]
    if not tokens:
        return data
    i = draw(st.sampled_from(tokens))
    parts[i] = draw(st.sampled_from(EVIL_TOKENS + ([] if kind == "number" else [parts[i] + b" " + parts[i]])))
    return b"".join(parts)


def expect(call, paths, line: bool = True):
    """call()'s result, or None when it raised a DatasetError naming one of `paths` (`path:line` if
    `line`); any other exception propagates and fails the test."""
    try:
        return call()
    except DatasetError as exc:
        msg = str(exc)
        named = [p for p in map(str, paths) if p in msg]
        assert named, f"the error names none of {list(map(str, paths))}: {msg}"
        if line:
            assert any(re.search(re.escape(p) + r":\d+", msg) for p in named), f"the error names no line: {msg}"
        return None


# -- what a valid result is -----------------------------------------------------------------------------
def check_camera(c: Camera) -> None:
    assert isinstance(c, Camera) and c.width >= 1 and c.height >= 1
    assert np.all(np.isfinite(c.params)) and c.focal_lengths.min() > 0
    (cx, cy) = c.principal_point
    assert -0.5 * c.width <= cx <= 1.5 * c.width and -0.5 * c.height <= cy <= 1.5 * c.height


def check_pose(p: Pose) -> None:
    assert np.all(np.isfinite(p.tvec)) and abs(np.linalg.norm(p.qvec) - 1) < 1e-9


def check_model(m: ColmapModel) -> None:
    for c in m.cameras.values():
        check_camera(c)
    for im in m.images.values():
        assert im.camera_id in m.cameras and im.name
        check_pose(im.cam_from_world)
        assert im.points2d.shape == (len(im.point3d_ids), 2) and np.all(np.isfinite(im.points2d))
        assert im.point3d_ids.dtype == np.int64 and np.all(im.point3d_ids >= -1)
    n = len(m.point_ids)
    assert m.xyz.shape == (n, 3) and np.all(np.isfinite(m.xyz)) and m.rgb.shape == (n, 3) and m.rgb.dtype == np.uint8
    assert len(m.error) == len(m.tracks) == n and len(set(m.point_ids.tolist())) == n
    assert all(t.shape[1:] == (2,) and t.dtype == np.int64 and np.all(t >= 0) for t in m.tracks)


def check_nvm(models: list[nvm.NvmModel]) -> None:
    assert models
    for m in models:
        for c in m.cameras:
            assert np.isfinite(c.focal) and c.focal > 0 and np.isfinite(c.radial) and c.name
            check_pose(c.cam_from_world)
        assert m.xyz.shape == (len(m.tracks), 3) and np.all(np.isfinite(m.xyz)) and m.rgb.dtype == np.uint8
        for t, uv in zip(m.tracks, m.measurements):
            assert t.shape == uv.shape and np.all((t[:, 0] >= 0) & (t[:, 0] < len(m.cameras))) and np.all(t[:, 1] >= 0)
            assert np.all(np.isfinite(uv))


def check_records(records: list[ImageRecord]) -> None:
    for r in records:
        assert r.name
        check_camera(r.camera)


def check_dataset(ds: Dataset) -> None:
    check_model(ds.model)
    check_records(ds.database + ds.queries)
    for r in ds.database:
        check_pose(r.cam_from_world)


# -- samples --------------------------------------------------------------------------------------------
def sample_model() -> ColmapModel:
    cams = {1: Camera("PINHOLE", 64, 48, [50, 51, 32, 24]), 2: Camera("SIMPLE_RADIAL", 40, 30, [30, 20, 15, 0.01])}
    images = {1: ColmapImage("db/a.jpg", 1, Pose(np.array([0.9, 0.1, 0, 0.1]), np.array([1.0, 2, 3])),
                             np.array([[1.5, 2.5], [10, 20], [30.25, 40]]), np.array([1, -1, 2])),
              2: ColmapImage("db/b.jpg", 2, Pose.identity(), np.array([[5.0, 6.0]]), np.array([2]))}
    m = ColmapModel(cams, images)
    m.point_ids, m.xyz = np.array([1, 2]), np.array([[0.5, 1.5, 2.5], [-1, 2, 3]])
    m.rgb, m.error = np.array([[10, 20, 30], [255, 0, 7]], np.uint8), np.array([0.5, 1.25])
    m.tracks = [np.array([[1, 0]]), np.array([[1, 2], [2, 0]])]
    return m


def binary_fields(folder: Path) -> dict[str, list[tuple[int, str]]]:
    """(offset, struct format) of every field of the binary sample's files, for field mutations."""
    out = {}
    for name in ("cameras.bin", "images.bin", "points3D.bin"):
        data, pos, fields = (folder / name).read_bytes(), 0, []

        def take(fmt):
            nonlocal pos
            vals = struct.unpack_from("<" + fmt, data, pos)
            for f in fmt:
                fields.append((pos, f))
                pos += struct.calcsize("<" + f)
            return vals

        (count,) = take("Q")
        for _ in range(count):
            if name == "cameras.bin":
                _, mid, _, _ = take("iiQQ")
                take("d" * colmap_model.MODEL_IDS[mid][1])
            elif name == "images.bin":
                take("i" + "d" * 7 + "i")
                pos = data.index(b"\x00", pos) + 1
                (n,) = take("Q")
                for _ in range(n):
                    take("ddq")
            else:
                *_, n = take("QdddBBBdQ")
                take("ii" * n)
        out[name] = fields
    return out


NVM_TEXT = """NVM_V3

2
./db/a.jpg 50.5 1 0 0 0 1 2 3 0.01 0
db/b.jpg 60 0.9 0.1 0 0 -1 0 2 -0.02 0

2
0.5 1.5 2.5 10 20 30 2 0 0 10.5 11.5 1 3 12 13
-1 2 3 255 0 7 1 1 1 5 6

0
"""

KAPTURE = {
    "sensors.txt": "# kapture format: 1.1\n# sensor_device_id, name, sensor_type, [sensor_params]+\n"
                   "cam0, , camera, SIMPLE_RADIAL, 64, 48, 50.5, 32, 24, -0.01\n"
                   "cam1, left, camera, PINHOLE, 40, 30, 30, 31, 20, 15\n"
                   "gps0, , gnss, EPSG:4326\n",
    "rigs.txt": "# rig_device_id, sensor_device_id, qw, qx, qy, qz, tx, ty, tz\nrig0, cam1, 1, 0, 0, 0, 0.1, 0, 0\n",
    "trajectories.txt": "# timestamp, device_id, qw, qx, qy, qz, tx, ty, tz\n0, cam0, 0.9, 0.1, 0, 0.1, 1, 2, 3\n"
                        "1, rig0, 1, 0, 0, 0, 4, 5, 6\n",
    "records_camera.txt": "# timestamp, device_id, image_path\n0, cam0, a.jpg\n1, cam1, b.jpg\n2, cam0, c.jpg\n",
}

QUERIES_TEXT = "query/night/q.jpg SIMPLE_RADIAL 64 48 50.5 32 24 -0.01\nquery/day/r.jpg PINHOLE 40 30 30 31 20 15\n"
POSES_TEXT = "query/night/q.jpg 0.9 0.1 0 0.1 1 2 3\nquery/day/r.jpg 1 0 0 0 -1.5 0 2e1\n"
CONDITIONS_TEXT = "query/night/q.jpg night\nquery/day/r.jpg day\n"


def write(root: Path, files: dict[str, bytes | str]) -> None:
    for name, content in files.items():
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_bytes(content.encode() if isinstance(content, str) else content)


def text_files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


@pytest.fixture(scope="module")
def colmap_samples(tmp_path_factory) -> tuple[dict[str, bytes], dict[str, bytes], dict[str, list]]:
    """(text files, binary files, binary field offsets) of the sample model."""
    root = tmp_path_factory.mktemp("colmap")
    colmap_model.write_text(sample_model(), root / "txt")
    colmap_model.write_binary(sample_model(), root / "bin")
    return text_files(root / "txt"), text_files(root / "bin"), binary_fields(root / "bin")


# -- the samples are valid --------------------------------------------------------------------------------
def test_unmutated_samples_read_back(colmap_samples, tmp_path):
    txt, bn, _ = colmap_samples
    write(tmp_path / "txt", txt)
    write(tmp_path / "bin", bn)
    for folder in ("txt", "bin"):
        m = colmap_model.read_model(tmp_path / folder)
        check_model(m)
        assert len(m.cameras) == 2 and len(m.images) == 2 and len(m.point_ids) == 2
    write(tmp_path, {"a.nvm": NVM_TEXT, "q.txt": QUERIES_TEXT, "gt.txt": POSES_TEXT, "c.txt": CONDITIONS_TEXT})
    (m,) = nvm.read_nvm(tmp_path / "a.nvm")
    assert [c.name for c in m.cameras] == ["db/a.jpg", "db/b.jpg"] and len(m.xyz) == 2
    assert len(dataset.read_queries(tmp_path / "q.txt")) == 2 and len(dataset.read_poses(tmp_path / "gt.txt")) == 2
    assert dataset.read_conditions(tmp_path / "c.txt") == {"query/night/q.jpg": "night", "query/day/r.jpg": "day"}
    write(tmp_path / "k" / "sensors", KAPTURE)
    recs = importers.read_kapture(tmp_path / "k")
    assert [r.cam_from_world is None for r in recs] == [False, False, True]


# -- COLMAP ---------------------------------------------------------------------------------------------
@FUZZ
@given(data=st.data())
def test_fuzzed_colmap_text_model(colmap_samples, data):
    txt, _, _ = colmap_samples
    name = data.draw(st.sampled_from(sorted(txt)))
    with tempfile.TemporaryDirectory() as d:
        root = Path(d)
        write(root, {**txt, name: data.draw(mutated(txt[name]))})
        m = expect(lambda: colmap_model.read_model(root), [root / n for n in txt])
        if m is not None:
            check_model(m)


@FUZZ
@given(data=st.data())
def test_fuzzed_colmap_binary_model(colmap_samples, data):
    _, bn, fields = colmap_samples
    name = data.draw(st.sampled_from(sorted(bn)))
    with tempfile.TemporaryDirectory() as d:
        root = Path(d)
        write(root, {**bn, name: data.draw(mutated(bn[name], fields[name] if data.draw(st.booleans()) else None))})
        m = expect(lambda: colmap_model.read_binary(root), [root / n for n in bn], line=False)
        if m is not None:
            check_model(m)


@FUZZ
@given(data=st.data())
def test_fuzzed_colmap_dense_array(data):
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "a.bin"
        colmap_model.write_array(path, np.arange(24, dtype=np.float32).reshape(3, 4, 2))
        path.write_bytes(data.draw(mutated(path.read_bytes())))
        arr = expect(lambda: colmap_model.read_array(path), [path], line=False)
        if arr is not None:
            assert arr.dtype == np.float32 and arr.ndim in (2, 3) and min(arr.shape) >= 1


# -- NVM, kapture and the benchmark layout's text files --------------------------------------------------------
@FUZZ
@given(text=mutated(NVM_TEXT.encode()))
def test_fuzzed_nvm(text):
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "model.nvm"
        path.write_bytes(text)
        models = expect(lambda: nvm.read_nvm(path), [path])
        if models is not None:
            check_nvm(models)


@FUZZ
@given(data=st.data())
def test_fuzzed_kapture(data):
    name = data.draw(st.sampled_from(sorted(KAPTURE)))
    with tempfile.TemporaryDirectory() as d:
        root = Path(d)
        write(root / "sensors", {**KAPTURE, name: data.draw(mutated(KAPTURE[name].encode()))})
        recs = expect(lambda: importers.read_kapture(root), [root / "sensors" / n for n in KAPTURE])
        for r in recs or []:
            check_camera(r.camera)
            assert r.name and (r.cam_from_world is None or check_pose(r.cam_from_world) is None)


@pytest.mark.parametrize("reader,text,check", [
    (dataset.read_queries, QUERIES_TEXT, check_records),
    (dataset.read_poses, POSES_TEXT, lambda poses: [check_pose(p) for p in poses.values()]),
    (dataset.read_conditions, CONDITIONS_TEXT, lambda c: all(isinstance(v, str) and v for v in c.values())),
    (importers._cmu_poses, POSES_TEXT.replace("query/", "") + "img_2_c0_1us.jpg\n",
     lambda poses: [check_pose(p) for p in poses.values() if p is not None]),
], ids=["queries_with_intrinsics", "queries_gt", "conditions", "cmu_poses"])
@FUZZ
@given(data=st.data())
def test_fuzzed_line_files(reader, text, check, data):
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "list.txt"
        path.write_bytes(data.draw(mutated(text.encode())))
        out = expect(lambda: reader(path), [path])
        if out is not None:
            check(out)


@FUZZ
@given(text=mutated(b"fx 400.000000\nfy 401.5\ncx 502.5\ncy 490.3\n"))
def test_fuzzed_robotcar_intrinsics(text):
    """A key missing or a camera refused is a fault of the whole file: the error names it, without a line."""
    with tempfile.TemporaryDirectory() as d:
        root = Path(d)
        good = b"fx 400\nfy 400\ncx 500\ncy 500\n"
        write(root / "intrinsics", {"left_intrinsics.txt": text, "right_intrinsics.txt": good, "rear_intrinsics.txt": good})
        left = root / "intrinsics" / "left_intrinsics.txt"
        cams = expect(lambda: importers._robotcar_intrinsics(root), [left], line=False)
        for c in (cams or {}).values():
            check_camera(c)


@FUZZ
@given(text=st.text(max_size=40) | st.sampled_from(["PINHOLE 640 480 500 500 320 240"]).flatmap(
    lambda s: mutated(s.encode()).map(lambda b: b.decode("utf-8", "replace"))))
def test_fuzzed_parse_camera(text):
    try:
        cam = importers.parse_camera(text)
    except DatasetError as exc:
        assert "camera " in str(exc) and "e.g. 'PINHOLE" in str(exc)
        return
    check_camera(cam)


# -- Dataset.open and the benchmark layouts --------------------------------------------------------------
def dataset_files(colmap_txt: dict[str, bytes]) -> dict[str, bytes | str]:
    files: dict[str, bytes | str] = {f"sparse/{n}": b for n, b in colmap_txt.items()}
    files.update({dataset.QUERIES: QUERIES_TEXT, dataset.CONDITIONS: CONDITIONS_TEXT})
    files.update({f"images/{n}": b"" for n in ("db/a.jpg", "db/b.jpg", "query/night/q.jpg", "query/day/r.jpg")})
    return files


@FUZZ_LAYOUT
@given(data=st.data())
def test_fuzzed_dataset_open(colmap_samples, data):
    files = dataset_files(colmap_samples[0])
    name = data.draw(st.sampled_from([n for n in files if not n.startswith("images/")]))
    with tempfile.TemporaryDirectory() as d:
        root = Path(d)
        text = files[name].encode() if isinstance(files[name], str) else files[name]
        write(root, {**files, name: data.draw(mutated(text))})
        ds = expect(lambda: Dataset.open(root), [root], line=False)
        if ds is not None:
            check_dataset(ds)


AACHEN = {
    "3D-models/aachen_cvpr2018_db.nvm": NVM_TEXT,
    "3D-models/database_intrinsics.txt": "db/a.jpg SIMPLE_RADIAL 64 48 50.5 32 24 -0.01\n"
                                         "db/b.jpg SIMPLE_RADIAL 40 30 60 20 15 0.02\n",
    "queries/night_time_queries_with_intrinsics.txt": "query/night/q.jpg SIMPLE_RADIAL 64 48 50.5 32 24 -0.01\n",
    "queries/day_time_queries_with_intrinsics.txt": "query/day/r.jpg PINHOLE 40 30 30 31 20 15\n",
    **{f"images_upright/{n}": "" for n in ("db/a.jpg", "db/b.jpg", "query/night/q.jpg", "query/day/r.jpg")},
}
ROBOTCAR = {
    "3D-models/all-merged/all.nvm": NVM_TEXT.replace("./db/a.jpg", "./overcast-reference/left/1.png")
                                             .replace("db/b.jpg", "overcast-reference/rear/2.jpg"),
    **{f"intrinsics/{s}_intrinsics.txt": "fx 400\nfy 401\ncx 500.5\ncy 490\n" for s in importers.ROBOTCAR_CAMERAS},
    **{f"images/{n}": "" for n in ("overcast-reference/left/1.jpg", "overcast-reference/rear/2.jpg", "night/right/5.jpg")},
}
CMU = {
    "intrinsics.txt": "# id model w h fx fy cx cy k1 k2 p1 p2\n"
                      "c0 OPENCV 1024 768 868.9 866.0 525.9 420.0 -0.399 0.188 0.000153 0.000571\n"
                      "c1 OPENCV 1024 768 873.3 876.4 529.3 397.2 -0.397 0.181 0.000176 -0.000579\n",
    "slice2/ground-truth-database-images-slice2.txt":
        "img_00122_c0_1303398475046031us.jpg 0.63 0.56 0.37 -0.35 -85.3 55.2 -2.9\n",
    "slice2/test-images-slice2.txt": "img_01234_c1_1287503834101237us.jpg\nimg_01235_c0_1287503834101300us.jpg\n",
    "slice2/camera-poses/slice2_query.txt": "img_01234_c1_1287503834101237us.jpg 1 0 0 0 1.0 2.0 3.0\n",
    "slice2/database/img_00122_c0_1303398475046031us.jpg": "",
    "slice2/query/img_01234_c1_1287503834101237us.jpg": "",
    "slice2/query/img_01235_c0_1287503834101300us.jpg": "",
}
LAYOUTS = {
    "aachen": (AACHEN, lambda root, out: importers.import_aachen(root, out, "1.0")),
    "robotcar": (ROBOTCAR, importers.import_robotcar),
    "cmu": (CMU, lambda root, out: importers.import_cmu(root, 2, out)),
}


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_unmutated_layouts_import(layout, tmp_path):
    files, run = LAYOUTS[layout]
    write(tmp_path / "in", files)
    ds = Dataset.open(run(tmp_path / "in", tmp_path / "out"))
    check_dataset(ds)
    assert len(ds.database) >= 1 and len(ds.queries) >= 1


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
@FUZZ_LAYOUT
@given(data=st.data())
def test_fuzzed_layouts(layout, data):
    """An import either writes a dataset that opens and is valid, or names what in its input is wrong."""
    files, run = LAYOUTS[layout]
    name = data.draw(st.sampled_from([n for n, text in files.items() if text]))
    with tempfile.TemporaryDirectory() as d:
        root = Path(d) / "in"
        write(root, {**files, name: data.draw(mutated(files[name].encode()))})
        out = expect(lambda: run(root, Path(d) / "out"), [root], line=False)
        if out is not None:
            check_dataset(Dataset.open(out))


# -- cameras that are NaN, negative or inconsistent with the image size are refused at load ------------------
BAD_CAMERAS = {   # PINHOLE 64x48 fx fy cx cy with one thing wrong, and what the error says
    "nan focal": ("64 48 nan 50 32 24", "focal lengths must be > 0"),
    "negative focal": ("64 48 -50 50 32 24", "focal lengths must be > 0"),
    "zero focal": ("64 48 50 0 32 24", "focal lengths must be > 0"),
    "inf principal point": ("64 48 50 50 inf 24", "every parameter finite"),
    "zero width": ("0 48 50 50 32 24", "size must be positive"),
    "negative height": ("64 -48 50 50 32 24", "size must be positive"),
    "principal point outside": ("64 48 50 50 320 24", "principal point"),
    "principal point above the image": ("64 48 50 50 32 -30", "principal point"),
}


@pytest.mark.parametrize("bad", sorted(BAD_CAMERAS))
def test_bad_cameras_are_refused_at_load(bad, tmp_path):
    spec, says = BAD_CAMERAS[bad]
    w, h, *params = spec.split()
    write(tmp_path / "txt", {"cameras.txt": f"# comment\n7 PINHOLE {spec}\n", "images.txt": ""})
    with pytest.raises(DatasetError, match=rf"cameras.txt:2: camera 7: .*{says}"):
        colmap_model.read_model(tmp_path / "txt")
    head = struct.pack("<QiiQQ", 1, 7, 1, max(int(w), 0), max(int(h), 0)) + struct.pack("<4d", *map(float, params))
    write(tmp_path / "bin", {"cameras.bin": head, "images.bin": struct.pack("<Q", 0)})
    if int(w) > 0 and int(h) > 0:
        with pytest.raises(DatasetError, match=rf"cameras.bin, byte 8 .*camera 7: .*{says}"):
            colmap_model.read_model(tmp_path / "bin")
    write(tmp_path, {"q.txt": f"ok.jpg PINHOLE 64 48 50 50 32 24\nq.jpg PINHOLE {spec}\n"})
    with pytest.raises(DatasetError, match=rf"q.txt:2: query 'q.jpg': .*{says}"):
        dataset.read_queries(tmp_path / "q.txt")
    write(tmp_path / "k" / "sensors", {**KAPTURE, "sensors.txt": f"cam0, , camera, PINHOLE, {spec.replace(' ', ', ')}\n"})
    with pytest.raises(DatasetError, match=rf"sensors.txt:1: camera 'cam0': .*{says}"):
        importers.read_kapture(tmp_path / "k")


def test_nvm_and_robotcar_cameras_are_checked(tmp_path):
    for focal in ("nan", "-3", "0"):
        write(tmp_path, {"a.nvm": NVM_TEXT.replace("60 0.9", f"{focal} 0.9")})
        with pytest.raises(DatasetError, match=r"a.nvm:5: malformed NVM: camera 'db/b.jpg': focal length"):
            nvm.read_nvm(tmp_path / "a.nvm")
    good = "fx 400\nfy 400\ncx 500\ncy 500\n"
    write(tmp_path / "intrinsics", {f"{s}_intrinsics.txt": good for s in importers.ROBOTCAR_CAMERAS})
    (tmp_path / "intrinsics" / "rear_intrinsics.txt").write_text("fx 400\nfy 400\ncx 5000\ncy 500\n")
    with pytest.raises(DatasetError, match=r"rear_intrinsics.txt: the rear camera: .*principal point"):
        importers._robotcar_intrinsics(tmp_path)
    (tmp_path / "intrinsics" / "rear_intrinsics.txt").write_text("fx 400\nfy x\n")
    with pytest.raises(DatasetError, match=r"rear_intrinsics.txt:2: could not convert"):
        importers._robotcar_intrinsics(tmp_path)
