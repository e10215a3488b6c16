"""The synthetic city: streets, sidewalks, buildings with textured facades, vegetation, poles, signs,
lights, and dynamic objects (cars, persons, a bus) placed anew for each capture session.

World frame: z up, metres. Every triangle carries a Cityscapes train id and a material.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from semloc.core.labels import ID
from semloc.core.synth import textures
from semloc.core.synth.textures import Texture

# material kinds
PLANAR, ROAD, PAVING, GRASS, SOLID, FOLIAGE, LAMP = range(7)


@dataclass
class Material:
    """How a surface looks. PLANAR maps a texture by (p - origin) . u / . v (metres, v pointing down the
    texture); ROAD uses origin/u/v as the street frame (u along, v across) and `half_width` for markings."""

    kind: int
    color: np.ndarray
    texture: int = -1
    origin: np.ndarray = field(default_factory=lambda: np.zeros(3))
    u: np.ndarray = field(default_factory=lambda: np.array([1.0, 0, 0]))
    v: np.ndarray = field(default_factory=lambda: np.array([0, 0, -1.0]))
    half_width: float = 0.0
    noise_scale: float = 0.3


@dataclass
class Mesh:
    """Triangles with per-triangle label and material ids."""

    vertices: np.ndarray
    triangles: np.ndarray
    labels: np.ndarray
    materials: np.ndarray

    @staticmethod
    def empty() -> "Mesh":
        return Mesh(np.zeros((0, 3)), np.zeros((0, 3), np.int64), np.zeros(0, np.uint8), np.zeros(0, np.int32))


class MeshBuilder:
    def __init__(self) -> None:
        self.v: list[np.ndarray] = []
        self.t: list[np.ndarray] = []
        self.lab: list[np.ndarray] = []
        self.mat: list[np.ndarray] = []
        self.n = 0

    def add(self, verts: np.ndarray, tris: np.ndarray, label: str, material: int) -> None:
        self.v.append(np.asarray(verts, float))
        self.t.append(np.asarray(tris, np.int64) + self.n)
        self.lab.append(np.full(len(tris), ID[label], np.uint8))
        self.mat.append(np.full(len(tris), material, np.int32))
        self.n += len(verts)

    def quad(self, a, b, c, d, label: str, material: int) -> None:
        """Quad a-b-c-d (counter-clockwise seen from the front)."""
        self.add(np.array([a, b, c, d]), np.array([[0, 1, 2], [0, 2, 3]]), label, material)

    def box(self, center, size, yaw: float, label: str, material: int | list[int]) -> None:
        """Axis box of `size` (along, across, height) rotated by yaw about z; center at its base centre.
        `material` may list 5 materials: +x, -x, +y, -y, top."""
        cx, cy, cz = center
        sx, sy, sz = np.asarray(size) / 2
        c, s = np.cos(yaw), np.sin(yaw)
        R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
        corners = np.array([[x, y, z] for z in (0, 2 * sz) for y in (-sy, sy) for x in (-sx, sx)]) @ R.T + [cx, cy, cz]
        faces = [(1, 3, 7, 5), (2, 0, 4, 6), (3, 2, 6, 7), (0, 1, 5, 4), (4, 5, 7, 6)]
        mats = material if isinstance(material, list) else [material] * 5
        for (i, j, k, l), m in zip(faces, mats):
            self.quad(corners[i], corners[j], corners[k], corners[l], label, m)

    def cylinder(self, base, top, radius: float, label: str, material: int, segments: int = 10) -> None:
        base, top = np.asarray(base, float), np.asarray(top, float)
        axis = top - base
        axis /= np.linalg.norm(axis)
        ref = np.array([1.0, 0, 0]) if abs(axis[0]) < 0.9 else np.array([0, 1.0, 0])
        e1 = np.cross(axis, ref)
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(axis, e1)
        ang = np.linspace(0, 2 * np.pi, segments, endpoint=False)
        ring = radius * (np.cos(ang)[:, None] * e1 + np.sin(ang)[:, None] * e2)
        verts = np.concatenate([base + ring, top + ring, [top]])
        tris = []
        for i in range(segments):
            j = (i + 1) % segments
            tris += [[i, j, segments + j], [i, segments + j, segments + i], [segments + i, segments + j, 2 * segments]]
        self.add(verts, np.array(tris), label, material)

    def blob(self, center, radius: float, rng: np.random.Generator, label: str, material: int) -> None:
        """An irregular sphere (tree crown, bush)."""
        import open3d as o3d

        sphere = o3d.geometry.TriangleMesh.create_sphere(radius=1.0, resolution=8)
        v = np.asarray(sphere.vertices)
        bumps = 1.0 + 0.18 * np.sin(v @ rng.normal(size=(3, 3)) * 3.0).sum(1) / 3.0
        self.add(v * (radius * bumps)[:, None] * [1, 1, 0.85] + center, np.asarray(sphere.triangles), label, material)

    def build(self) -> Mesh:
        if not self.v:
            return Mesh.empty()
        return Mesh(np.concatenate(self.v), np.concatenate(self.t), np.concatenate(self.lab), np.concatenate(self.mat))


@dataclass
class Street:
    """A straight street: centreline from `a` to `b` (2-D), half road width, sidewalk width.
    `oneway` = (s0, s1): the stretch, in metres from `a`, where the database drives one way only."""

    a: np.ndarray
    b: np.ndarray
    half: float = 4.0
    sidewalk: float = 3.0
    oneway: tuple[float, float] | None = None

    @property
    def length(self) -> float:
        return float(np.linalg.norm(self.b - self.a))

    @property
    def direction(self) -> np.ndarray:
        return (self.b - self.a) / self.length

    @property
    def normal(self) -> np.ndarray:
        d = self.direction
        return np.array([-d[1], d[0]])

    def point(self, s: float, lateral: float = 0.0) -> np.ndarray:
        return self.a + s * self.direction + lateral * self.normal


@dataclass
class Scene:
    static: Mesh
    leafy: Mesh          # tree crowns (summer)
    bare: Mesh           # bare branches (snow)
    materials: list[Material]
    textures: list[Texture]
    lamps: np.ndarray    # (L, 3) lamp head positions
    streets: list[Street]
    dynamic_palette: dict[str, list[int]]
    window_seed: int


class SceneBuilder:
    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self.materials: list[Material] = []
        self.textures: list[Texture] = []
        self.static, self.leafy, self.bare = MeshBuilder(), MeshBuilder(), MeshBuilder()
        self.lamps: list[np.ndarray] = []
        self.designs: list[tuple[float, float, int]] = []
        self.all_streets: list[Street] = []

    def material(self, kind: int, color, **kw) -> int:
        self.materials.append(Material(kind, np.asarray(color, float), **kw))
        return len(self.materials) - 1

    def texture(self, tex: Texture) -> int:
        self.textures.append(tex)
        return len(self.textures) - 1

    def planar(self, tex_id: int, origin, u, v) -> int:
        return self.material(PLANAR, [1, 1, 1], texture=tex_id, origin=np.asarray(origin, float),
                             u=np.asarray(u, float), v=np.asarray(v, float))


def _wall(b: MeshBuilder, p0, p1, z0: float, z1: float, label: str, mat: int) -> None:
    """Vertical quad from p0 to p1 (2-D), facing left of p0->p1."""
    a, c = np.r_[p0, z0], np.r_[p1, z0]
    b.quad(a, c, np.r_[p1, z1], np.r_[p0, z1], label, mat)


def build_scene(streets: list[Street], rng: np.random.Generator) -> Scene:
    """Lay out the city along `streets`: ground, buildings, vegetation, street furniture."""
    sb = SceneBuilder(rng)
    sb.all_streets = streets
    st = sb.static
    curb, walk_z = sb.material(SOLID, [0.6, 0.6, 0.58], noise_scale=0.1), 0.12
    paving = sb.material(PAVING, [0.62, 0.6, 0.57])
    grass = sb.material(GRASS, [0.25, 0.42, 0.15])
    roof = sb.material(SOLID, [0.3, 0.28, 0.28], noise_scale=0.5)
    backwall = sb.material(SOLID, [0.65, 0.6, 0.55], noise_scale=1.0)
    bark = sb.material(SOLID, [0.3, 0.22, 0.15], noise_scale=0.08)
    metal = sb.material(SOLID, [0.35, 0.37, 0.4], noise_scale=0.2)
    lamp_mat = sb.material(LAMP, [0.9, 0.9, 0.8])
    leaves = [sb.material(FOLIAGE, c) for c in ([0.2, 0.38, 0.12], [0.28, 0.42, 0.1], [0.16, 0.33, 0.16])]
    hedge = sb.material(FOLIAGE, [0.18, 0.36, 0.14])
    light_box = sb.material(SOLID, [0.12, 0.12, 0.1], noise_scale=0.05)
    sign_mats = [sb.texture(textures.sign(k)) for k in ("stop", "blue", "priority", "warning")]

    lo = np.min([np.minimum(s.a, s.b) for s in streets], 0) - 40
    hi = np.max([np.maximum(s.a, s.b) for s in streets], 0) + 40
    st.quad([lo[0], lo[1], -0.05], [hi[0], lo[1], -0.05], [hi[0], hi[1], -0.05], [lo[0], hi[1], -0.05], "terrain", grass)

    def inside_other_road(street: Street, s: float, margin: float) -> bool:
        p = street.point(s)
        for o in streets:
            if o is street:
                continue
            rel = p - o.a
            along, across = rel @ o.direction, rel @ o.normal
            if -margin <= along <= o.length + margin and abs(across) < o.half + margin:
                return True
        return False

    for k, street in enumerate(streets):
        d, n = street.direction, street.normal
        road = sb.material(ROAD, [0.22, 0.22, 0.23], origin=np.r_[street.a, 0.0], u=np.r_[d, 0], v=np.r_[n, 0],
                           half_width=street.half)
        # road pieces, leaving intersections to the first street that covers them
        cuts = [s for s in np.arange(0, street.length + 0.5, 0.5) if k > 0 and inside_other_road(street, s, -0.01)]
        pieces, start = [], -8.0
        if cuts:
            pieces.append((start, min(cuts)))
            start = max(cuts)
        pieces.append((start, street.length + 8.0))
        for s0, s1 in pieces:
            if s1 - s0 < 0.1:
                continue
            a0, a1 = street.point(s0, -street.half), street.point(s1, -street.half)
            b1, b0 = street.point(s1, street.half), street.point(s0, street.half)
            st.quad(np.r_[a0, 0], np.r_[a1, 0], np.r_[b1, 0], np.r_[b0, 0], "road", road)
        for side in (-1, 1):
            _street_side(sb, street, side, inside_other_road, paving, curb, walk_z, grass, roof, backwall, bark,
                         leaves, hedge, metal, lamp_mat, light_box, sign_mats)
    palette = {
        "car": [sb.material(SOLID, c, noise_scale=0.5) for c in
                ([0.7, 0.05, 0.05], [0.05, 0.1, 0.4], [0.85, 0.85, 0.85], [0.1, 0.1, 0.1], [0.5, 0.5, 0.52], [0.1, 0.35, 0.15])],
        "glass": [sb.material(SOLID, [0.06, 0.08, 0.1], noise_scale=0.3)],
        "person": [sb.material(SOLID, c, noise_scale=0.1) for c in
                   ([0.1, 0.1, 0.3], [0.5, 0.1, 0.1], [0.2, 0.2, 0.2], [0.7, 0.6, 0.4], [0.1, 0.3, 0.3])],
        "skin": [sb.material(SOLID, [0.8, 0.6, 0.5], noise_scale=0.05)],
        "bus": [sb.material(SOLID, [0.9, 0.75, 0.1], noise_scale=0.8)],
    }
    return Scene(st.build(), sb.leafy.build(), sb.bare.build(), sb.materials, sb.textures, np.array(sb.lamps).reshape(-1, 3),
                 streets, palette, int(rng.integers(1 << 30)))


def _street_side(sb: SceneBuilder, street: Street, side: int, inside_other_road, paving, curb, walk_z, grass, roof,
                 backwall, bark, leaves, hedge, metal, lamp_mat, light_box, sign_mats) -> None:
    rng, st = sb.rng, sb.static
    d, n = street.direction, street.normal * side
    front = street.half + street.sidewalk
    # sidewalk and curb, cut where another road crosses
    s_values = np.arange(-8.0, street.length + 8.0, 2.0)
    for s0 in s_values:
        s1 = s0 + 2.0
        mid = street.point(s0 + 1.0) + n * (street.half + street.sidewalk / 2)
        if _in_road(mid, street, sb, with_sidewalk=False):  # corner squares are covered by both streets
            continue
        p = lambda s, l: np.r_[street.a + s * d + l * n, walk_z]  # noqa: E731
        quad = [p(s0, street.half), p(s1, street.half), p(s1, front), p(s0, front)]
        if side < 0:
            quad = quad[::-1]
        st.quad(*quad, "sidewalk", paving)
        c0, c1 = street.a + s0 * d + street.half * n, street.a + s1 * d + street.half * n
        _wall(st, c1, c0, 0.0, walk_z, "sidewalk", curb) if side > 0 else _wall(st, c0, c1, 0.0, walk_z, "sidewalk", curb)
    # lots along the frontage
    s = -6.0
    while s < street.length + 6.0:
        reuse = sb.designs and rng.random() < 0.22
        if reuse:
            width, height, tex_id = sb.designs[int(rng.integers(len(sb.designs)))]
        else:
            width, height, tex_id = float(rng.uniform(7, 15)), float(rng.uniform(7, 20)), -1
        mid = street.a + (s + width / 2) * d + (front + 2) * n
        if _in_road(mid, street, sb) or _in_road(street.a + s * d + (front + 2) * n, street, sb) or \
                _in_road(street.a + (s + width) * d + (front + 2) * n, street, sb):
            s += 2.0
            continue
        if rng.random() < 0.18:
            _park(sb, street, side, s, width, front, grass, bark, leaves, hedge)
        else:
            if tex_id < 0:
                tex_id = sb.texture(textures.facade(width, height, rng))
                sb.designs.append((width, height, tex_id))
            _building(sb, street, side, s, width, height, tex_id, front, roof, backwall, mirror=reuse and rng.random() < 0.5)
        s += width + float(rng.uniform(0.0, 0.6))
    # street furniture
    for s_f in np.arange(4.0 + (6.0 if side > 0 else 0.0), street.length, 16.0):
        base2 = street.point(s_f, side * (street.half + 0.4))
        if _in_road(base2, street, sb):
            continue
        top = np.r_[base2, 5.5]
        st.cylinder(np.r_[base2, walk_z], top, 0.08, "pole", metal)
        head = np.r_[base2 - n * 0.9, 5.5]
        st.cylinder(top, head, 0.05, "pole", metal, 6)
        st.box(head - [0, 0, 0.2], (0.6, 0.25, 0.2), np.arctan2(d[1], d[0]), "pole", lamp_mat)
        sb.lamps.append(head - [0, 0, 0.25])
    for s_t in np.arange(10.0 + (8.0 if side < 0 else 0.0), street.length, 14.0):
        if rng.random() < 0.5:
            continue
        base2 = street.point(s_t, side * (street.half + 1.2))
        if _in_road(base2, street, sb):
            continue
        _tree(sb, np.r_[base2, walk_z], bark, leaves)
    for s_s in (float(rng.uniform(8, max(9, street.length / 2))), float(rng.uniform(street.length / 2, street.length - 4))):
        base2 = street.point(s_s, side * (street.half + 0.6))
        if _in_road(base2, street, sb):
            continue
        st.cylinder(np.r_[base2, walk_z], np.r_[base2, 2.9], 0.05, "pole", metal, 8)
        facing = -d * side  # the sign faces the traffic of this side
        yaw = np.arctan2(facing[1], facing[0])
        tex = sign_mats[int(rng.integers(len(sign_mats)))]
        centre = np.r_[base2, 2.9]
        right = np.array([-facing[1], facing[0], 0.0])
        mat = sb.planar(tex, centre + np.r_[facing * 0.03, 0] - right * 0.35 + [0, 0, 0.7], right, [0, 0, -1.0])
        st.box(centre, (0.04, 0.7, 0.7), yaw, "traffic sign", [mat, metal, metal, metal, metal])
    if side > 0:  # one traffic light per street, near its start
        base2 = street.point(2.0, street.half + 0.5)
        st.cylinder(np.r_[base2, walk_z], np.r_[base2, 3.2], 0.07, "pole", metal, 8)
        st.box(np.r_[base2, 3.2], (0.3, 0.3, 0.9), np.arctan2(d[1], d[0]), "traffic light", light_box)


def _in_road(p2: np.ndarray, street: Street, sb: SceneBuilder, with_sidewalk: bool = True) -> bool:
    """Is a 2-D point on another street's road (or its sidewalk), where nothing else is built?"""
    for o in sb.all_streets:
        if o is street:
            continue
        rel = p2 - o.a
        along, across = rel @ o.direction, rel @ o.normal
        if -12 <= along <= o.length + 12 and abs(across) < o.half + (o.sidewalk + 0.05 if with_sidewalk else 0.0):
            return True
    return False


