"""Centre of mass and mass from the wrist readings of earlier lifts (the physics [Veres20] uses).

Table frame, metres, newtons. A lift at grasp point p with force F and torque τ = (c − p) × F
gives c × F = b, b = τ + p × F, linear in the centre of mass c; c_z is unobservable while F is
vertical (fixed to mid-height ``z0`` of the observed top surface) and (c_x, c_y) is the weighted
least-squares solution over the lifts, covariance (AᵀWA)⁻¹. The mass is |F_z| / g averaged over
the lifts. Without a usable lift, the estimate is the object's points weighted by
∏ P_fail(|x_j − p_f|) over the failures, P_fail(d) = σ(β₀ + β₁ d) (:func:`fit_peel_curve`).
The rows, their variances and why: docs/methods/affordance.md § Centre of mass and mass.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from sklearn.linear_model import LogisticRegression

from workers.affordance.history import HistoryBatch

GRAVITY = 9.81
MIN_LIFT_FORCE_SIGMAS = 3.0


@dataclass(frozen=True)
class PhysicsPrior:
    """What the estimator knows before any lift: sensor noise, peel curve and mass prior.

    Attributes
    ----------
    force_sigma, torque_sigma : float — per-axis std of one averaged reading (N, N·m)
    contact_sigma : float — std of the sealed contact about the reported point (m)
    peel_intercept, peel_slope : float — P_fail(d) = σ(β₀ + β₁ d), d in metres
    mass_mean, mass_std : float — mass prior (kg) over the training configurations
    """

    force_sigma: float
    torque_sigma: float
    contact_sigma: float
    peel_intercept: float
    peel_slope: float
    mass_mean: float
    mass_std: float

    def to_dict(self) -> dict:
        return asdict(self)

    def log_fail(self, distance: np.ndarray) -> np.ndarray:
        """log P_fail(d) of the peel curve, elementwise."""
        return -np.logaddexp(0.0, -(self.peel_intercept + self.peel_slope * distance))


@dataclass(frozen=True)
class ComEstimate:
    """Centre-of-mass and mass estimates for H histories.

    Attributes
    ----------
    com : (H, 3) float, metres, table frame
    cov : (H, 3, 3) float, m²
    mass, mass_std : (H,) float, kg
    n_lifts : (H,) int — lifts that entered the least squares
    """

    com: np.ndarray
    cov: np.ndarray
    mass: np.ndarray
    mass_std: np.ndarray
    n_lifts: np.ndarray


def usable_lifts(batch: HistoryBatch, prior: PhysicsPrior) -> np.ndarray:
    """Successful attempts whose force is clear of the sensor noise, ``(H, K)`` bool."""
    weight = np.abs(batch.force[..., 2])
    return batch.success & batch.valid & (weight > MIN_LIFT_FORCE_SIGMAS * prior.force_sigma)


def lift_com(batch: HistoryBatch, z0: float, lever_scale: float,
             prior: PhysicsPrior) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Weighted least-squares centre of mass from the lifts (module docstring).

    Parameters
    ----------
    batch : HistoryBatch of H histories (K slots)
    z0 : float, metres — assumed height of the centre of mass
    lever_scale : float, metres — lever arm on which force noise acts (object RMS radius)
    prior : PhysicsPrior — the noise levels

    Returns
    -------
    com_xy : (H, 2) float, metres — NaN where a history has no usable lift
    cov_xy : (H, 2, 2) float, m² — NaN likewise
    n_lifts : (H,) int
    """
    used = usable_lifts(batch, prior)
    F, p, tau = batch.force, batch.position, batch.torque
    b = tau + np.cross(p, F)
    Fx, Fy, Fz = F[..., 0], F[..., 1], F[..., 2]
    zero = np.zeros_like(Fz)
    A = np.stack([np.stack([zero, Fz], -1), np.stack([-Fz, zero], -1),
                  np.stack([Fy, -Fx], -1)], axis=-2)  # (H, K, 3, 2)
    rhs = np.stack([b[..., 0] + z0 * Fy, b[..., 1] - z0 * Fx, b[..., 2]], axis=-1)
    var = (prior.torque_sigma**2 + (prior.force_sigma * lever_scale) ** 2
           + prior.contact_sigma**2 * np.sum(F**2, axis=-1))
    w = used / var
    normal = np.einsum("hkri,hk,hkrj->hij", A, w, A)
    moment = np.einsum("hkri,hk,hkr->hi", A, w, rhs)
    n_lifts = used.sum(axis=1)
    ok = n_lifts > 0
    com = np.full((len(batch), 2), np.nan)
    cov = np.full((len(batch), 2, 2), np.nan)
    if ok.any():
        cov[ok] = np.linalg.inv(normal[ok])
        com[ok] = np.einsum("hij,hj->hi", cov[ok], moment[ok])
    return com, cov, n_lifts


