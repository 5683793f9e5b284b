"""Per-point features of the history-conditioned affordance model ([Veres20] §II-C, Fig. 1).

Three groups, as the guided network's three encoders: **query** (edge and centroid distance,
principal-axis coordinates, local occupancy: the shape prior at k = 0), **support** (each earlier
attempt's relation to the query and its own shape descriptors, pooled separately over successes
and failures; an empty class is NaN) and **physics** (centre of mass and mass from
:mod:`workers.affordance.com`, and the gravity moment a grasp at the query must resist against
the moments the history showed the cup can and cannot hold). Metres, newtons; invariant to a
rigid motion in the table plane, so the object frame and the table frame give the same features.
Why, and the edge-distance estimate: docs/methods/affordance.md § Features.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.spatial import cKDTree

from workers.affordance.com import GRAVITY, ComEstimate, PhysicsPrior, estimate_com, usable_lifts
from workers.affordance.history import HistoryBatch

#: Pitch of the resampled top surface every affordance observation is made of, metres.
OBSERVATION_PITCH = 0.004
BOUNDARY_RADIUS_SPACINGS = 2.5
BOUNDARY_GAP = np.deg2rad(120.0)
# half a millimetre off the grid: on a regular (4 mm, or any whole-mm) grid, points exactly at
# the radius would flip in or out with rounding and make the counts depend on the pose
OCCUPANCY_RADII = (0.0205, 0.0405, 0.0805)
SUPPORT_KERNELS = (0.015, 0.04)
GRASPABLE_DT_FRACTION = 0.6  # [Veres20] §III-C: within 40 % of the maximum distance transform

QUERY_FEATURES = (
    "q_dt", "q_dt_rel", "q_r", "q_r_rel", "q_u", "q_v",
    *(f"q_occ_{int(r * 1000)}" for r in OCCUPANCY_RADII),
    *(f"q_shift_{int(r * 1000)}" for r in OCCUPANCY_RADII[1:]),
    "obj_area", "obj_rms", "obj_sigma1", "obj_sigma2", "obj_max_dt",
)
_CLASS_FEATURES = ("n", "d_min", "d_mean", *(f"kern_{int(s * 1000)}" for s in SUPPORT_KERNELS),
                   "d_centroid", "dt_rel_mean", "r_rel_mean", "q_r_rel_minus")
SUPPORT_FEATURES = ("k", "frac_pos", *(f"{c}_{f}" for c in ("pos", "neg") for f in _CLASS_FEATURES))
PHYSICS_FEATURES = (
    "n_lifts", "com_d", "com_sigma_along", "com_z", "com_sigma", "com_offset_rel",
    "mass", "mass_std", "moment", "moment_minus_lift_max", "moment_minus_fail_min",
    "com_d_minus_fail_min",
)
GROUPS = {"query": QUERY_FEATURES, "support": SUPPORT_FEATURES, "physics": PHYSICS_FEATURES}


@dataclass(frozen=True)
class Observation:
    """The observed top surface of an object and its shape descriptors.

    Parameters
    ----------
    points : (n, 3) float, metres, table frame (z up, table at z = 0)
    """

    points: np.ndarray

    @cached_property
    def xy(self) -> np.ndarray:
        return np.ascontiguousarray(self.points[:, :2], dtype=np.float64)

    @cached_property
    def z_top(self) -> float:
        """Height of the top surface, metres (median over the points)."""
        return float(np.median(self.points[:, 2]))

    @cached_property
    def tree(self) -> cKDTree:
        return cKDTree(self.xy)

    @cached_property
    def spacing(self) -> float:
        """Median nearest-neighbour distance of the points, metres."""
        if len(self.xy) < 2:
            return 0.0
        d, _ = self.tree.query(self.xy, k=2)
        return float(np.median(d[:, 1]))

    @cached_property
    def centre(self) -> np.ndarray:
        return self.xy.mean(axis=0)

    @cached_property
    def _principal(self) -> tuple[np.ndarray, np.ndarray]:
        dev = self.xy - self.centre
        vals, vecs = np.linalg.eigh(dev.T @ dev / len(dev))
        return np.sqrt(np.maximum(vals[::-1], 0.0)), vecs[:, ::-1]

    @property
    def sigma(self) -> np.ndarray:
        """Standard deviations along the principal axes ``(2,)``, largest first, metres."""
        return self._principal[0]

    @cached_property
    def rms_radius(self) -> float:
        return float(np.sqrt(np.sum(self.sigma**2)))

    @cached_property
    def area(self) -> float:
        """Footprint estimate ``n · spacing²``, m²."""
        return len(self.xy) * self.spacing**2

    @cached_property
    def boundary(self) -> np.ndarray:
        """Points on the outline (outer edge and holes), ``(b, 2)`` metres."""
        n = len(self.xy)
        k = min(n, 32)
        d, idx = self.tree.query(self.xy, k=k,
                                 distance_upper_bound=BOUNDARY_RADIUS_SPACINGS * self.spacing)
        found = np.isfinite(d) & (d > 0)
        vec = self.xy[np.minimum(idx, n - 1)] - self.xy[:, None]
        # absent neighbours sort last behind a sentinel angle beyond 2π
        ang = np.sort(np.where(found, np.arctan2(vec[..., 1], vec[..., 0]), 4 * np.pi), axis=1)
        count = found.sum(axis=1)
        inner = np.arange(1, k)[None] < count[:, None]
        gaps = np.where(inner, np.diff(ang, axis=1), 0.0)
        last = np.take_along_axis(ang, np.maximum(count - 1, 0)[:, None], axis=1)[:, 0]
        wrap = np.where(count > 0, ang[:, 0] + 2 * np.pi - last, 2 * np.pi)
        max_gap = np.maximum(gaps.max(axis=1, initial=0.0), wrap)
        return self.xy[(count < 3) | (max_gap > BOUNDARY_GAP)]

    def edge_distance(self, q: np.ndarray) -> np.ndarray:
        """Distance from points ``q (m, 2)`` to the object's outline, metres.

        Boundary points sit half a spacing inside the true edge; points off the object
        (farther than a spacing from every point) get a negative distance.
        """
        half = self.spacing / 2
        d_edge = cKDTree(self.boundary).query(q)[0] + half
        d_obj = self.tree.query(q)[0]
        return np.where(d_obj <= self.spacing, d_edge, half - d_obj)

    @cached_property
    def dt(self) -> np.ndarray:
        """Edge distance of every observed point ``(n,)``, metres."""
        return self.edge_distance(self.xy)

    @cached_property
    def max_dt(self) -> float:
        return float(self.dt.max())

    def graspable(self) -> np.ndarray:
        """Points within 40 % of the maximum edge distance, ``(n,)`` bool ([Veres20] §III-C)."""
        return self.dt >= GRASPABLE_DT_FRACTION * self.max_dt - 1e-12


def voxel_groups(points: np.ndarray, pitch: float) -> tuple[np.ndarray, np.ndarray]:
    """Points grouped into ``pitch``-sized cells of the x-y plane.

    Parameters
    ----------
    points : (n, 3) float, metres
    pitch : float, metres

    Returns
    -------
    centroids : (u, 3) float — mean of the points of each occupied cell
    inverse : (n,) int — the cell of each point
    """
    cells = np.floor(points[:, :2] / pitch).astype(np.int64)
    _, inverse = np.unique(cells, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    counts = np.bincount(inverse)
    centroids = np.stack([np.bincount(inverse, points[:, a]) for a in range(3)], axis=1)
    return centroids / counts[:, None], inverse


def resample_surface(points: np.ndarray, pitch: float) -> np.ndarray:
    """A top surface at no finer than ``pitch``: voxel centroids if the cloud is denser.

    The model is trained on surfaces sampled every ``pitch`` (the dataset's 4 mm grid);
    a denser cloud carries no more shape information at the cup's 17.5 mm scale, while
    the neighbourhood features cost grows with the density squared (a 1 mm cloud is 16×
    the points, each with 16× the neighbours). A cloud at or coarser than the pitch (its
    median neighbour distance above 3/4 of it) is returned as it is.

    Parameters
    ----------
    points : (n, 3) float, metres, table frame
    pitch : float, metres

    Returns
    -------
    (m, 3) float, m ≤ n
    """
    if Observation(points).spacing >= 0.75 * pitch:
        return points
    return voxel_groups(points, pitch)[0]


def query_features(obs: Observation, q: np.ndarray) -> np.ndarray:
    """Shape-prior features of query points, ``(m, 2) -> (m, len(QUERY_FEATURES))``."""
    dev = q - obs.centre
    r = np.linalg.norm(dev, axis=1)
    uv = np.abs(dev @ obs._principal[1]) / np.maximum(obs.sigma, 1e-9)
    dt = obs.edge_distance(q)
    cols = [dt, dt / obs.max_dt, r, r / obs.rms_radius, uv[:, 0], uv[:, 1]]
    qtree = cKDTree(q)
    for radius in OCCUPANCY_RADII:
        cols.append(obs.tree.query_ball_point(q, radius, return_length=True)
                    * obs.spacing**2 / (np.pi * radius**2))
    for radius in OCCUPANCY_RADII[1:]:
        pairs = qtree.sparse_distance_matrix(obs.tree, radius, output_type="ndarray")
        count = np.bincount(pairs["i"], minlength=len(q))
        total = np.stack([np.bincount(pairs["i"], obs.xy[pairs["j"], a], minlength=len(q))
                          for a in range(2)], axis=1)
        mean = total / np.maximum(count, 1)[:, None]
        cols.append(np.where(count > 0, np.linalg.norm(mean - q, axis=1) / radius, np.nan))
    m = len(q)
    cols += [np.full(m, v) for v in (obs.area, obs.rms_radius, *obs.sigma, obs.max_dt)]
    return np.column_stack(cols)


def _masked_mean(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    n = mask.sum(axis=-1)
    s = np.where(mask, values, 0.0).sum(axis=-1)
    return np.where(n > 0, s / np.maximum(n, 1), np.nan)


def _masked_min(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    out = np.where(mask, values, np.inf).min(axis=-1, initial=np.inf)
    return np.where(np.isfinite(out), out, np.nan)


def _masked_max(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    out = np.where(mask, values, -np.inf).max(axis=-1, initial=-np.inf)
    return np.where(np.isfinite(out), out, np.nan)


def support_features(obs: Observation, batch: HistoryBatch, hist_index: np.ndarray,
                     q: np.ndarray, q_r_rel: np.ndarray) -> np.ndarray:
    """Guided-network pooling of positive and negative supports, fused with the query.

    Parameters
    ----------
    obs : Observation
    batch : HistoryBatch (H histories)
    hist_index : (r,) int — history of each row
    q : (r, 2) float, metres — query point of each row
    q_r_rel : (r,) float — the query's centroid distance over the RMS radius

    Returns
    -------
    (r, len(SUPPORT_FEATURES)) float, NaN where a class has no support
    """
    H, K = batch.valid.shape
    flat = batch.position[..., :2].reshape(-1, 2)
    s_dt_rel = (obs.edge_distance(flat) / obs.max_dt).reshape(H, K)
    s_r_rel = (np.linalg.norm(flat - obs.centre, axis=1) / obs.rms_radius).reshape(H, K)
    P = batch.position[hist_index, :, :2]
    valid = batch.valid[hist_index]
    succ = batch.success[hist_index]
    d = np.linalg.norm(P - q[:, None], axis=-1)
    k = valid.sum(axis=1)
    n_pos = (succ & valid).sum(axis=1)
    cols = [k, np.where(k > 0, n_pos / np.maximum(k, 1), np.nan)]
    for mask in (succ & valid, ~succ & valid):
        n = mask.sum(axis=1)
        centroid = np.stack([_masked_mean(P[..., a], mask) for a in range(2)], axis=1)
        r_rel_mean = _masked_mean(s_r_rel[hist_index], mask)
        cols += [n, _masked_min(d, mask), _masked_mean(d, mask)]
        cols += [np.where(mask, np.exp(-0.5 * (d / s) ** 2), 0.0).sum(axis=1)
                 for s in SUPPORT_KERNELS]
        cols += [np.linalg.norm(centroid - q, axis=1), _masked_mean(s_dt_rel[hist_index], mask),
                 r_rel_mean, q_r_rel - r_rel_mean]
    return np.column_stack(cols)


def physics_features(obs: Observation, batch: HistoryBatch, hist_index: np.ndarray,
                     q: np.ndarray, estimate: ComEstimate, prior: PhysicsPrior) -> np.ndarray:
    """Gravity-moment features from the estimated centre of mass and mass.

    Parameters
    ----------
    obs, batch, hist_index, q : as :func:`support_features`
    estimate : ComEstimate of the H histories
    prior : PhysicsPrior

    Returns
    -------
    (r, len(PHYSICS_FEATURES)) float; ``moment`` = m̂ g |q − ĉ| (N·m) is what the cup would
    have to hold; it is compared with the largest moment measured in a lift (|τ_xy|) and
    the smallest moment at which a grasp of the history failed.
    """
    c = estimate.com[:, :2]
    cov = estimate.cov[:, :2, :2]
    lifts = usable_lifts(batch, prior)
    lift_moment = _masked_max(np.linalg.norm(batch.torque[..., :2], axis=-1), lifts)
    failed = batch.valid & ~batch.success
    fail_dist = _masked_min(np.linalg.norm(batch.position[..., :2] - c[:, None], axis=-1), failed)
    weight = estimate.mass * GRAVITY
    ch, covh, wh = c[hist_index], cov[hist_index], weight[hist_index]
    dev = q - ch
    dist = np.linalg.norm(dev, axis=1)
    u = dev / np.maximum(dist, 1e-12)[:, None]
    along = np.sqrt(np.maximum(np.einsum("ri,rij,rj->r", u, covh, u), 0.0))
    moment = wh * dist
    return np.column_stack([
        estimate.n_lifts[hist_index],
        dist,
        along,
        dist / np.maximum(along, 1e-9),
        np.sqrt(np.trace(covh, axis1=1, axis2=2)),
        np.linalg.norm(ch - obs.centre, axis=1) / obs.rms_radius,
        estimate.mass[hist_index],
        estimate.mass_std[hist_index],
        moment,
        moment - lift_moment[hist_index],
        moment - (weight * fail_dist)[hist_index],
        dist - fail_dist[hist_index],
    ])


def feature_matrix(obs: Observation, batch: HistoryBatch, hist_index: np.ndarray,
                   queries: np.ndarray, query_index: np.ndarray, prior: PhysicsPrior,
                   groups: tuple[str, ...], estimate: ComEstimate | None = None) -> np.ndarray:
    """Feature rows for (history, query point) pairs.

    Parameters
    ----------
    obs : Observation
    batch : HistoryBatch of H histories, table frame of ``obs``
    hist_index : (r,) int — history of each row
    queries : (u, 2) float, metres — distinct query points
    query_index : (r,) int — query point of each row
    prior : PhysicsPrior
    groups : names from :data:`GROUPS`, in order
    estimate : ComEstimate of ``batch``, optional (computed when the physics group needs it)

    Returns
    -------
    (r, sum of the groups' lengths) float
    """
    qf = query_features(obs, queries)
    q = queries[query_index]
    blocks = {"query": lambda: qf[query_index]}
    blocks["support"] = lambda: support_features(
        obs, batch, hist_index, q, qf[query_index, QUERY_FEATURES.index("q_r_rel")])
    blocks["physics"] = lambda: physics_features(
        obs, batch, hist_index, q,
        estimate if estimate is not None else estimate_com(obs.xy, obs.z_top, batch, prior),
        prior)
    return np.column_stack([blocks[g]() for g in groups])
