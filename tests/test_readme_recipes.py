"""The README's "Your own data" recipes, run as written on real photos.

The commands are read from the README's block and run one by one through the CLI, with only the
placeholders (SPARSE_DIR, DB_IMAGES, QUERY_PHOTOS, FILE) replaced: six of Sceaux castle's photos
(`../shared/data/sceaux_castle`), five as the database and one as the query, at a quarter of their
2832 x 2128 pixels (708 x 532) with their EXIF kept (a user's smaller photos; at full size the map takes 15 min,
docs/dataset.md). The COLMAP model of recipe 1 is the shared one restricted to the five database photos
and scaled with them. Nothing in the runs reads ground truth; the test then judges the query's pose
against the COLMAP model's (recipe 2: after aligning SfM's own frame to the model's by the database
cameras). Measured (2026-12-24, 2 cores, 160 s alone): recipe 1 0.201 units and 0.048 deg, recipe 2
0.178 units and 0.204 deg from the model's pose; the allowance (0.47 units, 0.5 deg) is what the EXIF
focal length's error implies by itself, plus 2 % of the camera spacing. At a sixth of the pixels the
rotation error grew to 0.45-0.50 deg, so the photos stay at a quarter."""
from __future__ import annotations

import re
import shlex
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
DB = ["100_7100.JPG", "100_7101.JPG", "100_7102.JPG", "100_7104.JPG", "100_7105.JPG"]
QUERY = "100_7103.JPG"
SCALE = 0.25


def _recipes() -> tuple[list[str], list[str]]:
    """(recipe 1, recipe 2): the block's semloc lines, the two import alternatives split apart."""
    readme = (ROOT / "README.md").read_text()
    block = re.search(r"## Your own data\n\n```bash\n(.*?)```", readme, re.S).group(1)
    lines = [re.sub(r"\s+#\s.*$", "", ln).strip() for ln in block.splitlines()]
    lines = [ln for ln in lines if ln.startswith("semloc ")]
    imports = [ln for ln in lines if ln.startswith("semloc import ")]
    rest = [ln for ln in lines if not ln.startswith("semloc import ")]
    assert [ln.split()[2] for ln in imports] == ["colmap", "images"], imports
    assert [ln.split()[1] for ln in rest] == ["weights", "build-map", "localize"], rest
    return [imports[0], *rest], [imports[1], *rest]


def _photos(shared: Path, folder: Path, names: list[str]) -> None:
    from PIL import Image

    folder.mkdir(parents=True)
    for name in names:
        with Image.open(shared / "data" / "sceaux_castle" / "images" / name) as im:
            small = im.resize((round(im.width * SCALE), round(im.height * SCALE)), Image.LANCZOS)
            small.save(folder / name, quality=95, exif=im.info["exif"])


def _db_model(shared: Path, out: Path):
    """The shared COLMAP model of the database photos only, scaled with them; no points (as a user's
    model of other photos would not share the query's)."""
    from dataclasses import replace

    from semloc.core.io import colmap_model

    full = colmap_model.read_model(shared / "data" / "sceaux_castle" / "reconstructions_sbcv" / "colmap_example_model_txt")
    cams = {}
    for cid, c in full.cameras.items():
        assert c.model == "SIMPLE_RADIAL"           # f cx cy k: the pixel quantities scale, k does not
        p = np.asarray(c.params, float)
        cams[cid] = replace(c, width=round(c.width * SCALE), height=round(c.height * SCALE),
                            params=np.r_[p[:3] * SCALE, p[3:]])
    images = {i: colmap_model.ColmapImage(im.name, im.camera_id, im.cam_from_world)
              for i, im in full.images.items() if im.name in DB}
    assert len(images) == len(DB)
    colmap_model.write_text(colmap_model.ColmapModel(cams, images), out)
    return full


def _run(line: str, subs: dict[str, str]) -> None:
    from semloc.cli import main

    words = []
    for w in shlex.split(line)[1:]:
        key, _, value = w.partition("=")
        words.append(f"{key}={subs[value]}" if value in subs else w)
    assert main(words) == 0, f"semloc {' '.join(words)} failed"


def _focal_bound(full, query: str, f_used: float) -> float:
    """The position error a focal length f_used instead of the model's calibrated one implies, by itself:
    the query's distance to the scene it sees (median over the model's points in its view) times the
    relative focal error (a frontal scene's distance scales with the focal length)."""
    im = next(i for i in full.images.values() if i.name == query)
    cam = full.cameras[im.camera_id]
    x = (im.cam_from_world.R @ full.xyz.T).T + np.asarray(im.cam_from_world.tvec)
    f, cx, cy = cam.params[:3]
    u, v = f * x[:, 0] / x[:, 2] + cx, f * x[:, 1] / x[:, 2] + cy
    seen = (x[:, 2] > 0) & (u >= 0) & (u < cam.width) & (v >= 0) & (v < cam.height)
    return float(np.median(np.linalg.norm(x[seen], axis=1))) * abs(f_used / (SCALE * f) - 1)


