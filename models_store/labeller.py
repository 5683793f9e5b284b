"""Physics-grounded analytic grasp labeller for a parallel-jaw hand on a full object mesh.

DESIGN.md "The store" §2: every database grasp is labelled on the complete mesh by
(1) open-hand collision of palm and fingers with the object and the table, (2) closing
contacts found by ray casting across the finger pads, (3) the antipodal friction-cone test,
(4) resistance to the object's gravity wrench under a soft-finger contact model, and
(5) robustness, the success fraction under small pose perturbations. It replaces the
physics simulation seed-000 §V-A's database used ([17] there) with an analytic evaluator
that is deterministic, vectorised over grasps and fast enough to label every candidate.

Frames and units: the object mesh and the hand poses are in the *table frame* (table plane
z = 0, +z up, gravity −z); a pose is the hand frame at closing (workers.gripper: TCP at the
origin, +z approach, +x closing). Metres, kilograms, newtons.

All ray casting uses open3d's ``RaycastingScene`` (exact ray–triangle intersection over a
BVH); the mesh must be watertight with outward normals, as the catalog guarantees.

Step 0 — execution (:mod:`workers.execution`)
    :meth:`GraspLabeller.label` judges each pose as a robot executes it: a guarded approach
    that stops where the open hand comes within ``table_clearance`` of the table
    (:func:`workers.execution.table_backoff`). The nominal pose of a planned grasp is already
    that stop (the build plans it with :func:`workers.execution.guarded_stop`, the service
    likewise), so the stop changes it only where it is below the clearance; each *perturbed*
    pose, an execution error of the arm relative to the object, is stopped again, because the
    guarded move stops on the real table whatever the error. :meth:`GraspLabeller.evaluate`
    judges poses exactly as given.

Step 1 — open-hand collision (fingers at ``max_aperture``)
    *Table*: a box is below the plane z = 0 iff one of its corners is (exact for boxes).
    *Object*: each hand box is filled with a bundle of line segments
    parallel to its longest axis, on a grid of the two other axes at spacing
    ``s = collision_spacing`` that includes the box faces; each segment is cast as a ray with
    its vector as direction, so a hit with t ≤ 1 means the surface crosses the box. The
    first hit along the whole ray also tells whether the segment starts inside the object
    (its triangle faces away from the ray), which catches a box wholly inside the object and
    a wall thicker than s whose faces lie between the grid lines. Exact, except for
    object parts narrower than the grid in both directions across the segments: an edge or
    vertex poking into a box by less than about s/2 between two grid lines, or a rod thinner
    than s parallel to the segments, can be missed. With s = 2.5 mm every wall ≥ 2.5 mm is
    detected, and a surface 2.5 mm outside a box is never reported (no tolerance is added).
    ``approach > 0`` extends every box backward along −z by that travel, so the straight
    approach from the pre-grasp is checked too (the swept volume of the open hand).

Step 2 — closing contacts
    A grid of ``pad_rays`` = (n_y, n_z) rays on each finger's inner face, at the centres of
    equal pad cells, cast toward the other finger along ∓x up to the full aperture. The
    jaws close symmetrically and the object may slide along x to re-centre between them; a
    translation along x leaves the point each ray meets on the object unchanged, so each
    finger's contact is the first surface it meets, t_f = min over its pad rays. The patch
    is the rays hitting within ``patch_tolerance`` of t_f; contact point = the patch's hit
    centroid, contact normal = mean outward triangle normal of the patch, patch radius
    r = largest pad-plane distance of a patch ray from the patch centroid, clipped to
    ``patch_radius_range`` (a single-ray patch still has the compliant pad's minimum area).
    Width = a − t_left − t_right. No hit on either finger -> ``no_contact``.

    *Compliant pads* (``pad_compliance`` δ > 0; 0 is rigid pads; stores are labelled with
    ``models_store.build.PAD_COMPLIANCE``): the pads' elastic layer conforms to the surface
    within δ of each finger's first contact, so the patch is the rays hitting within δ (instead
    of ``patch_tolerance``). Where the two fingers' patches face each other — their extents over
    the pad grid's cell centres overlap in both y and z — the object seats between the opposing
    pressure regions: both contacts are placed at the centre of the overlap, on the planes where
    the pads stopped (x = ∓a/2 ± t_f), so the closing line is the pads' normal and steps 3 and 4
    test each patch's mean surface normal and the weight against it. Without an overlap the
    contacts are the patch centroids, as for rigid pads. Why: rigid point contacts pinch a thin
    flared wall (a bowl's or a jug's rim) between the inner pad's lower edge and the outer pad's
    upper edge, a closing line almost along the wall that no friction holds, where a real
    gripper's rubber pads seat the wall flat (measured by ``graspdb eval coverage``).
    Simplification: the small rotation that seats the object is not modelled, and the overlap is
    decided on the pad grid (``pad_rays``).

Step 3 — antipodal friction cones (μ = ``friction``)
    With a = (c2 − c1)/|c2 − c1| the closing line (contact 1 on the −x finger), both
    ``a · (−n1) ≥ cos(atan μ)`` and ``(−a) · (−n2) ≥ cos(atan μ)``: the line lies inside
    both friction cones (the classic two-contact force-closure condition), else
    ``friction_cone``.

Step 4 — gravity wrench, soft-finger contacts
    Mass m = density × mesh volume, centre of mass g_c from the mesh (uniform density),
    W = (0, 0, −m·9.81) at g_c. Contact separation d, mid-point p = (c1 + c2)/2. Contact i
    transmits a normal force along ±a, a tangential force f_i ⊥ a and a torsional moment
    τ_i about a. Equilibrium of the object (normals taken along the contact line, which
    step 3 keeps inside the cones):

    * along a: F1 − F2 + W·a = 0. The jaws are coupled symmetrically (rack or linkage), so
      by virtual work the actuator fixes F1 + F2 = 2 F_grip and the arm takes the net
      axial load: F1 = F_grip − W·a/2, F2 = F_grip + W·a/2; both must be > 0
      (|W·a| < 2 F_grip).
    * tangential forces: f1 + f2 = −W_t, with W_t = W − (W·a) a.
    * moment about p, M = (g_c − p) × W = M_a a + M_⊥:
      (d/2) a × (f2 − f1) + (τ1 + τ2) a + M = 0, hence, because f2 − f1 ⊥ a,
      f2 − f1 = (2/d) a × M_⊥ and τ1 + τ2 = −M_a, so
      f1 = (−W_t − (2/d) a × M_⊥)/2,  f2 = (−W_t + (2/d) a × M_⊥)/2.
    * each contact must stay inside the elliptic soft-finger limit surface
      (|f_i| / (μ F_i))² + (τ_i / (μ r_i F_i))² ≤ 1. The split of the torsion between the two
      contacts is statically indeterminate; the grasp holds iff some split is feasible:
      |f_i| ≤ μ F_i for both and Σ_i μ r_i F_i √(1 − (|f_i|/(μ F_i))²) ≥ |M_a|. (For two equal
      contacts this is the equal split τ_i = |M_a|/2.) Else ``wrench``.

Step 5 — robustness
    The nominal pose and ``n_perturbations`` poses T·ΔT, ΔT a rotation about the TCP with
    axis-angle ~ N(0, σ_r² I) and a translation ~ N(0, σ_t² I) (drawn from the caller's
    generator), are evaluated; probability = success fraction, label = probability ≥
    ``success_threshold``.
"""
from __future__ import annotations

