"""Presets, camera trajectories and the writer of a synthetic world in the benchmark layout."""
from __future__ import annotations

import dataclasses
import json
import logging
import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from semloc.core.errors import SemlocError
from semloc.core.geometry import look_at
from semloc.core.io import colmap_model, dataset
from semloc.core.synth.render import CONDITIONS, Condition, Renderer
from semloc.core.synth.scene import Scene, Street, build_scene, dynamic_objects
from semloc.core.types import Camera, ImageRecord, Pose

logger = logging.getLogger(__name__)

FORMAT_VERSION = 3   # 2: supersampled colour (Preset.supersample), db_yaw; 3: the calibrated night (Preset.night)
QUERY_CONDITIONS = ("day", "dusk", "night", "snow", "fog")
SESSIONS = ("db", *QUERY_CONDITIONS)   # their order seeds each session's dynamic objects: append, never reorder


@dataclass(frozen=True)
class Preset:
    """A world's size. Streets are ((ax, ay), (bx, by), oneway stretch or None)."""

    streets: tuple
    width: int
    height: int
    db_spacing: float
    queries: dict = field(default_factory=dict)   # condition -> number of queries
    reverse: dict = field(default_factory=dict)   # condition -> how many of them face against the database
    db_height: float = 1.7
    lane: float = 1.8
    supersample: int = 1          # rays per pixel side: the colour integrates over the pixel (render.py)
    db_yaw: tuple = (0.0,)        # degrees towards the kerb, cycled along each street's database shots
    night: str = "night"          # the condition the night session is rendered under (night_v1: worlds before 3)


PRESETS: dict[str, Preset] = {
    "tiny": Preset(
        streets=(((0.0, 0.0), (60.0, 0.0), (29.0, 60.0)),),
        width=320, height=240, db_spacing=4.0,
        queries={"day": 4, "dusk": 2, "night": 3, "snow": 1, "fog": 2}, reverse={"dusk": 1}, supersample=2,
    ),
    "default": Preset(
        streets=(((-64.0, 0.0), (64.0, 0.0), None), ((0.0, -64.0), (0.0, 64.0), (70.0, 128.0))),
        width=640, height=480, db_spacing=3.5,
        queries={c: 12 for c in QUERY_CONDITIONS}, reverse={c: 1 for c in QUERY_CONDITIONS}, supersample=2,
    ),
    # A street grid of 4 x 4 blocks of 256 m (ten 1 km streets, one with a one-way stretch): about 5,800
    # database images, the default's queries. For scaling studies (docs/scaling.md); rendering it takes hours.
    "large": Preset(
        streets=tuple(((-512.0, y), (512.0, y), None) for y in (-512.0, -256.0, 0.0, 256.0, 512.0))
        + tuple(((x, -512.0), (x, 512.0), (70.0, 128.0) if x == 0.0 else None) for x in (-512.0, -256.0, 0.0, 256.0, 512.0)),
        width=640, height=480, db_spacing=3.5,
        queries={c: 12 for c in QUERY_CONDITIONS}, reverse={c: 1 for c in QUERY_CONDITIONS}, supersample=2,
    ),
}
# The default streets with more labelled night images: training data for the shipped segmenter
# (rendered with another seed than the demo world, so the demo's images stay held out).
PRESETS["segtrain"] = dataclasses.replace(
    PRESETS["default"], queries={"day": 20, "dusk": 6, "night": 45, "snow": 6, "fog": 6}, reverse={})


@dataclass(frozen=True)
class Shot:
    name: str
    pose: Pose
    street: int
    s: float
    direction: int          # +1 along the street, -1 against
    condition: str
    reverse: bool = False


def db_camera(p: Preset) -> Camera:
    f = 0.78 * p.width
    return Camera("PINHOLE", p.width, p.height, [f, f, p.width / 2, p.height / 2])


def query_camera(p: Preset) -> Camera:
    return Camera("SIMPLE_PINHOLE", p.width, p.height, [0.85 * p.width, p.width / 2, p.height / 2])


def camera_pose(center: np.ndarray, yaw: float, pitch: float = 0.0, roll: float = 0.0) -> Pose:
    forward = np.array([np.cos(yaw) * np.cos(pitch), np.sin(yaw) * np.cos(pitch), np.sin(pitch)])
    R = look_at(center, center + forward)
    c, s = np.cos(roll), np.sin(roll)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ R
    return Pose.from_Rt(R, -R @ center)


