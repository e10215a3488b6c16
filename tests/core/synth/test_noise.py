"""core.synth.noise: the lattice hash is uniform in [0, 1) and seed-dependent, value noise interpolates it
(equal to it on the lattice, smoothstep between, in [0, 1], Lipschitz), fbm's period is `scale` metres, and
noise_image's feature size is `scale` pixels; statistics are compared with the uniform distribution's."""
from __future__ import annotations

import numpy as np
import pytest

from semloc.core.synth import noise


def lattice(n: int, offset: int = 0):
    ix, iy, iz = np.meshgrid(np.arange(n), np.arange(n), np.arange(4), indexing="ij")
    return ix.ravel() + offset, iy.ravel() - offset, iz.ravel()


# -- the hash -------------------------------------------------------------------------------------------------
def test_hash_is_a_uint32_deterministic_per_coordinates_and_seed():
    ix, iy, iz = lattice(16)
    h = noise.hash_u32(ix, iy, iz, 3)
    assert h.dtype == np.uint32 and h.shape == ix.shape
    np.testing.assert_array_equal(h, noise.hash_u32(ix.copy(), iy.copy(), iz.copy(), 3))
    assert np.mean(h == noise.hash_u32(ix, iy, iz, 4)) < 0.01
    assert len(np.unique(h)) > 0.99 * len(h)                 # 1024 points, hardly a collision in 2^32


def test_hash01_is_uniform_in_the_unit_interval():
    ix, iy, iz = lattice(64, offset=-20)                     # 16384 points, negative coordinates included
    u = noise.hash01(ix, iy, iz, 0)
    assert u.dtype == np.float32
    assert u.min() >= 0 and u.max() < 1
    # uniform: mean 1/2, variance 1/12, each tenth holds 1/10 (standard errors 0.0023, 0.0007, 0.0023)
    assert abs(u.mean() - 0.5) < 0.012
    assert abs(u.var() - 1 / 12) < 0.004
    np.testing.assert_allclose(np.histogram(u, bins=10, range=(0, 1))[0] / len(u), 0.1, atol=0.012)


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_neighbouring_lattice_values_are_uncorrelated(axis):
    ix, iy, iz = lattice(64)
    step = [np.zeros_like(ix) for _ in range(3)]
    step[axis] += 1
    a = noise.hash01(ix, iy, iz, 5)
    b = noise.hash01(ix + step[0], iy + step[1], iz + step[2], 5)
    assert abs(np.corrcoef(a, b)[0, 1]) < 0.05                # 1/sqrt(16384) = 0.008 for independent values


def test_different_seeds_are_uncorrelated():
    ix, iy, iz = lattice(64)
    assert abs(np.corrcoef(noise.hash01(ix, iy, iz, 1), noise.hash01(ix, iy, iz, 2))[0, 1]) < 0.05


# -- value noise ----------------------------------------------------------------------------------------------
def test_value_noise_on_the_lattice_is_the_lattice_value():
    ix, iy, iz = lattice(8, offset=-3)
    p = np.stack([ix, iy, iz], 1).astype(float)
    np.testing.assert_allclose(noise.value_noise(p, 9), noise.hash01(ix, iy, iz, 9), atol=1e-6)


def test_value_noise_halfway_is_the_mean_of_the_corners():
    """smoothstep(1/2) = 1/2: halfway along an edge the mean of its two ends, at a cell's centre of its eight."""
    h = {(x, y, z): float(noise.hash01(np.array([x]), np.array([y]), np.array([z]), 2)[0])
         for x in (4, 5) for y in (-1, 0) for z in (7, 8)}
    edge, centre = noise.value_noise(np.array([[4.5, -1, 7], [4.5, -0.5, 7.5]]), 2)
    assert edge == pytest.approx((h[4, -1, 7] + h[5, -1, 7]) / 2, abs=1e-6)
    assert centre == pytest.approx(np.mean(list(h.values())), abs=1e-6)


def test_value_noise_at_a_quarter_uses_the_smoothstep_weight():
    """smoothstep(1/4) = 3/16 - 2/64 = 0.15625: the far end's weight."""
    h0, h1 = (float(noise.hash01(np.array([x]), np.array([0]), np.array([0]), 0)[0]) for x in (0, 1))
    v = noise.value_noise(np.array([[0.25, 0, 0]]), 0)[0]
    assert v == pytest.approx(0.84375 * h0 + 0.15625 * h1, abs=1e-6)


