"""Cityscapes train ids in one place: names, colours, which classes are dynamic or scored.

Label maps everywhere in semloc are (H, W) uint8 train ids 0..18, 255 = void.
"""
from __future__ import annotations

import numpy as np

VOID = 255

#: Train id -> (name, RGB colour of the official Cityscapes palette).
CLASSES: tuple[tuple[str, tuple[int, int, int]], ...] = (
    ("road", (128, 64, 128)),
    ("sidewalk", (244, 35, 232)),
    ("building", (70, 70, 70)),
    ("wall", (102, 102, 156)),
    ("fence", (190, 153, 153)),
    ("pole", (153, 153, 153)),
    ("traffic light", (250, 170, 30)),
    ("traffic sign", (220, 220, 0)),
    ("vegetation", (107, 142, 35)),
    ("terrain", (152, 251, 152)),
    ("sky", (70, 130, 180)),
    ("person", (220, 20, 60)),
    ("rider", (255, 0, 0)),
    ("car", (0, 0, 142)),
    ("truck", (0, 0, 70)),
    ("bus", (0, 60, 100)),
    ("train", (0, 80, 100)),
    ("motorcycle", (0, 0, 230)),
    ("bicycle", (119, 11, 32)),
)
NAMES: tuple[str, ...] = tuple(name for name, _ in CLASSES)
ID: dict[str, int] = {name: i for i, name in enumerate(NAMES)}
NUM_CLASSES = len(CLASSES)

#: Classes removed from the map by default: they move, or (sky) have no depth.
DEFAULT_DYNAMIC: tuple[str, ...] = (
    "person", "rider", "car", "truck", "bus", "train", "motorcycle", "bicycle", "sky",
)


def ids_of(names: tuple[str, ...] | list[str]) -> np.ndarray:
    """Train ids of class names; an unknown name is an error listing the valid ones."""
    bad = [n for n in names if n not in ID]
    if bad:
        raise ValueError(f"unknown Cityscapes class(es) {bad}; classes are {list(NAMES)}")
    return np.array([ID[n] for n in names], dtype=np.uint8)


def colorize(labels: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 RGB visualization of a train-id map (void in black)."""
    palette = np.zeros((256, 3), np.uint8)
    palette[: NUM_CLASSES] = [c for _, c in CLASSES]
    return palette[np.asarray(labels, dtype=np.uint8)]
