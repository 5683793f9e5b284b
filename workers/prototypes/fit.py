"""Fitting prototypes to a snapshot: collision-free, reachable best-fitting pose ([Detry13] §III-E, eq. 6–7).

For a prototype P (points in its part frame) and a snapshot S (the observed cloud, any frame),
the pose (t, r) of the part frame maximises ``s*(T_{t,r}(P), S) · R_{t,r}(B, S) · V`` (eq. 7):
**s*** (eq. 1–2) = ``mean_k f_P(T⁻¹ x_k) / E_{φ_P}[f_P]`` over samples x_k from the segmented
object points (:func:`workers.shared.scene.segment_scene`), reported as ``min(1, ·)``; **R**
(eq. 6) = 0 where the guarded stop (:func:`workers.shared.execution.guarded_stop`) misses the pads,
the swept open hand hits an observed point or the table, or the grasp leaves the client's
``workspace`` box / ``approach_cone``; **V** (optional, beyond the paper) = the fraction of the
prototype points the sensor should have seen that have an observed point within
``explained_radius``. Search: simulated annealing of (s*·R·V)^β on ``n_chains`` chains, global and
local proposals, Metropolis–Hastings acceptance; seeded.

Simplification, named: the global proposal is treated as symmetric (an annealed search for the
maximum, not an exact sampler). Why each choice: docs/methods/prototypes.md § Fitting prototypes.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from models_store.errors import InputError
from workers.prototypes.model import PrototypeModel
from workers.prototypes.parts import in_box
from workers.prototypes.similarity import SimilarityParams, draw_samples, kernel_sum
from workers.shared.execution import Stop, box_corners, guarded_stop
from workers.shared.geometry import compose, normalize, random_rotations_small
from workers.shared.gripper import Gripper
from workers.shared.normals import estimate_normals
from workers.shared.observation import SceneObservation
from workers.shared.scene import Plane
from workers.shared.visibility import Visibility


@dataclass(frozen=True)
class FitParams:
    """Annealing and scoring parameters.

    Attributes
    ----------
    n_chains, n_steps : int
    polish_steps : int
        Greedy local steps from the best pose after the annealing.
    init_factor : int
        The chains start at the best ``n_chains`` of ``init_factor × n_chains`` global draws.
    global_probability : float
        Chance a step proposes a global jump.
    local_translation : float, metres
        σ of the local translation step at β = ``beta_start`` (quartered by ``beta_end``).
    local_rotation_deg : float
        σ of each axis-angle component of the local rotation step, likewise shrinking.
    beta_start, beta_end : float
        Power of the target at the first and last step.
    n_samples : int
        Monte-Carlo samples of φ_S.
    visibility : bool
        Multiply by the visibility term (module docstring).
    visibility_points : int
        Prototype points the visibility term checks (a fixed subset).
    explained_radius : float, metres
        An observed point this close explains a prototype point.
    """

    n_chains: int = 12
    n_steps: int = 60
    polish_steps: int = 20
    init_factor: int = 16
    global_probability: float = 0.15
    local_translation: float = 0.006
    local_rotation_deg: float = 6.0
    beta_start: float = 2.0
    beta_end: float = 200.0
    n_samples: int = 160
    visibility: bool = False
    visibility_points: int = 120
    explained_radius: float = 0.008

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Reachability:
    """The client's reachability model (the paper's ∃IK), cloud frame.

    Attributes
    ----------
    lo, hi : (3,) float, metres
        Workspace box of the TCP (±inf where unbounded).
    axis : (3,) float, unit
        Allowed approach directions are within ``max_angle`` of it.
    cos_max : float
        cos(max_angle).
    """

    lo: np.ndarray
    hi: np.ndarray
    axis: np.ndarray
    cos_max: float

    def allows(self, T_cloud_hand: np.ndarray) -> np.ndarray:
        """``(c,)`` bool for hand poses ``(c, 4, 4)``."""
        t = T_cloud_hand[:, :3, 3]
        inside = ((t >= self.lo) & (t <= self.hi)).all(axis=1)
        return inside & (T_cloud_hand[:, :3, 2] @ self.axis >= self.cos_max - 1e-12)


def reachability(table: Plane, workspace: dict | None, approach_cone: dict | None) -> Reachability:
    """The request's reachability model, with the defaults of docs/methods/prototypes.md § Fitting prototypes.

    Raises
    ------
    InputError
        ``workspace``: min above max on an axis; ``approach_cone.axis``: zero or not finite;
        ``approach_cone.max_angle_deg``: outside (0, 180].
    """
    lo, hi = np.full(3, -np.inf), np.full(3, np.inf)
    if workspace is not None:
        lo, hi = np.asarray(workspace["min"], dtype=np.float64), np.asarray(workspace["max"], dtype=np.float64)
        if lo.shape != (3,) or hi.shape != (3,) or not (np.isfinite(lo).all() and np.isfinite(hi).all()):
            raise InputError("workspace", "min and max must be three finite numbers [x, y, z] each")
        if (lo > hi).any():
            axis = "xyz"[int(np.argmax(lo > hi))]
            raise InputError("workspace", f"min.{axis} > max.{axis}: the box is empty")
    axis, angle = -table.normal, 90.0
    if approach_cone is not None:
        axis = np.asarray(approach_cone["axis"], dtype=np.float64)
        angle = float(approach_cone.get("max_angle_deg", 90.0))
        if axis.shape != (3,) or not np.isfinite(axis).all() or np.linalg.norm(axis) < 1e-9:
            raise InputError("approach_cone.axis", "must be a non-zero direction [x, y, z]")
        if not 0.0 < angle <= 180.0:
            raise InputError("approach_cone.max_angle_deg", f"must be in (0, 180], got {angle}")
        axis = axis / np.linalg.norm(axis)
    return Reachability(lo, hi, axis, float(np.cos(np.radians(angle))))


#: Edge of the voxels the collision test thins the observed points to (metres): below half the
#: finger thickness, so a surface crossing a finger box (≥ 10 mm thick) keeps a point inside it.
COLLISION_VOXEL = 0.004


def thin(points: np.ndarray, voxel: float) -> np.ndarray:
    """One point ``(q, 3)`` per occupied ``voxel`` cube (the first in cloud order)."""
    keys = np.floor(points / voxel).astype(np.int64)
    _, first = np.unique(keys, axis=0, return_index=True)
    return points[np.sort(first)]


@dataclass
class Snapshot:
    """A segmented snapshot ready for fitting.

    Attributes
    ----------
    points : (n, 3) float, the cloud (checked)
    viewpoint : (3,) float
    table : Plane
    object_points, object_normals : (m, 3) float
        The clustered points above the table, normals towards the viewpoint.
    tree : cKDTree of ``object_points``
    collision_points : (q, 3) float
        ``object_points`` thinned to one per ``COLLISION_VOXEL`` cube (what the finger boxes
        are tested against).
    samples : (M, 3) float
        Draws from φ_S.
    visibility : Visibility or None
    """

    points: np.ndarray
    viewpoint: np.ndarray
    table: Plane
    object_points: np.ndarray
    object_normals: np.ndarray
    tree: cKDTree
    collision_points: np.ndarray
    samples: np.ndarray
    visibility: Visibility | None


def prepare_snapshot(obs: SceneObservation, *, min_points: int, params: FitParams,
                     sim: SimilarityParams) -> Snapshot:
    """Segment and sample a snapshot of a checked observation.

    ``obs`` carries the segmentation when the caller has it already (the planner shares one
    among its representations); otherwise its table plane is fitted first (the same RANSAC
    draws the segmentation's) so that a cloud upside down is refused before clustering.

    Raises
    ------
    InputError
        ``cloud`` / ``cloud.viewpoint`` (:func:`workers.shared.scene.check_cloud`,
        :func:`workers.shared.scene.segment_scene`); ``cloud`` when most points off the table plane lie
        below it (on the far side from the viewpoint) or the objects have fewer points than a
        prototype part needs (``min_points``).
    """
    points, viewpoint, scene = obs.points, obs.viewpoint, obs.params
    height = obs.table().height(points)
    below, above = int((height < -scene.min_height).sum()), int((height > scene.min_height).sum())
    if below > above:
        raise InputError("cloud", f"{below} points lie below the table plane RANSAC found and {above} above it "
                                  "(on the cloud.viewpoint side): the cloud is not a view of objects on a table")
    segmentation = obs.segmentation()
    obj = points[segmentation.object_points]
    if len(obj) < min_points:
        raise InputError("cloud", f"{len(obj)} object points above the table; a prototype part needs at least "
                                  f"{min_points}")
    rng = np.random.default_rng([obs.seed, 11])
    return Snapshot(
        points=points, viewpoint=viewpoint, table=segmentation.table, object_points=obj,
        object_normals=estimate_normals(obj, viewpoint), tree=cKDTree(obj), collision_points=thin(obj, COLLISION_VOXEL),
        samples=draw_samples(obj, params.n_samples, sim.kernel_sigma, rng),
        visibility=obs.visibility() if params.visibility else None,
    )


def swept_boxes(boxes: np.ndarray, approach: float) -> np.ndarray:
    """Hand boxes ``(3, 2, 3)`` extended back along −z by the approach travel (the swept open hand)."""
    out = np.array(boxes, dtype=np.float64)
    out[:, 0, 2] -= approach
    return out


@dataclass
class Objective:
    """s*·R(·V) of one prototype on one snapshot, for many part poses at once (eq. 7)."""

    points: np.ndarray
    normals: np.ndarray
    tree: cKDTree
    self_overlap: float
    T_part_hand: np.ndarray
    standoff: float
    gripper: Gripper
    clearance: float
    boxes_hand: np.ndarray
    corners_hand: np.ndarray
    snapshot: Snapshot
    reach: Reachability
    sim: SimilarityParams
    params: FitParams
    visible_subset: np.ndarray
    reach_box: np.ndarray

    def stops(self, T: np.ndarray) -> Stop:
        """Where the guarded approach of the grasp of part poses ``T (c, 4, 4)`` stops above the table."""
        table = self.snapshot.table
        return guarded_stop(T @ self.T_part_hand, self.standoff, self.gripper, table.normal, table.offset,
                            self.clearance)

    def __call__(self, T: np.ndarray) -> np.ndarray:
        """Scores ``(c,)`` ≥ 0 (unclipped, module docstring) of part poses ``T (c, 4, 4)`` (cloud frame)."""
        stop = self.stops(T)
        ok = stop.reachable & self.reach.allows(stop.poses)
        ok[ok] = ~self.collides(stop.poses[ok])
        score = np.zeros(len(T))
        if ok.any():
            score[ok] = self.similarity(T[ok])
            if self.params.visibility:
                score[ok] *= self.visible_explained(T[ok])
        return score

    def collides(self, hands: np.ndarray) -> np.ndarray:
        """``(c,)`` bool: a swept hand box reaching below the table plane or holding an observed object point.

        The boxes are thin across the hand's y axis, so the points' y in each hand frame (one
        matrix product) rules most of them out before the full box test.
        """
        table = self.snapshot.table
        corners = np.einsum("cij,kj->cki", hands[:, :3, :3], self.corners_hand) + hands[:, None, :3, 3]
        below = (corners @ table.normal + table.offset).min(axis=1) < 0.0
        points = self.snapshot.collision_points
        y = points @ hands[:, :3, 1].T - np.einsum("ci,ci->c", hands[:, :3, 3], hands[:, :3, 1])  # (q, c)
        near = (y >= self.boxes_hand[:, 0, 1].min()) & (y <= self.boxes_hand[:, 1, 1].max())
        q, c = np.nonzero(near)
        local = np.einsum("kj,kji->ki", points[q] - hands[c, :3, 3], hands[c, :3, :3])
        inside = np.zeros(len(q), dtype=bool)
        for box in self.boxes_hand:
            inside |= in_box(local, box)
        hit = np.zeros(len(hands), dtype=bool)
        hit[c[inside]] = True
        return below | hit

    def similarity(self, T: np.ndarray) -> np.ndarray:
        """s*(T(P), S) for poses ``(c, 4, 4)``: samples of φ_S in each part frame (one query)."""
        x = np.matmul(self.snapshot.samples[None] - T[:, None, :3, 3], T[:, :3, :3])
        near = in_box(x, self.reach_box)  # beyond the kernel support of every point f_P is 0
        f = np.zeros(x.shape[:2])
        if near.any():
            f[near] = kernel_sum(self.tree, x[near], self.sim)
        return f.mean(axis=1) / self.self_overlap

    def visible_explained(self, T: np.ndarray) -> np.ndarray:
        """Fraction ``(c,)`` of the should-be-visible prototype points with an observed point nearby."""
        snap = self.snapshot
        p = np.einsum("cij,nj->cni", T[:, :3, :3], self.points[self.visible_subset]) + T[:, None, :3, 3]
        n = np.einsum("cij,nj->cni", T[:, :3, :3], self.normals[self.visible_subset])
        flat = p.reshape(-1, 3)
        facing = (np.einsum("cni,cni->cn", n, snap.viewpoint - p) > 0).reshape(-1)
        should = facing & ~snap.visibility.hidden(flat)
        d, _ = snap.tree.query(flat, k=1, distance_upper_bound=self.params.explained_radius)
        explained = should & np.isfinite(d)
        should, explained = should.reshape(p.shape[:2]), explained.reshape(p.shape[:2])
        count = should.sum(axis=1)
        return np.where(count > 0, explained.sum(axis=1) / np.maximum(count, 1), 1.0)


def objective(model: PrototypeModel, i: int, snapshot: Snapshot, reach: Reachability, params: FitParams,
              rng: np.random.Generator) -> Objective:
    """The eq. 7 objective of prototype ``i`` of ``model``."""
    d, sim = model.dictionary, model.similarity
    points, normals = d.part(i)
    boxes = swept_boxes(d.hand_boxes[i], float(model.gripper.approach_distance(d.standoff[i])))
    subset = np.sort(rng.choice(len(points), size=min(params.visibility_points, len(points)), replace=False))
    support = sim.cutoff * sim.kernel_sigma
    reach_box = np.stack([points.min(axis=0) - support, points.max(axis=0) + support])
    return Objective(points, normals, cKDTree(points), float(d.self_overlap[i]), d.T_part_hand[i], float(d.standoff[i]),
                     model.gripper, model.table_clearance, boxes, box_corners(boxes), snapshot, reach, sim, params,
                     subset, reach_box)


def align(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotations ``(c, 3, 3)`` taking unit vectors ``a (c, 3)`` onto ``b (c, 3)`` (shortest arc)."""
    axis = np.cross(a, b)
    s = np.linalg.norm(axis, axis=1)
    c = np.einsum("ci,ci->c", a, b)
    angle = np.arctan2(s, c)
    # antiparallel: any axis perpendicular to a
    fallback = np.cross(a, np.where(np.abs(a[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]]))
    axis = np.where(s[:, None] > 1e-9, axis, fallback)
    return Rotation.from_rotvec(normalize(axis) * angle[:, None]).as_matrix()


def global_proposals(obj: Objective, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` part poses ``(n, 4, 4)``: a random prototype point on a random observed point, normals aligned.

    The prototype's outward normal is turned onto the observed normal (both point out of the
    surface, towards the sensor for the observed one), then spun by a uniform angle about it.
    """
    snap = obj.snapshot
    k = rng.integers(0, len(obj.points), size=n)
    j = rng.integers(0, len(snap.object_points), size=n)
    target_n = snap.object_normals[j]
    R = align(obj.normals[k], target_n)
    spin = Rotation.from_rotvec(target_n * rng.uniform(0, 2 * np.pi, size=(n, 1))).as_matrix()
    R = spin @ R
    t = snap.object_points[j] - np.einsum("cij,cj->ci", R, obj.points[k])
    return compose(R, t)


@dataclass(frozen=True)
class FitResult:
    """The best pose of one prototype.

    Attributes
    ----------
    T_cloud_part : (4, 4) float
    T_cloud_hand : (4, 4) float
        Its grasp where the guarded approach stops (:meth:`Objective.stops`).
    depth : float, metres
        TCP depth behind the surface at that stop.
    score : float
        s*·R (·V) at that pose, unclipped (≥ 0); 0 when no collision-free reachable pose was found.
    evaluations : int
    """

    T_cloud_part: np.ndarray
    T_cloud_hand: np.ndarray
    depth: float
    score: float
    evaluations: int


def local_moves(T: np.ndarray, translation: float, rotation_rad: float, rng: np.random.Generator) -> np.ndarray:
    """Local proposals ``(c, 4, 4)``: each pose turned about its part origin and shifted (symmetric)."""
    out = T @ compose(random_rotations_small(len(T), rotation_rad, rng), np.zeros((len(T), 3)))
    out[:, :3, 3] += rng.normal(0.0, translation, size=(len(T), 3))
    return out


def anneal(obj: Objective, params: FitParams, rng: np.random.Generator) -> FitResult:
    """Simulated annealing over mixed local/global Metropolis–Hastings moves, then a local polish.

    The polish (``polish_steps``, the β → ∞ end of the schedule) restarts every chain at the
    best pose found and keeps only improving local moves at the smallest step size.
    """
    C = params.n_chains
    T = global_proposals(obj, params.init_factor * C, rng)  # start from the best of many global draws
    f = obj(T)
    keep = np.argsort(-f, kind="stable")[:C]
    T, f = T[keep], f[keep]
    best_T, best_f = T.copy(), f.copy()
    betas = np.geomspace(params.beta_start, params.beta_end, params.n_steps)
    shrink = np.linspace(1.0, 0.25, params.n_steps)
    rotation = np.radians(params.local_rotation_deg)
    for step, beta in enumerate(betas):
        jump = rng.random(C) < params.global_probability
        local = local_moves(T, params.local_translation * shrink[step], rotation * shrink[step], rng)
        proposal = np.where(jump[:, None, None], global_proposals(obj, C, rng), local)
        g = obj(proposal)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            ratio = np.where(f > 0, (g / np.where(f > 0, f, 1.0)) ** beta, 1.0)
        accept = rng.random(C) < np.minimum(ratio, 1.0)
        T[accept], f[accept] = proposal[accept], g[accept]
        better = f > best_f
        best_T[better], best_f[better] = T[better], f[better]
    i = int(np.argmax(best_f))
    T_best, f_best = best_T[i], best_f[i]
    for _ in range(params.polish_steps if f_best > 0 else 0):
        proposal = local_moves(np.repeat(T_best[None], C, axis=0), params.local_translation * shrink[-1],
                               rotation * shrink[-1], rng)
        g = obj(proposal)
        j = int(np.argmax(g))
        if g[j] > f_best:
            T_best, f_best = proposal[j], g[j]
    stop = obj.stops(T_best[None])
    return FitResult(T_best, stop.poses[0], float(stop.depth[0]), float(f_best),
                     C * (params.init_factor + params.n_steps + params.polish_steps))