def _query_pose(results: Path):
    from semloc.core.io import dataset

    poses = dataset.read_poses(results / "poses.txt")
    assert list(poses) == [QUERY], f"the query was not localized: {(results / 'results.json').read_text()[:2000]}"
    return poses[QUERY]


def _umeyama(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """(s, R, t) with dst ~ s R src + t (least squares, Umeyama 1991)."""
    ms, md = src.mean(0), dst.mean(0)
    a, b = src - ms, dst - md
    u, d, vt = np.linalg.svd(b.T @ a / len(src))
    e = np.diag([1, 1, np.sign(np.linalg.det(u @ vt))])
    r = u @ e @ vt
    s = float(np.trace(np.diag(d) @ e) / (a ** 2).sum(1).mean())
    return s, r, md - s * r @ ms


@pytest.mark.slow
def test_the_readme_recipes_run_as_written_on_real_photos(shared, tmp_path, monkeypatch):
    from semloc.core.geometry import rotation_angle_deg
    from semloc.core.io import colmap_model
    from semloc.core.io.dataset import Dataset

    weights = shared / "reference" / "official_weights" / "sacmehta_espnetv2" / "espnetv2_s_2.0_city_1024x512.pth"
    monkeypatch.setenv("SEMLOC_WEIGHTS_DIR", str(tmp_path / "cache"))    # `weights get` fills an empty cache
    _photos(shared, tmp_path / "db", DB)
    _photos(shared, tmp_path / "queries", [QUERY])
    full = _db_model(shared, tmp_path / "sparse")
    truth = {im.name: im.cam_from_world for im in full.images.values()}
    spacing = float(np.median([np.linalg.norm(truth[a].center - truth[b].center) for a, b in zip(DB, DB[1:])]))
    subs = {"SPARSE_DIR": str(tmp_path / "sparse"), "DB_IMAGES": str(tmp_path / "db"),
            "QUERY_PHOTOS": str(tmp_path / "queries"), "FILE": str(weights)}
    recipe1, recipe2 = _recipes()

    # 1. a COLMAP model + query photos: the pose in the model's frame
    (tmp_path / "recipe1").mkdir()
    monkeypatch.chdir(tmp_path / "recipe1")
    for line in recipe1:
        _run(line, subs)
    pos, rot = _query_pose(Path("results")).errors_to(truth[QUERY])
    # the query's intrinsics came from its EXIF (35 mm focal length: 3.6 % below COLMAP's calibration), which
    # can move the camera along its axis by up to its distance to the scene (about 12 units) times that error:
    # 0.44 units. Allowed: that plus 2 % of the camera spacing (1.87); a wrong pose is off by the scene's size
    f_exif = Dataset.open("mydata").queries[0].camera.params[0]
    bound = _focal_bound(full, QUERY, f_exif) + 0.02 * spacing
    print(f"\nrecipe 1: {pos:.3f} units, {rot:.3f} deg (allowed {bound:.3f}, 0.5)")
    assert pos < bound and rot < 0.5, (pos, rot, bound)

    # 2. photos only: SfM's own frame, aligned to the model's by the five database cameras
    (tmp_path / "recipe2").mkdir()
    monkeypatch.chdir(tmp_path / "recipe2")
    for line in recipe2:
        _run(line, subs)
    sfm = colmap_model.read_model(Path("mydata") / "sparse")
    posed = {Path(im.name).name: im.cam_from_world for im in sfm.images.values()}
    assert sorted(posed) == sorted(DB), sorted(posed)
    s, r, t = _umeyama(np.array([posed[n].center for n in DB]), np.array([truth[n].center for n in DB]))
    got = _query_pose(Path("results"))
    pos2 = float(np.linalg.norm(s * r @ got.center + t - truth[QUERY].center))
    rot2 = rotation_angle_deg(got.R @ r.T @ truth[QUERY].R.T)    # cam_from_model = cam_from_sfm . sfm_from_model
    f_exif = Dataset.open("mydata").queries[0].camera.params[0]
    bound = _focal_bound(full, QUERY, f_exif) + 0.02 * spacing
    print(f"recipe 2: {pos2:.3f} units, {rot2:.3f} deg (allowed {bound:.3f}, 0.5)")
    assert pos2 < bound and rot2 < 0.5, (pos2, rot2, bound)
