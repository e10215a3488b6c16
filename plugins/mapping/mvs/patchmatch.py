"""PatchMatch multi-view stereo in torch: one code path on CPU and CUDA.

    per reference image:  source views from the sparse model (shared points, triangulation angle)
      -> random depth (uniform in inverse depth) and normal per pixel
      -> iterations of: propagation (every pixel tries the planes of neighbours at distance 1 and 5,
         all pixels at once) and random refinement (perturbed depth/normal, new depth, new normal)
      -> cost = 1 - bilaterally weighted NCC over a sparse patch, per source view, the patch warped by
         the plane-induced homography (exact, or to first order about the pixel); the views are
         aggregated by the mean of the best half (a view where the pixel is occluded drops out); on a CPU
         one compiled pass per pixel computes it (kernel.py), on CUDA the tensor code below
      -> geometric-consistency iterations (refine_geometric, COLMAP's geom_consistency): + forward-backward
         reprojection error through the source views' photometric depth maps
    filter: a depth is kept when its reprojection agrees with at least N neighbour depth maps within a
    relative tolerance tau ((d_R - d_N) / d_N < tau), the paper's permissive N = 1 by default.

Only one reference image's hypotheses and one candidate's per-view costs are in memory at a time
(about H*W*(samples + 10) floats per source view); nothing is kept across reference images except the
depth maps themselves.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F


@dataclass(frozen=True)
class PatchMatchConf:
    num_sources: int = 5            # source views per reference image
    levels: int = 3                 # coarse-to-fine pyramid: each level halves the resolution
    iterations: int = 3             # photometric propagation + refinement rounds per coarse level
    fine_iterations: int = 1        # rounds at full resolution
    blur: float = 0.8               # Gaussian sigma (pixels) applied to the grey images against sensor noise
    warp: str = "exact"             # patch warp: exact (the plane's homography divided per sample, as COLMAP) or
                                    # first_order (linearized about each pixel: the torch kernel's cheaper option)
    fine_candidates: str = "all"    # rounds that start from earlier planes (the full-resolution photometric round and the
                                    # geometric rounds): all (propagation at 1 and 5 px, refinement, random depth, random
                                    # normal, as every round) or local (propagation at 1 px and refinement only)
    geom_iterations: int = 2        # map=mvs: rounds with geometric consistency after all photometric maps (0 = none)
    geom_weight: float = 0.3        # cost += weight * min(reprojection error, geom_max_error) / geom_max_error
    geom_max_error: float = 3.0     # pixels
    patch_radius: int = 4           # half window (pixels)
    patch_step: int = 2             # sample every step-th pixel of the window: (2r/step + 1)^2 samples
    sigma_color: float = 0.12       # bilateral weight on grey-level difference to the centre (in [0, 1])
    sigma_spatial: float = 3.0      # bilateral weight on distance to the centre (pixels)
    best_views: int | None = None   # views aggregated per pixel (None = ceil(sources / 2))
    min_tri_angle_deg: float = 1.0  # view selection: points seen under less parallax do not count
    depth_margin: float = 0.25      # depth range = sparse points' 1st..99th percentile widened by this (COLMAP's rule)
    depth_near: float = 0.5         # ... and starting no farther than this times the nearest sparse point (0 = COLMAP's
                                    # rule alone: the near road of a street capture has no sparse points, docs/mvs_log.md)
    scale: float = 1.0              # run on images resized by this factor (depth returned at full size)
    # ... and at most this many pixels on the database images' longest side (a smaller scale is then used and
    # logged; COLMAP's automatic reconstruction caps at 1600 for medium quality). null: no cap. The default
    # world's 640 px images are under it; a 12-MP photo goes to 1600 px instead of minutes per image
    max_image_size: int | None = 1600
    max_cost: float | None = None   # before the filter: drop a photometric cost above this (cost in [0, 2]; None = keep
                                    # every depth, the paper; 0.7 = semloc's earlier cut, docs/mvs_log.md measures it)
    min_views: int = 1              # filter: N
    tau: float = 0.01               # filter: relative depth tolerance
    filter_sample: str = "nearest"  # filter: the neighbour's depth at the projected point: nearest (the pixel it falls
                                    # in) or bilinear (interpolated where the 4 pixels around it have a depth: a
                                    # slanted surface at a coarse scale=, not the paper's; docs/speed.md measures it)
    upsample: str = "nearest"       # the filtered depth resampled at the camera's pixels: nearest (the PatchMatch pixel
                                    # each falls in) or bilinear (inverse depth between the 4 pixel centres on the
                                    # nearest's surface: exact on planes; at scale < 1 a staircase otherwise)
    device: str = "cpu"
    kernel: str = "auto"            # the matching cost: torch (any device), numba (CPU, compiled per pixel:
                                    # kernel.py, the same cost), auto = numba on a CPU, torch on CUDA
    seed: int = 0

    def __post_init__(self) -> None:
        if self.levels < 1 or self.fine_iterations < 1:
            raise ValueError("levels >= 1 and fine_iterations >= 1 are required")
        if self.num_sources < 1 or self.iterations < 1 or self.patch_radius < 1 or self.patch_step < 1:
            raise ValueError("num_sources, iterations, patch_radius and patch_step must be >= 1")
        if self.warp not in ("first_order", "exact"):
            raise ValueError(f"warp must be first_order or exact, got {self.warp!r}")
        if self.kernel not in ("auto", "torch", "numba"):
            raise ValueError(f"kernel must be auto, torch or numba, got {self.kernel!r}")
        if self.fine_candidates not in ("all", "local"):
            raise ValueError(f"fine_candidates must be all or local, got {self.fine_candidates!r}")
        if self.min_views < 1 or self.tau <= 0 or not 0 < self.scale <= 1:
            raise ValueError("min_views >= 1, tau > 0 and 0 < scale <= 1 are required")
        if self.filter_sample not in ("nearest", "bilinear"):
            raise ValueError(f"filter_sample must be nearest or bilinear, got {self.filter_sample!r}")
        if self.upsample not in ("nearest", "bilinear"):
            raise ValueError(f"upsample must be nearest or bilinear, got {self.upsample!r}")
        if self.max_image_size is not None and self.max_image_size < 32:
            raise ValueError(f"max_image_size must be >= 32 pixels or null, got {self.max_image_size}")


@dataclass
class View:
    """A pinhole view: grey image (H, W) in [0, 1], K (3, 3), cam_from_world R (3, 3), t (3,)."""

    gray: torch.Tensor
    K: torch.Tensor
    R: torch.Tensor
    t: torch.Tensor

    @property
    def center(self) -> torch.Tensor:
        return -self.R.T @ self.t


def make_view(gray: np.ndarray, K: np.ndarray, R: np.ndarray, t: np.ndarray, device: torch.device, scale: float = 1.0,
              blur: float = 0.0) -> View:
    import cv2

    g = gray.astype(np.float32) / (255.0 if gray.dtype == np.uint8 else 1.0)
    if blur > 0:
        g = cv2.GaussianBlur(g, (0, 0), blur)
    g, K = resized(g, np.array(K, np.float64), scale)
    f = lambda a: torch.tensor(np.asarray(a), dtype=torch.float32, device=device)  # noqa: E731
    return View(f(g), f(K), f(R), f(np.asarray(t).reshape(3)))


class PatchMatch:
    """Depth and normal maps of one reference view from its source views."""

    def __init__(self, conf: PatchMatchConf, device: torch.device) -> None:
        if conf.kernel == "numba" and device.type != "cpu":
            raise ValueError(f"map.patchmatch.kernel=numba runs on the CPU only (device is {device}): use kernel=auto or torch")
        self.c, self.device = conf, device
        r, s = conf.patch_radius, conf.patch_step
        o = torch.arange(-r, r + 1, s, dtype=torch.float32, device=device)
        self.steps = o                                                    # offsets along a patch row or column
        oy, ox = torch.meshgrid(o, o, indexing="ij")
        self.offsets = torch.stack([ox.reshape(-1), oy.reshape(-1)], 1)   # (K, 2) pixels
        self.compiled = conf.kernel == "numba" or (conf.kernel == "auto" and device.type == "cpu")
        self._sources_key, self._sources = None, None

    # -- setup ----------------------------------------------------------------------------------------
    def _prepare(self, ref: View) -> None:
        c, dev = self.c, self.device
        self._sources_key = None
        h, w = ref.gray.shape
        v, u = torch.meshgrid(torch.arange(h, device=dev, dtype=torch.float32), torch.arange(w, device=dev, dtype=torch.float32),
                              indexing="ij")
        self.Kinv = torch.linalg.inv(ref.K)
        self.pu, self.pv = u + 0.5, v + 0.5                                 # pixel centres
        self.rays = torch.stack([self.pu, self.pv, torch.ones_like(u)], -1) @ self.Kinv.T   # (H, W, 3), z = 1
        # reference patches and bilateral weights, independent of the hypotheses
        pad = c.patch_radius
        img = F.pad(ref.gray[None, None], (pad, pad, pad, pad), mode="replicate")[0, 0]
        patches = torch.stack([img[pad + int(oy): pad + int(oy) + h, pad + int(ox): pad + int(ox) + w] for ox, oy in self.offsets.tolist()])
        center = ref.gray[None]
        wts = torch.exp(-((patches - center) ** 2) / (2 * c.sigma_color ** 2)
                        - (self.offsets ** 2).sum(1)[:, None, None] / (2 * c.sigma_spatial ** 2))
        self.wsum = wts.sum(0)
        self.wts = wts / self.wsum
        self.ref_mean = (self.wts * patches).sum(0)
        self.ref_var = (self.wts * patches ** 2).sum(0) - self.ref_mean ** 2
        self.wref = self.wts * patches
        if self.compiled:
            from semloc.plugins.mapping.mvs import kernel as PK

            self._reference = PK.Reference(self.rays.numpy(), ref.K.numpy(), self.wts.numpy(), self.wref.numpy(),
                                           self.ref_mean.numpy(), self.ref_var.numpy(), self.offsets.numpy())

    # -- cost -----------------------------------------------------------------------------------------
    def _warp(self, ref: View, src: View, depth: torch.Tensor, normal: torch.Tensor):
        """(u, v, z, (g, gx, gy)): where each reference pixel's plane point lands in the source (pixels), its
        depth there, and the basis of its patch's sample positions, g + ox gx + oy gy: the position (H, W, 2)
        and its derivatives along the patch's x and y offsets, or (warp=exact) the homogeneous position
        (H, W, 3) and the homography's two columns, divided per sample.

        The plane n.X = c through each pixel's 3D point maps reference pixels q to the source by the
        homography H = Ks (R + t n^T / c) Kr^-1 = A + b m^T (A = Ks R Kr^-1, b = Ks t, m = Kr^-T n / c, and
        m.p = 1 / depth at the pixel p itself). The patch samples q = p + o use H's first-order expansion at
        p: the pixel p's exact projection plus the 2x2 Jacobian times o. Measured against the exact
        homography (tests/plugins/mapping/mvs/test_patchmatch.py): 0.003 px on a plane 5 m away, but 0.58 px
        median (3.2 px at the 99th percentile) on the road just ahead of a source 3.5 m in front, the
        grazing case of a street capture; warp=exact divides per sample instead."""
        R = src.R @ ref.R.T
        t = src.t - R @ ref.t
        A = src.K @ R @ self.Kinv
        b = src.K @ t
        cplane = depth * (normal * self.rays).sum(-1)                          # n . X (< 0: the plane faces the camera)
        m0 = normal[..., 0] / (ref.K[0, 0] * cplane)
        m1 = normal[..., 1] / (ref.K[1, 1] * cplane)
        inv_d = 1.0 / depth
        y = [depth * (A[i, 0] * self.pu + A[i, 1] * self.pv + A[i, 2] + b[i] * inv_d) for i in range(3)]   # Ks Y = depth H p
        z = y[2].clamp(min=1e-6)                                               # the point's depth in the source
        u, v = y[0] / z, y[1] / z                                              # projection of the pixel centre
        hz = z * inv_d                                                         # (H p)_z
        c0 = [A[i, 0] + b[i] * m0 for i in range(3)]                           # H's first two columns
        c1 = [A[i, 1] + b[i] * m1 for i in range(3)]
        if self.c.warp == "exact":   # depth H (p + o) = y + ox depth c0 + oy depth c1
            d = depth[..., None]
            return u, v, y[2], (torch.stack(y, -1), d * torch.stack(c0, -1), d * torch.stack(c1, -1))
        jx = torch.stack([(c0[0] - u * c0[2]) / hz, (c0[1] - v * c0[2]) / hz], -1)   # d (u, v) / d ox
        jy = torch.stack([(c1[0] - u * c1[2]) / hz, (c1[1] - v * c1[2]) / hz], -1)   # d (u, v) / d oy
        return u, v, y[2], (torch.stack([u, v], -1), jx, jy)

    def sample_positions(self, ref: View, src: View, depth: torch.Tensor, normal: torch.Tensor) -> torch.Tensor:
        """(K, H, W, 2) source pixel of every patch sample (in the order of self.offsets), as the cost reads them."""
        basis = self._warp(ref, src, depth, normal)[3]
        return self._grid(basis, torch.ones(2, device=depth.device), 0.0).reshape(-1, *depth.shape, 2)

    def _grid(self, basis, scale: torch.Tensor, shift: float) -> torch.Tensor:
        """(n, n, H, W, 2) sample positions * scale - shift, sample k = row * n + column: g + ox gx + oy gy
        built separably over the patch's columns and rows (divided by its third coordinate if homogeneous)."""
        g, gx, gy = basis
        o = self.steps[:, None, None, None]
        if g.shape[-1] == 3:
            Y = (o * gy[None])[:, None] + (g[None] + o * gx[None])[None]
            return Y[..., :2] / Y[..., 2:].clamp(min=1e-6) * scale - shift
        return (o * (gy * scale)[None])[:, None] + ((g * scale - shift)[None] + o * (gx * scale)[None])[None]

    def _view_cost(self, ref: View, src: View, depth: torch.Tensor, normal: torch.Tensor,
                   src_depth: torch.Tensor | None) -> torch.Tensor:
        """(H, W) cost of the planes (depth, normal) for one source view (inf where it does not see them):
        1 - bilateral NCC of the patch warped by the plane (_warp, _grid)."""
        R = src.R @ ref.R.T
        t = src.t - R @ ref.t
        u, v, zs, basis = self._warp(ref, src, depth, normal)
        hs, ws = src.gray.shape
        grid = self._grid(basis, torch.tensor([2.0 / ws, 2.0 / hs], device=depth.device), 1.0)   # grid_sample's [-1, 1]
        hh, ww = depth.shape
        o = self.steps
        # grid_sample's CPU kernel parallelizes over the batch only: the grid goes in as 8 batches of the
        # same image (measured on 2 cores, 640x480x25 samples: 40 ms as one batch, 13 ms as 8)
        nb = next(b for b in (8, 4, 2, 1) if (len(o) ** 2 * hh) % b == 0)
        vals = F.grid_sample(src.gray[None, None].expand(nb, 1, hs, ws), grid.reshape(nb, -1, ww, 2), mode="bilinear",
                             padding_mode="border", align_corners=False).reshape(-1, hh, ww)
        m = torch.einsum("khw,khw->hw", self.wts, vals)
        var = torch.einsum("khw,khw->hw", self.wts, vals * vals) - m * m
        cov = torch.einsum("khw,khw->hw", self.wref, vals) - m * self.ref_mean
        ncc = cov / torch.sqrt((var * self.ref_var).clamp(min=1e-10))
        cost = 1 - ncc.clamp(-1, 1)
        inside = (zs > 1e-3) & (u >= 0) & (u < ws) & (v >= 0) & (v < hs)
        if src_depth is not None:
            cost = cost + self.c.geom_weight * self._reprojection(ref, src, R, t, u, v, src_depth) / self.c.geom_max_error
        return torch.where(inside & (self.ref_var > 1e-6) & (var > 1e-6), cost, torch.full_like(cost, math.inf))

    def _reprojection(self, ref: View, src: View, R, t, us, vs, src_depth) -> torch.Tensor:
        """min(forward-backward reprojection error, max) through the source's depth map, in reference pixels."""
        hs, ws = src_depth.shape
        col, row = us.long().clamp(0, ws - 1), vs.long().clamp(0, hs - 1)
        ds = src_depth[row, col]
        Kinv = torch.linalg.inv(src.K)
        pix = torch.stack([us, vs, torch.ones_like(us)], -1)
        Xs = (pix @ Kinv.T) * ds[..., None]
        Xr = (Xs - t) @ R                                                      # back into the reference frame
        zr = Xr[..., 2].clamp(min=1e-6)
        ur = ref.K[0, 0] * Xr[..., 0] / zr + ref.K[0, 2]
        vr = ref.K[1, 1] * Xr[..., 1] / zr + ref.K[1, 2]
        err = torch.sqrt((ur - self.pu) ** 2 + (vr - self.pv) ** 2)
        return torch.where(ds > 0, err.clamp(max=self.c.geom_max_error), torch.full_like(err, self.c.geom_max_error))

    def cost(self, ref: View, sources: list[View], depth, normal, src_depths=None) -> torch.Tensor:
        """(H, W) aggregated cost: the mean of the best `best_views` source views among those that see the
        plane (a pixel near the border that only one view sees keeps that view's cost); 2 where none does."""
        if self.compiled:
            return self._compiled_cost(ref, sources, depth, normal, src_depths)
        costs = torch.stack([self._view_cost(ref, s, depth, normal, None if src_depths is None else src_depths[i])
                             for i, s in enumerate(sources)])
        k = min(self.c.best_views or math.ceil(len(sources) / 2), len(sources))
        best = torch.topk(costs, k, dim=0, largest=False).values            # ascending, inf (unseen) last
        seen = torch.isfinite(best)
        n = seen.sum(0)
        mean = torch.where(seen, best, torch.zeros_like(best)).sum(0) / n.clamp(min=1)
        return torch.where(n > 0, mean, torch.full_like(mean, 2.0))

    def _compiled_cost(self, ref: View, sources: list[View], depth, normal, src_depths) -> torch.Tensor:
        from semloc.plugins.mapping.mvs import kernel as PK

        key = (ref, *sources, *(src_depths or ()), src_depths is None)
        same = self._sources_key is not None and len(key) == len(self._sources_key) and all(
            a is b for a, b in zip(key, self._sources_key))
        if not same:   # the stacked sources are built once per run, not per candidate (the key holds the objects,
            # so an id cannot be reused while they are cached)
            np_ = lambda a: a.numpy().astype(np.float64)  # noqa: E731
            self._sources = PK.Sources(np_(ref.K), np_(ref.R), np_(ref.t), [(s.gray.numpy(), np_(s.K), np_(s.R), np_(s.t))
                                                                          for s in sources],
                                       None if src_depths is None else [x.numpy() for x in src_depths])
            self._sources_key = key
        k = min(self.c.best_views or math.ceil(len(sources) / 2), len(sources))
        out = PK.cost(self._reference, self._sources, depth.numpy(), normal.numpy(), exact=self.c.warp == "exact", best=k,
                      geom_weight=self.c.geom_weight, geom_max=self.c.geom_max_error, threads=torch.get_num_threads())
        return torch.from_numpy(out)

    # -- hypotheses -----------------------------------------------------------------------------------
    def _random_normal(self, shape, gen) -> torch.Tensor:
        """Unit normals facing the camera (n . ray < 0), within 80 degrees of the viewing ray."""
        n = torch.randn(*shape, 3, generator=gen, device=self.device)
        n = n / n.norm(dim=-1, keepdim=True)
        ray = self.rays / self.rays.norm(dim=-1, keepdim=True)
        n = torch.where(((n * ray).sum(-1, keepdim=True) > 0), -n, n)
        cos = -(n * ray).sum(-1, keepdim=True)
        bad = cos < math.cos(math.radians(80))
        return torch.where(bad, -ray, n)

    def _perturb_normal(self, n: torch.Tensor, amount: float, gen) -> torch.Tensor:
        p = n + amount * torch.randn(n.shape, generator=gen, device=self.device)
        p = p / p.norm(dim=-1, keepdim=True)
        ray = self.rays / self.rays.norm(dim=-1, keepdim=True)
        return torch.where((p * ray).sum(-1, keepdim=True) < -0.17, p, n)

    def run(self, ref: View, sources: list[View], depth_range: tuple[float, float],
            init: tuple[torch.Tensor, torch.Tensor] | None = None, src_depths: list[torch.Tensor] | None = None,
            iterations: int | None = None, fine: bool = False) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(depth, normal, cost) maps of the reference view. `fine`: a level that starts from a coarser
        level's planes, where the candidates are conf.fine_candidates."""
        self._prepare(ref)
        h, w = ref.gray.shape
        gen = torch.Generator(device=self.device).manual_seed(self.c.seed)
        lo, hi = 1.0 / depth_range[1], 1.0 / depth_range[0]
        rand_depth = lambda: 1.0 / (lo + (hi - lo) * torch.rand(h, w, generator=gen, device=self.device))  # noqa: E731
        if init is None:
            depth, normal = rand_depth(), self._random_normal((h, w), gen)
        else:
            depth, normal = init
        cost = self.cost(ref, sources, depth, normal, src_depths)

        def consider(d_new, n_new):
            nonlocal depth, normal, cost
            d_new = d_new.clamp(depth_range[0], depth_range[1])
            c_new = self.cost(ref, sources, d_new, n_new, src_depths)
            better = c_new < cost
            depth = torch.where(better, d_new, depth)
            normal = torch.where(better[..., None], n_new, normal)
            cost = torch.where(better, c_new, cost)

        n_iter = self.c.iterations if iterations is None else iterations
        for it in range(n_iter):
            fast = fine and self.c.fine_candidates == "local"
            for dist in (1,) if fast else (1, 5):
                for dy, dx in ((0, dist), (0, -dist), (dist, 0), (-dist, 0)):
                    nb_d, nb_n = _roll_fill(depth, dy, dx), _roll_fill(normal, dy, dx)
                    nb_rays = _roll_fill(self.rays, dy, dx)
                    # the neighbour's plane, intersected with this pixel's ray
                    cplane = nb_d * (nb_n * nb_rays).sum(-1)
                    d_new = cplane / (nb_n * self.rays).sum(-1).clamp(max=-1e-6)
                    consider(torch.where(d_new > 0, d_new, depth), nb_n)
            amount = 0.5 ** (it + 1)
            consider(depth * (1 + 0.1 * amount * (2 * torch.rand(h, w, generator=gen, device=self.device) - 1)),
                     self._perturb_normal(normal, 0.3 * amount, gen))
            if not fast:
                consider(rand_depth(), normal)
                consider(depth, self._random_normal((h, w), gen))
        if src_depths is not None:   # the filter's threshold is on photometric cost, as COLMAP's
            cost = self.cost(ref, sources, depth, normal)
        return depth, normal, cost


