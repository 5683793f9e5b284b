"""Double centring, the PSD approximation ([Detry13] eq. 5) and the spectral clustering of parts."""
from __future__ import annotations

import numpy as np

from tests.workers.prototypes.test_similarity import cylinder_patch, plane_patch
from workers.prototypes.dictionary import cluster_parts, double_centre, psd_approximation, symmetrise
from workers.prototypes.similarity import SimilarityParams, density, dissimilarity_matrix


def test_double_centring_of_squared_distances_gives_the_centred_gram_matrix():
    X = np.random.default_rng(0).normal(size=(7, 3))
    D = ((X[:, None] - X[None]) ** 2).sum(axis=2)
    Xc = X - X.mean(axis=0)
    C, eigenvalues, embedding = psd_approximation(double_centre(D))
    assert np.allclose(double_centre(D), Xc @ Xc.T)
    assert np.allclose(C, Xc @ Xc.T)
    assert np.all(eigenvalues[:3] > 0) and np.allclose(eigenvalues[3:], 0, atol=1e-9)
    assert np.allclose(embedding @ embedding.T, C)


def test_psd_approximation_drops_negative_eigenvalues_and_is_closer_than_any_other_psd_matrix():
    rng = np.random.default_rng(1)
    A = rng.normal(size=(6, 6))
    K = A + A.T
    C, eigenvalues, _ = psd_approximation(K)
    assert np.linalg.eigvalsh(C).min() > -1e-9
    assert np.linalg.norm(K - C) ** 2 == np.sum(np.clip(eigenvalues, None, 0) ** 2).__float__() or np.isclose(
        np.linalg.norm(K - C) ** 2, np.sum(np.clip(eigenvalues, None, 0) ** 2))
    for _ in range(20):
        B = rng.normal(size=(6, 6))
        assert np.linalg.norm(K - C) <= np.linalg.norm(K - (C + 0.01 * B @ B.T)) + 1e-12


def test_symmetrise_averages_both_directions():
    D = np.array([[0.0, 0.2], [0.4, 0.0]])
    assert np.allclose(symmetrise(D), [[0.0, 0.3], [0.3, 0.0]])


def test_spectral_clustering_separates_two_obviously_different_part_families():
    params = SimilarityParams()
    parts = [density(cylinder_patch(300, seed=s), params, np.random.default_rng(s)) for s in range(6)]
    parts += [density(plane_patch(300, seed=10 + s), params, np.random.default_rng(10 + s)) for s in range(6)]
    clustering = cluster_parts(dissimilarity_matrix(parts, params, seed=0), seed=0, max_clusters=4)
    assert clustering.n_clusters == 2  # the eigengap criterion, not a given k
    assert len(set(clustering.labels[:6])) == 1 and len(set(clustering.labels[6:])) == 1
    assert clustering.labels[0] != clustering.labels[6]
    assert sorted(clustering.centres // 6) == [0, 1]  # one centre in each family
    assert np.argmax(clustering.eigengap) == list(clustering.candidates_k).index(2)
