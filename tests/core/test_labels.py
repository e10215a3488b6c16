"""Label sets, remapping and the mIoU arithmetic."""
from __future__ import annotations

import numpy as np
import pytest

from semloc.core import labels as L


def test_cityscapes_label_ids_map_to_train_ids():
    ids = np.array([[7, 8, 26], [0, 33, -1]], np.int32)   # road, sidewalk, car / unlabeled, bicycle, license plate
    assert L.remap(ids, "cityscapes_id").tolist() == [[0, 1, 13], [255, 18, 255]]
    assert len(set(L.CITYSCAPES_ID_TO_TRAIN.values())) == L.NUM_CLASSES  # every train id has exactly one source


def test_ade20k_maps_outdoor_classes_and_voids_the_rest():
    ids = np.array([3, 7, 13, 21, 5, 4, 0], np.uint8)   # sky, road, person, car, tree / floor, other
    assert L.remap(ids, "ade20k").tolist() == [L.ID["sky"], L.ID["road"], L.ID["person"], L.ID["car"],
                                               L.ID["vegetation"], 255, 255]


def test_train_ids_pass_through_and_unknown_sets_are_named():
    lab = np.array([[0, 18, 255]], np.uint8)
    assert np.array_equal(L.remap(lab, "train_id"), lab)
    with pytest.raises(ValueError, match="label sets are"):
        L.remap(lab, "coco")


def test_scored_classes_are_the_static_ones():
    assert set(L.DEFAULT_SCORED) | set(L.DEFAULT_DYNAMIC) == set(L.NAMES)
    assert not set(L.DEFAULT_SCORED) & set(L.DEFAULT_DYNAMIC) and "building" in L.DEFAULT_SCORED


def test_iou_by_hand():
    gt = np.array([0, 0, 0, 1, 1, 255, 2])
    pred = np.array([0, 0, 1, 1, 255, 0, 2])   # a void prediction counts against its class
    c = L.confusion(pred, gt, num_classes=3)
    assert c.shape == (3, 4) and c.sum() == 6   # the void ground-truth pixel is ignored
    iou = L.iou(c)
    np.testing.assert_allclose(iou, [2 / 3, 1 / 3, 1.0])   # class 0: tp 2, union 3; class 1: tp 1, union 3
    assert L.mean_iou(c) == pytest.approx((2 / 3 + 1 / 3 + 1) / 3)
    absent = L.confusion(np.array([0]), np.array([0]), num_classes=3)
    assert L.mean_iou(absent) == 1.0 and np.isnan(L.iou(absent)[1])   # classes absent everywhere do not count



def test_a_point_voted_mostly_void_is_void_by_the_majority_vote():
    """votes: [road, building, ..., void]. The paper's majority vote counts void like a class (void wins only
    with strictly more votes); `ignore` takes the most class votes (semloc's earlier rule)."""
    votes = np.zeros((4, L.NUM_CLASSES + 1), np.int32)
    votes[0, [L.ID["road"], L.NUM_CLASSES]] = [2, 5]          # mostly void
    votes[1, [L.ID["road"], L.NUM_CLASSES]] = [3, 3]          # a tie: the class
    votes[2, [L.ID["building"], L.ID["road"], L.NUM_CLASSES]] = [4, 1, 3]
    votes[3, L.NUM_CLASSES] = 1                                 # only void
    assert L.vote_labels(votes).tolist() == [L.VOID, L.ID["road"], L.ID["building"], L.VOID]
    assert L.vote_labels(votes, "ignore").tolist() == [L.ID["road"], L.ID["road"], L.ID["building"], L.VOID]