def _oneway(street: Street, s: float) -> bool:
    return street.oneway is not None and street.oneway[0] <= s <= street.oneway[1]


def database_shots(streets: list[Street], p: Preset) -> list[Shot]:
    """Regular spacing along every street, both directions (one only on a street's one-way stretch).
    The i-th shot of a street and direction turns `p.db_yaw[i % len]` degrees towards its kerb."""
    shots = []
    for k, st in enumerate(streets):
        heading = np.arctan2(st.direction[1], st.direction[0])
        for i, s in enumerate(np.arange(6.0, st.length - 5.9, p.db_spacing)):
            for direction in (1, -1):
                if direction < 0 and _oneway(st, s):
                    continue
                center = np.r_[st.point(s, -direction * p.lane), p.db_height]
                # the kerb is on the camera's side of the centreline: -direction * normal, i.e. to the right
                yaw = heading + (0 if direction > 0 else np.pi) - np.radians(p.db_yaw[i % len(p.db_yaw)])
                pose = camera_pose(center, yaw, np.radians(-3.0))
                shots.append(Shot(f"db/{len(shots):04d}.jpg", pose, k, float(s), direction, "db"))
    return shots


def query_shots(streets: list[Street], p: Preset, rng: np.random.Generator) -> list[Shot]:
    """Offset from the database: lateral and height shifts, yaw up to 30 degrees, small pitch and roll.
    `reverse` queries face against every database image nearby (on a one-way stretch)."""
    shots = []
    oneway = [(k, st) for k, st in enumerate(streets) if st.oneway is not None]
    for cond in QUERY_CONDITIONS:
        n, n_rev = p.queries.get(cond, 0), p.reverse.get(cond, 0)
        for i in range(n):
            reverse = i >= n - n_rev and bool(oneway)
            if reverse:
                k, st = oneway[int(rng.integers(len(oneway)))]
                # 15 m inside the stretch: no database image facing the query's way within 15 m
                hi = st.length - 8.0 if st.oneway[1] >= st.length - 6.0 else st.oneway[1] - 15.0
                s = float(rng.uniform(st.oneway[0] + 15.0, hi))
                direction = -1
            else:
                k = int(rng.integers(len(streets)))
                st = streets[k]
                s = float(rng.uniform(8.0, st.length - 8.0))
                direction = 1 if _oneway(st, s) else int(rng.choice([-1, 1]))
            heading = np.arctan2(st.direction[1], st.direction[0]) + (0 if direction > 0 else np.pi)
            lateral = -direction * p.lane + float(rng.uniform(-1.2, 1.2))
            center = np.r_[st.point(s, lateral), p.db_height + float(rng.uniform(-0.3, 0.3))]
            yaw = heading + np.radians(float(rng.uniform(-30, 30)))
            pose = camera_pose(center, yaw, np.radians(float(rng.uniform(-6, 3))), np.radians(float(rng.uniform(-3, 3))))
            shots.append(Shot(f"query/{cond}/{i:04d}.jpg", pose, k, s, direction, cond, reverse))
    return shots


def nearest_db(query: Shot, db: list[Shot]) -> str:
    """The database image closest in position among those facing within 60 degrees of the query."""
    zq = query.pose.R[2]
    best, best_d = "", np.inf
    for d in db:
        if d.pose.R[2] @ zq < 0.5:
            continue
        dist = np.linalg.norm(d.pose.center - query.pose.center)
        if dist < best_d:
            best, best_d = d.name, dist
    return best


@dataclass
class World:
    """A generated (not yet written) world: scene, shots, and per-session renderers on demand."""

    preset: Preset
    seed: int
    scene: Scene
    db: list[Shot]
    queries: list[Shot]

    def condition(self, session: str) -> Condition:
        """The illumination, weather and sensor a session (`db` or a query condition) is rendered under."""
        return CONDITIONS[self.preset.night if session == "night" else session]

    def renderer(self, session: str, also_avoid: np.ndarray | None = None) -> Renderer:
        """`db` or a query condition: that session's trees and dynamic objects (kept away from the
        session's cameras and from `also_avoid` (N, 3) centres)."""
        cond = self.condition(session)
        shots = self.db if session == "db" else [q for q in self.queries if q.condition == session]
        rng = np.random.default_rng([self.seed, 7, SESSIONS.index(session)])
        centers = np.array([s.pose.center for s in shots]).reshape(-1, 3)
        if also_avoid is not None:
            centers = np.concatenate([centers, np.asarray(also_avoid, float).reshape(-1, 3)])
        density = 0.6 if session == "night" else 1.0
        return Renderer(self.scene, cond.trees, dynamic_objects(self.scene, rng, centers, density))


