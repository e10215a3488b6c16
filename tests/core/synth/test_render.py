"""The renderer's night-calibration options (core/synth/render.py), each against a hand computation on a
synthetic radiance image, and their defaults changing nothing."""
from __future__ import annotations

import dataclasses

import numpy as np

from semloc.core.synth.render import CONDITIONS, Condition, Renderer


def _quiet(**kw) -> Condition:
    """A sensor with no noise, blur or gamma curve, so the options' effect is read off directly."""
    return dataclasses.replace(Condition("t"), **{"noise": 0.0, "shot_noise": 0.0, "gamma": 1.0, **kw})


def test_defaults_change_nothing():
    img = np.random.default_rng(0).uniform(0, 1, (40, 50, 3)).astype(np.float32)
    for name in ("db", "day", "dusk", "night_v1", "snow", "fog"):    # the conditions of FORMAT_VERSION 2 worlds
        c = CONDITIONS[name]
        assert (c.lamp_tint, c.bloom, c.noise_grain, c.vignette, c.lamp_shadows) == (0.0, 0.0, 0.0, 0.0, False), name
    a = Renderer._sensor(img, CONDITIONS["night_v1"], np.random.default_rng(1))
    b = Renderer._sensor(img, dataclasses.replace(CONDITIONS["night_v1"], bloom_knee=0.1, bloom_sigma=3.0), np.random.default_rng(1))
    assert np.array_equal(a, b)     # bloom 0: its knee and width are never read


def test_vignette_darkens_the_corners_by_its_share():
    img = np.full((101, 201, 3), 0.5, np.float32)
    out = Renderer._sensor(img, _quiet(vignette=0.3), np.random.default_rng(0)).astype(float) / 255
    # r^2 = ((x - w/2)/(w/2))^2 + ((y - h/2)/(h/2))^2 is 2 at a corner: the full 30 % lost; 0 at the centre
    assert abs(out[50, 100, 0] - 0.5) < 1 / 255 and abs(out[0, 0, 0] - 0.35) < 1 / 255


def test_bloom_spreads_light_above_the_knee_only():
    img = np.full((61, 61, 3), 0.1, np.float32)
    img[30, 30] = 50.0          # a lamp far above the knee
    plain = Renderer._sensor(img, _quiet(), np.random.default_rng(0)).astype(float)
    glare = Renderer._sensor(img, _quiet(bloom=0.5, bloom_sigma=6.0), np.random.default_rng(0)).astype(float)
    # 6 px away: the excess 49.3 x 0.5 x the Gaussian's weight there (2-D, sigma 6: exp(-0.5) / (2 pi 36))
    want = 0.1 + 0.5 * 49.3 * np.exp(-0.5) / (2 * np.pi * 36)
    assert abs(glare[30, 36, 0] / 255 - want) < 2 / 255 and plain[30, 36, 0] == round(0.1 * 255)
    assert glare[0, 0, 0] == plain[0, 0, 0]      # far from the source: unchanged (the excess is 0 elsewhere)


def test_noise_grain_correlates_neighbouring_pixels_at_the_same_deviation():
    img = np.full((200, 200, 3), 0.3, np.float32)
    fine = Renderer._sensor(img, _quiet(noise=0.05), np.random.default_rng(0)).astype(float) / 255
    grain = Renderer._sensor(img, _quiet(noise=0.05, noise_grain=1.5), np.random.default_rng(0)).astype(float) / 255

    def neighbour_corr(x):
        d = x[..., 0] - x[..., 0].mean()
        return np.corrcoef(d[:, :-1].ravel(), d[:, 1:].ravel())[0, 1]

    assert abs(neighbour_corr(fine)) < 0.05 and neighbour_corr(grain) > 0.6   # white vs low-passed
    assert abs(fine.std() - 0.05) < 0.005 and abs(grain.std() - 0.05) < 0.005  # the same deviation (noise 0.05)


def test_lamps_cast_shadows_as_the_inverse_square_law_says():
    """One lamp 5 m above a ground plane, a 1 m square roof 2 m up beneath it. The lamp's light at a ground
    point is power cos(incidence) sqrt(cos from the vertical) / (d^2 + 1) in sodium colour: under the roof
    nothing with shadows on (power / 26 without), 3 m away (its line to the lamp passes the roof at 1.8 m)
    the same with and without."""
    from semloc.core.synth.scene import SOLID, Material, Mesh, MeshBuilder, Scene

    mb = MeshBuilder()
    mb.quad([-10, -10, 0], [10, -10, 0], [10, 10, 0], [-10, 10, 0], "road", 0)
    mb.quad([-0.5, -0.5, 2], [0.5, -0.5, 2], [0.5, 0.5, 2], [-0.5, 0.5, 2], "building", 0)   # the roof
    static = mb.build()
    scene = Scene(static, Mesh.empty(), Mesh.empty(), [Material(SOLID, np.ones(3))], [], np.array([[0.0, 0.0, 5.0]]),
                  [], {}, 0)
    rend = Renderer(scene)
    p = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0]])
    n = np.array([[0.0, 0.0, 1.0]] * 2)
    sodium = np.array([1.0, 0.8, 0.5])
    lit = rend._lamps(p, n, 7.0, np.zeros(3))
    shaded = rend._lamps(p, n, 7.0, np.zeros(3), shadows=True)
    cos = 5 / np.sqrt(34)
    np.testing.assert_allclose(lit[0], 7.0 / 26 * sodium, rtol=1e-5)
    np.testing.assert_allclose(lit[1], 7.0 * cos * np.sqrt(cos) / 35 * sodium, rtol=1e-5)
    np.testing.assert_allclose(shaded[0], 0.0)
    np.testing.assert_allclose(shaded[1], lit[1])
