"""A parallel-jaw grasp trial in MuJoCo: the physics check of the analytic labeller.

The object (convex parts by coacd, mass = density × mesh volume, inertia from the mesh) rests
free on the table plane z = 0 in its stored pose; the hand (the Gripper's palm and two finger
boxes, a free body welded to a mocap target, jaws coupled, each force-limited to ``grip_force``)
starts at the pre-grasp, moves along its +z to the guarded stop (:func:`workers.shared.execution.guarded_stop`),
closes, lifts and holds. Outcomes: ``collision`` (a hand–object or hand–table contact before
closing), ``no_contact`` (not both pads on the object after closing), ``slipped`` (a pad lost
the object, or it slid > ``max_slide`` or turned > ``max_turn_deg`` in the hand), ``held``.
Solver (``TrialParams``): elliptic cones, impratio 10, 3 noslip iterations, 1 ms steps, condim
4 with torsional friction μ × ``torsion_radius`` (the labeller's soft-finger patch), contacts
with a 5 ms time constant; flips
against other settings are in docs/methods/physics.md. Deterministic: one compiled model per
object pose, reset before every trial. coacd needs open3d imported first (std::bad_cast).
"""
from __future__ import annotations

import hashlib
import json
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import open3d  # noqa: F401  (before coacd: the other import order fails with std::bad_cast)
import trimesh

from models_store.errors import InputError
from models_store.labels import LabelParams
from models_store.store import files_intact, load_array, save_arrays, write_json_atomic
from workers.shared.execution import guarded_stop
from workers.shared.geometry import invert
from workers.shared.gripper import Gripper

OUTCOMES = ("held", "collision", "no_contact", "slipped")
HELD, COLLISION, NO_CONTACT, SLIPPED = OUTCOMES
_UP = np.array([0.0, 0.0, 1.0])
#: coacd settings of a store's parts, and the fast ones of the selftests (a few seconds an object).
#: Concavity threshold 0.02 (≈ 2 mm on a 10 cm object, the pads' compliance; 0.05 filled cup and
#: mug walls) and up to 32 parts: the physics then holds 0.913 of the small store's positives
#: against 0.890, its negatives' agreement unchanged (docs/methods/physics.md § Convex parts).
DECOMPOSITION = {"threshold": 0.02, "max_convex_hull": 32, "resolution": 2000, "mcts_iterations": 150, "seed": 0}
FAST_DECOMPOSITION = {"threshold": 0.2, "max_convex_hull": 8, "resolution": 500, "mcts_iterations": 40,
                      "mcts_nodes": 10, "seed": 0}


@dataclass(frozen=True)
class TrialParams:
    """Physics and motion of a trial (metres, seconds, kilograms).

    Parameters
    ----------
    friction : float
        Coulomb μ of pads, object and table (``LabelParams.friction``).
    density : float
        Object density, kg/m³ (``LabelParams.density``).
    table_clearance : float
        Guarded stop: the open hand's lowest corner this high above the table.
    torsion_radius : float
        Torsional friction = μ × this (condim 4): the radius of a pad's contact patch.
    lift, approach_speed, close_speed, lift_speed, settle, hold : float
        Lift height, speeds (m/s) and the settle / hold durations (s).
    max_slide, max_turn_deg : float
        Largest motion of the object in the hand from closed to the end of the hold that still
        counts as held (metres, degrees).
    timestep, impratio : float
    contact_timeconst : float, seconds
        Time constant of MuJoCo's contact spring (``solref``, damping ratio 1) on every geom:
        5 ms, stiff enough that 40 N jaws stop on a 2 mm cup wall (docs/methods/physics.md).
    cone : str
    noslip_iterations, condim : int
    multiccd : bool
        Several contact points per convex pair (MuJoCo's ``multiccd`` flag).
    """

    friction: float = 0.5
    density: float = 500.0
    table_clearance: float = 0.003
    torsion_radius: float = 0.005
    lift: float = 0.12
    approach_speed: float = 0.2
    close_speed: float = 0.15
    lift_speed: float = 0.3
    settle: float = 0.03
    hold: float = 0.3
    max_slide: float = 0.02
    max_turn_deg: float = 20.0
    timestep: float = 0.001
    contact_timeconst: float = 0.005
    cone: str = "elliptic"
    impratio: float = 10.0
    noslip_iterations: int = 3
    condim: int = 4
    multiccd: bool = True

    @classmethod
    def of(cls, labeller: LabelParams, **changes) -> "TrialParams":
        """The trial of a store's labeller: its μ, density and table clearance (``changes`` on top)."""
        return cls(friction=labeller.friction, density=labeller.density, table_clearance=labeller.table_clearance,
                   **changes)


