"""The prototype dictionary: clusters of similar part candidates and their centres ([Detry13] §III-D).

Per preshape: D (eq. 4) symmetrised as (D + Dᵀ)/2 and treated as squared distances; the
inner-product matrix K = −½ J D J, J = I − 11ᵀ/n; its best positive semi-definite approximation
Ĉ = V max(Λ, 0) Vᵀ (eq. 5), which embeds the parts as X = V √max(Λ, 0); normalised-cuts spectral
clustering of A_ij = exp(−δ²_ij / 2τ²) (δ the embedding distance, τ its median); k by the
eigengap of the normalised Laplacian, ``min_clusters`` ≤ k ≤ ``max_clusters``; each cluster's prototype is the
member nearest its mean (Fig. 4). Each step's reason: docs/methods/prototypes.md § Clustering.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sklearn.cluster import SpectralClustering
from sklearn.metrics import silhouette_score

#: Fewest parts a preshape needs to be clustered; with fewer, every part is its own prototype.
MIN_PARTS_TO_CLUSTER = 6


def symmetrise(D: np.ndarray) -> np.ndarray:
    """(D + Dᵀ)/2 with a zero diagonal, ``(n, n)``."""
    S = 0.5 * (D + D.T)
    np.fill_diagonal(S, 0.0)
    return S


def double_centre(D: np.ndarray) -> np.ndarray:
    """K = −½ J D J, ``(n, n)``: the inner products of points whose squared distances are D."""
    J = np.eye(len(D)) - 1.0 / len(D)
    return -0.5 * J @ D @ J


def psd_approximation(K: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """argmin_C ||K − C||_F over PSD C (eq. 5), by eigen-decomposition.

    Returns
    -------
    C : (n, n) float
    eigenvalues : (n,) float
        K's eigenvalues, descending (the negative ones are what the approximation drops).
    X : (n, n) float
        Embedding with ``X Xᵀ = C`` (columns by descending eigenvalue).
    """
    w, V = np.linalg.eigh(0.5 * (K + K.T))
    order = np.argsort(w)[::-1]
    w, V = w[order], V[:, order]
    X = V * np.sqrt(np.clip(w, 0.0, None))
    return X @ X.T, w, X


def affinity(C: np.ndarray) -> np.ndarray:
    """Gaussian affinity ``(n, n)`` of the embedded parts (step 4 of docs/methods/prototypes.md § Clustering)."""
    d2 = np.clip(np.diag(C)[:, None] + np.diag(C)[None, :] - 2.0 * C, 0.0, None)
    off = np.sqrt(d2[~np.eye(len(C), dtype=bool)])
    tau = float(np.median(off)) if len(off) and np.median(off) > 0 else 1.0
    return np.exp(-d2 / (2.0 * tau**2))


def laplacian_spectrum(A: np.ndarray) -> np.ndarray:
    """Ascending eigenvalues ``(n,)`` of the normalised Laplacian I − D^{-½} A D^{-½}."""
    inv = 1.0 / np.sqrt(A.sum(axis=1))
    L = np.eye(len(A)) - inv[:, None] * A * inv[None, :]
    return np.sort(np.linalg.eigvalsh(0.5 * (L + L.T)))


@dataclass(frozen=True)
class Clustering:
    """One preshape's clustering.

    Attributes
    ----------
    labels : (n,) int
    centres : (k,) int
        Index of each cluster's prototype part (cluster order).
    embedding : (n, n) float
        X of :func:`psd_approximation` (first two columns: the Fig. 4 plot).
    eigenvalues : (n,) float
        K's eigenvalues, descending.
    laplacian : (n,) float
        Normalised-Laplacian eigenvalues, ascending.
    candidates_k : (c,) int
        The cluster counts considered.
    eigengap : (c,) float
        λ_{k+1} − λ_k of each considered k (the criterion).
    silhouette : (c,) float
        Silhouette of the clustering with k clusters, in the dissimilarity D (recorded only).
    """

    labels: np.ndarray
    centres: np.ndarray
    embedding: np.ndarray
    eigenvalues: np.ndarray
    laplacian: np.ndarray
    candidates_k: np.ndarray
    eigengap: np.ndarray
    silhouette: np.ndarray

    @property
    def n_clusters(self) -> int:
        return len(self.centres)


def cluster_centres(X: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """Per cluster (label order), the member nearest to the cluster's mean in ``X``; ``(k,)`` int."""
    out = []
    for c in np.unique(labels):
        members = np.flatnonzero(labels == c)
        out.append(members[np.argmin(np.linalg.norm(X[members] - X[members].mean(axis=0), axis=1))])
    return np.asarray(out, dtype=np.int64)


def spectral_labels(A: np.ndarray, k: int, seed: int) -> np.ndarray:
    """Normalised-cuts labels ``(n,)`` of affinity ``A`` into ``k`` clusters."""
    model = SpectralClustering(n_clusters=k, affinity="precomputed", assign_labels="discretize", random_state=seed)
    return model.fit_predict(A)


def cluster_parts(D: np.ndarray, seed: int, max_clusters: int = 8, min_clusters: int = 2) -> Clustering:
    """Steps 1–6 of docs/methods/prototypes.md § Clustering for one preshape's dissimilarity matrix ``D (n, n)``.

    The eigengap chooses k in ``[min_clusters, max_clusters]`` (both at most a third of the parts).
    """
    S = symmetrise(np.asarray(D, dtype=np.float64))
    C, eigenvalues, X = psd_approximation(double_centre(S))
    n = len(S)
    if n < MIN_PARTS_TO_CLUSTER:
        labels = np.arange(n)
        return Clustering(labels, np.arange(n), X, eigenvalues, np.zeros(n), np.zeros(0, int), np.zeros(0), np.zeros(0))
    A = affinity(C)
    lap = laplacian_spectrum(A)
    hi = max(2, min(max_clusters, n // 3))
    ks = np.arange(min(max(2, min_clusters), hi), hi + 1)
    gaps = lap[ks] - lap[ks - 1]
    k = int(ks[np.argmax(gaps)])
    runs = {int(j): spectral_labels(A, int(j), seed) for j in ks}
    sil = np.array([silhouette_score(S, runs[int(j)], metric="precomputed") if len(np.unique(runs[int(j)])) > 1
                    else np.nan for j in ks])
    labels = np.unique(runs[k], return_inverse=True)[1]
    return Clustering(labels, cluster_centres(X, labels), X, eigenvalues, lap, ks, gaps, sil)
