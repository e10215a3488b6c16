"""core.synth.textures: sizes at px_per_m, albedo in [0, 1], window-id maps (0 = no glass, ids 1..num_windows,
each a glass rectangle), the facade's floors of windows laid out as computed by hand, determinism per seed,
and the traffic signs' official colours where each face is painted."""
from __future__ import annotations

import numpy as np
import pytest

from semloc.core.synth import textures
from semloc.core.synth.textures import Texture


def boxes(wid: np.ndarray) -> dict[int, tuple[int, int, int, int, int]]:
    """{id: (row0, row1, col0, col1, pixel count)} of each window id (bounds inclusive)."""
    out = {}
    for k in np.unique(wid):
        if k == 0:
            continue
        rows, cols = np.nonzero(wid == k)
        out[int(k)] = (int(rows.min()), int(rows.max()), int(cols.min()), int(cols.max()), len(rows))
    return out


def check_texture(t: Texture, h: int, w: int) -> None:
    assert t.albedo.shape == (h, w, 3) and t.albedo.dtype == np.float32
    assert t.window_ids.shape == (h, w) and t.window_ids.dtype == np.uint16
    assert np.isfinite(t.albedo).all() and t.albedo.min() >= 0 and t.albedo.max() <= 1
    ids = set(np.unique(t.window_ids).tolist()) - {0}
    assert ids <= set(range(1, t.num_windows + 1)), (ids, t.num_windows)


def test_size_in_metres_is_pixels_over_pixels_per_metre():
    t = Texture(np.zeros((80, 120, 3), np.float32), np.zeros((80, 120), np.uint16), 40.0)
    assert t.size_m == (3.0, 2.0) and t.num_windows == 0


# -- facade ---------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("width_m, height_m, px, h, w", [(10.0, 12.0, 40, 480, 400), (7.3, 9.1, 20, 182, 146)])
def test_facade_size_range_and_ids(width_m, height_m, px, h, w):
    t = textures.facade(width_m, height_m, np.random.default_rng(0), px=px)
    check_texture(t, h, w)
    assert t.px_per_m == px
    assert t.size_m == pytest.approx((width_m, height_m), abs=1 / px)


def test_facade_is_deterministic_per_seed():
    a, b = (textures.facade(8.0, 10.0, np.random.default_rng(5)) for _ in range(2))
    np.testing.assert_array_equal(a.albedo, b.albedo)
    np.testing.assert_array_equal(a.window_ids, b.window_ids)
    assert a.num_windows == b.num_windows
    c = textures.facade(8.0, 10.0, np.random.default_rng(6))
    assert not np.array_equal(a.albedo, c.albedo)


@pytest.mark.parametrize("seed", range(4))
def test_facade_without_shops_two_floors_of_two_or_three_windows(seed):
    """10 m x 12 m: a 4 m ground floor, floors of 2.9-3.4 m up to 0.6 m below the top: exactly two; windows
    every 2.4-3.6 m across the 9.2 m left of 10 - 0.8: 2 or 3 a floor; no shop, so no window below the
    ground floor's top (row (12 - 4) * 40 = 320)."""
    t = textures.facade(10.0, 12.0, np.random.default_rng(seed), shops=False)
    check_texture(t, 480, 400)
    assert t.num_windows in (4, 6)
    b = boxes(t.window_ids)
    assert sorted(b) == list(range(1, t.num_windows + 1))       # every window's glass is in the map
    n = t.num_windows // 2
    for k, (r0, r1, c0, c1, count) in b.items():
        assert count == (r1 - r0 + 1) * (c1 - c0 + 1), k      # a rectangle
        assert r1 < 320
    sizes = {(r1 - r0, c1 - c0) for r0, r1, c0, c1, _ in b.values()}
    assert len(sizes) == 1                                      # one window size for the facade
    lower, upper = [b[k] for k in range(1, n + 1)], [b[k] for k in range(n + 1, 2 * n + 1)]
    assert len({r0 for r0, *_ in lower}) == 1 and len({r0 for r0, *_ in upper}) == 1
    assert upper[0][0] < lower[0][0]                           # the second floor above the first
    for floor in (lower, upper):
        centres = [(c0 + c1) / 2 for _, _, c0, c1, _ in floor]
        assert np.all(np.diff(centres) > 0)
        assert np.mean(centres) == pytest.approx(200, abs=2)   # centred on the facade


