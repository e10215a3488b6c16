"""Rotations and poses in COLMAP's conventions (core.geometry), against hand-written matrices."""
from __future__ import annotations

import numpy as np
import pytest

from semloc.core.geometry import look_at, qvec_to_rotmat, rotation_angle_deg, rotmat_to_qvec

S = np.sqrt(0.5)
#: quaternion (w, x, y, z) -> its rotation matrix, written out by hand
HAND = [
    ((1, 0, 0, 0), np.eye(3)),
    ((S, 0, 0, S), np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]])),      # +90 deg about z
    ((S, S, 0, 0), np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]])),      # +90 deg about x
    ((0, 1, 0, 0), np.diag([1, -1, -1])),                              # 180 deg about x: Shepperd's x branch
    ((0, 0, 1, 0), np.diag([-1, 1, -1])),                              # 180 deg about y
    ((0, 0, 0, 1), np.diag([-1, -1, 1])),                              # 180 deg about z
]


@pytest.mark.parametrize("q, R", HAND)
def test_quaternion_and_matrix_agree_with_the_hand_values(q, R):
    assert np.allclose(qvec_to_rotmat(np.array(q, float)), R, atol=1e-12)
    assert np.allclose(rotmat_to_qvec(R.astype(float)), q, atol=1e-12)


def test_a_quaternion_is_normalized_and_its_sign_chosen():
    assert np.allclose(qvec_to_rotmat([2 * S, 0, 0, 2 * S]), HAND[1][1])       # length 2: the same rotation
    assert rotmat_to_qvec(qvec_to_rotmat([-S, 0, 0, -S]))[0] > 0               # q and -q: w >= 0 returned
    for bad in ([0, 0, 0, 0], [1, 0, 0], [np.nan, 0, 0, 1]):
        with pytest.raises(ValueError, match="quaternion"):
            qvec_to_rotmat(bad)
    with pytest.raises(ValueError, match="shape"):
        rotmat_to_qvec(np.eye(4))


def test_rotation_angle():
    assert rotation_angle_deg(np.eye(3)) == 0
    assert rotation_angle_deg(HAND[1][1]) == pytest.approx(90)
    assert rotation_angle_deg(HAND[3][1]) == pytest.approx(180)
    c, s = np.cos(np.radians(30)), np.sin(np.radians(30))
    assert rotation_angle_deg(np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])) == pytest.approx(30)


def test_look_at_points_z_at_the_target_with_y_down():
    R = look_at(np.zeros(3), np.array([10.0, 0, 0]))          # looking along +x, world up +z
    assert np.allclose(R, [[0, -1, 0], [0, 0, -1], [1, 0, 0]])  # rows: camera x (right), y (down), z (forward)
    with pytest.raises(ValueError, match="parallel"):
        look_at(np.zeros(3), np.array([0, 0, 5.0]))
