"""s* ([Detry13] eq. 1–2) and d (eq. 3–4) on known geometry."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from workers.prototypes.similarity import (
    SimilarityParams,
    density,
    dissimilarity_matrix,
    dissimilarity_row,
    kappa_for_angle,
    kernel_sum,
    perturbations,
    similarity,
)
from workers.shared.geometry import compose, transform_points

PARAMS = SimilarityParams()


def cylinder_patch(n: int = 500, radius: float = 0.03, seed: int = 0) -> np.ndarray:
    """Points on a half cylinder (axis y), the kind of part a side grasp sees."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(-np.pi / 2, np.pi / 2, n)
    return np.column_stack([radius * np.sin(a), rng.uniform(-0.04, 0.04, n), radius * np.cos(a)])


def plane_patch(n: int = 500, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-0.04, 0.04, n), rng.uniform(-0.04, 0.04, n), np.zeros(n)])


def test_a_part_is_exactly_similar_to_itself():
    P = density(cylinder_patch(), PARAMS, np.random.default_rng(1))
    assert similarity(P, P, PARAMS) == pytest.approx(1.0, abs=1e-12)


def test_similarity_falls_with_a_shift_and_stays_in_unit_interval():
    points = plane_patch()
    P = density(points, PARAMS, np.random.default_rng(1))
    values = [similarity(P, density(points + [0.0, 0.0, dz], PARAMS, np.random.default_rng(2)), PARAMS)
              for dz in (0.0, 0.002, 0.005, 0.01, 0.02)]
    assert all(0.0 <= v <= 1.0 for v in values)
    assert values[0] > 0.95  # other samples of the same surface
    assert all(a > b for a, b in zip(values, values[1:]))
    assert values[-1] < 0.05  # 4 σ away: nothing overlaps


def test_differently_sampled_copies_of_one_surface_are_similar_whatever_the_density():
    dense = density(plane_patch(300, seed=3), PARAMS, np.random.default_rng(1))
    sparse = density(plane_patch(120, seed=4), PARAMS, np.random.default_rng(2))
    shifted = density(plane_patch(300, seed=5) + [0.0, 0.0, 0.01], PARAMS, np.random.default_rng(3))
    for a, b in ((dense, sparse), (sparse, dense)):
        assert similarity(a, b, PARAMS) > 0.65  # random samplings at ~σ spacing: a lumpy density
        assert similarity(a, b, PARAMS) > similarity(a, shifted, PARAMS) + 0.2


def test_a_small_part_inside_a_large_one_is_not_the_large_one():
    big = plane_patch(800)
    small = big[np.abs(big[:, :2]).max(axis=1) < 0.015]
    B = density(big, PARAMS, np.random.default_rng(1))
    S = density(small, PARAMS, np.random.default_rng(2))
    assert similarity(B, S, PARAMS) < 0.6 and similarity(S, B, PARAMS) < 0.6


def test_kernel_sum_equals_the_brute_force_sum_within_the_support():
    points = cylinder_patch(300)
    P = density(points, PARAMS, np.random.default_rng(1))
    x = P.samples[:20]
    d = np.linalg.norm(x[:, None] - points[None], axis=2)
    k = np.exp(-0.5 * (d / PARAMS.kernel_sigma) ** 2)
    nearest = np.sort(np.where(d <= PARAMS.cutoff * PARAMS.kernel_sigma, k, 0.0), axis=1)[:, ::-1]
    assert np.allclose(kernel_sum(P.tree, x, PARAMS), nearest[:, :PARAMS.neighbours].sum(axis=1))


def test_vmf_rotations_lie_mostly_within_ten_degrees_and_the_first_is_the_identity():
    T = perturbations(SimilarityParams(n_perturbations=4001), np.random.default_rng(0))
    assert np.allclose(T[0], np.eye(4))
    angles = np.degrees(Rotation.from_matrix(T[1:, :3, :3]).magnitude())
    assert 0.87 < np.mean(angles < 10.0) < 0.93
    assert np.std(T[1:, :3, 3], axis=0) == pytest.approx([0.01] * 3, rel=0.1)
    assert kappa_for_angle(10.0) == pytest.approx(4 * 6.2514 / np.radians(10) ** 2, rel=1e-3)


def test_pose_robust_dissimilarity_forgives_a_small_misplacement():
    points = cylinder_patch()
    moved = transform_points(compose(Rotation.from_euler("x", 6, degrees=True).as_matrix(), [0.0, 0.0, 0.006]),
                             points)
    P = density(points, PARAMS, np.random.default_rng(1))
    Q = density(moved, PARAMS, np.random.default_rng(2))
    plain = (1.0 - similarity(P, Q, PARAMS)) ** 2
    robust = dissimilarity_row(P, [P, Q], perturbations(PARAMS, np.random.default_rng(3)), PARAMS)
    assert robust[0] == pytest.approx(0.0, abs=1e-12)
    assert robust[1] < 0.5 * plain


def test_dissimilarity_matrix_is_deterministic_and_separates_shapes():
    parts = [density(cylinder_patch(seed=s), PARAMS, np.random.default_rng(s)) for s in (0, 1)]
    parts += [density(plane_patch(seed=s), PARAMS, np.random.default_rng(s)) for s in (2, 3)]
    D = dissimilarity_matrix(parts, PARAMS, seed=5, n_jobs=2)
    assert np.array_equal(D, dissimilarity_matrix(parts, PARAMS, seed=5, n_jobs=1))
    assert np.all(np.diag(D) == 0.0)
    assert max(D[0, 1], D[2, 3]) < min(D[0, 2], D[1, 3], D[2, 0])