@dataclass(frozen=True)
class TrialResult:
    """One trial's outcome.

    Attributes
    ----------
    outcome : str
        One of :data:`OUTCOMES`.
    lift : float, metres
        Rise of the object's centre of mass at the end (0 where the hand never lifted).
    slide : float, metres
        Displacement of the centre of mass in the hand frame from closed to the end (NaN before lifting).
    turn_deg : float, degrees
        Rotation of the object in the hand over the same interval (NaN before lifting).
    sim_time : float, seconds
        Simulated time at which the outcome was decided.
    penetration : float, metres
        Deepest finger–object contact once the jaws have closed (NaN where they never closed):
        how far the contact model lets the pads sink into the object at the grip force.
    wall_time : float, seconds
        Computing time (not compared: trials are otherwise deterministic).
    """

    outcome: str
    lift: float
    slide: float
    turn_deg: float
    sim_time: float
    penetration: float = np.nan
    wall_time: float = field(default=0.0, compare=False)


@dataclass(frozen=True)
class ConvexParts:
    """Convex pieces of a mesh, object frame, metres.

    Attributes
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int32, indices into each part's own vertices
    vertex_offsets, face_offsets : (p + 1,) int64
        Part ``i`` is ``vertices[vertex_offsets[i]:vertex_offsets[i+1]]`` (faces likewise).
    """

    vertices: np.ndarray
    faces: np.ndarray
    vertex_offsets: np.ndarray
    face_offsets: np.ndarray

    @classmethod
    def of(cls, parts: list[tuple[np.ndarray, np.ndarray]]) -> "ConvexParts":
        """Pack ``[(vertices (n_i, 3), faces (m_i, 3))]``."""
        return cls(np.concatenate([np.asarray(v, dtype=np.float64) for v, _ in parts]),
                   np.concatenate([np.asarray(f, dtype=np.int32) for _, f in parts]),
                   np.cumsum([0] + [len(v) for v, _ in parts]).astype(np.int64),
                   np.cumsum([0] + [len(f) for _, f in parts]).astype(np.int64))

    def __len__(self) -> int:
        return len(self.vertex_offsets) - 1

    def part(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Vertices ``(n_i, 3)`` and faces ``(m_i, 3)`` of part ``i``."""
        v, f = self.vertex_offsets, self.face_offsets
        return self.vertices[v[i]:v[i + 1]], self.faces[f[i]:f[i + 1]]


def decompose(mesh: trimesh.Trimesh, settings: dict = DECOMPOSITION) -> ConvexParts:
    """Convex parts of a watertight mesh: its hull when it is convex, else coacd's (``settings``:
    :func:`coacd.run_coacd` keywords, its ``seed`` included, so the parts are reproducible)."""
    if mesh.is_convex:
        hull = mesh.convex_hull
        return ConvexParts.of([(hull.vertices, hull.faces)])
    import coacd

    coacd.set_log_level("error")
    parts = coacd.run_coacd(coacd.Mesh(np.asarray(mesh.vertices), np.asarray(mesh.faces)), **settings)
    return ConvexParts.of([(np.asarray(v), np.asarray(f)) for v, f in parts])


def parts_key(mesh: trimesh.Trimesh, settings: dict) -> str:
    """SHA-256 of a mesh's vertices and faces and the decomposition settings: a cache's key."""
    h = hashlib.sha256(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    h.update(json.dumps(settings, sort_keys=True).encode())
    return h.hexdigest()


#: The cache's record: the key of the mesh and settings and the SHA-256 of each part file.
PARTS_RECORD = "convex.json"


def cached_parts(mesh: trimesh.Trimesh, directory: Path, settings: dict = DECOMPOSITION) -> ConvexParts:
    """The mesh's parts from ``directory`` (``convex_*.npy``, as :func:`save_parts` writes them),
    decomposed and saved there when missing, made from another mesh or settings, or when a file
    no longer has the checksum its record (:data:`PARTS_RECORD`) gives."""
    directory = Path(directory)
    key = parts_key(mesh, settings)
    record = directory / PARTS_RECORD
    if record.is_file():
        doc = json.loads(record.read_text())
        if doc.get("key") == key and files_intact(directory, doc["files"]):
            return ConvexParts(*(load_array(directory / f"convex_{k}.npy", mmap=False)
                                 for k in ("vertices", "faces", "vertex_offsets", "face_offsets")))
    parts = decompose(mesh, settings)
    save_parts(directory, parts, key)
    return parts


def save_parts(directory: Path, parts: ConvexParts, key: str) -> dict[str, str]:
    """Write ``convex_{vertices,faces,vertex_offsets,face_offsets}.npy``, then their record
    (:data:`PARTS_RECORD`: ``key`` and each file's SHA-256, written last and atomically); ``{file: sha256}``."""
    directory = Path(directory)
    sums = save_arrays(directory, {f"convex_{k}": v for k, v in asdict(parts).items()})
    write_json_atomic(directory / PARTS_RECORD, {"key": key, "files": sums})
    return sums


def _vec(values) -> str:
    return " ".join(f"{float(x):.9g}" for x in np.ravel(values))


def _quat(R: np.ndarray) -> np.ndarray:
    """MuJoCo quaternion ``[w, x, y, z]`` of a rotation matrix ``(3, 3)``."""
    import mujoco

    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=np.float64).ravel())
    return q