def estimate(pm: PatchMatch, ref: tuple, sources: list[tuple], depth_range: tuple[float, float],
             src_depths: list[np.ndarray] | None = None, init: tuple | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Coarse-to-fine PatchMatch of one reference view. `ref` and `sources` are (grey uint8 image, K, R, t);
    returns (depth, normal, cost) at the reference image's full size (times conf.scale)."""
    c, dev = pm.c, pm.device
    state = init
    for level in range(c.levels - 1, -1, -1):
        s = c.scale / 2 ** level
        rv = make_view(*ref, dev, s, c.blur)
        svs = [make_view(*v, dev, s, c.blur) for v in sources]
        h, w = rv.gray.shape
        if state is not None:
            d, n = state
            d = F.interpolate(d[None, None], size=(h, w), mode="nearest")[0, 0]
            n = F.interpolate(n.permute(2, 0, 1)[None], size=(h, w), mode="nearest")[0].permute(1, 2, 0)
            state = (d.clamp(*depth_range), n / n.norm(dim=-1, keepdim=True).clamp(min=1e-6))
        sd = None
        if src_depths is not None and level == 0:
            sd = [F.interpolate(torch.tensor(x, dtype=torch.float32, device=dev)[None, None], size=v.gray.shape,
                                mode="nearest")[0, 0] for x, v in zip(src_depths, svs)]
        its = c.fine_iterations if level == 0 else c.iterations
        depth, normal, cost = pm.run(rv, svs, depth_range, init=state, src_depths=sd, iterations=its, fine=level == 0 and state is not None)
        state = (depth, normal)
    return depth.cpu().numpy(), normal.cpu().numpy(), cost.cpu().numpy()


def refine_geometric(conf: PatchMatchConf, device: torch.device, ref: tuple, sources: list[tuple], depth: np.ndarray,
                     normal: np.ndarray, src_depths: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """COLMAP's geometric-consistency iterations: `conf.geom_iterations` full-resolution rounds from a
    photometric (depth, normal) where each candidate also pays the forward-backward reprojection error
    through the sources' photometric depth maps. Returns (depth, normal, photometric cost)."""
    ok = depth > 0
    if not ok.any() or conf.geom_iterations < 1:
        raise ValueError("refine_geometric needs a depth map with valid pixels and geom_iterations >= 1")
    one = PatchMatch(dataclasses.replace(conf, levels=1, fine_iterations=conf.geom_iterations), device)
    f = lambda a: torch.tensor(np.asarray(a, np.float32), device=device)  # noqa: E731
    rng = (float(depth[ok].min()), float(depth[ok].max()))
    return estimate(one, ref, sources, rng, src_depths=src_depths, init=(f(np.where(ok, depth, rng[1])), f(normal)))


def _roll_fill(x: torch.Tensor, dy: int, dx: int) -> torch.Tensor:
    """y[v, u] = x[v - dy, u - dx], edges repeated (x is (H, W) or (H, W, C))."""
    h, w = x.shape[:2]
    rows = (torch.arange(h, device=x.device) - dy).clamp(0, h - 1)
    cols = (torch.arange(w, device=x.device) - dx).clamp(0, w - 1)
    return x[rows][:, cols]


# -- neighbours, ranges, filtering ------------------------------------------------------------------------
# A shared point counts fully towards a source view from this triangulation angle on. Measured on the tiny
# world (benchmarks/mvs.py, 8 consecutive references, N = 1): 5 deg gave 0.96% / 10.8% (error /
# completeness), 2 deg 0.89% / 14.8%, 1 deg 0.92% / 14.1%: a forward-moving street capture needs the
# low-parallax views behind the camera.
FULL_PARALLAX_DEG = 2.0


def select_sources(centers: np.ndarray, axes: np.ndarray, tracks_by_image: list[set[int]] | None, points: np.ndarray | None,
                   ref: int, count: int, min_angle_deg: float = 1.0) -> list[int]:
    """Source views of `ref` from the sparse points it shares with them. A shared point counts by its
    triangulation angle (min(angle / FULL_PARALLAX_DEG, 1), nothing under min_angle), and views are
    picked greedily by how much they add where the chosen ones do not already cover the reference's points
    ceil(count / 2) times over (the views the cost aggregates per pixel). Plain score ranking picks views far
    ahead of a forward-moving camera (large angles on the few central points they share) and leaves most of
    the image unseen; coverage brings the views behind it in. Without points: the nearest cameras looking
    the same way."""
    n = len(centers)
    if tracks_by_image is not None and points is not None and len(tracks_by_image[ref]):
        mine = np.fromiter(tracks_by_image[ref], np.int64)
        column = {int(p): i for i, p in enumerate(mine)}
        a = points[mine] - centers[ref]
        a /= np.linalg.norm(a, axis=1, keepdims=True) + 1e-12
        weights = np.zeros((n, len(mine)))
        for j in range(n):
            shared = tracks_by_image[ref] & tracks_by_image[j] if j != ref else ()
            if not shared:
                continue
            cols = np.fromiter((column[p] for p in shared), np.int64, len(shared))
            b = points[mine[cols]] - centers[j]
            cos = (a[cols] * b).sum(1) / (np.linalg.norm(b, axis=1) + 1e-12)
            ang = np.degrees(np.arccos(np.clip(cos, -1, 1)))
            weights[j, cols] = np.minimum(ang / FULL_PARALLAX_DEG, 1.0) * (ang >= min_angle_deg)
        if weights.any():
            target = math.ceil(count / 2)
            cover = np.zeros(len(mine))
            chosen: list[int] = []
            for _ in range(count):
                gain = np.minimum(weights, np.maximum(target - cover, 0)).sum(1)
                gain[chosen] = -1
                j = int(np.argmax(gain))
                if gain[j] <= 0:
                    break
                chosen.append(j)
                cover += weights[j]
            return chosen
    d = np.linalg.norm(centers - centers[ref], axis=1)
    score = np.where(axes @ axes[ref] > 0.5, 1.0 / (d + 1e-3), 0.0)
    score[ref] = 0
    order = np.argsort(-score, kind="stable")
    return [int(j) for j in order[:count] if score[j] > 0]


def depth_range(points_cam_z: np.ndarray, margin: float, fallback: tuple[float, float], near: float = 0.0) -> tuple[float, float]:
    """(min, max) depth of a view's hypotheses from its sparse points' depths: COLMAP's rule (1st..99th
    percentile, widened by `margin`), and with `near` > 0 down to `near` times the nearest point at least
    (for near < 1 - margin that is always the nearer bound). PatchMatch never leaves this range, and a
    street capture's sparse points stop short of the road at the bottom of the image (docs/mvs_log.md,
    "The depth range")."""
    z = points_cam_z[points_cam_z > 0]
    if len(z) < 10:
        return fallback
    lo, hi = np.percentile(z, 1), np.percentile(z, 99)
    lo = lo * (1 - margin)
    if near > 0:   # one close outlier can pull it down, never below the fallback's minimum
        lo = max(min(lo, near * float(z.min())), min(fallback[0], lo))
    return float(lo), float(hi * (1 + margin))


def _world_points(depth: np.ndarray, K: np.ndarray, R: np.ndarray, t: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(M, 3) world points of the `mask` pixels of a z-depth map (pixel centres at +0.5)."""
    v, u = np.nonzero(mask)
    pix = np.stack([u + 0.5, v + 0.5, np.ones(len(u))], 1)
    return ((pix @ np.linalg.inv(K).T) * depth[mask][:, None] - t) @ R


def _project(X: np.ndarray, K: np.ndarray, R: np.ndarray, t: np.ndarray, shape: tuple[int, int]):
    """(uv (M, 2) pixels, z (M,), inside (M,)) of world points in the view (K, R, t) of size `shape`."""
    Y = X @ R.T + t
    z = Y[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = np.stack([K[0, 0] * Y[:, 0] / z + K[0, 2], K[1, 1] * Y[:, 1] / z + K[1, 2]], 1)
    inside = (z > 0) & (uv[:, 0] >= 0) & (uv[:, 1] >= 0) & (uv[:, 0] < shape[1]) & (uv[:, 1] < shape[0])
    return uv, z, inside


def cost_cut(depth: np.ndarray, cost: np.ndarray, max_cost: float | None) -> np.ndarray:
    """depth with 0 where the photometric cost exceeds max_cost (None: no cut; the paper's filter has none)."""
    return depth if max_cost is None else np.where(cost <= max_cost, depth, 0)


def consistent_views(depth: np.ndarray, K: np.ndarray, R: np.ndarray, t: np.ndarray,
                     neighbours: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]], tau: float,
                     sample: str = "nearest") -> np.ndarray:
    """(H, W) count of neighbour depth maps that agree with each depth: the reference pixel's 3D point
    projects into the neighbour at depth d_R, the neighbour's depth there is d_N, and |d_R - d_N| / d_N < tau.
    d_N is the depth of the pixel the point falls in (`nearest`), or (`bilinear`) interpolated between the
    centres of the 4 pixels around it where all 4 have a depth (else the nearest)."""
    if sample not in ("nearest", "bilinear"):
        raise ValueError(f"sample must be nearest or bilinear, got {sample!r}")
    ok = depth > 0
    Xw = _world_points(depth, K, R, t, ok)
    count = np.zeros(depth.shape, np.int32)
    for dn, Kn, Rn, tn in neighbours:
        uv, z, inside = _project(Xw, Kn, Rn, tn, dn.shape)
        agree = np.zeros(len(z), bool)
        u, v = uv[inside, 0], uv[inside, 1]
        d_n = dn[v.astype(np.int64), u.astype(np.int64)]
        if sample == "bilinear":
            d_n = _bilinear_where_complete(dn, u - 0.5, v - 0.5, d_n)
        agree[inside] = (d_n > 0) & (np.abs(z[inside] - d_n) < tau * d_n)
        count[ok] += agree
    return count


def _bilinear_where_complete(dn: np.ndarray, x: np.ndarray, y: np.ndarray, nearest: np.ndarray) -> np.ndarray:
    """dn interpolated at (x, y) in pixel-centre coordinates where the 4 surrounding pixels are inside and all
    have a depth; `nearest` elsewhere."""
    h, w = dn.shape
    x0, y0 = np.floor(x).astype(np.int64), np.floor(y).astype(np.int64)
    full = (x0 >= 0) & (y0 >= 0) & (x0 + 1 < w) & (y0 + 1 < h)
    xi, yi = np.where(full, x0, 0), np.where(full, y0, 0)
    a, b, c, d = dn[yi, xi], dn[yi, xi + 1], dn[yi + 1, xi], dn[yi + 1, xi + 1]
    full &= (a > 0) & (b > 0) & (c > 0) & (d > 0)
    fx, fy = x - x0, y - y0
    inter = (a * (1 - fx) + b * fx) * (1 - fy) + (c * (1 - fx) + d * fx) * fy
    return np.where(full, inter, nearest)


def depth_sensitivity(depth: np.ndarray, K: np.ndarray, R: np.ndarray, t: np.ndarray,
                      sources: list[tuple[np.ndarray, np.ndarray, np.ndarray, tuple[int, int]]], rel: float = 0.01) -> np.ndarray:
    """(H, W) pixels by which a relative depth change `rel` moves each reference pixel's projection, in the
    source view (K, R, t, (height, width)) where it moves most among those that see the point (0 where none
    does). Photometric stereo cannot resolve `rel` where this is well under a pixel: near the epipole of a
    forward-moving camera and far away, whatever the matcher."""
    ok = depth > 0
    X0 = _world_points(depth, K, R, t, ok)
    X1 = _world_points(depth * (1.0 + rel), K, R, t, ok)
    best = np.zeros(int(ok.sum()))
    for Ks, Rs, ts, shape in sources:
        a, _, sees = _project(X0, Ks, Rs, ts, shape)
        b, _, _ = _project(X1, Ks, Rs, ts, shape)
        best = np.maximum(best, np.where(sees, np.linalg.norm(a - b, axis=1), 0.0))
    out = np.zeros(depth.shape)
    out[ok] = best
    return out


# -- real cameras: undistort for MVS, and bring depth back to the image's own pixel grid ------------------------
def undistorted(pixels: np.ndarray, camera, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """(grey uint8 image, K) of an image resampled to a pinhole camera with the same focal length and
    principal point, at `scale` (MVS runs on pinhole images)."""
    import cv2

    gray = pixels if pixels.ndim == 2 else cv2.cvtColor(pixels, cv2.COLOR_RGB2GRAY)
    K = camera.K.copy()
    if not camera.is_pinhole:
        gray = cv2.undistort(gray, K, camera.distortion)
    return resized(gray, K, scale)


def scaled_K(camera, scale: float) -> np.ndarray:
    """The calibration `undistorted(..., camera, scale)` returns, without touching an image."""
    K = camera.K.copy()
    if scale != 1.0:
        K[0] *= max(8, round(camera.width * scale)) / camera.width
        K[1] *= max(8, round(camera.height * scale)) / camera.height
    return K


def resized(gray: np.ndarray, K: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """An image and its calibration scaled by `scale` (sides rounded, at least 8 px)."""
    import cv2

    if scale == 1.0:
        return gray, K
    h, w = gray.shape
    nw, nh = max(8, round(w * scale)), max(8, round(h * scale))
    K = K.copy()
    K[0] *= nw / w
    K[1] *= nh / h
    return cv2.resize(gray, (nw, nh), interpolation=cv2.INTER_AREA), K


def sparse_neighbourhood(model) -> tuple[list[str], list[set[int]], np.ndarray, np.ndarray]:
    """Per image of a sparse model (in image-id order): names, the indices of the 3D points it sees,
    camera centres and viewing axes, the inputs of select_sources and depth_range."""
    items = sorted(model.images.items())
    index = {iid: k for k, (iid, _) in enumerate(items)}
    tracks: list[set[int]] = [set() for _ in items]
    for p, tr in enumerate(model.tracks):
        for iid, _ in tr:
            if int(iid) in index:
                tracks[index[int(iid)]].add(p)
    centers = np.array([im.cam_from_world.center for _, im in items]).reshape(-1, 3)
    axes = np.array([im.cam_from_world.R[2] for _, im in items]).reshape(-1, 3)
    return [im.name for _, im in items], tracks, centers, axes


def depth_to_camera_grid(depth: np.ndarray, K: np.ndarray, camera, sample: str = "nearest") -> np.ndarray:
    """A depth map computed on the pinhole grid K, resampled at every pixel of `camera` (distortion and
    size); pixels that fall outside get 0. `sample`: nearest (the grid pixel each falls in) or bilinear
    (core.localization.lift.sample_depth: inverse depth interpolated over those of the 4 surrounding grid
    pixels on the nearest's surface, so a plane stays a plane and two surfaces are never mixed)."""
    import cv2

    from semloc.core.localization.lift import sample_depth

    if sample not in ("nearest", "bilinear"):
        raise ValueError(f"sample must be nearest or bilinear, got {sample!r}")
    v, u = np.mgrid[0: camera.height, 0: camera.width]
    xy = camera.pixel_rays(np.stack([u.ravel() + 0.5, v.ravel() + 0.5], 1))
    mx = (K[0, 0] * xy[:, 0] + K[0, 2] - 0.5).reshape(camera.height, camera.width).astype(np.float32)
    my = (K[1, 1] * xy[:, 1] + K[1, 2] - 0.5).reshape(camera.height, camera.width).astype(np.float32)
    if sample == "bilinear" and min(depth.shape) >= 2:
        z = sample_depth(depth, np.stack([mx.ravel() + 0.5, my.ravel() + 0.5], 1))
        return z.reshape(camera.height, camera.width).astype(np.float32)
    return cv2.remap(depth.astype(np.float32), mx, my, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
