"""Surface similarity s*(P, Q) and the pose-robust dissimilarity d(P, Q) ([Detry13] §III-C, eq. 1–4).

Parts are points in the hand frame, metres. A part ``P = {a_i}`` defines the kernel sum
``f_P(x) = Σ_i exp(−|x − a_i|² / 2σ²)`` (σ = ``kernel_sigma``); ⟨f_P, f_Q⟩ (eq. 1) is estimated by
Monte-Carlo samples from φ_Q (eq. 2), and normalised as a cosine,

    s*(P, Q) = ⟨f_P, f_Q⟩ / √(⟨f_P, f_P⟩ ⟨f_Q, f_Q⟩) ∈ [0, 1],   s*(P, P) = 1.

d(P, Q) = (1 − max_i s*(P, T_i Q))^p (eq. 4), p = 2, over ℓ rigid perturbations T_i of Q's
frame: von Mises–Fisher rotations about the TCP (eq. 3; 90 % within 10°) and Gaussian
translations of σ_t = 0.01 m; T_0 is the identity, so d(P, P) = 0. The derivation, why σ_t and
the vectorisation: docs/methods/prototypes.md § Surface similarity.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from functools import lru_cache

import numpy as np
from joblib import Parallel, delayed
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation
from scipy.stats import vonmises_fisher

from workers.shared.geometry import compose


@dataclass(frozen=True)
class SimilarityParams:
    """Parameters of s* and d (stored in the manifest).

    Attributes
    ----------
    kernel_sigma : float, metres
        σ of the Gaussian kernels of φ (eq. 1).
    n_samples : int
        Monte-Carlo samples M per part (eq. 2).
    n_perturbations : int
        ℓ of eq. 4 (the identity included).
    rotation_within_deg : float
        90 % of the vMF rotations are within this angle (paper: "mainly in [0°, 10°]").
    translation_sigma : float, metres
        σ_t of the Gaussian translations (module docstring).
    exponent : float
        p of eq. 4.
    neighbours : int
        Kernel terms kept per evaluation point (k-d tree k).
    cutoff : float
        Kernel support, in σ.
    """

    kernel_sigma: float = 0.005
    n_samples: int = 48
    n_perturbations: int = 16
    rotation_within_deg: float = 10.0
    translation_sigma: float = 0.01
    exponent: float = 2.0
    neighbours: int = 24
    cutoff: float = 2.5

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Density:
    """A part's object-surface density φ_P with its fixed Monte-Carlo samples.

    Attributes
    ----------
    points : (n, 3) float, metres, the part's frame
    tree : cKDTree of ``points``
    samples : (M, 3) float, metres
        Draws from φ_P (eq. 2).
    self_overlap : float
        ``mean f_P(samples)``, E_{φ_P}[f_P], P's self-term of the cosine.
    """

    points: np.ndarray
    tree: cKDTree
    samples: np.ndarray
    self_overlap: float


def kernel_sum(tree: cKDTree, x: np.ndarray, params: SimilarityParams) -> np.ndarray:
    """``f_P(x)`` (eq. 1, unnormalised) at ``x (q, 3)`` for the points of ``tree``; ``(q,)`` float."""
    k = min(params.neighbours, tree.n)
    d, _ = tree.query(x, k=k, distance_upper_bound=params.cutoff * params.kernel_sigma)
    d = d.reshape(len(x), k)
    return np.exp(-0.5 * (d / params.kernel_sigma) ** 2).sum(axis=1)  # exp(-inf) = 0 beyond the cutoff


def draw_samples(points: np.ndarray, n: int, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """``n`` draws ``(n, 3)`` from the kernel density of ``points (m, 3)`` (eq. 2's x_i ∼ φ)."""
    return points[rng.integers(0, len(points), size=n)] + rng.normal(0.0, sigma, size=(n, 3))


def density(points: np.ndarray, params: SimilarityParams, rng: np.random.Generator) -> Density:
    """φ_P of ``points (n, 3)`` with its M samples and self-overlap."""
    points = np.asarray(points, dtype=np.float64)
    tree = cKDTree(points)
    samples = draw_samples(points, params.n_samples, params.kernel_sigma, rng)
    return Density(points, tree, samples, float(kernel_sum(tree, samples, params).mean()))


def cosine(P: Density, Q: Density, cross: np.ndarray) -> np.ndarray:
    """s* from Monte-Carlo cross terms ``cross = E_{φ_Q}[f_P]`` (any shape), clipped to [0, 1]."""
    scale = np.sqrt(len(Q.points) / len(P.points) / (P.self_overlap * Q.self_overlap))
    return np.clip(cross * scale, 0.0, 1.0)


def similarity(P: Density, Q: Density, params: SimilarityParams) -> float:
    """s*(P, Q) (eq. 1–2, the cosine of the module docstring), in [0, 1]."""
    return float(cosine(P, Q, kernel_sum(P.tree, Q.samples, params).mean()))


@lru_cache(maxsize=16)
def kappa_for_angle(within_deg: float, fraction: float = 0.9) -> float:
    """vMF concentration κ on S³ putting ``fraction`` of rotation angles below ``within_deg``.

    For large κ the quaternion's tangent deviation is ≈ N(0, I₃/κ) and the rotation angle is
    twice its norm, so θ² κ / 4 ∼ χ²₃: κ = 4 χ²₃(fraction) / θ².
    """
    from scipy.stats import chi2

    theta = np.radians(within_deg)
    return float(4.0 * chi2.ppf(fraction, 3) / theta**2)


def perturbations(params: SimilarityParams, rng: np.random.Generator) -> np.ndarray:
    """The ℓ transforms T_i of eq. 4, ``(ℓ, 4, 4)``; T_0 = identity.

    Rotations: vMF on unit quaternions about the identity (eq. 3), concentration
    :func:`kappa_for_angle`; translations N(0, σ_t² I).
    """
    n = params.n_perturbations - 1
    kappa = kappa_for_angle(params.rotation_within_deg)
    q_wxyz = vonmises_fisher(np.array([1.0, 0.0, 0.0, 0.0]), kappa).rvs(n, random_state=rng).reshape(n, 4)
    R = Rotation.from_quat(q_wxyz[:, [1, 2, 3, 0]]).as_matrix()
    t = rng.normal(0.0, params.translation_sigma, size=(n, 3))
    return np.concatenate([np.eye(4)[None], compose(R, t)])


def perturbed_samples(Q: Density, T: np.ndarray) -> np.ndarray:
    """Q's samples under every perturbation, ``(ℓ, M, 3)``: samples of φ_{T_i Q}."""
    return np.einsum("lij,mj->lmi", T[:, :3, :3], Q.samples) + T[:, None, :3, 3]


def dissimilarity_row(P: Density, Qs: list[Density], T: np.ndarray, params: SimilarityParams) -> np.ndarray:
    """d(P, Q) (eq. 4) for every Q in ``Qs``, ``(len(Qs),)``: one k-d-tree query for all pairs."""
    x = np.stack([perturbed_samples(Q, T) for Q in Qs])  # (q, ℓ, M, 3)
    f = kernel_sum(P.tree, x.reshape(-1, 3), params).reshape(x.shape[:3])
    best = np.array([cosine(P, Q, f[j].mean(axis=1)).max() for j, Q in enumerate(Qs)])
    return (1.0 - best) ** params.exponent


def dissimilarity_matrix(parts: list[Density], params: SimilarityParams, seed: int, n_jobs: int = 2) -> np.ndarray:
    """D with ``D[i, j] = d(P_i, P_j)`` (eq. 4), ``(n, n)`` float, zero diagonal; not symmetric.

    The ℓ perturbations are drawn once (from ``seed``) and shared by every pair, so D is a
    deterministic function of the parts and the seed; rows run on ``n_jobs`` threads.
    """
    T = perturbations(params, np.random.default_rng(seed))
    rows = Parallel(n_jobs=n_jobs, prefer="threads")(
        delayed(dissimilarity_row)(P, parts, T, params) for P in parts)
    D = np.asarray(rows, dtype=np.float64).reshape(len(parts), len(parts))
    np.fill_diagonal(D, 0.0)
    return D