def test_value_noise_is_in_the_unit_interval_smooth_and_deterministic():
    rng = np.random.default_rng(0)
    p = rng.uniform(-50, 50, (5000, 3))
    v = noise.value_noise(p, 1)
    assert v.dtype == np.float32 and v.shape == (5000,)
    assert v.min() >= 0 and v.max() <= 1
    np.testing.assert_array_equal(v, noise.value_noise(p.copy(), 1))
    assert not np.array_equal(v, noise.value_noise(p, 2))
    # corner values differ by at most 1 and smoothstep's slope is at most 3/2: |dv/dx| <= 1.5
    d = 1e-3
    for axis in range(3):
        q = p.copy()
        q[:, axis] += d
        assert np.abs(noise.value_noise(q, 1) - v).max() <= 1.5 * d + 1e-5


def test_value_noise_between_two_lattice_points_is_monotonic():
    x = np.linspace(3, 4, 101)
    p = np.stack([x, np.full_like(x, 2.0), np.full_like(x, -1.0)], 1)
    dv = np.diff(noise.value_noise(p, 4).astype(np.float64))
    assert np.all(dv >= -1e-6) or np.all(dv <= 1e-6)


# -- fbm ------------------------------------------------------------------------------------------------------
def test_fbm_of_one_octave_is_value_noise_at_the_scaled_point():
    p = np.random.default_rng(1).uniform(-20, 20, (500, 3))
    np.testing.assert_allclose(noise.fbm(p, 6, 2.5, octaves=1), noise.value_noise(p / 2.5, 6), atol=1e-6)


def test_fbm_scales_with_its_period():
    """fbm(k p, scale k s) = fbm(p, scale s): the period is in metres (k a power of two: exact)."""
    p = np.random.default_rng(2).uniform(-10, 10, (500, 3))
    np.testing.assert_allclose(noise.fbm(4 * p, 0, 8.0), noise.fbm(p, 0, 2.0), atol=1e-6)


def test_fbm_is_a_normalized_mean_of_octaves_in_the_unit_interval():
    p = np.random.default_rng(3).uniform(-30, 30, (20000, 3))
    v = noise.fbm(p, 0, 3.0, octaves=4)
    assert v.min() >= 0 and v.max() <= 1 + 1e-6
    assert abs(v.mean() - 0.5) < 0.03
    assert v.var() < 1 / 12                                  # averaging octaves shrinks the uniform variance


# -- noise_image ----------------------------------------------------------------------------------------------
def corr(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.corrcoef(a.ravel(), b.ravel())[0, 1])


def test_noise_image_shape_range_and_determinism_per_generator_seed():
    a = noise.noise_image(190, 230, np.random.default_rng(7), 10.0)
    assert a.shape == (190, 230) and a.dtype == np.float32
    assert a.min() >= 0 and a.max() <= 1
    np.testing.assert_array_equal(a, noise.noise_image(190, 230, np.random.default_rng(7), 10.0))
    assert abs(corr(a, noise.noise_image(190, 230, np.random.default_rng(8), 10.0))) < 0.3


def test_noise_image_mean_is_the_uniform_mean():
    a = noise.noise_image(200, 200, np.random.default_rng(0), 4.0, octaves=1)
    assert abs(a.mean() - 0.5) < 0.02


def test_noise_image_feature_size_is_scale_pixels():
    """Scale 1: independent pixels; scale 16: neighbours alike, pixels 48 apart unrelated."""
    fine = noise.noise_image(200, 200, np.random.default_rng(0), 1.0, octaves=1)
    assert abs(corr(fine[:, :-1], fine[:, 1:])) < 0.05
    assert abs(fine.var() - 1 / 12) < 0.005                  # scale 1: the uniform values themselves
    coarse = noise.noise_image(512, 512, np.random.default_rng(0), 16.0, octaves=1)
    assert corr(coarse[:, :-1], coarse[:, 1:]) > 0.95 and corr(coarse[:-1], coarse[1:]) > 0.95
    assert abs(corr(coarse[:, :-48], coarse[:, 48:])) < 0.15
    assert coarse.var() < fine.var()