def _building(sb, street, side, s, width, height, tex_id, front, roof, backwall, mirror: bool) -> None:
    rng, st = sb.rng, sb.static
    d, n = street.direction, street.normal * side
    depth = float(rng.uniform(9, 13))
    p0 = street.a + s * d + front * n          # front-left corner, seen from the street
    p1 = p0 + width * d
    if side > 0:
        p0, p1 = p1, p0  # keep the facade's left edge at p0 when seen from the street
    along = (p1 - p0) / np.linalg.norm(p1 - p0)
    u = -along if mirror else along
    origin = np.r_[p1 if mirror else p0, height]
    front_mat = sb.planar(tex_id, origin, np.r_[u, 0], [0, 0, -1.0])
    _wall(st, p0, p1, 0.0, height, "building", front_mat)
    b0, b1 = p0 + depth * n, p1 + depth * n
    side_tex = sb.texture(textures.side_wall(depth, height, rng))
    left = sb.planar(side_tex, np.r_[b0, height], np.r_[-n, 0], [0, 0, -1.0])
    right = sb.planar(side_tex, np.r_[p1, height], np.r_[n, 0], [0, 0, -1.0])
    _wall(st, b0, p0, 0.0, height, "building", left)
    _wall(st, p1, b1, 0.0, height, "building", right)
    _wall(st, b1, b0, 0.0, height, "building", backwall)
    st.quad(np.r_[p0, height], np.r_[p1, height], np.r_[b1, height], np.r_[b0, height], "building", roof)


