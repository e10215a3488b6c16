"""Deterministic procedural noise evaluated at world coordinates, so textures agree across views."""
from __future__ import annotations

import numpy as np

_M1, _M2, _M3 = np.uint32(0x8DA6B343), np.uint32(0xD8163841), np.uint32(0xCB1AB31F)


def hash_u32(ix: np.ndarray, iy: np.ndarray, iz: np.ndarray, seed: int) -> np.ndarray:
    """A well-mixed uint32 of integer lattice coordinates and a seed."""
    with np.errstate(over="ignore"):
        h = (ix.astype(np.int64).astype(np.uint32) * _M1) ^ (iy.astype(np.int64).astype(np.uint32) * _M2)
        h ^= iz.astype(np.int64).astype(np.uint32) * _M3
        h ^= np.uint32((int(seed) * 0x27D4EB2F) & 0xFFFFFFFF)
        h ^= h >> np.uint32(15)
        h *= np.uint32(0x2C1B3C6D)
        h ^= h >> np.uint32(12)
        h *= np.uint32(0x297A2D39)
        h ^= h >> np.uint32(15)
    return h


def hash01(ix: np.ndarray, iy: np.ndarray, iz: np.ndarray, seed: int) -> np.ndarray:
    """Uniform float32 in [0, 1) per lattice point."""
    return (hash_u32(ix, iy, iz, seed) >> np.uint32(8)).astype(np.float32) / np.float32(1 << 24)


def value_noise(p: np.ndarray, seed: int) -> np.ndarray:
    """Smooth value noise in [0, 1] at points (N, 3) (lattice spacing 1)."""
    p = np.asarray(p, dtype=np.float64)
    base = np.floor(p)
    f = (p - base).astype(np.float32)
    f = f * f * (3 - 2 * f)
    i = base.astype(np.int64)
    out = np.zeros(len(p), np.float32)
    for dx in (0, 1):
        wx = f[:, 0] if dx else 1 - f[:, 0]
        for dy in (0, 1):
            wy = f[:, 1] if dy else 1 - f[:, 1]
            for dz in (0, 1):
                wz = f[:, 2] if dz else 1 - f[:, 2]
                out += wx * wy * wz * hash01(i[:, 0] + dx, i[:, 1] + dy, i[:, 2] + dz, seed)
    return out


def fbm(p: np.ndarray, seed: int, scale: float, octaves: int = 4, gain: float = 0.5) -> np.ndarray:
    """Fractal noise in about [0, 1]: `octaves` of value noise from period `scale` (metres) down."""
    p = np.asarray(p, dtype=np.float64) / scale
    total = np.zeros(len(p), np.float32)
    amp, norm = 1.0, 0.0
    for o in range(octaves):
        total += amp * value_noise(p * (2.0**o), seed + 101 * o)
        norm += amp
        amp *= gain
    return total / norm


def noise_image(h: int, w: int, rng: np.random.Generator, scale: float, octaves: int = 4) -> np.ndarray:
    """(h, w) float32 fractal noise in about [0, 1] for painting textures (feature size `scale` pixels)."""
    import cv2

    out = np.zeros((h, w), np.float32)
    amp, norm = 1.0, 0.0
    for o in range(octaves):
        s = max(1.0, scale / 2**o)
        grid = rng.random((int(h / s) + 3, int(w / s) + 3)).astype(np.float32)
        up = cv2.resize(grid, (int((w / s + 3) * s), int((h / s + 3) * s)), interpolation=cv2.INTER_CUBIC)
        out += amp * up[:h, :w]
        norm += amp
        amp *= 0.5
    return np.clip(out / norm, 0, 1)
