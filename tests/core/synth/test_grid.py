"""core.synth.grid: the 3 x 3 mosaic (db, day, dusk / night, snow, fog / labels, depth, blank) of one database
pose, checked tile by tile on a stand-in world whose renderer paints each session a known flat colour, and
the captions (scaled with the image width, drawn on a copy)."""
from __future__ import annotations

from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from semloc.core.synth import grid
from semloc.core.types import Pose

W, H = 160, 120
SESSIONS = ("db", "day", "dusk", "night", "snow", "fog")
COLOUR = {"db": (10, 20, 30), "day": (200, 180, 40), "dusk": (90, 60, 120), "night": (5, 5, 40), "snow": (230, 230, 240),
          "fog": (150, 160, 170)}
ROAD, CAR = (128, 64, 128), (0, 0, 142)        # Cityscapes palette, train ids 0 and 13
TURBO_TOP = (122, 4, 3)                        # the Turbo colormap's last entry (0.4796, 0.0158, 0.0106) in 8 bits
CAPTION_ROWS = 30                              # the caption of a 160 px wide tile stays above this row


def depth_map() -> np.ndarray:
    d = np.full((H, W), 10.0, np.float32)
    d[:, : W // 4] = 0                         # no depth (sky)
    d[100:104, 100:110] = 1000.0               # far beyond the 95th percentile: saturates like the rest
    return d


def label_map() -> np.ndarray:
    lab = np.zeros((H, W), np.uint8)
    lab[H // 2 :] = 13
    lab[80:100, 120:150] = 255
    return lab


class Renderer:
    def __init__(self, world, session):
        self.world, self.session = world, session

    def render(self, cam, pose, cond, seed=None, supersample=None):
        self.world.calls.append((self.session, cam, pose, cond, seed, supersample))
        rgb = np.empty((cam.height, cam.width, 3), np.uint8)
        rgb[:] = COLOUR[self.session]
        return rgb, depth_map(), label_map()


class World:
    def __init__(self, n_db=4):
        self.preset = SimpleNamespace(width=W, height=H, supersample=3)
        self.db = [SimpleNamespace(pose=Pose(np.array([1.0, 0, 0, 0]), np.array([-i, 0.0, -1.5]))) for i in range(n_db)]
        self.calls, self.renderers = [], []

    def condition(self, session):
        return SimpleNamespace(name=f"{session}-condition")

    def renderer(self, session, also_avoid=None):
        self.renderers.append((session, np.asarray(also_avoid)))
        return Renderer(self, session)


@pytest.fixture
def world(monkeypatch):
    w = World()
    made = []

    def make_world(preset, seed, night=None):
        made.append((preset, seed, night))
        return w

    monkeypatch.setattr(grid, "make_world", make_world)
    w.made = made
    return w


def tile(mosaic, row, col):
    return mosaic[row * H : (row + 1) * H, col * W : (col + 1) * W]


def test_mosaic_layout_tile_by_tile(world):
    m = grid.render_grid("tiny", 3)
    assert m.shape == (3 * H, 3 * W, 3) and m.dtype == np.uint8
    for k, session in enumerate(SESSIONS):
        t = tile(m, k // 3, k % 3)
        assert (t[CAPTION_ROWS:] == COLOUR[session]).all(), session
        assert (t[:CAPTION_ROWS] != COLOUR[session]).any(axis=2).any(), f"{session}: no caption"
    labels = tile(m, 2, 0)[CAPTION_ROWS:]
    lab = label_map()[CAPTION_ROWS:]
    assert (labels[(lab == 0)] == ROAD).all() and (labels[lab == 13] == CAR).all() and (labels[lab == 255] == 0).all()
    depth = tile(m, 2, 1)[CAPTION_ROWS:]
    d = depth_map()[CAPTION_ROWS:]
    assert (depth[d == 0] == 0).all()                                     # no depth: black
    assert np.abs(depth[d > 0].astype(int) - TURBO_TOP).max() <= 2        # at or beyond the 95th percentile: the top colour
    assert not tile(m, 2, 2).any()                                        # the blank tile


def test_every_condition_is_rendered_from_one_database_pose(world):
    grid.render_grid("tiny", 3, night="night_v1")
    assert world.made == [("tiny", 3, "night_v1")]
    assert [s for s, *_ in world.calls] == list(SESSIONS)
    assert [s for s, _ in world.renderers] == list(SESSIONS)              # each session its own objects and trees
    shot = world.db[4 // 3]                                               # the default: a third along the database
    for session, cam, pose, cond, seed, supersample in world.calls:
        assert pose is shot.pose and cond.name == f"{session}-condition" and supersample == 3
        assert (cam.model, cam.width, cam.height) == ("PINHOLE", W, H)
        np.testing.assert_allclose(cam.params, [0.78 * W, 0.78 * W, W / 2, H / 2])
    for _, avoid in world.renderers:
        np.testing.assert_allclose(avoid, [[1.0, 0, 1.5]])                # the shot's centre, kept clear


def test_shot_index_picks_the_database_shot(world):
    grid.render_grid("tiny", 0, shot_index=3)
    assert all(pose is world.db[3].pose for _, _, pose, *_ in world.calls)
    assert world.made == [("tiny", 0, None)]


def test_depth_scale_is_the_95th_percentile_of_the_valid_depth(world, monkeypatch):
    """Valid depths 1..100 evenly: p95 = 95.05, so 47.5 m maps to 127 and 100 m saturates."""
    d = np.zeros((H, W), np.float32)
    d[:, W // 4 :] = np.linspace(1, 100, H * (W - W // 4)).reshape(H, -1)
    monkeypatch.setattr(Renderer, "render", lambda self, cam, pose, cond, seed=None, supersample=None:
                        (np.zeros((H, W, 3), np.uint8), d, np.zeros((H, W), np.uint8)))
    depth = tile(grid.render_grid("tiny", 0), 2, 1)
    p95 = np.percentile(d[d > 0], 95)
    assert p95 == pytest.approx(95.05, abs=0.01)
    turbo = cv2.applyColorMap(np.arange(256, dtype=np.uint8)[:, None], cv2.COLORMAP_TURBO)[:, 0, ::-1]
    for r, c in [(60, 60), (100, 150), (119, 159), (CAPTION_ROWS, 50)]:
        level = min(255, int(d[r, c] / p95 * 255))
        assert (depth[r, c] == turbo[level]).all(), (r, c, d[r, c])
    assert (depth[CAPTION_ROWS:, : W // 4] == 0).all()


def test_write_grid_writes_the_mosaic_as_jpeg(world, tmp_path):
    out = grid.write_grid("tiny", 1, tmp_path / "docs" / "grid.jpg")
    assert out == tmp_path / "docs" / "grid.jpg"
    assert out.read_bytes()[:2] == b"\xff\xd8"                            # JPEG's start-of-image marker
    img = cv2.imread(str(out))[..., ::-1].astype(int)
    assert img.shape == (3 * H, 3 * W, 3)
    for k, session in enumerate(SESSIONS):
        centre = tile(img, k // 3, k % 3)[60:110, 40:120]
        assert np.abs(centre.mean((0, 1)) - COLOUR[session]).max() < 4, session
    assert tile(img, 2, 2)[10:-10, 10:-10].max() < 10


# -- captions -------------------------------------------------------------------------------------------------
def test_caption_is_drawn_on_a_copy_top_left_and_scales_with_the_width():
    for width, clear_from in ((640, 40), (1280, 80)):
        img = np.full((width * 3 // 4, width, 3), 128, np.uint8)
        out = grid._caption(img, "DAY")
        assert (img == 128).all()                                          # the input is left alone
        assert out.shape == img.shape and out.dtype == np.uint8
        changed = (out != 128).any(axis=2)
        rows, cols = np.nonzero(changed)
        assert len(rows) > 0 and (out[changed] == 0).all(axis=1).any()    # a black outline
        assert rows.max() < clear_from and cols.max() < width // 2 and cols.min() < width // 40
        assert rows.max() > clear_from // 2                                # the text reaches its baseline
    a = grid._caption(np.full((120, 160, 3), 128, np.uint8), "day")
    b = grid._caption(np.full((120, 160, 3), 128, np.uint8), "fog")
    assert not np.array_equal(a, b)