def _park(sb, street, side, s, width, front, grass, bark, leaves, hedge) -> None:
    rng, st = sb.rng, sb.static
    d, n = street.direction, street.normal * side
    a = street.a + s * d + front * n
    corners = [a, a + width * d, a + width * d + 14 * n, a + 14 * n]
    if side < 0:
        corners = corners[::-1]
    st.quad(*[np.r_[c, 0.1] for c in corners], "terrain", grass)
    yaw = np.arctan2(d[1], d[0])
    if rng.random() < 0.7:
        st.box(np.r_[a + (width / 2) * d + 0.6 * n, 0.1], (width * 0.8, 0.7, 0.9), yaw, "vegetation", hedge)
    for _ in range(int(rng.integers(1, 4))):
        p = a + float(rng.uniform(1.5, width - 1.5)) * d + float(rng.uniform(3, 12)) * n
        _tree(sb, np.r_[p, 0.1], bark, leaves)


def _tree(sb: SceneBuilder, base: np.ndarray, bark: int, leaves: list[int]) -> None:
    rng = sb.rng
    h = float(rng.uniform(2.3, 3.5))
    r = float(rng.uniform(1.6, 2.6))
    top = base + [0, 0, h]
    sb.static.cylinder(base, top, float(rng.uniform(0.12, 0.22)), "vegetation", bark, 8)
    sb.leafy.blob(top + [0, 0, r * 0.75], r, rng, "vegetation", leaves[int(rng.integers(len(leaves)))])
    for _ in range(int(rng.integers(4, 7))):  # bare branches for winter
        direction = np.r_[rng.normal(size=2), rng.uniform(0.8, 1.6)]
        direction /= np.linalg.norm(direction)
        sb.bare.cylinder(top - [0, 0, 0.3], top + direction * r * 1.2, 0.05, "vegetation", bark, 6)