def trial_xml(mesh: trimesh.Trimesh, parts: ConvexParts, gripper: Gripper, params: TrialParams) -> str:
    """The MJCF of one object and the hand (object body at the origin; placed per trial)."""
    mesh = mesh.copy()
    mesh.density = params.density
    inertia = np.asarray(mesh.moment_inertia)
    mu, torsion = params.friction, params.friction * params.torsion_radius
    assets = "\n".join(f'<mesh name="part{i}" vertex="{_vec(parts.part(i)[0])}" inertia="shell"/>'
                       for i in range(len(parts)))
    geoms = "\n".join(f'<geom name="object{i}" type="mesh" mesh="part{i}"/>' for i in range(len(parts)))
    lo_l, hi_l = gripper.boxes()[0]
    lo_r, hi_r = gripper.boxes()[1]
    lo_p, hi_p = gripper.boxes()[2]
    half = gripper.max_aperture / 2
    force = gripper.grip_force
    return f"""<mujoco model="grasp_trial">
<compiler angle="radian" autolimits="true"/>
<option timestep="{params.timestep}" cone="{params.cone}" impratio="{params.impratio}"
 noslip_iterations="{params.noslip_iterations}" integrator="implicitfast">
 <flag multiccd="{'enable' if params.multiccd else 'disable'}"/>
</option>
<default><geom condim="{params.condim}" solref="{params.contact_timeconst} 1" friction="{mu} {torsion} 0.0001"/></default>
<asset>
{assets}
</asset>
<worldbody>
<geom name="table" type="plane" size="2 2 0.01"/>
<body name="object">
<freejoint name="object"/>
<inertial pos="{_vec(mesh.center_mass)}" mass="{mesh.mass:.9g}" fullinertia="{_vec(inertia[[0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2]])}"/>
{geoms}
</body>
<body name="target" mocap="true"/>
<body name="hand" gravcomp="1">
<freejoint name="hand"/>
<geom name="palm" type="box" pos="{_vec((lo_p + hi_p) / 2)}" size="{_vec((hi_p - lo_p) / 2)}" mass="0.5"/>
<body name="finger_l" gravcomp="1">
<joint name="finger_l" type="slide" axis="1 0 0" range="0 {half:.9g}" damping="20"/>
<geom name="finger_l" type="box" pos="{_vec((lo_l + hi_l) / 2)}" size="{_vec((hi_l - lo_l) / 2)}" mass="0.05"/>
</body>
<body name="finger_r" gravcomp="1">
<joint name="finger_r" type="slide" axis="-1 0 0" range="0 {half:.9g}" damping="20"/>
<geom name="finger_r" type="box" pos="{_vec((lo_r + hi_r) / 2)}" size="{_vec((hi_r - lo_r) / 2)}" mass="0.05"/>
</body>
</body>
</worldbody>
<contact><exclude body1="finger_l" body2="finger_r"/></contact>
<equality>
<weld body1="target" body2="hand" relpose="0 0 0 1 0 0 0" solref="0.005 1"/>
<joint joint1="finger_l" joint2="finger_r" polycoef="0 1 0 0 0"/>
</equality>
<actuator>
<position name="finger_l" joint="finger_l" kp="4000" forcerange="{-force:.9g} {force:.9g}"/>
<position name="finger_r" joint="finger_r" kp="4000" forcerange="{-force:.9g} {force:.9g}"/>
</actuator>
</mujoco>"""