def make_world(preset: str, seed: int, night: str | None = None) -> World:
    """The world of a preset and seed; `night` renders its night session under another condition (night_v1:
    the night of worlds before FORMAT_VERSION 3)."""
    if preset not in PRESETS:
        raise SemlocError(f"unknown synthetic preset {preset!r}; presets are {sorted(PRESETS)}")
    p = PRESETS[preset]
    if night is not None:
        if not night.startswith("night") or night not in CONDITIONS:
            raise SemlocError(f"unknown night condition {night!r}; nights are "
                              f"{sorted(c for c in CONDITIONS if c.startswith('night'))}")
        p = dataclasses.replace(p, night=night)
    rng = np.random.default_rng([seed, 1])
    streets = [Street(np.array(a, float), np.array(b, float), oneway=ow) for a, b, ow in p.streets]
    scene = build_scene(streets, rng)
    db = database_shots(streets, p)
    queries = query_shots(streets, p, np.random.default_rng([seed, 2]))
    return World(p, seed, scene, db, queries)


def write_world(preset: str, seed: int, out: str | Path, overwrite: bool = False, progress: bool = True,
                night: str | None = None) -> Path:
    """Generate a world and write it in the benchmark layout to `out` (written to a temporary folder
    first, then renamed, so an interrupted run leaves no half-written dataset)."""
    out = Path(out)
    if out.exists() and any(out.iterdir()) and not overwrite:
        raise SemlocError(f"{out} exists and is not empty; choose another out= or pass overwrite=true")
    t0 = time.time()
    world = make_world(preset, seed, night)
    p = world.preset
    tmp = out.with_name(f".{out.name}.tmp-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    dbcam, qcam = db_camera(p), query_camera(p)
    total = len(world.db) + len(world.queries)
    bar = tqdm(total=total, desc=f"synth {preset}", unit="img", disable=not progress)
    for session in ("db", *QUERY_CONDITIONS):
        shots = world.db if session == "db" else [q for q in world.queries if q.condition == session]
        if not shots:
            continue
        renderer = world.renderer(session)
        cond = world.condition(session)
        cam = dbcam if session == "db" else qcam
        for shot in shots:
            rgb, depth, labels = renderer.render(cam, shot.pose, cond, seed=_image_seed(seed, shot.name),
                                                 supersample=p.supersample)
            dataset.write_image(tmp / "images" / shot.name, rgb, cond.jpeg_quality)
            dataset.write_labels(dataset.per_image_path(tmp, "semantics", shot.name, ".png"), labels)
            if session == "db":
                dataset.write_depth(dataset.per_image_path(tmp, "depth", shot.name, ".npy"), depth)
            bar.update()
    bar.close()
    model = colmap_model.ColmapModel(
        {1: dbcam}, {i + 1: colmap_model.ColmapImage(s.name, 1, s.pose) for i, s in enumerate(world.db)}
    )
    sfm_points(model, tmp)
    colmap_model.write_text(model, tmp / "sparse")
    dataset.write_queries(tmp / dataset.QUERIES, [ImageRecord(q.name, qcam) for q in world.queries])
    dataset.write_poses(tmp / dataset.GROUND_TRUTH, {q.name: q.pose for q in world.queries})
    dataset.write_conditions(tmp / dataset.CONDITIONS, {q.name: q.condition for q in world.queries})
    meta = {
        "generator": "semloc.core.synth", "format_version": FORMAT_VERSION, "preset": preset, "seed": seed,
        "supersample": p.supersample, "db_yaw": list(p.db_yaw), "night_condition": p.night,
        "queries": {q.name: {"condition": q.condition, "reverse": q.reverse, "street": q.street, "s": q.s,
                             "nearest_db": nearest_db(q, world.db)} for q in world.queries},
    }
    (tmp / "synthetic.json").write_text(json.dumps(meta, indent=1))
    dataset.write_benchmark(tmp, "synth")   # what it is: evaluate scores it at the standard thresholds
    if out.exists():
        shutil.rmtree(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    os.replace(tmp, out)
    logger.info("wrote %s world (%d database, %d queries) to %s in %.1f s", preset, len(world.db), len(world.queries), out,
                time.time() - t0)
    return out


def sfm_points(model: colmap_model.ColmapModel, root: Path, per_image: int = 600, voxel: float = 0.05) -> None:
    """Give the model SfM-like 3D points with tracks, as a real dataset's model has: SIFT keypoints of each
    database image lifted with its ground-truth depth, merged in 5 cm voxels, and observed by every
    database image whose depth agrees (1%) at the projection. Tracks shorter than 2 are dropped."""
    import cv2

    from semloc.core.localization.lift import lift

    sift = cv2.SIFT_create(nfeatures=per_image)
    items = sorted(model.images.items())
    pts, cols = [], []
    depths = {}
    for iid, im in items:
        rgb = cv2.imread(str(root / "images" / im.name))
        depth = np.load(dataset.per_image_path(root, "depth", im.name, ".npy"))
        depths[iid] = depth
        kps = sift.detect(cv2.cvtColor(rgb, cv2.COLOR_BGR2GRAY), None)
        xy = np.array([k.pt for k in kps], np.float64).reshape(-1, 2) + 0.5
        X, ok = lift(xy, depth, model.cameras[im.camera_id], im.cam_from_world)
        pts.append(X[ok])
        ij = np.floor(xy[ok]).astype(int)
        cols.append(rgb[ij[:, 1], ij[:, 0], ::-1])
    xyz, rgb = np.concatenate(pts), np.concatenate(cols)
    key = np.floor(xyz / voxel).astype(np.int64)
    _, first = np.unique(key, axis=0, return_index=True)
    xyz, rgb = xyz[np.sort(first)], rgb[np.sort(first)]
    tracks: list[list[tuple[int, int]]] = [[] for _ in range(len(xyz))]
    for iid, im in items:
        cam = model.cameras[im.camera_id]
        c = im.cam_from_world.transform(xyz)
        idx = np.nonzero(c[:, 2] > 0.1)[0]
        uv = cam.project(c[idx])
        col, row = np.floor(uv[:, 0]).astype(int), np.floor(uv[:, 1]).astype(int)
        inside = (col >= 0) & (row >= 0) & (col < cam.width) & (row < cam.height)
        idx, uv, col, row = idx[inside], uv[inside], col[inside], row[inside]
        d = depths[iid][row, col]
        seen = (d > 0) & (np.abs(c[idx, 2] - d) < 0.01 * d)
        im.points2d = uv[seen]
        im.point3d_ids = idx[seen].astype(np.int64)  # renumbered below
        for k, p in enumerate(idx[seen]):
            tracks[p].append((iid, k))
    keep = np.array([len(t) >= 2 for t in tracks], bool)
    new_id = np.full(len(xyz), -1, np.int64)
    new_id[keep] = np.arange(1, keep.sum() + 1)
    for _, im in items:
        im.point3d_ids = new_id[im.point3d_ids]
    model.point_ids = new_id[keep]
    model.xyz, model.rgb = xyz[keep], rgb[keep].astype(np.uint8)
    model.error = np.zeros(int(keep.sum()))
    model.tracks = [np.array(t, np.int64) for t, k in zip(tracks, keep) if k]


def _image_seed(seed: int, name: str) -> int:
    return int(np.random.SeedSequence([seed, *name.encode()]).generate_state(1)[0])


def render_session(preset: str, seed: int, session: str, count: int | None = None,
                   names: list[str] | None = None, night: str | None = None) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(name, RGB, train-id labels) of the first `count` images (or the images `names`) of one session
    (`db` or a query condition) of a world, exactly as write_world renders them, without writing the
    whole world."""
    world = make_world(preset, seed, night)
    if session != "db" and session not in QUERY_CONDITIONS:
        raise SemlocError(f"unknown session {session!r}; sessions are db and {list(QUERY_CONDITIONS)}")
    shots = world.db if session == "db" else [q for q in world.queries if q.condition == session]
    cam = db_camera(world.preset) if session == "db" else query_camera(world.preset)
    renderer, cond = world.renderer(session), world.condition(session)
    out = []
    for shot in (shots[:count] if names is None else [s for s in shots if s.name in set(names)]):
        rgb, _, labels = renderer.render(cam, shot.pose, cond, seed=_image_seed(seed, shot.name),
                                         supersample=world.preset.supersample)
        ok, buf = cv2.imencode(".jpg", rgb[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, int(cond.jpeg_quality)])
        out.append((shot.name, cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1].copy(), labels))
    return out