import copy
from dataclasses import asdict, dataclass

import numpy as np
import open3d as o3d
import trimesh

from models_store.errors import InputError
from workers.execution import box_corners, retreat, table_backoff
from workers.geometry import compose, normalize, random_rotations_small
from workers.gripper import Gripper

#: Outcome codes; ``unreachable`` (appended, so older codes keep their values) marks a planned
#: grasp whose guarded stop leaves the template origin outside the finger pads
#: (:mod:`workers.execution`): not executed, kept in the store as a failure.
FAILURES = ("ok", "collision", "no_contact", "friction_cone", "wrench", "unreachable")
OK, COLLISION, NO_CONTACT, FRICTION_CONE, WRENCH, UNREACHABLE = range(len(FAILURES))
GRAVITY = 9.81
_TABLE_NORMAL = np.array([0.0, 0.0, 1.0])
# Poses per ray-casting batch: bounds the ray arrays to a few tens of MB.
_CHUNK = 8192


@dataclass(frozen=True)
class LabelParams:
    """Labelling parameters (stored in the manifest with the gripper).

    Parameters
    ----------
    friction : float
        Coulomb friction coefficient μ of the finger pads on the object.
    density : float
        Uniform object density, kg/m³.
    n_perturbations : int
        Perturbed poses per grasp besides the nominal one.
    sigma_translation : float
        Per-axis standard deviation of the TCP translation perturbation, metres.
    sigma_rotation_deg : float
        Standard deviation of each axis-angle component of the rotation about the TCP, degrees.
    success_threshold : float
        Label = 1 iff the success probability is at least this.
    table_clearance : float
        Where the guarded approach stops: every corner of the open hand this high above the
        table, metres (:mod:`workers.execution`).
    collision_spacing : float
        Grid spacing of the collision segments, metres (walls this thick are always found).
    pad_rays : (int, int)
        Closing rays per finger pad across y and along z.
    patch_tolerance : float
        Pad rays hitting within this of the first contact form the contact patch, metres.
    patch_radius_range : (float, float)
        Clip range of the soft-finger patch radius, metres.
    pad_compliance : float
        Depth of the finger pads' elastic layer, metres (Step 2, compliant pads); 0: rigid pads.
    """

    friction: float = 0.5
    density: float = 500.0
    n_perturbations: int = 8
    sigma_translation: float = 0.002
    sigma_rotation_deg: float = 2.0
    success_threshold: float = 0.5
    table_clearance: float = 0.003
    collision_spacing: float = 0.0025
    pad_rays: tuple[int, int] = (3, 5)
    patch_tolerance: float = 0.001
    patch_radius_range: tuple[float, float] = (0.002, 0.010)
    pad_compliance: float = 0.0

    def __post_init__(self) -> None:
        positive = ("friction", "density", "collision_spacing", "patch_tolerance")
        for name in positive:
            if not np.isfinite(getattr(self, name)) or getattr(self, name) <= 0:
                raise InputError(name, f"must be a finite number > 0, got {getattr(self, name)!r}")
        for name in ("sigma_translation", "sigma_rotation_deg"):
            if not np.isfinite(getattr(self, name)) or getattr(self, name) < 0:
                raise InputError(name, f"must be a finite number >= 0, got {getattr(self, name)!r}")
        if int(self.n_perturbations) != self.n_perturbations or self.n_perturbations < 0:
            raise InputError("n_perturbations", f"must be an integer >= 0, got {self.n_perturbations!r}")
        if not 0.0 < self.success_threshold <= 1.0:
            raise InputError("success_threshold", f"must be in (0, 1], got {self.success_threshold!r}")
        for name in ("table_clearance", "pad_compliance"):
            if not np.isfinite(getattr(self, name)) or getattr(self, name) < 0:
                raise InputError(name, f"must be a finite number >= 0, got {getattr(self, name)!r}")
        if len(self.pad_rays) != 2 or min(self.pad_rays) < 1:
            raise InputError("pad_rays", f"must be two integers >= 1, got {self.pad_rays!r}")
        lo, hi = self.patch_radius_range
        if not 0.0 < lo <= hi:
            raise InputError("patch_radius_range", f"must satisfy 0 < min <= max, got {self.patch_radius_range!r}")

    def to_dict(self) -> dict:
        """JSON-ready dict of every parameter (tuples as lists)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict) -> "LabelParams":
        """The parameters of a :meth:`to_dict` dict (a store manifest's ``labeller``); a field it
        lacks (a store built before the field existed) takes its default."""
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


def pads_name(compliance: float) -> str:
    """``"rigid pads"`` for ``compliance`` 0, else ``"2 mm pads"`` (``compliance`` in metres)."""
    return f"{1e3 * compliance:g} mm pads" if compliance else "rigid pads"


@dataclass
class GraspOutcome:
    """Nominal evaluation of G grasps.

    Attributes
    ----------
    success : (G,) bool
    failure : (G,) int8
        Index into :data:`FAILURES` (first failed step; 0 = ok).
    width : (G,) float, metres
        Finger opening at contact; NaN without contact.
    contacts : (G, 2, 3) float, metres, table frame
        Contact points of the −x and the +x finger; NaN without contact.
    normals : (G, 2, 3) float, table frame
        Outward unit surface normals at the contacts; NaN without contact.
    """

    success: np.ndarray
    failure: np.ndarray
    width: np.ndarray
    contacts: np.ndarray
    normals: np.ndarray

    def take(self, index) -> "GraspOutcome":
        """The outcomes of the grasps ``index`` (any numpy index along G)."""
        return GraspOutcome(*(getattr(self, k)[index] for k in ("success", "failure", "width", "contacts", "normals")))


class GraspLabeller:
    """Labels parallel-jaw grasps on one object resting on the table (see the module text).

    Parameters
    ----------
    mesh_table : trimesh.Trimesh
        Watertight object mesh in the table frame (resting on z = 0).
    gripper : Gripper
    params : LabelParams
    table : bool
        Whether the table plane z = 0 is an obstacle (False: grasps "in air").
    nthreads : int
        open3d ray-casting threads (0 = all cores).

    Attributes
    ----------
    volume : float, m³
    mass : float, kg
    com : (3,) float, metres, table frame
    """

    def __init__(
        self,
        mesh_table: trimesh.Trimesh,
        gripper: Gripper,
        params: LabelParams = LabelParams(),
        *,
        table: bool = True,
        nthreads: int = 0,
    ):
        if not mesh_table.is_watertight or not mesh_table.is_winding_consistent:
            raise InputError("mesh_table", "the labeller needs a watertight, consistently wound mesh")
        if mesh_table.volume < 0:
            mesh_table = mesh_table.copy()
            mesh_table.invert()
        if not mesh_table.volume > 0:
            raise InputError("mesh_table", "mesh encloses no volume")
        self.gripper = gripper
        self.params = params
        self.table = table
        self.nthreads = int(nthreads)
        self.volume = float(mesh_table.volume)
        self.mass = float(params.density * self.volume)
        self.com = np.asarray(mesh_table.center_mass, dtype=np.float64)
        self._scene = o3d.t.geometry.RaycastingScene()
        self._scene.add_triangles(
            o3d.core.Tensor(np.asarray(mesh_table.vertices, dtype=np.float32)),
            o3d.core.Tensor(np.asarray(mesh_table.faces, dtype=np.uint32)),
        )
        self._pad_yz, self._pad_rays = _pad_grid(gripper, params.pad_rays)

    def with_params(self, params: LabelParams) -> "GraspLabeller":
        """This object's labeller with other labelling parameters (the mesh's ray-casting scene is shared)."""
        other = copy.copy(self)
        other.params = params
        other.mass = float(params.density * self.volume)
        other._pad_yz, other._pad_rays = _pad_grid(self.gripper, params.pad_rays)
        return other

    def evaluate(self, poses: np.ndarray, *, approach: float = 0.0) -> GraspOutcome:
        """Evaluate grasps at their nominal poses (steps 1–4).

        Parameters
        ----------
        poses : (G, 4, 4) float
            Hand frames at closing, table frame.
        approach : float, metres
            Travel of the open hand along +z from the pre-grasp to the pose
            (``Gripper.approach_distance``); 0 checks the closing pose only.

        Returns
        -------
        GraspOutcome
        """
        poses = _checked_poses(poses)
        if not np.isfinite(approach) or approach < 0:
            raise InputError("approach", f"must be a finite number >= 0, got {approach!r}")
        segments = _collision_segments(self.gripper, self.params.collision_spacing, float(approach))
        starts = range(0, max(len(poses), 1), _CHUNK)  # one (empty) chunk when G = 0
        parts = [self._evaluate_chunk(poses[i : i + _CHUNK], segments) for i in starts]
        return GraspOutcome(*(np.concatenate([getattr(p, k) for p in parts]) for k in
                              ("success", "failure", "width", "contacts", "normals")))

    def label(
        self, poses: np.ndarray, rng: np.random.Generator, *, approach: float = 0.0
    ) -> tuple[np.ndarray, np.ndarray, GraspOutcome]:
        """Robust labels (step 5).

        Parameters
        ----------
        poses : (G, 4, 4) float
            Hand frames at closing, table frame.
        rng : np.random.Generator
            Source of the perturbations (same state -> same result).
        approach : float, metres
            As in :meth:`evaluate`.

        Returns
        -------
        probability : (G,) float32
            Success fraction over the nominal and the perturbed poses.
        label : (G,) uint8
            ``probability >= success_threshold``.
        nominal : GraspOutcome
            The unperturbed evaluation.
        """
        poses = _checked_poses(poses)
        p = self.params
        G, P = len(poses), int(p.n_perturbations)
        shift = rng.normal(0.0, p.sigma_translation, size=(G * P, 3))
        turn = random_rotations_small(G * P, np.deg2rad(p.sigma_rotation_deg), rng)
        perturbed = poses[:, None] @ compose(turn, shift).reshape(G, P, 4, 4)
        every = self.executed(np.concatenate([poses[:, None], perturbed], axis=1).reshape(G * (P + 1), 4, 4))
        outcome = self.evaluate(every, approach=approach)
        probability = outcome.success.reshape(G, P + 1).mean(axis=1).astype(np.float32)
        label = (probability >= np.float32(p.success_threshold)).astype(np.uint8)
        return probability, label, outcome.take(slice(0, None, P + 1))

    def executed(self, poses: np.ndarray) -> np.ndarray:
        """Where the guarded approach of each pose stops on this labeller's table (step 0).

        Parameters
        ----------
        poses : (G, 4, 4) float
            Commanded hand frames at closing, table frame.

        Returns
        -------
        (G, 4, 4) float
            Each pose moved back along its −z until the open hand clears the table by
            ``table_clearance``; unchanged without a table, or where no back-off helps (the
            collision test then fails it).
        """
        if not self.table:
            return poses
        return retreat(poses, table_backoff(poses, self.gripper, _TABLE_NORMAL, 0.0, self.params.table_clearance))

    def _cast(self, poses: np.ndarray, template: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Cast hand-frame rays from every pose.

        Parameters
        ----------
        poses : (G, 4, 4) float
        template : (n, 6) float32, hand frame, rows ``[origin, direction]``

        Returns
        -------
        rays : (G, n, 6) float32, table frame
        t_hit : (G, n) float32, first hit in units of the direction's length (inf = miss)
        normals : (G, n, 3) float32, table frame, outward normal of the hit triangle
        """
        rays = np.matmul(template[None], _block_rotations(poses))
        rays[..., :3] += poses[:, None, :3, 3].astype(np.float32)
        hit = self._scene.cast_rays(o3d.core.Tensor(rays.reshape(-1, 6)), nthreads=self.nthreads)
        shape = rays.shape[:2]
        return rays, hit["t_hit"].numpy().reshape(shape), hit["primitive_normals"].numpy().reshape(shape + (3,))

    def _evaluate_chunk(self, poses: np.ndarray, segments: tuple[np.ndarray, np.ndarray]) -> GraspOutcome:
        G = len(poses)
        failure = np.full(G, OK, dtype=np.int8)
        width = np.full(G, np.nan)
        contacts = np.full((G, 2, 3), np.nan)
        normals = np.full((G, 2, 3), np.nan)

        collide = self._collides(poses, segments)
        failure[collide] = COLLISION
        free = np.flatnonzero(~collide)
        c, n, w, radius, touching = self._contacts(poses[free])
        failure[free[~touching]] = NO_CONTACT
        held = free[touching]
        c, n, radius = c[touching], n[touching], radius[touching]
        width[held], contacts[held], normals[held] = w[touching], c, n

        in_cones = _in_friction_cones(c, n, self.params.friction)
        failure[held[~in_cones]] = FRICTION_CONE
        held, c, radius = held[in_cones], c[in_cones], radius[in_cones]
        resists = _resists_gravity(c, radius, self.com, self.mass, self.gripper.grip_force, self.params.friction)
        failure[held[~resists]] = WRENCH
        return GraspOutcome(failure == OK, failure, width, contacts, normals)

    def _collides(self, poses: np.ndarray, segments: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
        """Step 1: (G,) bool, open hand intersects the table or the object."""
        template, corners = segments
        collide = np.zeros(len(poses), dtype=bool)
        if self.table:
            corner_z = corners @ poses[:, 2, :3].T + poses[:, 2, 3]  # (24, G): world z of every box corner
            collide |= corner_z.min(axis=0) < 0.0
        todo = np.flatnonzero(~collide)
        rays, t_hit, n_hit = self._cast(poses[todo], template)
        crossing = t_hit <= 1.0
        starts_inside = np.isfinite(t_hit) & (np.einsum("gni,gni->gn", n_hit, rays[..., 3:]) > 0)
        collide[todo] = (crossing | starts_inside).any(axis=1)
        return collide

    def _contacts(self, poses: np.ndarray):
        """Step 2 for G collision-free poses.

        Returns
        -------
        contacts : (G, 2, 3) float, table frame
        normals : (G, 2, 3) float, unit, outward
        width : (G,) float, metres
        radius : (G, 2) float, patch radii, metres
        touching : (G,) bool
            Both fingers meet the object with the object between them; the other
            outputs are meaningful only where it is True.
        """
        p, a = self.params, self.gripper.max_aperture
        _, t_hit, n_hit = self._cast(poses, self._pad_rays)  # (G, 2 n_pad): unit directions, t in metres
        n_pad = len(self._pad_yz)
        t_hit = t_hit.reshape(len(poses), 2, n_pad)
        n_hit = n_hit.reshape(len(poses), 2, n_pad, 3)
        t_hit = np.where(t_hit <= a, t_hit, np.inf)
        first = t_hit.min(axis=2)  # (G, 2)
        width = a - first.sum(axis=1)
        touching = np.isfinite(first).all(axis=1) & (width > 0)
        depth = p.pad_compliance if p.pad_compliance > 0 else p.patch_tolerance
        patch = t_hit <= first[..., None] + depth  # empty where a finger meets nothing
        count = patch.sum(axis=2)
        safe = np.maximum(count, 1)[..., None]
        mean_t = np.where(patch, t_hit, 0.0).sum(axis=2) / safe[..., 0]
        mean_yz = np.einsum("gfn,nk->gfk", patch.astype(np.float64), self._pad_yz) / safe
        x_hand = np.stack([-a / 2 + mean_t[:, 0], a / 2 - mean_t[:, 1]], axis=1)
        local = np.concatenate([x_hand[..., None], mean_yz], axis=-1)  # (G, 2, 3), hand frame
        if p.pad_compliance > 0:
            local = _seated(local, patch, self._pad_yz, np.stack([-a / 2 + first[:, 0], a / 2 - first[:, 1]], axis=1))
        contacts = np.einsum("gij,gfj->gfi", poses[:, :3, :3], local) + poses[:, None, :3, 3]
        normals = normalize(np.where(patch[..., None], n_hit, 0.0).sum(axis=2))
        spread = np.linalg.norm(self._pad_yz[None, None] - mean_yz[:, :, None, :], axis=-1)
        radius = np.clip(np.where(patch, spread, 0.0).max(axis=2), *p.patch_radius_range)
        return contacts, normals, width, radius, touching


def _checked_poses(poses: np.ndarray) -> np.ndarray:
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise InputError("poses", f"expected shape (G, 4, 4), got {poses.shape}")
    if not np.isfinite(poses).all():
        raise InputError("poses", "contains NaN or inf")
    return poses


def _bundle(lo: np.ndarray, hi: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Segments through the box [lo, hi] along its longest axis, on a grid of the other two.

    Returns
    -------
    starts, vectors : (n, 3) float, hand frame
        Segment k runs from ``starts[k]`` to ``starts[k] + vectors[k]``.
    """
    extent = hi - lo
    axis = int(np.argmax(extent))
    others = [k for k in range(3) if k != axis]
    grids = [np.linspace(lo[k], hi[k], int(np.ceil(extent[k] / spacing - 1e-9)) + 1) for k in others]
    u, v = np.meshgrid(*grids, indexing="ij")
    starts = np.empty((u.size, 3))
    starts[:, others[0]], starts[:, others[1]], starts[:, axis] = u.ravel(), v.ravel(), lo[axis]
    vectors = np.zeros_like(starts)
    vectors[:, axis] = extent[axis]
    return starts, vectors


def _collision_segments(gripper: Gripper, spacing: float, approach: float) -> tuple[np.ndarray, np.ndarray]:
    """Collision segments and box corners of the open hand, swept back by ``approach``.

    Returns
    -------
    template : (n, 6) float32, hand frame
        Rows ``[start, segment vector]``.
    corners : (24, 3) float, hand frame
        The 8 corners of each of the 3 boxes.
    """
    boxes = gripper.boxes()
    boxes[:, 0, 2] -= approach
    template = np.concatenate([np.hstack(_bundle(lo, hi, spacing)) for lo, hi in boxes]).astype(np.float32)
    return template, box_corners(boxes)


def _pad_grid(gripper: Gripper, pad_rays: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Closing rays from the centres of ``n_y × n_z`` equal cells of each inner face.

    Returns
    -------
    yz : (n, 2) float, pad-plane coordinates, hand frame
    template : (2 n, 6) float32, hand frame
        Rows ``[origin, unit direction]``: the −x finger's rays (along +x), then the +x finger's.
    """
    ny, nz = pad_rays
    y = ((np.arange(ny) + 0.5) / ny - 0.5) * gripper.finger_width
    z = ((np.arange(nz) + 0.5) / nz - 0.5) * gripper.finger_length
    yz = np.stack(np.meshgrid(y, z, indexing="ij"), axis=-1).reshape(-1, 2)
    half, n = gripper.max_aperture / 2, len(yz)
    rows = [np.column_stack([np.full(n, -s * half), yz, np.full(n, s), np.zeros((n, 2))]) for s in (1.0, -1.0)]
    return yz, np.concatenate(rows).astype(np.float32)


def _seated(local: np.ndarray, patch: np.ndarray, yz: np.ndarray, pad_x: np.ndarray) -> np.ndarray:
    """Contacts of compliant pads (Step 2): where the two fingers' patches overlap in the pad
    plane, both at the overlap's centre on the plane each pad stopped at; elsewhere ``local``.

    Parameters
    ----------
    local : (G, 2, 3) float, hand frame
        The patch centroids.
    patch : (G, 2, n) bool
        Each finger's patch rays.
    yz : (n, 2) float, hand frame
        The pad rays' cell centres.
    pad_x : (G, 2) float, hand frame
        x of each pad's face where it stopped (inf for a finger that met nothing).

    Returns
    -------
    (G, 2, 3) float, hand frame
    """
    inside = patch[..., None]
    start = np.where(inside, yz, np.inf).min(axis=2).max(axis=1)  # (G, 2): the overlap's y, z intervals
    stop = np.where(inside, yz, -np.inf).max(axis=2).min(axis=1)
    overlap = (start <= stop).all(axis=1)
    with np.errstate(invalid="ignore"):  # inf − inf where a finger met nothing: no overlap there
        centre = np.repeat(((start + stop) / 2)[:, None], 2, axis=1)
        seated = np.concatenate([pad_x[..., None], centre], axis=-1)
    return np.where(overlap[:, None, None], seated, local)


def _block_rotations(poses: np.ndarray) -> np.ndarray:
    """(G, 6, 6) float32 ``diag(Rᵀ, Rᵀ)``: right-multiplies ``[point, vector]`` rows into the table frame."""
    RT = poses[:, :3, :3].transpose(0, 2, 1).astype(np.float32)
    out = np.zeros((len(poses), 6, 6), dtype=np.float32)
    out[:, :3, :3] = RT
    out[:, 3:, 3:] = RT
    return out


def _in_friction_cones(contacts: np.ndarray, normals: np.ndarray, friction: float) -> np.ndarray:
    """Step 3: (G,) bool, the line c1 -> c2 inside both friction cones (half-angle atan μ).

    Parameters
    ----------
    contacts, normals : (G, 2, 3) float, table frame (normals outward, unit)
    """
    axis = contacts[:, 1] - contacts[:, 0]
    separated = np.linalg.norm(axis, axis=1) > 0
    axis = normalize(axis)
    cos_limit = 1.0 / np.sqrt(1.0 + friction**2)
    cos1 = -np.einsum("gi,gi->g", axis, normals[:, 0])
    cos2 = np.einsum("gi,gi->g", axis, normals[:, 1])
    return separated & (cos1 >= cos_limit) & (cos2 >= cos_limit)


def _resists_gravity(
    contacts: np.ndarray, radius: np.ndarray, com: np.ndarray, mass: float, grip_force: float, friction: float
) -> np.ndarray:
    """Step 4: (G,) bool, two soft-finger contacts can hold the object's weight.

    Parameters
    ----------
    contacts : (G, 2, 3) float, metres, table frame
    radius : (G, 2) float, patch radii, metres
    com : (3,) float, table frame; mass : kg; grip_force : N; friction : μ
    """
    axis = contacts[:, 1] - contacts[:, 0]
    d = np.linalg.norm(axis, axis=1)
    axis = normalize(axis)
    mid = contacts.mean(axis=1)
    weight = np.array([0.0, 0.0, -mass * GRAVITY])
    w_axial = axis @ weight
    w_tangential = weight - w_axial[:, None] * axis
    moment = np.cross(com - mid, weight)
    m_axial = np.einsum("gi,gi->g", moment, axis)
    m_perp = moment - m_axial[:, None] * axis
    lever = np.cross(axis, m_perp) * (2.0 / np.where(d > 0, d, np.inf))[:, None]
    f = np.stack([-w_tangential - lever, -w_tangential + lever], axis=1) / 2.0  # (G, 2, 3)
    normal = grip_force + np.stack([-w_axial, w_axial], axis=1) / 2.0  # (G, 2)
    pressed = (normal > 0).all(axis=1) & (d > 0)
    limit = friction * np.maximum(normal, 1e-12)
    usage = np.linalg.norm(f, axis=2) / limit
    slides = (usage > 1.0).any(axis=1)
    torsion = (limit * radius * np.sqrt(np.clip(1.0 - usage**2, 0.0, None))).sum(axis=1)
    return pressed & ~slides & (torsion >= np.abs(m_axial))