def test_facade_shop_windows_come_after_the_floors_and_sit_on_the_ground_floor():
    seen_shops = 0
    for seed in range(6):
        t = textures.facade(10.0, 12.0, np.random.default_rng(seed), shops=True)
        check_texture(t, 480, 400)
        b = boxes(t.window_ids)
        upper = sorted(k for k, v in b.items() if v[1] < 320)
        ground = sorted(k for k, v in b.items() if v[1] >= 320)
        assert len(upper) in (4, 6) and upper == list(range(1, len(upper) + 1))
        assert ground == list(range(len(upper) + 1, len(upper) + 1 + len(ground)))
        assert all(b[k][0] >= 320 + 40 for k in ground)          # shop glass starts 1.1 m below the ground floor's top
        seen_shops += len(ground)
    assert seen_shops > 0


# -- side walls -----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(6))
def test_side_wall_windows_by_hand(seed):
    """10 m x 9 m at 20 px/m: window slots at heights 6.5 and 3.3 m, x 1.5 and 6 m (each taken half the time):
    0.8 x 1.1 m frames (16 x 22 px) with a 2 px border, so glass 12 x 18 px starting 2 px inside x 30 or 120."""
    t = textures.side_wall(10.0, 9.0, np.random.default_rng(seed))
    check_texture(t, 180, 200)
    assert t.px_per_m == 20.0 and t.size_m == (10.0, 9.0)
    assert 0 <= t.num_windows <= 4
    b = boxes(t.window_ids)
    assert sorted(b) == list(range(1, t.num_windows + 1))
    for r0, r1, c0, c1, count in b.values():
        assert (r1 - r0 + 1, c1 - c0 + 1, count) == (18, 12, 216)
        assert c0 in (32, 122)
        assert min(abs(r0 - 28), abs(r0 - 92)) <= 1             # (9 - 6.5 - 1.2) * 20 + 2, (9 - 3.3 - 1.2) * 20 + 2


def test_some_side_wall_has_windows_and_none_has_more_than_its_slots():
    counts = [textures.side_wall(10.0, 9.0, np.random.default_rng(s)).num_windows for s in range(8)]
    assert max(counts) > 0 and max(counts) <= 4
    assert textures.side_wall(3.0, 2.0, np.random.default_rng(0)).num_windows == 0   # no slot fits


# -- signs ----------------------------------------------------------------------------------------------------
GREY, WHITE = (150, 150, 150), (255, 255, 255)


@pytest.mark.parametrize("kind, probes", [
    ("stop", {(0, 0): GREY, (4, 32): (190, 12, 12), (58, 32): (190, 12, 12)}),
    ("blue", {(0, 0): GREY, (32, 6): (12, 50, 180), (40, 32): WHITE}),
    ("priority", {(0, 0): GREY, (32, 32): (240, 190, 12), (6, 32): WHITE}),
    ("warning", {(0, 0): GREY, (58, 10): (200, 12, 12), (48, 22): WHITE}),
])
def test_sign_faces_at_known_pixels(kind, probes):
    t = textures.sign(kind)
    check_texture(t, 64, 64)
    assert t.num_windows == 0 and not t.window_ids.any()
    assert t.px_per_m == pytest.approx(64 / 0.7)                 # a 0.7 m face
    for (row, col), rgb in probes.items():
        np.testing.assert_allclose(t.albedo[row, col], np.array(rgb) / 255, atol=1e-6, err_msg=f"{kind} {(row, col)}")


def test_stop_sign_has_white_lettering_inside_the_red_disc():
    a = textures.sign("stop").albedo
    band = a[20:40, 8:56]
    assert (band > 0.98).all(axis=2).sum() > 20


@pytest.mark.parametrize("px", [32, 128])
def test_sign_size_follows_px(px):
    t = textures.sign("priority", px)
    check_texture(t, px, px)
    assert t.size_m == pytest.approx((0.7, 0.7))
