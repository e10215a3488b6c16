"""Procedural facade and sign textures: bricks, plaster, stone, windows, doors, shop signs.

A texture is painted in image orientation (row 0 = top of the wall) at `px_per_m` pixels per metre,
with a window-id map (0 = not glass) so that windows can light up at night.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from semloc.core.synth.noise import noise_image

PX_PER_M = 40  # 2.5 cm per texel: finer than a 640x480 pixel beyond about 10 m


@dataclass
class Texture:
    """Albedo (H, W, 3) float32 in [0, 1] and window ids (H, W) uint16 (0 = no window)."""

    albedo: np.ndarray
    window_ids: np.ndarray
    px_per_m: float
    num_windows: int = 0

    @property
    def size_m(self) -> tuple[float, float]:
        return self.albedo.shape[1] / self.px_per_m, self.albedo.shape[0] / self.px_per_m


def _jitter(rng: np.random.Generator, color: np.ndarray, amount: float) -> np.ndarray:
    return np.clip(color + rng.uniform(-amount, amount, 3), 0.02, 0.98)


def _brick(h: int, w: int, rng: np.random.Generator, base: np.ndarray, px: float) -> np.ndarray:
    bh, bw = max(2, round(0.075 * px)), max(4, round(0.24 * px))
    yy, xx = np.mgrid[0:h, 0:w]
    row = yy // bh
    off = (row % 2) * (bw // 2)
    col = (xx + off) // bw
    ids = (row * 7919 + col * 104729) % 1000003
    sub = np.random.default_rng(int(rng.integers(1 << 30)))
    jit = sub.uniform(-0.12, 0.12, size=(4096, 1)) + sub.uniform(-0.03, 0.03, size=(4096, 3))  # mostly brightness
    img = base[None, None] + jit[ids % len(jit)]
    mortar = (yy % bh == 0) | ((xx + off) % bw == 0)
    img[mortar] = np.clip(base * 0.4 + 0.45, 0, 1)
    return img


def _stone(h: int, w: int, rng: np.random.Generator, base: np.ndarray, px: float) -> np.ndarray:
    bh, bw = max(4, round(0.35 * px)), max(8, round(0.7 * px))
    yy, xx = np.mgrid[0:h, 0:w]
    row = yy // bh
    off = (row % 3) * (bw // 3)
    col = (xx + off) // bw
    jit = np.random.default_rng(int(rng.integers(1 << 30))).uniform(-0.08, 0.08, size=(997, 3))
    img = base[None, None] + jit[(row * 31 + col * 17) % 997]
    groove = (yy % bh < 1) | ((xx + off) % bw < 1)
    img[groove] *= 0.55
    return img


def _plaster(h: int, w: int, rng: np.random.Generator, base: np.ndarray) -> np.ndarray:
    n = 0.4 * noise_image(h, w, rng, 3.0, 2) + 0.6 * noise_image(h, w, rng, 14.0, 3)
    return base[None, None] * (0.62 + 0.7 * n[..., None])


def _window(img, wid, k, x0, y0, ww, wh, rng, frame, glass, px):
    """Paint one window with frame, glass gradient, mullions and optional shutters; ids on the glass."""
    fw = max(2, round(0.08 * px))
    cv2.rectangle(img, (x0, y0), (x0 + ww, y0 + wh), frame.tolist(), -1)
    gx0, gy0, gx1, gy1 = x0 + fw, y0 + fw, x0 + ww - fw, y0 + wh - fw
    if gx1 <= gx0 or gy1 <= gy0:
        return
    grad = np.linspace(1.15, 0.75, gy1 - gy0)[:, None, None]
    img[gy0:gy1, gx0:gx1] = np.clip(glass[None, None] * grad + rng.uniform(-0.03, 0.03), 0, 1)
    wid[gy0:gy1, gx0:gx1] = k
    if rng.random() < 0.6:  # mullions
        cx, cy = (gx0 + gx1) // 2, gy0 + (gy1 - gy0) // 3
        cv2.line(img, (cx, gy0), (cx, gy1), frame.tolist(), max(1, fw // 2))
        cv2.line(img, (gx0, cy), (gx1, cy), frame.tolist(), max(1, fw // 2))
    if rng.random() < 0.3:  # curtain on one side
        cw = (gx1 - gx0) // 3
        img[gy0:gy1, gx0 : gx0 + cw] = _jitter(rng, np.array([0.8, 0.75, 0.65]), 0.15)
    cv2.rectangle(img, (x0 - fw, y0 + wh), (x0 + ww + fw, y0 + wh + fw), (frame * 0.9).tolist(), -1)  # sill
    if rng.random() < 0.25:  # shutters
        sc = _jitter(rng, np.array([0.2, 0.4, 0.25]), 0.15).tolist()
        sw = ww // 2
        for sx in (x0 - sw, x0 + ww):
            cv2.rectangle(img, (sx, y0), (sx + sw, y0 + wh), sc, -1)
            for yy in range(y0, y0 + wh, max(2, round(0.06 * px))):
                cv2.line(img, (sx, yy), (sx + sw, yy), (np.array(sc) * 0.6).tolist(), 1)


def _shop_sign(img, x0, y0, x1, y1, rng, px):
    color = _jitter(rng, rng.choice([[0.7, 0.1, 0.1], [0.1, 0.2, 0.6], [0.1, 0.45, 0.2], [0.85, 0.7, 0.1]]), 0.1)
    y1, x1 = min(y1, img.shape[0]), min(x1, img.shape[1])
    patch = np.empty((y1 - y0, x1 - x0, 3), np.uint8)
    patch[:] = (color * 255).astype(np.uint8)
    letters = "ABCDEFGHKLMNOPRSTUVWXYZ"
    word = "".join(rng.choice(list(letters), size=int(rng.integers(4, 9))))
    scale = (y1 - y0) / 34.0
    thick = max(1, int(scale * 2))
    (tw, th), _ = cv2.getTextSize(word, cv2.FONT_HERSHEY_DUPLEX, scale, thick)
    ink = (255, 255, 255) if color.mean() < 0.5 else (12, 12, 12)
    _put_text(patch, word, (max(2, (patch.shape[1] - tw) // 2), patch.shape[0] - (patch.shape[0] - th) // 2), scale, ink, thick)
    img[y0:y1, x0:x1] = patch.astype(np.float32) / 255.0


def _put_text(img8: np.ndarray, text: str, org, scale: float, color, thick: int, font=cv2.FONT_HERSHEY_DUPLEX) -> None:
    cv2.putText(img8, text, tuple(int(v) for v in org), font, scale, color, thick, cv2.LINE_AA)


def _door(img, x0, y0, w, h, rng, px):
    wood = _jitter(rng, np.array([0.35, 0.2, 0.1]), 0.1)
    cv2.rectangle(img, (x0, y0), (x0 + w, y0 + h), wood.tolist(), -1)
    m = max(2, round(0.1 * px))
    for i in range(2):
        for j in range(3):
            px0 = x0 + m + i * (w - m) // 2
            py0 = y0 + m + j * (h - m) // 3
            cv2.rectangle(img, (px0, py0), (px0 + (w - 3 * m) // 2, py0 + (h - 4 * m) // 3), (wood * 0.7).tolist(), 2)
    cv2.circle(img, (x0 + w - 2 * m, y0 + h // 2), max(1, m // 2), (0.8, 0.7, 0.3), -1)


def facade(width_m: float, height_m: float, rng: np.random.Generator, shops: bool = True, px: float = PX_PER_M) -> Texture:
    """A building front: wall material, floors of windows, ground floor with shops or doors, cornices, dirt."""
    w, h = max(8, int(round(width_m * px))), max(8, int(round(height_m * px)))
    style = rng.choice(["brick", "plaster", "plaster", "stone"])
    if style == "brick":
        base = _jitter(rng, np.array([0.55, 0.28, 0.18]), 0.12)
        img = _brick(h, w, rng, base, px)
    elif style == "stone":
        base = _jitter(rng, np.array([0.7, 0.66, 0.58]), 0.1)
        img = _stone(h, w, rng, base, px)
    else:
        base = _jitter(rng, rng.choice([[0.85, 0.8, 0.65], [0.75, 0.55, 0.45], [0.6, 0.7, 0.75], [0.9, 0.88, 0.85]]), 0.08)
        img = _plaster(h, w, rng, base)
    img = np.ascontiguousarray(np.clip(img, 0, 1).astype(np.float32))
    wid = np.zeros((h, w), np.uint16)
    frame = _jitter(rng, rng.choice([[0.92, 0.92, 0.9], [0.2, 0.2, 0.22], [0.4, 0.25, 0.15]]), 0.05)
    glass = _jitter(rng, np.array([0.18, 0.24, 0.3]), 0.05)
    ground_h, floor_h = 4.0, float(rng.uniform(2.9, 3.4))
    spacing = float(rng.uniform(2.4, 3.6))
    ww_m, wh_m = float(rng.uniform(0.9, 1.4)), float(rng.uniform(1.3, 1.8))
    n_win = max(1, int((width_m - 0.8) // spacing))
    margin = (width_m - n_win * spacing) / 2
    k = 0
    top = height_m
    floor_base = ground_h
    while floor_base + floor_h <= height_m - 0.6:
        y_top_m = height_m - (floor_base + 0.9 + wh_m)  # distance from the top of the texture
        for i in range(n_win):
            k += 1
            x0 = int((margin + i * spacing + (spacing - ww_m) / 2) * px)
            _window(img, wid, k, x0, int(y_top_m * px), int(ww_m * px), int(wh_m * px), rng, frame, glass, px)
        yb = int((height_m - floor_base) * px)
        cv2.rectangle(img, (0, yb - max(2, int(0.15 * px))), (w, yb), (base * 0.75).tolist(), -1)  # cornice
        floor_base += floor_h
    top_band = int(0.5 * px)
    img[:top_band] = np.clip(base * 0.7, 0, 1)
    # ground floor
    gy0 = int((height_m - ground_h) * px)
    x = margin
    while x + 1.5 < width_m - margin:
        if shops and rng.random() < 0.55 and x + 3.2 < width_m:
            sw = float(rng.uniform(2.5, 3.2))
            _shop_sign(img, int(x * px), gy0 + int(0.2 * px), int((x + sw) * px), gy0 + int(0.85 * px), rng, px)
            k += 1
            _window(img, wid, k, int(x * px), gy0 + int(1.1 * px), int(sw * px), int(2.2 * px), rng, frame * 0.5, glass, px)
            x += sw + 0.5
        else:
            dw = float(rng.uniform(1.0, 1.4))
            _door(img, int(x * px), h - int(2.3 * px), int(dw * px), int(2.3 * px) - 1, rng, px)
            x += dw + float(rng.uniform(0.8, 2.0))
    # posters and dirt: low-frequency darkening, stronger near the ground
    dirt = noise_image(h, w, rng, 60.0, 3)
    ramp = np.linspace(1.0, 0.8, h)[:, None]
    img *= (0.8 + 0.25 * dirt[..., None]) * ramp[..., None]
    for _ in range(int(rng.integers(1, 4))):
        pw, ph = int(rng.uniform(0.5, 0.9) * px), int(rng.uniform(0.7, 1.2) * px)
        px0, py0 = int(rng.uniform(0, max(1, w - pw))), h - int(rng.uniform(1.0, 2.2) * px)
        patch = noise_image(ph, pw, rng, 6.0, 3)[..., None] * _jitter(rng, np.array([0.6, 0.5, 0.4]), 0.4)
        img[py0 : py0 + ph, px0 : px0 + pw] = patch[: max(0, min(ph, h - py0)), : max(0, min(pw, w - px0))]
    del top
    return Texture(np.clip(img, 0, 1).astype(np.float32), wid, px, k)


def side_wall(width_m: float, height_m: float, rng: np.random.Generator, px: float = 20.0) -> Texture:
    """A plainer wall (sides, backs): plaster or brick with a few small windows."""
    w, h = max(8, int(round(width_m * px))), max(8, int(round(height_m * px)))
    base = _jitter(rng, np.array([0.72, 0.66, 0.58]), 0.12)
    img = (_brick(h, w, rng, base * 0.8, px) if rng.random() < 0.4 else _plaster(h, w, rng, base)).astype(np.float32)
    img = np.ascontiguousarray(np.clip(img, 0, 1))
    wid = np.zeros((h, w), np.uint16)
    k = 0
    for fy in np.arange(height_m - 2.5, 3.0, -3.2):
        for fx in np.arange(1.5, width_m - 1.5, 4.5):
            if rng.random() < 0.5:
                k += 1
                _window(img, wid, k, int(fx * px), int((height_m - fy - 1.2) * px), int(0.8 * px), int(1.1 * px), rng,
                        np.array([0.85, 0.85, 0.85]), np.array([0.2, 0.25, 0.3]), px)
    return Texture(img, wid, px, k)


def sign(kind: str, px: int = 64) -> Texture:
    """Traffic sign faces: `stop`, `priority`, `blue` (round blue), `warning`."""
    img = np.full((px, px, 3), 150, np.uint8)
    c = (px // 2, px // 2)
    if kind == "stop":
        cv2.circle(img, c, px // 2 - 1, (190, 12, 12), -1)
        _put_text(img, "STOP", (px // 8, px // 2 + px // 10), px / 90, (255, 255, 255), 2, cv2.FONT_HERSHEY_SIMPLEX)
    elif kind == "blue":
        cv2.circle(img, c, px // 2 - 1, (12, 50, 180), -1)
        cv2.arrowedLine(img, (px // 2, px - px // 5), (px // 2, px // 5), (255, 255, 255), max(2, px // 12), tipLength=0.4)
    elif kind == "priority":
        pts = np.array([[px // 2, 1], [px - 2, px // 2], [px // 2, px - 2], [1, px // 2]])
        cv2.fillPoly(img, [pts], (255, 255, 255))
        cv2.fillPoly(img, [((pts - px // 2) * 0.6 + px // 2).astype(np.int32)], (240, 190, 12))
    else:
        pts = np.array([[px // 2, 2], [px - 2, px - 4], [2, px - 4]])
        cv2.fillPoly(img, [pts], (200, 12, 12))
        cv2.fillPoly(img, [((pts - [px // 2, px * 0.6]) * 0.7 + [px // 2, px * 0.6]).astype(np.int32)], (255, 255, 255))
        _put_text(img, "!", (px // 2 - px // 12, px - px // 5), px / 60, (0, 0, 0), 2, cv2.FONT_HERSHEY_SIMPLEX)
    return Texture(img.astype(np.float32) / 255.0, np.zeros((px, px), np.uint16), px / 0.7)
