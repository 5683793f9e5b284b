"""Physics-grounded analytic grasp labeller for a parallel-jaw hand on a full object mesh.

Every store grasp is labelled on the complete mesh ([Bohg16] §V-A labels its database in a
physics simulation; this is an analytic, deterministic, vectorised stand-in): step 0 the
guarded approach stops the hand above the table; 1 open-hand collision with object and table;
2 closing contacts by ray casting across the finger pads (rigid or compliant pads); 3 the
antipodal friction-cone test a·(−n1) ≥ cos(atan μ), (−a)·(−n2) ≥ cos(atan μ); 4 the gravity
wrench under soft-finger contacts, (|f_i|/(μF_i))² + (τ_i/(μ r_i F_i))² ≤ 1; 5 robustness, the
success fraction over perturbed poses (label: fraction ≥ ``success_threshold``).

Frames and units: mesh and hand poses in the table frame (z = 0 the table, +z up, gravity −z); a
pose is the hand frame at closing (workers.shared.gripper: TCP at the origin, +z approach, +x
closing). Metres, kilograms, newtons. The derivation of every step, and the simplification of
compliant-pad seating: docs/methods/store.md "Labeller".
"""
from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
import open3d as o3d
import trimesh

from models_store.errors import InputError
from models_store.labels import LabelParams
from workers.shared.execution import box_corners, retreat, table_backoff
from workers.shared.geometry import compose, normalize, random_rotations_small
from workers.shared.gripper import Gripper

#: Outcome codes; ``unreachable`` (appended, so older codes keep their values) marks a planned
#: grasp whose guarded stop leaves the template origin outside the finger pads
#: (:mod:`workers.shared.execution`): not executed, kept in the store as a failure.
FAILURES = ("ok", "collision", "no_contact", "friction_cone", "wrench", "unreachable")
OK, COLLISION, NO_CONTACT, FRICTION_CONE, WRENCH, UNREACHABLE = range(len(FAILURES))
GRAVITY = 9.81
_TABLE_NORMAL = np.array([0.0, 0.0, 1.0])
# Poses per ray-casting batch: bounds the ray arrays to a few tens of MB.
_CHUNK = 8192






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
