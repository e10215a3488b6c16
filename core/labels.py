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

#: Classes whose agreement counts in the semantic consistency score: the static ones (the map holds
#: no dynamic point, and a query pixel of a dynamic class can agree with nothing in it).
DEFAULT_SCORED: tuple[str, ...] = tuple(n for n in NAMES if n not in DEFAULT_DYNAMIC)

# -- other label sets ---------------------------------------------------------------------------------
# Each table maps a label set's ids to train ids; ids not listed become void (255).

#: Full Cityscapes label ids (gtFine *_labelIds.png, 0..33, -1 license plate) -> train ids: the
#: official `cityscapesscripts/helpers/labels.py` trainId column.
CITYSCAPES_ID_TO_TRAIN: dict[int, int] = {
    7: 0, 8: 1, 11: 2, 12: 3, 13: 4, 17: 5, 19: 6, 20: 7, 21: 8, 22: 9, 23: 10, 24: 11, 25: 12,
    26: 13, 27: 14, 28: 15, 31: 16, 32: 17, 33: 18,
}

#: ADE20K SceneParsing ids (150 classes, 1-based as in the benchmark's PNGs, 0 = other) -> the
#: Cityscapes class that best describes it for localization. Indoor and ambiguous classes stay void.
ADE20K_TO_TRAIN_NAMES: dict[int, str] = {
    1: "wall", 2: "building", 3: "sky", 5: "vegetation", 7: "road", 10: "terrain", 12: "sidewalk",
    13: "person", 14: "terrain", 17: "vegetation", 18: "vegetation", 21: "car", 26: "building",
    33: "fence", 39: "fence", 44: "traffic sign", 47: "terrain", 48: "building", 53: "sidewalk",
    55: "road", 69: "vegetation", 73: "vegetation", 81: "bus", 84: "truck", 88: "traffic light",
    91: "sidewalk", 94: "pole", 103: "truck", 117: "motorcycle", 128: "bicycle",
}

LABEL_SETS: dict[str, dict[int, int] | None] = {
    "train_id": None,                                   # already train ids
    "cityscapes_id": CITYSCAPES_ID_TO_TRAIN,
    "ade20k": {k: ID[v] for k, v in ADE20K_TO_TRAIN_NAMES.items()},
}


def remap(labels: np.ndarray, label_set: str) -> np.ndarray:
    """Train ids of a label map in another label set (see LABEL_SETS); unknown ids become void."""
    if label_set not in LABEL_SETS:
        raise ValueError(f"unknown label set {label_set!r}; label sets are {sorted(LABEL_SETS)}")
    table = LABEL_SETS[label_set]
    labels = np.asarray(labels)
    if table is None:
        return labels.astype(np.uint8)
    lut = np.full(65536, VOID, np.uint8)
    for src, dst in table.items():
        lut[src] = dst
    if labels.min(initial=0) < 0:
        labels = np.where(labels < 0, 65535, labels)  # Cityscapes' -1 (license plate) is void
    return lut[labels.astype(np.int64)]


def confusion(pred: np.ndarray, gt: np.ndarray, num_classes: int = NUM_CLASSES) -> np.ndarray:
    """(C, C + 1) pixel counts: rows = ground truth, columns = prediction, the last column = predicted
    void (an error for every class). Void ground truth is ignored."""
    gt, pred = np.asarray(gt).ravel().astype(np.int64), np.asarray(pred).ravel().astype(np.int64)
    ok = gt < num_classes
    pred = np.where(pred[ok] < num_classes, pred[ok], num_classes)
    return np.bincount(gt[ok] * (num_classes + 1) + pred,
                       minlength=num_classes * (num_classes + 1)).reshape(num_classes, num_classes + 1)


def iou(conf: np.ndarray) -> np.ndarray:
    """Per-class IoU of a `confusion` matrix; NaN where a class is absent from ground truth and prediction."""
    conf = np.asarray(conf, np.float64)
    c = conf.shape[0]
    tp = np.diag(conf[:, :c])
    union = conf.sum(1) + conf[:, :c].sum(0) - tp
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(union > 0, tp / union, np.nan)


def mean_iou(conf: np.ndarray) -> float:
    """Mean IoU over the classes present in the ground truth (the Cityscapes benchmark convention)."""
    conf = np.asarray(conf)
    present = conf.sum(1) > 0
    return float(np.nanmean(iou(conf)[present])) if present.any() else float("nan")


def vote_labels(votes: np.ndarray, void_vote: str = "majority") -> np.ndarray:
    """Labels (N,) uint8 from votes (N, NUM_CLASSES + 1), the last column void's. majority: the most votes, void
    included (a tie between void and a class goes to the class); ignore: the most class votes, void only without any."""
    classes = votes[:, :NUM_CLASSES]
    labels = np.argmax(classes, 1).astype(np.uint8)
    labels[classes.sum(1) == 0] = VOID
    if void_vote == "majority":
        labels[votes[:, NUM_CLASSES] > classes.max(1)] = VOID
    return labels