def dynamic_objects(scene: Scene, rng: np.random.Generator, avoid: np.ndarray, density: float = 1.0) -> Mesh:
    """Cars parked along the kerbs, persons on sidewalks and one bus in a lane, kept away from `avoid`
    (camera centres of the capture session, (N, 3)) so that no camera sits inside or against an object."""
    mb = MeshBuilder()
    pal = scene.dynamic_palette
    avoid2 = np.asarray(avoid, float)[:, :2] if len(avoid) else np.zeros((0, 2))

    def free(p2, r):
        return len(avoid2) == 0 or np.min(np.linalg.norm(avoid2 - p2, axis=1)) > r

    for street in scene.streets:
        yaw = np.arctan2(street.direction[1], street.direction[0])
        for side in (-1, 1):
            s = float(rng.uniform(0, 6))
            while s < street.length - 3:
                if rng.random() < 0.55 * density:
                    p = street.point(s, side * (street.half - 1.05))
                    if free(p, 7.0):
                        body = pal["car"][int(rng.integers(len(pal["car"])))]
                        mb.box(np.r_[p, 0.25], (4.2, 1.8, 0.75), yaw, "car", body)
                        mb.box(np.r_[p - 0.2 * street.direction, 1.0], (2.3, 1.6, 0.55), yaw, "car", pal["glass"][0])
                s += float(rng.uniform(5.0, 11.0))
            s = float(rng.uniform(0, 8))
            while s < street.length:
                if rng.random() < 0.5 * density:
                    p = street.point(s, side * (street.half + float(rng.uniform(0.8, 2.6))))
                    if free(p, 5.0):
                        cloth = pal["person"][int(rng.integers(len(pal["person"])))]
                        py = float(rng.uniform(0, 2 * np.pi))
                        mb.box(np.r_[p, 0.12], (0.3, 0.35, 0.85), py, "person", pal["person"][2])
                        mb.box(np.r_[p, 0.97], (0.3, 0.45, 0.65), py, "person", cloth)
                        mb.box(np.r_[p, 1.62], (0.22, 0.2, 0.24), py, "person", pal["skin"][0])
                s += float(rng.uniform(6.0, 16.0))
    street = scene.streets[int(rng.integers(len(scene.streets)))]
    for _ in range(20):
        s = float(rng.uniform(8, street.length - 8))
        p = street.point(s, float(rng.choice([-1.9, 1.9])))
        if free(p, 8.0):
            yaw = np.arctan2(street.direction[1], street.direction[0])
            mb.box(np.r_[p, 0.3], (11.0, 2.5, 1.4), yaw, "bus", pal["bus"][0])
            mb.box(np.r_[p, 1.7], (10.9, 2.45, 1.0), yaw, "bus", pal["glass"][0])
            mb.box(np.r_[p, 2.7], (11.0, 2.5, 0.4), yaw, "bus", pal["bus"][0])
            break
    return mb.build()
