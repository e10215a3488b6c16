"""Ray-cast rendering of the synthetic city with open3d's RaycastingScene (CPU).

Per image: RGB (uint8), z-depth in metres (float32, 0 = sky), Cityscapes train ids (uint8). Rays go
through pixel centres in COLMAP's convention ((0.5, 0.5) is the centre of the top-left pixel), with
z = 1 in the camera frame, so the ray parameter of a hit is its z-depth.

With `supersample=s` > 1 the colour integrates over the pixel, as a real sensor does: s x s rays on a
regular grid inside each pixel are shaded and averaged (a box filter) before the sensor model. Depth
and labels stay those of the ray through the pixel centre, so the ground truth is exact at the pixel
centre, where `lift` reads it.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import cv2
import numpy as np

from semloc.core.errors import SemlocError
from semloc.core.labels import ID
from semloc.core.synth.noise import fbm, hash01
from semloc.core.synth.scene import FOLIAGE, GRASS, LAMP, PAVING, PLANAR, ROAD, Mesh, Scene
from semloc.core.types import Camera, Pose

SKY = ID["sky"]


@dataclass(frozen=True)
class Condition:
    """Illumination, weather and sensor of one capture condition."""

    name: str
    sun_azimuth: float = 135.0        # degrees from +x towards +y
    sun_elevation: float = 50.0
    sun: tuple[float, float, float] = (1.0, 0.97, 0.9)   # sun radiance (0 = overcast/night)
    ambient: tuple[float, float, float] = (0.38, 0.42, 0.5)
    sky_zenith: tuple[float, float, float] = (0.3, 0.5, 0.95)
    sky_horizon: tuple[float, float, float] = (0.75, 0.85, 1.0)
    clouds: float = 0.35
    lamps: float = 0.0                # street lamp power
    windows: float = 0.0              # fraction of windows lit
    window_power: float = 0.0
    snow: bool = False
    fog_distance: float = 0.0         # metres for 63% fog; 0 = none
    fog: tuple[float, float, float] = (0.75, 0.77, 0.8)
    auto_exposure: float = 0.0        # target mean brightness (0 = fixed exposure 1)
    max_gain: float = 1.0
    noise: float = 0.004              # read noise (linear units, after gain)
    shot_noise: float = 0.004
    blur: float = 0.0                 # Gaussian sigma, pixels
    motion_blur: int = 0              # horizontal kernel length, pixels
    gamma: float = 2.2
    cast: tuple[float, float, float] = (1.0, 1.0, 1.0)
    jpeg_quality: int = 95
    trees: str = "leafy"
    # night-calibration options (docs/synthetic.md); their defaults change nothing
    lamp_tint: float = 0.0            # per-lamp colour spread: 0 = every lamp sodium-orange, 1 = sodium to cold LED white
    bloom: float = 0.0                # veiling glare: this share of the light above `bloom_knee` spread by a wide blur
    bloom_knee: float = 0.7
    bloom_sigma: float = 12.0         # pixels
    noise_grain: float = 0.0          # spatial correlation of the noise, pixels (demosaicing and denoising blotches)
    vignette: float = 0.0             # brightness lost at the image corners (0.3 = 30 %)
    lamp_shadows: bool = False        # street lamps cast shadows (poles, trees, people, cars)


CONDITIONS: dict[str, Condition] = {
    "db": Condition("db"),
    "day": Condition("day", sun_azimuth=245.0, sun_elevation=32.0, sun=(1.05, 1.0, 0.92), clouds=0.5),
    "dusk": Condition(
        "dusk", sun_azimuth=290.0, sun_elevation=5.0, sun=(0.55, 0.3, 0.12), ambient=(0.1, 0.09, 0.13),
        sky_zenith=(0.12, 0.12, 0.3), sky_horizon=(0.9, 0.45, 0.2), clouds=0.2, lamps=0.6, windows=0.25,
        window_power=0.5, auto_exposure=0.3, max_gain=2.5, noise=0.012, shot_noise=0.012, blur=0.6, gamma=2.4,
        jpeg_quality=90,
    ),
    "snow": Condition(
        "snow", sun=(0.0, 0.0, 0.0), ambient=(0.85, 0.87, 0.92), sky_zenith=(0.78, 0.8, 0.84),
        sky_horizon=(0.86, 0.87, 0.9), clouds=0.1, snow=True, trees="bare", noise=0.006, gamma=2.2,
    ),
    "fog": Condition(
        "fog", sun=(0.15, 0.15, 0.14), ambient=(0.6, 0.62, 0.66), sky_zenith=(0.75, 0.77, 0.8),
        sky_horizon=(0.75, 0.77, 0.8), clouds=0.0, fog_distance=28.0, noise=0.006, blur=0.5,
    ),
    # the night of worlds before the calibration (FORMAT_VERSION 2): `semloc synth night=night_v1` renders them
    "night_v1": Condition(
        "night_v1", sun=(0.0, 0.0, 0.0), ambient=(0.004, 0.005, 0.009), sky_zenith=(0.004, 0.005, 0.012),
        sky_horizon=(0.025, 0.02, 0.018), clouds=0.0, lamps=7.0, windows=0.45, window_power=0.9,
        auto_exposure=0.22, max_gain=10.0, noise=0.025, shot_noise=0.035, blur=1.1, motion_blur=5, gamma=2.8,
        cast=(1.0, 0.78, 0.5), jpeg_quality=80,
    ),
}
# a candidate of the calibration, kept for its tables: brighter exposure and more noise, glare, vignetting, mixed
# lamp colours, heavier JPEG, and blotchy noise (which breaks LightGlue more than real nights do)
CONDITIONS["night_v2"] = dataclasses.replace(
    CONDITIONS["night_v1"], name="night_v2", auto_exposure=0.32, max_gain=24.0, noise=0.03, shot_noise=0.05,
    cast=(1.0, 0.85, 0.62), jpeg_quality=75, lamp_tint=1.0, bloom=0.35, noise_grain=0.8, vignette=0.3)
# the night every preset renders, calibrated against real day-night pairs (docs/synthetic.md,
# benchmarks/night_calibration.py): night_v2 without its blotchy noise, and lamps that cast shadows
CONDITIONS["night"] = dataclasses.replace(CONDITIONS["night_v2"], name="night", noise_grain=0.0, lamp_shadows=True)


def sample(image: np.ndarray, col: np.ndarray, row: np.ndarray, interp: int) -> np.ndarray:
    """Values of `image` at float (col, row) positions (texel centres at integers), reflected at borders."""
    n, width = len(col), 1024
    pad = (-n) % width
    mx = np.pad(col.astype(np.float32), (0, pad)).reshape(-1, width)  # cv2.remap needs maps under 32767 rows
    my = np.pad(row.astype(np.float32), (0, pad)).reshape(-1, width)
    out = cv2.remap(image, mx, my, interp, borderMode=cv2.BORDER_REFLECT)
    return out.reshape(-1, *image.shape[2:])[:n]


def sun_direction(c: Condition) -> np.ndarray:
    az, el = np.radians(c.sun_azimuth), np.radians(c.sun_elevation)
    return np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])


class Renderer:
    """Renders one capture session: the static city, its tree variant and that session's dynamic objects."""

    def __init__(self, scene: Scene, trees: str = "leafy", dynamic: Mesh | None = None) -> None:
        import open3d as o3d

        self.scene = scene
        meshes = [scene.static, scene.leafy if trees == "leafy" else scene.bare]
        if dynamic is not None and len(dynamic.triangles):
            meshes.append(dynamic)
        self.rc = o3d.t.geometry.RaycastingScene()
        self.offsets = []
        labels, mats, total = [], [], 0
        for m in meshes:
            if not len(m.triangles):
                continue
            gid = self.rc.add_triangles(
                o3d.core.Tensor(m.vertices.astype(np.float32)), o3d.core.Tensor(m.triangles.astype(np.uint32))
            )
            assert gid == len(self.offsets)
            self.offsets.append(total)
            total += len(m.triangles)
            labels.append(m.labels)
            mats.append(m.materials)
        self.labels = np.concatenate(labels)
        self.mats = np.concatenate(mats)
        self.offsets = np.array(self.offsets, np.int64)

    def cast(self, camera: Camera, pose: Pose, offset: tuple[float, float] = (0.5, 0.5)) -> dict[str, np.ndarray]:
        """Hit data of every pixel: world point, normal, ray direction, z-depth, triangle index (-1 = sky).
        `offset` is where in each pixel the ray passes ((0.5, 0.5): the centre)."""
        import open3d as o3d

        w, h = camera.width, camera.height
        u, v = np.meshgrid(np.arange(w) + offset[0], np.arange(h) + offset[1])
        rays_cam = np.stack([u.ravel(), v.ravel()], 1)
        xy = camera.pixel_rays(rays_cam)
        dirs = np.concatenate([xy, np.ones((len(xy), 1))], 1) @ pose.R  # R^T applied to each row
        origin = np.broadcast_to(pose.center, dirs.shape)
        rays = np.concatenate([origin, dirs], 1).astype(np.float32)
        ans = self.rc.cast_rays(o3d.core.Tensor(rays))
        t = ans["t_hit"].numpy().astype(np.float64)
        hit = np.isfinite(t)
        gid = ans["geometry_ids"].numpy().astype(np.int64)
        prim = ans["primitive_ids"].numpy().astype(np.int64)
        tri = np.where(hit, self.offsets[np.where(hit, gid, 0)] + prim, -1)
        normals = ans["primitive_normals"].numpy().astype(np.float64)
        flip = np.sum(normals * dirs, 1) > 0
        normals[flip] *= -1
        t_safe = np.where(hit, t, 0.0)
        return {"points": origin + dirs * t_safe[:, None], "normals": normals, "dirs": dirs, "depth": t_safe, "tri": tri,
                "center": pose.center}

    def render(self, camera: Camera, pose: Pose, cond: Condition, seed: int,
               supersample: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(rgb (H, W, 3) uint8, depth (H, W) float32 z in metres, labels (H, W) uint8) of one view;
        the colour is the mean of `supersample`^2 rays per pixel."""
        if supersample < 1:
            raise SemlocError(f"supersample must be at least 1, got {supersample}")
        h, w = camera.height, camera.width
        g = self.cast(camera, pose)
        hit = g["tri"] >= 0
        labels = np.full(h * w, SKY, np.uint8)
        labels[hit] = self.labels[g["tri"][hit]]
        if supersample == 1:
            radiance = self._radiance(g, cond)
        else:
            steps = (np.arange(supersample) + 0.5) / supersample
            radiance = np.zeros((h * w, 3), np.float32)
            for dy in steps:
                for dx in steps:
                    radiance += self._radiance(self.cast(camera, pose, (dx, dy)), cond)
            radiance /= supersample**2
        rgb = self._sensor(radiance.reshape(h, w, 3), cond, np.random.default_rng(seed))
        return rgb, g["depth"].reshape(h, w).astype(np.float32), labels.reshape(h, w)

    def _radiance(self, g: dict, cond: Condition) -> np.ndarray:
        """(N, 3) linear radiance arriving along each ray of a cast, fog included."""
        hit = g["tri"] >= 0
        radiance = np.zeros((len(hit), 3), np.float32)
        radiance[~hit] = self._sky(g["dirs"][~hit], cond)
        radiance[hit] = self._surface(g, hit, cond)
        if cond.fog_distance > 0:
            dist = g["depth"] * np.linalg.norm(g["dirs"], axis=1)
            trans = np.where(hit, np.exp(-dist / cond.fog_distance), 0.0)[:, None].astype(np.float32)
            radiance = radiance * trans + np.asarray(cond.fog, np.float32) * (1 - trans)
        return radiance

    # -- shading ---------------------------------------------------------------------------------
    def _sky(self, dirs: np.ndarray, c: Condition) -> np.ndarray:
        d = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
        elev = np.clip(d[:, 2], 0, 1)[:, None] ** 0.6
        col = np.asarray(c.sky_horizon) * (1 - elev) + np.asarray(c.sky_zenith) * elev
        if c.clouds > 0:
            proj = d[:, :2] / np.maximum(d[:, 2:3], 0.05) * 3.0
            cl = fbm(np.c_[proj, np.zeros(len(d))], 7, 1.5, 4)
            cover = np.clip((cl - (1 - c.clouds)) * 3, 0, 1)[:, None]
            col = col * (1 - cover) + cover * (0.9 * np.asarray(c.sky_horizon) + 0.1)
        return col.astype(np.float32)

    def _surface(self, g: dict, hit: np.ndarray, c: Condition) -> np.ndarray:
        sc = self.scene
        tri = g["tri"][hit]
        mat_ids = self.mats[tri]
        p, n = g["points"][hit], g["normals"][hit]
        albedo = np.zeros((len(tri), 3), np.float32)
        emission = np.zeros((len(tri), 3), np.float32)
        kinds = np.array([m.kind for m in sc.materials])[mat_ids]
        for mid in np.unique(mat_ids):
            sel = np.nonzero(mat_ids == mid)[0]
            m = sc.materials[mid]
            q = p[sel]
            if m.kind == PLANAR:
                tex = sc.textures[m.texture]
                rel = q - m.origin
                col = (rel @ m.u) * tex.px_per_m - 0.5
                row = (rel @ m.v) * tex.px_per_m - 0.5
                albedo[sel] = sample(tex.albedo, col, row, cv2.INTER_LINEAR)
                if c.windows > 0 and tex.num_windows:
                    ids = sample(tex.window_ids, col + 0.5, row + 0.5, cv2.INTER_NEAREST)
                    lit = (ids > 0) & (hash01(np.full_like(ids, mid, dtype=np.int64), ids.astype(np.int64), np.zeros_like(ids, np.int64),
                                              sc.window_seed) < c.windows)
                    glow = np.array([1.0, 0.78, 0.45], np.float32) * c.window_power
                    emission[sel[lit]] = glow * (0.6 + 0.4 * albedo[sel[lit]].mean(1, keepdims=True) / 0.3)
            elif m.kind == ROAD:
                albedo[sel] = self._road(q, m)
            elif m.kind == PAVING:
                albedo[sel] = self._paving(q, m)
            elif m.kind == GRASS:
                t = fbm(q, 11, 0.15, 3)[:, None] * 0.6 + fbm(q, 12, 2.0, 2)[:, None] * 0.4
                albedo[sel] = m.color * (0.6 + 0.8 * t)
            elif m.kind == FOLIAGE:
                t = fbm(q, 13 + mid, 0.12, 3)[:, None]
                albedo[sel] = m.color * (0.3 + 1.4 * t**1.5)
            else:  # SOLID, LAMP
                t = fbm(q, 17 + mid, m.noise_scale, 3)[:, None]
                albedo[sel] = m.color * (0.8 + 0.4 * t)
                if m.kind == LAMP and c.lamps > 0:
                    emission[sel] = np.array([1.0, 0.85, 0.55]) * min(1.0, c.lamps)
        if c.snow:
            albedo = self._snow(albedo, p, n, kinds)
        light = np.broadcast_to(np.asarray(c.ambient, np.float32), albedo.shape).copy()
        light *= (0.75 + 0.25 * n[:, 2:3]).astype(np.float32)  # sky light comes from above
        if max(c.sun) > 0:
            s = sun_direction(c)
            lam = np.clip(n @ s, 0, None)
            lit = lam > 0
            if lit.any():
                import open3d as o3d

                origins = p[lit] + n[lit] * 0.03
                rays = np.concatenate([origins, np.broadcast_to(s, origins.shape)], 1).astype(np.float32)
                occluded = self.rc.test_occlusions(o3d.core.Tensor(rays)).numpy().astype(bool)
                lam[np.nonzero(lit)[0][occluded]] = 0.0
            light += lam[:, None].astype(np.float32) * np.asarray(c.sun, np.float32)
        if c.lamps > 0 and len(sc.lamps):
            light += self._lamps(p, n, c.lamps, g["center"], c.lamp_tint, c.lamp_shadows)
        return albedo * light + emission

    def _lamps(self, p: np.ndarray, n: np.ndarray, power: float, center: np.ndarray, tint: float = 0.0,
               shadows: bool = False) -> np.ndarray:
        out = np.zeros((len(p), 3), np.float32)
        sodium, led = np.array([1.0, 0.8, 0.5], np.float32), np.array([0.85, 0.92, 1.0], np.float32)
        p, n = p.astype(np.float32), n.astype(np.float32)
        near_view = np.linalg.norm(self.scene.lamps - center, axis=1) < 70.0     # the rest is fog-dark
        lamps = self.scene.lamps[near_view]
        index = np.nonzero(near_view)[0]
        for lamp, k in zip(lamps.astype(np.float32), index):
            color = sodium
            if tint > 0:   # a fixed colour per lamp (a city's mix of old sodium and new LED heads)
                mix = tint * float(hash01(np.array([k]), np.array([0]), np.array([0]), 51)[0])
                color = ((1 - mix) * sodium + mix * led).astype(np.float32)
            d = lamp - p
            dist2 = np.sum(d * d, 1)
            near = dist2 < 40.0**2
            if not near.any():
                continue
            cosang = np.clip(np.sum(d[near] * n[near], 1) / np.sqrt(dist2[near]), 0, None)
            down = np.clip(d[near, 2] / np.sqrt(dist2[near]), 0, None) ** 0.5  # lamps shine downwards (p below lamp)
            gain = cosang * down
            if shadows:
                gain[self._occluded(p[near], n[near], d[near], (gain > 0) & (dist2[near] > 0.4**2))] = 0.0
            out[near] += (power * gain / (dist2[near] + 1.0))[:, None].astype(np.float32) * color
        return out

    def _occluded(self, p: np.ndarray, n: np.ndarray, d: np.ndarray, lit: np.ndarray) -> np.ndarray:
        """Which points `p` (with normals n) have something between them and the light at p + d; only the
        `lit` ones are tested. The segment stops 0.4 m short of the light (its own head is no shadow)."""
        import open3d as o3d

        out = np.zeros(len(p), bool)
        idx = np.nonzero(lit)[0]
        if not len(idx):
            return out
        dist = np.linalg.norm(d[idx], axis=1, keepdims=True)
        seg = d[idx] * np.clip(dist - 0.4, 0, None) / dist    # t in [0, 1] covers the segment
        rays = np.concatenate([p[idx] + n[idx] * 0.03, seg], 1).astype(np.float32)
        out[idx] = self.rc.test_occlusions(o3d.core.Tensor(rays), tnear=0.0, tfar=1.0).numpy().astype(bool)
        return out

    @staticmethod
    def _road(q: np.ndarray, m) -> np.ndarray:
        rel = q - m.origin
        s, l = rel @ m.u, rel @ m.v
        grain = fbm(q, 21, 0.04, 2)
        mid = fbm(q, 24, 0.35, 3)
        patches = fbm(q, 22, 3.0, 3)
        base = m.color[None] * (0.45 + 0.5 * grain[:, None] + 0.6 * mid[:, None] + 0.4 * (patches[:, None] - 0.5))
        stain = fbm(q, 25, 0.8, 2) > 0.68  # tar patches and oil stains
        base[stain] *= 0.6
        dash = (np.abs(l) < 0.07) & (np.mod(s, 6.0) < 3.0)
        edge = np.abs(np.abs(l) - (m.half_width - 0.35)) < 0.07
        mark = (dash | edge) & (s > 0)
        wear = fbm(q, 23, 0.3, 2) > 0.3
        base[mark & wear] = 0.8 + 0.1 * grain[mark & wear, None]
        return base.astype(np.float32)

    @staticmethod
    def _paving(q: np.ndarray, m) -> np.ndarray:
        tile = 0.5
        ix, iy = np.floor(q[:, 0] / tile), np.floor(q[:, 1] / tile)
        fx, fy = q[:, 0] / tile - ix, q[:, 1] / tile - iy
        jitter = hash01(ix.astype(np.int64), iy.astype(np.int64), np.zeros_like(ix, np.int64), 31)
        grout = (fx < 0.04) | (fy < 0.04)
        col = m.color[None] * (0.6 + 0.55 * jitter[:, None] + 0.35 * fbm(q, 32, 0.06, 2)[:, None])
        col[grout] *= 0.55
        return col.astype(np.float32)

    @staticmethod
    def _snow(albedo: np.ndarray, p: np.ndarray, n: np.ndarray, kinds: np.ndarray) -> np.ndarray:
        up = np.clip((n[:, 2] - 0.55) / 0.3, 0, 1)
        cover = up * np.clip(0.55 + 0.6 * fbm(p, 41, 1.5, 3), 0, 1)
        cover = np.where(kinds == ROAD, cover * np.clip(fbm(p, 42, 0.8, 2) * 1.6 - 0.2, 0, 1), cover)  # tyre tracks
        snow = (0.92 + 0.06 * fbm(p, 43, 0.05, 2))[:, None]
        return (albedo * (1 - cover[:, None]) + snow * cover[:, None]).astype(np.float32)

    @staticmethod
    def _sensor(img: np.ndarray, c: Condition, rng: np.random.Generator) -> np.ndarray:
        gain = 1.0
        if c.auto_exposure > 0:
            gain = float(np.clip(c.auto_exposure / max(float(np.mean(img)), 1e-6), 1.0, c.max_gain))
        img = img * gain * np.asarray(c.cast, np.float32)
        if c.bloom > 0:          # light scattered in the lens: bright sources veil their surroundings
            excess = np.clip(img - c.bloom_knee, 0, None)
            img = img + c.bloom * cv2.GaussianBlur(excess, (0, 0), c.bloom_sigma)
        if c.vignette > 0:
            h, w = img.shape[:2]
            yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
            r2 = ((xx - w / 2) / (w / 2)) ** 2 + ((yy - h / 2) / (h / 2)) ** 2
            img = img * (1 - c.vignette * np.clip(r2 / 2, 0, 1))[..., None]
        if c.blur > 0:
            img = cv2.GaussianBlur(img, (0, 0), c.blur)
        if c.motion_blur > 1:
            img = cv2.filter2D(img, -1, np.full((1, c.motion_blur), 1.0 / c.motion_blur, np.float32))
        sigma = c.noise + c.shot_noise * np.sqrt(np.clip(img, 0, None))
        field = rng.normal(size=img.shape).astype(np.float32)
        if c.noise_grain > 0:     # blotchy noise: the same draw, low-passed and scaled back to unit deviation
            field = cv2.GaussianBlur(field, (0, 0), c.noise_grain)
            field /= max(float(field.std()), 1e-6)
        img = img + field * sigma
        img = np.clip(img, 0, 1) ** (1.0 / c.gamma)
        return (img * 255 + 0.5).astype(np.uint8)
