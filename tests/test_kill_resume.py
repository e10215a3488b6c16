"""A `semloc build-map` killed (SIGKILL, from outside) in every stage resumes to the same map.

The build (tiny world, map=mvs at coarse settings, the shipped segmenter) is killed eight times: twice
while extracting features, once while retrieval descriptors are computed, once while segmenting, three
times in PatchMatch (photometric and geometric) and once while the dense depth maps are staged. Each
restart must find the map unlocked, keep what the killed run finished (PatchMatch depth maps are not
redone), and the finished map must equal, array for array, a build that was never interrupted.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import map_arrays

FAST = ["map=mvs", "map.patchmatch.scale=0.25", "map.patchmatch.levels=1", "map.patchmatch.iterations=2",
        "map.patchmatch.fine_iterations=1", "map.patchmatch.num_sources=2", "map.patchmatch.tau=0.02",
        "map.patchmatch.geom_iterations=1", "segmentation=synth"]   # about 35 s a build on 2 cores


def _cmd(world: Path, map_dir: Path) -> list[str]:
    return [sys.executable, "-c", "import sys; from semloc.cli import main; sys.exit(main())",
            "build-map", f"dataset.path={world}", f"map_dir={map_dir}", *FAST]


def _staged(map_dir: Path, folder: str) -> int:
    d = map_dir / folder
    return len(list(d.glob("*.npz"))) if d.is_dir() else 0


def _part(map_dir: Path, part: str) -> dict | None:
    try:
        return json.loads((map_dir / "map.json").read_text())["parts"].get(part)
    except (OSError, ValueError):
        return None


@pytest.mark.slow
def test_build_map_killed_in_every_stage_resumes_to_the_same_map(tiny_world, tmp_path):
    ref, cut = tmp_path / "uninterrupted", tmp_path / "killed"
    subprocess.run(_cmd(tiny_world, ref), check=True, capture_output=True)
    # (what the kill waits for, a description); each condition is polled every 10 ms
    plan = [      # the second kill of a stage resumes from the images the first run left (features, PatchMatch)
        (lambda: _staged(cut, "staging/features/rootsift") >= 4, "features, 4 images stored"),
        (lambda: _staged(cut, "staging/features/rootsift") >= 12, "features, 12 images stored"),
        (lambda: (_part(cut, "retrieval") or {}).get("done") is False, "retrieval descriptors"),
        (lambda: _staged(cut, "staging/semantics") >= 6, "segmentation, 6 images stored"),
        (lambda: _staged(cut, "mvs_raw") >= 2, "PatchMatch, 2 depth maps"),
        (lambda: _staged(cut, "mvs_raw") >= 9, "PatchMatch, 9 depth maps"),
        (lambda: _staged(cut, "mvs_raw/geometric") >= 4, "PatchMatch geometric, 4 depth maps"),
        (lambda: _staged(cut, "staging/map/depth") >= 6, "dense map, 6 filtered depth maps"),
    ]
    kept: dict[Path, int] = {}
    for ready, what in plan:
        proc = subprocess.Popen(_cmd(tiny_world, cut), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        while proc.poll() is None and not ready():
            time.sleep(0.01)
        assert proc.poll() is None, f"the build finished before the kill during {what}: {proc.stderr.read()[-2000:]}"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        proc.stderr.close()
        if what.startswith("PatchMatch"):      # what a killed run finished is kept, not redone
            kept.update({f: f.stat().st_mtime_ns for f in (cut / "mvs_raw").rglob("*.npz")})
    done = subprocess.run(_cmd(tiny_world, cut), capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-3000:]
    assert all(f.stat().st_mtime_ns == t for f, t in kept.items()), "PatchMatch depth maps were redone after a kill"
    assert not (cut / "staging").exists()
    # map.json times each stage across the runs: SfM ran once (in the run killed in PatchMatch) and keeps its
    # time through the later kills and the resume, which found its points on disk
    stages = _part(cut, "map")["stages"]
    assert stages["sfm"]["seconds"] > 0 and "reused" not in stages["sfm"], stages
    assert stages["patchmatch photometric"]["seconds"] > 0 and stages["patchmatch geometric"]["seconds"] > 0
    a, b = map_arrays(ref), map_arrays(cut)
    assert sorted(a) == sorted(b)
    different = [k for k in a if a[k].shape != b[k].shape or not np.array_equal(a[k], b[k])]
    assert not different, different[:5]


TRAIN = {   # (command and options, key of the model's weights in OUT/model.pt); tiny settings, a few seconds an epoch
    "train-retrieval": (["resize_max=128", "clusters=8", "negatives=3", "batch_size=2", "freeze_until=14",
                         "kmeans_images=8", "whiten_dim=8", "epochs=3", "num_threads=1"], "model_state"),
    "train-segmenter": (["epochs=3", "batch_size=2", "crop=[64,96]", "eval_every=1", "num_threads=1"], "model_state"),
}


def _train(command: str, world: Path, val: Path, out: Path) -> list[str]:
    data = [f"data=[{world}]", f"out={out}"] + ([f"val=[{val}]"] if command == "train-retrieval" else [])
    return [sys.executable, "-c", "import sys; from semloc.cli import main; sys.exit(main())", command, *data,
            *TRAIN[command][0]]


@pytest.mark.slow
@pytest.mark.parametrize("command", sorted(TRAIN))
def test_training_killed_resumes_to_the_same_model(command, tiny_world, tmp_path):
    """A training command (NetVLAD, DeepLabv3+; every train-* command shares core/training.py's
    checkpoints, and the SuperPoint and D2-Net trainers test their resume in process) SIGKILLed 0.3 s
    after its first checkpoint (and train-retrieval again right after its second) gives the uninterrupted
    model."""
    import shutil

    import torch

    val = tmp_path / "val"
    shutil.copytree(tiny_world, val)
    subprocess.run(_train(command, tiny_world, val, tmp_path / "whole"), check=True, capture_output=True)
    cut = tmp_path / "cut"
    last = cut / "last.pt"
    for nth in ((1, 2) if command == "train-retrieval" else (1,)):   # the checkpoint code is shared: one kill suffices
        seen = last.stat().st_mtime_ns if last.exists() else None
        proc = subprocess.Popen(_train(command, tiny_world, val, cut), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        while proc.poll() is None and (not last.exists() or last.stat().st_mtime_ns == seen):
            time.sleep(0.01)
        if nth == 1:
            time.sleep(0.3)
        assert proc.poll() is None, "training finished before the kill"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    assert not (cut / "model.pt").exists()
    subprocess.run(_train(command, tiny_world, val, cut), check=True, capture_output=True)
    key = TRAIN[command][1]
    a = torch.load(tmp_path / "whole" / "model.pt", weights_only=True)[key]
    b = torch.load(cut / "model.pt", weights_only=True)[key]
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    last.write_bytes(last.read_bytes()[:1000])                  # a damaged checkpoint: one line naming it
    res = subprocess.run(_train(command, tiny_world, val, cut), capture_output=True, text=True)
    assert res.returncode == 2 and f"{last} is damaged" in res.stderr and "Traceback" not in res.stderr