class GraspTrial:
    """Trials of grasps on one object in one resting pose (one compiled MuJoCo model).

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Watertight object mesh, object frame, metres.
    parts : ConvexParts
        Its convex parts (:func:`decompose`, :func:`cached_parts`), object frame.
    rest_pose : (4, 4) float
        ``T_table_object``: the object resting on the table plane z = 0.
    gripper : Gripper
    params : TrialParams
    """

    def __init__(self, mesh: trimesh.Trimesh, parts: ConvexParts, rest_pose: np.ndarray, gripper: Gripper,
                 params: TrialParams = TrialParams()):
        import mujoco

        if not mesh.is_watertight or not mesh.volume > 0:
            raise InputError("mesh", "the physics trial needs a watertight mesh enclosing a volume")
        self.rest_pose = np.asarray(rest_pose, dtype=np.float64)
        self.gripper, self.params = gripper, params
        self.model = mujoco.MjModel.from_xml_string(trial_xml(mesh, parts, gripper, params))
        self.data = mujoco.MjData(self.model)
        gid = {mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_GEOM, i): i for i in range(self.model.ngeom)}
        self._object = np.array([i for n, i in gid.items() if n.startswith("object")])
        self._table = gid["table"]
        self._fingers = np.array([gid["finger_l"], gid["finger_r"]])
        self._hand = np.array([gid["palm"], *self._fingers])
        self._object_body = self.model.body("object").id
        self._hand_body = self.model.body("hand").id

    def __call__(self, grasp: np.ndarray, depth: float) -> TrialResult:
        """Run one grasp.

        Parameters
        ----------
        grasp : (4, 4) float
            Hand frame at closing in the **object frame** (a store's ``grasp_matrix``).
        depth : float, metres
            Its TCP depth behind the template origin (a store's ``grasp_depth``): the pre-grasp is
            ``gripper.pregrasp(grasp, depth)``; the approach stops there or earlier at the table.

        Returns
        -------
        TrialResult
        """
        start = time.perf_counter()
        planned = self.rest_pose @ np.asarray(grasp, dtype=np.float64)
        stop = guarded_stop(planned[None], depth, self.gripper, _UP, 0.0, self.params.table_clearance)
        closing = stop.poses[0]  # the planned pose where no back-off clears the table: the trial finds the collision
        pregrasp = self.gripper.pregrasp(planned, depth)
        result = self._run(pregrasp, closing)
        return replace(result, wall_time=time.perf_counter() - start)

    def _run(self, pregrasp: np.ndarray, closing: np.ndarray) -> TrialResult:
        import mujoco

        m, d, p = self.model, self.data, self.params
        mujoco.mj_resetData(m, d)
        d.qpos[0:3], d.qpos[3:7] = self.rest_pose[:3, 3], _quat(self.rest_pose[:3, :3])
        hand_quat = _quat(pregrasp[:3, :3])
        d.qpos[7:10], d.qpos[10:14] = pregrasp[:3, 3], hand_quat
        d.mocap_pos[0], d.mocap_quat[0] = pregrasp[:3, 3], hand_quat
        mujoco.mj_forward(m, d)
        com0 = d.xipos[self._object_body].copy()
        travel = closing[:3, 3] - pregrasp[:3, 3]
        n_settle = round(p.settle / p.timestep)
        n_approach = max(1, round(np.linalg.norm(travel) / p.approach_speed / p.timestep))
        for k in range(n_settle + n_approach):
            d.mocap_pos[0] = pregrasp[:3, 3] + travel * max(0, k + 1 - n_settle) / n_approach
            mujoco.mj_step(m, d)
            if self._hand_touches(np.append(self._object, self._table)):
                return TrialResult(COLLISION, 0.0, np.nan, np.nan, d.time)
        target_max = self.gripper.max_aperture / 2 + 2 * self.gripper.grip_force / 4000.0  # saturates the jaws
        n_close = round(target_max / p.close_speed / p.timestep)
        for k in range(n_close + round(0.1 / p.timestep)):
            d.ctrl[:] = target_max * min(1.0, (k + 1) / n_close)
            mujoco.mj_step(m, d)
        penetration = self._finger_penetration()
        if self._pads_on_object() < 2:
            return TrialResult(NO_CONTACT, 0.0, np.nan, np.nan, d.time, penetration)
        closed = self._object_in_hand()
        lift_from = d.mocap_pos[0].copy()
        n_lift = round(p.lift / p.lift_speed / p.timestep)
        for k in range(n_lift + round(p.hold / p.timestep)):
            d.mocap_pos[0] = lift_from + _UP * p.lift * min(1.0, (k + 1) / n_lift)
            mujoco.mj_step(m, d)
        held = self._object_in_hand()
        slide = float(np.linalg.norm(held[:3, 3] - closed[:3, 3]))
        turn = float(np.degrees(np.arccos(np.clip((np.trace(closed[:3, :3].T @ held[:3, :3]) - 1) / 2, -1, 1))))
        lift = float(d.xipos[self._object_body][2] - com0[2])
        ok = self._pads_on_object() == 2 and slide <= p.max_slide and turn <= p.max_turn_deg
        return TrialResult(HELD if ok else SLIPPED, lift, slide, turn, d.time, penetration)

    def _contact_pairs(self) -> np.ndarray:
        """``(ncon, 2)`` geom ids of the current contacts."""
        return np.asarray(self.data.contact.geom[: self.data.ncon]).reshape(-1, 2)

    def _hand_touches(self, others: np.ndarray) -> bool:
        pairs = self._contact_pairs()
        hand, other = np.isin(pairs, self._hand), np.isin(pairs, others)
        return bool(((hand[:, 0] & other[:, 1]) | (hand[:, 1] & other[:, 0])).any())

    def _finger_penetration(self) -> float:
        """Deepest finger–object contact now, metres (0 without one)."""
        pairs = self._contact_pairs()
        mine = np.isin(pairs, self._fingers).any(axis=1) & np.isin(pairs, self._object).any(axis=1)
        return float(max(0.0, -np.asarray(self.data.contact.dist[: self.data.ncon])[mine].min())) if mine.any() else 0.0

    def _pads_on_object(self) -> int:
        """How many of the two fingers touch the object."""
        pairs = self._contact_pairs()
        on_object = np.isin(pairs, self._object).any(axis=1)
        return int(sum(np.isin(f, pairs[on_object]) for f in self._fingers))

    def _object_in_hand(self) -> np.ndarray:
        """``(4, 4)`` pose of the object's inertial frame in the hand frame."""
        d = self.data
        pose = np.eye(4), np.eye(4)
        for T, b in zip(pose, (self._hand_body, self._object_body)):
            T[:3, :3], T[:3, 3] = d.xmat[b].reshape(3, 3), d.xipos[b] if b == self._object_body else d.xpos[b]
        return invert(pose[0]) @ pose[1]