def lift_mass(batch: HistoryBatch, prior: PhysicsPrior) -> tuple[np.ndarray, np.ndarray]:
    """Mass from |F_z| / g over the usable lifts, std σ_F / (g √k); the prior without lifts.

    Returns
    -------
    mass, std : (H,) float, kg
    """
    used = usable_lifts(batch, prior)
    n = used.sum(axis=1)
    total = np.where(used, np.abs(batch.force[..., 2]), 0.0).sum(axis=1)
    mass = np.where(n > 0, total / np.maximum(n, 1) / GRAVITY, prior.mass_mean)
    std = np.where(n > 0, prior.force_sigma / (GRAVITY * np.sqrt(np.maximum(n, 1))),
                   prior.mass_std)
    return mass, std


def failure_weighted_com(points_xy: np.ndarray, batch: HistoryBatch,
                         prior: PhysicsPrior) -> tuple[np.ndarray, np.ndarray]:
    """Centre of mass from the object's extent and the failed attempts alone.

    Parameters
    ----------
    points_xy : (n, 2) float, metres — observed top-surface points
    batch : HistoryBatch of H histories
    prior : PhysicsPrior — the peel curve

    Returns
    -------
    mean : (H, 2) float, metres — weighted mean of the points, weights ∏_f P_fail(|x − p_f|)
    cov : (H, 2, 2) float, m² — weighted covariance of the points
    """
    failed = batch.valid & ~batch.success
    d = np.linalg.norm(points_xy[None, :, None, :] - batch.position[:, None, :, :2], axis=-1)
    logw = np.einsum("hnk,hk->hn", prior.log_fail(d), failed.astype(float))
    w = np.exp(logw - logw.max(axis=1, keepdims=True))
    w /= w.sum(axis=1, keepdims=True)
    mean = w @ points_xy
    dev = points_xy[None] - mean[:, None]
    cov = np.einsum("hn,hni,hnj->hij", w, dev, dev)
    return mean, cov


def estimate_com(points_xy: np.ndarray, z_top: float, batch: HistoryBatch,
                 prior: PhysicsPrior) -> ComEstimate:
    """Centre of mass (least squares over lifts, else failure-weighted extent) and mass.

    Parameters
    ----------
    points_xy : (n, 2) float, metres, table frame — the observed top surface
    z_top : float, metres — height of the top surface above the table (z = 0)
    batch : HistoryBatch of H histories
    prior : PhysicsPrior

    Returns
    -------
    ComEstimate; the z of the centre of mass is ``z_top / 2`` with the variance of a
    uniform distribution over [0, z_top] (unobservable from a hanging object).
    """
    centre = points_xy.mean(axis=0)
    lever = float(np.sqrt(np.mean(np.sum((points_xy - centre) ** 2, axis=1))))
    z0 = z_top / 2
    com_xy, cov_xy, n_lifts = lift_com(batch, z0, lever, prior)
    no_lift = n_lifts == 0
    if no_lift.any():
        mean, cov = failure_weighted_com(points_xy, batch.take(np.flatnonzero(no_lift)), prior)
        com_xy[no_lift], cov_xy[no_lift] = mean, cov
    H = len(batch)
    com = np.column_stack([com_xy, np.full(H, z0)])
    cov3 = np.zeros((H, 3, 3))
    cov3[:, :2, :2] = cov_xy
    cov3[:, 2, 2] = z_top**2 / 12
    mass, mass_std = lift_mass(batch, prior)
    return ComEstimate(com, cov3, mass, mass_std, n_lifts)


def fit_peel_curve(distance: np.ndarray, failed: np.ndarray, seed: int) -> tuple[float, float]:
    """Logistic peel curve P_fail(d) = σ(β₀ + β₁ d) from training attempts.

    Parameters
    ----------
    distance : (n,) float, metres — grasp point to true centre of mass, horizontal
    failed : (n,) bool
    seed : int — ``random_state`` of the solver

    Returns
    -------
    (β₀, β₁) : intercept and slope per metre
    """
    if failed.all() or not failed.any():
        raise ValueError("the peel curve needs both failed and successful attempts")
    # distance in centimetres keeps the problem well scaled for the solver
    fit = LogisticRegression(C=1e4, random_state=seed).fit(distance[:, None] * 100, failed)
    return float(fit.intercept_[0]), float(fit.coef_[0, 0] * 100)
