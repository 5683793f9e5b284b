"""Fitting prototypes to a snapshot: collision-free, reachable best-fitting pose ([Detry13] §III-E, eq. 6–7).

For prototypes P (points in their part frames) and a snapshot S (the observed cloud, any frame),
each part pose (t, r) is scored ``s*(T_{t,r}(P), S) · R_{t,r}(B, S)`` (eq. 7), s* from both sides
of the match: **the prototype's side**, the mean, over the prototype points the visibility model
predicts the sensor sees (facing the viewpoint, not behind the observed surface,
:class:`workers.shared.visibility.Visibility`), of the kernel ``exp(−d²/2σ²)`` to the nearest
observed object point; times **the scene's side**, the mean kernel from each observed point inside
the prototype's own ROI at that pose (the scene's part, cut as the prototype was) to the
prototype. **R** (eq. 6) = 0 where the guarded stop (:func:`workers.shared.execution.guarded_stop`)
misses the pads, the swept open hand hits an observed point or the table, or the grasp leaves
the client's ``workspace`` / ``approach_cone``. Search: simulated annealing of (s*·R)^β, every
prototype's chains stacked in one array, global proposals (a prototype point put on an observed
point, so it is seen) and local moves, Metropolis–Hastings acceptance; seeded.

Simplifications, named: the global proposal is treated as symmetric (an annealed search for the
maximum, not an exact sampler); the scene side reads the kernel off a σ/2 grid
(:class:`workers.prototypes.model.KernelGrid`). Why each choice: docs/methods/prototypes.md §
Fitting prototypes.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from models_store.errors import InputError
from workers.prototypes.model import KernelGrid, PrototypeModel
from workers.prototypes.similarity import SimilarityParams
from workers.shared.execution import Stop, box_corners, guarded_stop
from workers.shared.geometry import compose, normalize, random_rotations_small
from workers.shared.gripper import Gripper
from workers.shared.normals import estimate_normals
from workers.shared.observation import SceneObservation
from workers.shared.scene import Plane
from workers.shared.visibility import Visibility


@dataclass(frozen=True)
class FitParams:
    """Annealing and scoring parameters (the paper's budget: docs/methods/prototypes.md § Search).

    Attributes
    ----------
    n_chains, n_steps : int
        Chains per prototype, and annealing steps of each.
    polish_steps : int
        Greedy local steps from each prototype's best pose after the annealing.
    init_factor : int
        Each prototype's chains start at the best ``n_chains`` of ``init_factor × n_chains`` global draws.
    global_probability : float
        Chance a step proposes a global jump.
    local_translation : float, metres
        σ of the local translation step at β = ``beta_start`` (quartered by ``beta_end``).
    local_rotation_deg : float
        σ of each axis-angle component of the local rotation step, likewise shrinking.
    beta_start, beta_end : float
        Power of the target at the first and last step.
    score_points : int
        Prototype points s* is averaged over (a fixed seeded subset of the part).
    min_visible : int
        Fewest of them that must be predicted visible; fewer score 0 (the sensor could not have
        told whether the part is there).
    """

    n_chains: int = 2
    n_steps: int = 600
    polish_steps: int = 20
    init_factor: int = 16
    global_probability: float = 0.6
    local_translation: float = 0.006
    local_rotation_deg: float = 6.0
    beta_start: float = 2.0
    beta_end: float = 30.0
    score_points: int = 96
    min_visible: int = 12

    def to_dict(self) -> dict:
        return asdict(self)


#: The budget of the search before issue 26 (12 chains × 60 steps, 15 % global proposals,
#: β 2 → 200), kept to measure the new one against (bench/prototypes.py).
OLD_BUDGET = {"n_chains": 12, "n_steps": 60, "global_probability": 0.15, "beta_end": 200.0}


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
        are tested against, and the scene side of s* averages over: one point per cube, so
        the surface near the sensor does not outweigh the rest).
    visibility : Visibility
        What the sensor could see from ``viewpoint`` (the whole cloud's range surface).
    """

    points: np.ndarray
    viewpoint: np.ndarray
    table: Plane
    object_points: np.ndarray
    object_normals: np.ndarray
    tree: cKDTree
    collision_points: np.ndarray
    visibility: Visibility


def prepare_snapshot(obs: SceneObservation, *, min_points: int) -> Snapshot:
    """Segment a snapshot of a checked observation and build its visibility model.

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
    return Snapshot(
        points=points, viewpoint=viewpoint, table=segmentation.table, object_points=obj,
        object_normals=estimate_normals(obj, viewpoint), tree=cKDTree(obj), collision_points=thin(obj, COLLISION_VOXEL),
        visibility=obs.visibility(),
    )


def swept_boxes(boxes: np.ndarray, approach: float) -> np.ndarray:
    """Hand boxes ``(3, 2, 3)`` extended back along −z by the approach travel (the swept open hand)."""
    out = np.array(boxes, dtype=np.float64)
    out[:, 0, 2] -= approach
    return out


@dataclass
class Objective:
    """s*·R (eq. 7) of ``P`` prototypes on one snapshot, for many (pose, prototype) pairs at once.

    s* is :meth:`support` (the prototype's side) × :meth:`explained` (the scene's side); each
    factor is in [0, 1], so each bounds the product.

    Attributes
    ----------
    points, normals : (P, n, 3) float, metres, part frames
        Each prototype's ``score_points`` points (a seeded subset, repeated when the part has fewer).
    T_part_hand : (P, 4, 4) float
    standoff : (P,) float, metres
    boxes_hand : (P, 3, 2, 3) float, metres, hand frame
        B of eq. 6: fingers and palm swept back along the approach.
    corners_hand : (P, 24, 3) float
        Their corners.
    roi_box : (P, 2, 3) float, metres, hand frame
        The ROI that cut each prototype.
    index : (P,) int
        Each prototype's index in the dictionary (its slice of ``grid``).
    grid : KernelGrid
        The dictionary's kernels, hand frames.
    """

    points: np.ndarray
    normals: np.ndarray
    T_part_hand: np.ndarray
    standoff: np.ndarray
    boxes_hand: np.ndarray
    corners_hand: np.ndarray
    gripper: Gripper
    clearance: float
    snapshot: Snapshot
    reach: Reachability
    sim: SimilarityParams
    params: FitParams
    roi_box: np.ndarray
    index: np.ndarray
    grid: KernelGrid

    def __post_init__(self):
        self.points_normals = np.concatenate([self.points, self.normals], axis=1)  # one product places both

    def __len__(self) -> int:
        return len(self.points)

    def stops(self, T: np.ndarray, k: np.ndarray) -> Stop:
        """Where the guarded approach of prototype ``k (c,)``'s grasp at part poses ``T (c, 4, 4)`` stops."""
        table = self.snapshot.table
        return guarded_stop(T @ self.T_part_hand[k], self.standoff[k], self.gripper, table.normal, table.offset,
                            self.clearance)

    def __call__(self, T: np.ndarray, k: np.ndarray) -> np.ndarray:
        """Scores s*·R ``(c,)`` in [0, 1] of part poses ``T (c, 4, 4)`` (cloud frame) of prototypes ``k (c,)``."""
        return self.support(T, k) * self.explained(T, k) * self.feasible(T, k)

    def feasible(self, T: np.ndarray, k: np.ndarray) -> np.ndarray:
        """R (eq. 6) ``(c,)`` bool: the guarded stop is on the pads, reachable, and the swept hand collides with nothing."""
        stop = self.stops(T, k)
        ok = stop.reachable & self.reach.allows(stop.poses)
        ok[ok] = ~self.collides(stop.poses[ok], k[ok])
        return ok

    def local(self, hands: np.ndarray) -> list[np.ndarray]:
        """Each collision point's x, y, z in each hand frame ``hands (c, 4, 4)``: three ``(q, c)`` arrays."""
        R, t = hands[:, :3, :3], hands[:, :3, 3]
        points = self.snapshot.collision_points
        return [points @ R[:, :, i].T - np.einsum("ci,ci->c", t, R[:, :, i]) for i in range(3)]

    def collides(self, hands: np.ndarray, k: np.ndarray) -> np.ndarray:
        """``(c,)`` bool: a swept hand box of prototype ``k`` reaching below the table plane or holding an observed point.

        Every collision point's coordinates in every hand frame are three matrix products.
        """
        table = self.snapshot.table
        R, t = hands[:, :3, :3], hands[:, :3, 3]
        corners = np.matmul(self.corners_hand[k], R.transpose(0, 2, 1)) + t[:, None]
        below = (corners @ table.normal + table.offset).min(axis=1) < 0.0
        local = self.local(hands)
        boxes = self.boxes_hand[k]  # (c, 3, 2, 3)
        hit = np.zeros(len(hands), dtype=bool)
        for b in range(boxes.shape[1]):
            inside = np.ones(local[0].shape, dtype=bool)
            for i in (1, 0, 2):  # y first: the boxes are thin across it
                inside &= (local[i] >= boxes[:, b, 0, i]) & (local[i] <= boxes[:, b, 1, i])
            hit |= inside.any(axis=0)
        return below | hit

    def explained(self, T: np.ndarray, k: np.ndarray) -> np.ndarray:
        """The scene's side of s* ``(c,)`` in [0, 1]: how well the prototype explains the scene's part.

        The collision points inside prototype ``k``'s ROI box at part pose ``T`` — the part of
        the scene the ROI cuts, as it cut the prototype from its object — each read the
        prototype's kernel at it (:class:`workers.prototypes.model.KernelGrid`); their mean,
        0 when the ROI holds no observed point.
        """
        local = self.local(T @ self.T_part_hand[k])
        box = self.roi_box[k]  # (c, 2, 3)
        inside = np.ones(local[0].shape, dtype=bool)
        for i in (1, 0, 2):  # y first: the ROIs are narrowest across it
            inside &= (local[i] >= box[:, 0, i]) & (local[i] <= box[:, 1, i])
        q, c = np.nonzero(inside)
        values = self.grid.lookup(self.index[k[c]], *(axis[q, c] for axis in local))
        count = np.bincount(c, minlength=len(T))
        return np.bincount(c, weights=values, minlength=len(T)) / np.maximum(count, 1)

    def visible(self, T: np.ndarray, k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The placed score points ``(c, n, 3)`` and which of them the sensor should see ``(c, n)`` bool.

        Seen: the outward normal faces the viewpoint and the point is not behind the observed
        range surface (:meth:`workers.shared.visibility.Visibility.hidden`).
        """
        snap = self.snapshot
        n = self.points.shape[1]
        placed = np.matmul(self.points_normals[k], T[:, :3, :3].transpose(0, 2, 1))  # (c, 2n, 3)
        p = placed[:, :n] + T[:, None, :3, 3]
        facing = ((snap.viewpoint - p) * placed[:, n:]).sum(axis=2) > 0
        seen = facing.copy()
        seen[facing] = ~snap.visibility.hidden(p[facing])
        return p, seen

    def support(self, T: np.ndarray, k: np.ndarray) -> np.ndarray:
        """The prototype's side of s* ``(c,)`` in [0, 1]: mean kernel from each should-be-seen prototype point to its nearest observed point.

        0 where fewer than ``min_visible`` points should be seen.
        """
        p, seen = self.visible(T, k)
        sigma = self.sim.kernel_sigma
        d, _ = self.snapshot.tree.query(p[seen], k=1, distance_upper_bound=self.sim.cutoff * sigma)
        kernel = np.zeros(seen.shape)
        kernel[seen] = np.exp(-0.5 * (d / sigma) ** 2)  # exp(-inf) = 0 beyond the cutoff
        count = seen.sum(axis=1)
        return np.where(count >= self.params.min_visible, kernel.sum(axis=1) / np.maximum(count, 1), 0.0)


def objective(model: PrototypeModel, indices, snapshot: Snapshot, reach: Reachability, params: FitParams,
              rng: np.random.Generator) -> Objective:
    """The eq. 7 objective of the prototypes ``indices`` of ``model`` (their score points drawn from ``rng``)."""
    d = model.dictionary
    points, normals, boxes = [], [], []
    for i in indices:
        part, part_normals = d.part(int(i))
        pick = rng.choice(len(part), size=params.score_points, replace=len(part) < params.score_points)
        points.append(part[pick])
        normals.append(part_normals[pick])
        boxes.append(swept_boxes(d.hand_boxes[i], float(model.gripper.approach_distance(d.standoff[i]))))
    boxes = np.stack(boxes)
    idx = np.asarray(list(indices), dtype=np.int64)
    return Objective(np.stack(points), np.stack(normals), d.T_part_hand[idx], np.asarray(d.standoff[idx], dtype=float),
                     boxes, np.stack([box_corners(b) for b in boxes]), model.gripper, model.table_clearance, snapshot,
                     reach, model.similarity, params, d.roi_box[idx], idx, model.kernel_grid)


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


def global_proposals(obj: Objective, k: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Part poses ``(c, 4, 4)`` of prototypes ``k (c,)``: a random point of each on a random observed point.

    The prototype point's outward normal is turned onto the observed normal (which points
    towards the sensor), then spun by a uniform angle about it: the drawn prototype point faces
    the viewpoint and lies on the observed surface, so it is one the sensor sees.
    """
    snap = obj.snapshot
    c = len(k)
    m = rng.integers(0, obj.points.shape[1], size=c)
    j = rng.integers(0, len(snap.object_points), size=c)
    target_n = snap.object_normals[j]
    R = align(obj.normals[k, m], target_n)
    spin = Rotation.from_rotvec(target_n * rng.uniform(0, 2 * np.pi, size=(c, 1))).as_matrix()
    R = spin @ R
    t = snap.object_points[j] - np.einsum("cij,cj->ci", R, obj.points[k, m])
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
        s*·R in [0, 1] at that pose; 0 when no collision-free reachable pose was found.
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


def acceptance(g: np.ndarray, f: np.ndarray, beta: float) -> np.ndarray:
    """Metropolis–Hastings acceptance ``min(1, (g/f)^β)`` ``(c,)`` of proposals scored ``g`` from states scored ``f``; 1 where f = 0."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        return np.minimum(np.where(f > 0, (g / np.where(f > 0, f, 1.0)) ** beta, 1.0), 1.0)


def anneal(obj: Objective, params: FitParams, rng: np.random.Generator) -> list[FitResult]:
    """Simulated annealing of every prototype of ``obj`` at once, then a local polish; one result per prototype.

    Each prototype runs ``n_chains`` chains (all ``P × n_chains`` are one array, one objective
    call a step) of mixed local/global Metropolis–Hastings moves under β rising geometrically
    from ``beta_start`` to ``beta_end``. The polish (``polish_steps``, the β → ∞ end) restarts
    from each prototype's best pose and keeps only improving local moves at the smallest step.
    """
    P, C = len(obj), params.n_chains
    k = np.repeat(np.arange(P), C)
    k0 = np.repeat(np.arange(P), C * params.init_factor)
    T0 = global_proposals(obj, k0, rng)  # each prototype's chains start at the best of many global draws
    f0 = obj(T0, k0).reshape(P, C * params.init_factor)
    keep = (np.argsort(-f0, axis=1, kind="stable")[:, :C] + (np.arange(P) * C * params.init_factor)[:, None]).ravel()
    T, f = T0[keep], f0.ravel()[keep]
    best_T, best_f = T.copy(), f.copy()
    betas = np.geomspace(params.beta_start, params.beta_end, params.n_steps)
    shrink = np.linspace(1.0, 0.25, params.n_steps)
    rotation = np.radians(params.local_rotation_deg)
    for step, beta in enumerate(betas):
        jump = rng.random(len(k)) < params.global_probability
        proposal = local_moves(T, params.local_translation * shrink[step], rotation * shrink[step], rng)
        if jump.any():
            proposal[jump] = global_proposals(obj, k[jump], rng)
        # each factor of s*·R bounds the product, so the next is needed only where the product so far
        # would be accepted: the same chain as scoring every proposal whole (R first: it rejects the most)
        g = obj.support(proposal, k)
        u = rng.random(len(k))
        accept = u < acceptance(g, f, beta)
        for factor in (obj.feasible, obj.explained):
            g[accept] *= factor(proposal[accept], k[accept])
            accept &= u < acceptance(g, f, beta)
        T[accept], f[accept] = proposal[accept], g[accept]
        better = f > best_f
        best_T[better], best_f[better] = T[better], f[better]
    top = np.argmax(best_f.reshape(P, C), axis=1) + np.arange(P) * C
    T_best, f_best = best_T[top], best_f[top]
    polish = np.repeat(np.arange(P), C)
    for _ in range(params.polish_steps):
        proposal = local_moves(np.repeat(T_best, C, axis=0), params.local_translation * shrink[-1],
                               rotation * shrink[-1], rng)
        g = np.where(np.repeat(f_best, C) > 0, obj(proposal, polish), 0.0).reshape(P, C)
        j = np.argmax(g, axis=1)
        up = g[np.arange(P), j] > f_best
        T_best[up], f_best[up] = proposal[(np.arange(P) * C + j)[up]], g[np.arange(P), j][up]
    stop = obj.stops(T_best, np.arange(P))
    evaluations = C * (params.init_factor + params.n_steps + params.polish_steps)
    return [FitResult(T_best[i], stop.poses[i], float(stop.depth[i]), float(f_best[i]), evaluations) for i in range(P)]
