"""Quaternions of rotation matrices: scipy's answer, including the ill-conditioned half-turns."""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from workers.shared.geometry import matrix_quaternions, matrix_to_pose, pose_to_matrix


def test_matrix_quaternions_equal_scipys_for_random_rotations_and_half_turns():
    rotations = Rotation.random(500, random_state=0)
    half_turns = Rotation.from_rotvec(np.pi * np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0]]) /
                                      np.linalg.norm([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0]], axis=1)[:, None])
    R = np.concatenate([rotations.as_matrix(), half_turns.as_matrix(), np.eye(3)[None]])
    q = matrix_quaternions(R)
    expected = Rotation.from_matrix(R).as_quat()
    assert np.allclose(np.abs(np.einsum("ni,ni->n", q, expected)), 1.0, atol=1e-12)  # the same rotation
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0) and (q[:, 3] >= 0).all()
    np.testing.assert_allclose(Rotation.from_quat(q).as_matrix(), R, atol=1e-12)


def test_matrix_quaternions_keep_leading_axes():
    R = Rotation.random(6, random_state=1).as_matrix().reshape(2, 3, 3, 3)
    assert matrix_quaternions(R).shape == (2, 3, 4)


def test_matrix_to_pose_inverts_pose_to_matrix():
    rng = np.random.default_rng(2)
    q = Rotation.random(50, random_state=2).as_quat()
    q = np.where(q[:, 3:4] < 0, -q, q)
    position = rng.normal(size=(50, 3))
    back_position, back_q = matrix_to_pose(pose_to_matrix(position, q))
    np.testing.assert_allclose(back_position, position)
    np.testing.assert_allclose(back_q, q, atol=1e-12)
