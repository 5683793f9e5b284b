"""Simulated suction-grasp dataset after [Veres20] §III (exploration-history affordance).

Nine planar objects of 40 mm hollow cells ([Veres20] Table I) rest flat on a table with 0–2
cells filled with steel balls; a 17.5 mm cup grasps top-down within 40 % of the mask's maximum
distance transform, lifts, and a wrist force/torque sensor records the end of the lift. A lift
holds iff W < F_s (no pull-off) and W·d ≤ κ·a·(F_s − W) (no peel), with F_s = Δp·π·a²,
W = m (g + a_lift), d the horizontal distance from contact to centre of mass.

Frames and units: object frame at the bounding box's lower-left corner on the table, z up;
readings F (force of the object on the gripper, table frame) and τ = r × F about the grasp
point; metres, kilograms, newtons, pascals. Shapes, masses, the cup and sensor numbers and the
simplifications: docs/methods/store.md "Suction simulation".
"""
from __future__ import annotations

import itertools
import json
import zipfile
from dataclasses import asdict, dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
from scipy import ndimage
from scipy.optimize import brentq

from workers.affordance.features import OBSERVATION_PITCH

GRAVITY = 9.81
CELL = 0.04
HEIGHT = 0.04
FILL_MASS = 0.202
BANANA_FILL_MASS = 0.140
SHELL_MASS_PER_CELL = 0.020
MASK_PITCH = 0.002
DT_FRACTION = 0.4
ATTEMPTS_PER_CONFIGURATION = 50
# [Veres20] §III-B: all 0/1/2-cell permutations for these; the larger ones get an empty and
# two random 1- and 2-cell configurations.
SMALL_SHAPES = ("L", "straight", "S", "T", "square", "long_L")
LARGE_SHAPES = ("F", "banana", "d")
RANDOM_CONFIGS_PER_COUNT = 2
WORKSPACE_HALF_WIDTH = 0.15


@dataclass(frozen=True)
class Shape:
    """A planar object of hollow cells ([Veres20] Table I), in its object frame.

    Grid shapes list ``cells`` as (column, row) of 40 mm squares; the banana is an annular
    band (``arc`` = inner radius, outer radius, span angle, all metres / radians) cut into
    ``n_arc_cells`` equal sectors.
    """

    name: str
    cells: tuple[tuple[int, int], ...] = ()
    arc: tuple[float, float, float] | None = None
    n_arc_cells: int = 0
    fill_mass: float = FILL_MASS

    @property
    def n_cells(self) -> int:
        return self.n_arc_cells if self.arc is not None else len(self.cells)

    @cached_property
    def extent(self) -> np.ndarray:
        """Bounding-box size ``(2,)``, metres (object frame origin at its lower-left corner)."""
        if self.arc is not None:
            r_in, r_out, span = self.arc
            return np.array([2 * r_out * np.sin(span / 2), r_out - r_in * np.cos(span / 2)])
        c = np.asarray(self.cells)
        return (c.max(axis=0) + 1) * CELL

    def cell_index(self, xy: np.ndarray) -> np.ndarray:
        """Cell containing each point, ``(n, 2)`` object-frame metres -> ``(n,)`` int, −1 outside."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        if self.arc is not None:
            r_in, r_out, span = self.arc
            rel = xy - self._arc_centre
            r = np.hypot(rel[:, 0], rel[:, 1])
            # angle measured from the band's right end, growing counter-clockwise
            theta = np.arctan2(rel[:, 1], rel[:, 0]) - (np.pi / 2 - span / 2)
            inside = (r >= r_in) & (r < r_out) & (theta >= 0) & (theta < span)
            idx = np.floor(theta / span * self.n_arc_cells).astype(int)
            return np.where(inside, np.clip(idx, 0, self.n_arc_cells - 1), -1)
        cols, rows = np.floor(xy[:, 0] / CELL).astype(int), np.floor(xy[:, 1] / CELL).astype(int)
        lut = -np.ones(tuple(np.asarray(self.cells).max(axis=0) + 1), dtype=int)
        for i, (cx, cy) in enumerate(self.cells):
            lut[cx, cy] = i
        ok = (cols >= 0) & (rows >= 0) & (cols < lut.shape[0]) & (rows < lut.shape[1])
        out = -np.ones(len(xy), dtype=int)
        out[ok] = lut[cols[ok], rows[ok]]
        return out

    @property
    def _arc_centre(self) -> np.ndarray:
        r_in, r_out, span = self.arc
        return np.array([r_out * np.sin(span / 2), -r_in * np.cos(span / 2)])

    @cached_property
    def cell_areas(self) -> np.ndarray:
        """Footprint of each cell ``(n_cells,)``, m²."""
        if self.arc is not None:
            r_in, r_out, span = self.arc
            return np.full(self.n_cells, span / self.n_cells / 2 * (r_out**2 - r_in**2))
        return np.full(self.n_cells, CELL**2)

    @cached_property
    def cell_centroids(self) -> np.ndarray:
        """Area centroid of each cell ``(n_cells, 2)``, object frame, metres."""
        if self.arc is not None:
            r_in, r_out, span = self.arc
            half = span / self.n_cells / 2
            # annular-sector centroid radius: 2/3 (R³−r³)/(R²−r²) · sin(h)/h
            rc = 2 / 3 * (r_out**3 - r_in**3) / (r_out**2 - r_in**2) * np.sin(half) / half
            mid = np.pi / 2 - span / 2 + half * (2 * np.arange(self.n_cells) + 1)
            return self._arc_centre + rc * np.stack([np.cos(mid), np.sin(mid)], axis=1)
        return (np.asarray(self.cells, dtype=np.float64) + 0.5) * CELL

    @property
    def cell_shell_masses(self) -> np.ndarray:
        """Shell mass attributed to each cell ``(n_cells,)``, kg (uniform areal density)."""
        return SHELL_MASS_PER_CELL * self.cell_areas / CELL**2

    def raster(self, pitch: float) -> tuple[np.ndarray, np.ndarray]:
        """Pixel grid over the bounding box.

        Returns
        -------
        centres : (h, w, 2) float
            Pixel centres, object frame, metres (x along columns, y along rows).
        cells : (h, w) int
            Cell index per pixel, −1 outside the object.
        """
        nx, ny = np.ceil(self.extent / pitch - 1e-9).astype(int)
        xs, ys = (np.arange(nx) + 0.5) * pitch, (np.arange(ny) + 0.5) * pitch
        centres = np.stack(np.meshgrid(xs, ys), axis=-1)
        return centres, self.cell_index(centres.reshape(-1, 2)).reshape(ny, nx)

    def top_points(self, pitch: float = OBSERVATION_PITCH) -> np.ndarray:
        """The top surface as points ``(n, 3)``, object frame, metres (z = object height)."""
        centres, cells = self.raster(pitch)
        xy = centres[cells >= 0]
        return np.column_stack([xy, np.full(len(xy), HEIGHT)])

    def distance_transform(self, pitch: float = MASK_PITCH) -> tuple[np.ndarray, np.ndarray]:
        """Euclidean distance transform of the mask, as [Veres20] §III-C uses it.

        Returns
        -------
        xy : (n, 2) float
            Object pixel centres, object frame, metres.
        dt : (n,) float
            Distance from each pixel centre to the nearest background pixel centre, metres.
        """
        centres, cells = self.raster(pitch)
        mask = np.pad(cells >= 0, 1)  # background all round, so edges count as boundary
        dt = ndimage.distance_transform_edt(mask)[1:-1, 1:-1] * pitch
        inside = cells >= 0
        return centres[inside], dt[inside]

    def grasp_region(self, pitch: float = MASK_PITCH) -> np.ndarray:
        """Pixel centres within 40 % of the mask's maximum distance transform, ``(n, 2)`` metres.

        [Veres20] §III-C: keep the pixels whose distance value is at least
        (1 − 0.4) × its maximum, so grasps stay off the edges.
        """
        xy, dt = self.distance_transform(pitch)
        return xy[dt >= (1.0 - DT_FRACTION) * dt.max() - 1e-12]


def _banana_arc(width: float = CELL, x_extent: float = 0.218, y_extent: float = 0.080):
    """(inner radius, outer radius, span) of a ``width`` band with the given bounding box."""

    def y_error(span: float) -> float:
        r_out = x_extent / 2 / np.sin(span / 2)
        return r_out - (r_out - width) * np.cos(span / 2) - y_extent

    span = brentq(y_error, 0.3, np.pi - 1e-3)
    r_out = x_extent / 2 / np.sin(span / 2)
    return (r_out - width, r_out, span)


SHAPES: dict[str, Shape] = {
    s.name: s
    for s in (
        Shape("L", ((0, 0), (1, 0), (2, 0), (2, 1))),
        Shape("straight", ((0, 0), (1, 0), (2, 0), (3, 0))),
        Shape("S", ((0, 0), (1, 0), (1, 1), (2, 1))),
        Shape("T", ((0, 0), (1, 0), (2, 0), (1, 1))),
        Shape("square", ((0, 0), (1, 0), (0, 1), (1, 1))),
        Shape("long_L", ((0, 0), (1, 0), (2, 0), (3, 0), (4, 0), (4, 1))),
        Shape("F", ((0, 0), (1, 0), (2, 0), (3, 0), (1, 1), (3, 1))),
        Shape("banana", arc=_banana_arc(), n_arc_cells=7, fill_mass=BANANA_FILL_MASS),
        Shape(
            "d",
            ((0, 0), (1, 0), (2, 0), (3, 0), (0, 1), (2, 1), (0, 2), (1, 2), (2, 2)),
        ),
    )
}
SHAPE_NAMES: tuple[str, ...] = tuple(SHAPES)


def mass_properties(shape: Shape, filled: np.ndarray) -> tuple[float, np.ndarray]:
    """Mass and centre of mass of a shell with some cells filled.

    Parameters
    ----------
    shape : Shape
    filled : (n_cells,) bool
        Which cells hold the steel fill.

    Returns
    -------
    mass : float, kg
    com : (3,) float, object frame, metres (z at mid-height)
    """
    filled = np.asarray(filled, dtype=bool)[: shape.n_cells]
    m = shape.cell_shell_masses + shape.fill_mass * filled
    com_xy = (m[:, None] * shape.cell_centroids).sum(axis=0) / m.sum()
    return float(m.sum()), np.append(com_xy, HEIGHT / 2)


@dataclass(frozen=True)
class CupModel:
    """17.5 mm suction cup with a holding-force and a peeling-moment limit (module docstring)."""

    radius: float = 0.00875
    vacuum_range: tuple[float, float] = (50e3, 85e3)
    lift_accel_range: tuple[float, float] = (0.5, 2.5)
    lip_lever: float = 1.0

    def holding_force(self, vacuum: np.ndarray) -> np.ndarray:
        """F_s = Δp · π a², newtons, for vacuum Δp in pascals."""
        return np.asarray(vacuum) * np.pi * self.radius**2


def lift_holds(
    mass: float | np.ndarray,
    com_xy: np.ndarray,
    contact_xy: np.ndarray,
    vacuum: np.ndarray,
    lift_accel: np.ndarray,
    cup: CupModel,
) -> np.ndarray:
    """Whether a sealed cup lifts the object (no pull-off, no peel).

    Parameters
    ----------
    mass : float or (...,) kg
    com_xy : (..., 2) float, metres
        Centre of mass in the same (horizontal) frame as ``contact_xy``.
    contact_xy : (..., 2) float, metres
    vacuum : (...,) float, pascals
    lift_accel : (...,) float, m/s², peak upward acceleration
    cup : CupModel

    Returns
    -------
    (...,) bool
        ``W < F_s and W·d <= κ·a·(F_s − W)`` with ``W = m (g + a_lift)``.
    """
    f_s = cup.holding_force(vacuum)
    load = np.asarray(mass) * (GRAVITY + np.asarray(lift_accel))
    lever = np.linalg.norm(np.asarray(contact_xy) - np.asarray(com_xy), axis=-1)
    return (load < f_s) & (load * lever <= cup.lip_lever * cup.radius * (f_s - load))


@dataclass(frozen=True)
class SensorModel:
    """Wrist force/torque sensor and contact-placement noise (module docstring)."""

    force_noise: float = 0.2
    torque_noise: float = 0.01
    samples_averaged: int = 5
    force_bias: float = 0.1
    torque_bias: float = 0.004
    contact_sigma: float = 0.0015

    @property
    def force_sigma(self) -> float:
        """Per-axis std of one averaged force reading, newtons."""
        return float(np.hypot(self.force_noise / np.sqrt(self.samples_averaged), self.force_bias))

    @property
    def torque_sigma(self) -> float:
        """Per-axis std of one averaged torque reading, N·m."""
        return float(
            np.hypot(self.torque_noise / np.sqrt(self.samples_averaged), self.torque_bias)
        )


def yaw_matrices(yaw: np.ndarray) -> np.ndarray:
    """Rotations about table +z, ``(n,) radians -> (n, 3, 3)``."""
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.zeros(np.shape(yaw) + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 1, 0], R[..., 1, 1], R[..., 2, 2] = c, -s, s, c, 1.0
    return R


def lift_readings(
    lifted: np.ndarray,
    mass: float,
    com: np.ndarray,
    contact: np.ndarray,
    rotation: np.ndarray,
    sensor: SensorModel,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """End-of-lift wrist readings in the table frame.

    Parameters
    ----------
    lifted : (n,) bool
        Whether the object is on the cup at the end of the lift.
    mass : float, kg
    com : (3,) float, object frame, metres
    contact : (n, 3) float, object frame, metres
        Where the cup actually sealed.
    rotation : (n, 3, 3) float
        Object-to-table rotation of each attempt.
    sensor : SensorModel
    rng : numpy Generator

    Returns
    -------
    force, torque : (n, 3) float, table frame (N, N·m)
        F = (0, 0, −m g) and τ = r × F about the contact (r contact -> CoM) while held,
        plus the mean of ``samples_averaged`` noisy samples and a tare bias; noise only
        when dropped.
    """
    n = len(lifted)
    weight = np.where(lifted, mass * GRAVITY, 0.0)
    force = np.zeros((n, 3))
    force[:, 2] = -weight
    r = np.einsum("nij,nj->ni", rotation, com - contact)
    torque = np.cross(r, force)
    k = sensor.samples_averaged
    force = force + rng.normal(0, sensor.force_noise, (n, k, 3)).mean(axis=1)
    torque = torque + rng.normal(0, sensor.torque_noise, (n, k, 3)).mean(axis=1)
    force += rng.normal(0, sensor.force_bias, (n, 3))
    torque += rng.normal(0, sensor.torque_bias, (n, 3))
    return force, torque


def configurations(seed: int) -> list[tuple[str, tuple[int, ...]]]:
    """The cell configurations of [Veres20] §III-B, ``[(shape name, filled cell indices)]``.

    All 0-, 1- and 2-cell subsets for :data:`SMALL_SHAPES`; for :data:`LARGE_SHAPES` the
    empty one plus two random distinct 1-cell and 2-cell subsets (drawn with ``seed``).
    """
    out: list[tuple[str, tuple[int, ...]]] = []
    for shape_index, name in enumerate(SHAPE_NAMES):
        n = SHAPES[name].n_cells
        if name in SMALL_SHAPES:
            out += [(name, c) for r in range(3) for c in itertools.combinations(range(n), r)]
            continue
        rng = np.random.default_rng([seed, shape_index, 1])
        out.append((name, ()))
        for r in (1, 2):
            subsets = list(itertools.combinations(range(n), r))
            pick = rng.choice(len(subsets), RANDOM_CONFIGS_PER_COUNT, replace=False)
            out += [(name, subsets[i]) for i in sorted(pick)]
    return out


@dataclass
class SuctionDataset:
    """Configurations and their grasp attempts ([Veres20] §III), deterministic for a seed.

    Attributes (C configurations, N attempts)
    ----------------------------------------
    config_shape : (C,) int, index into :data:`SHAPE_NAMES`
    config_filled : (C, 9) bool, filled cells (padded to 9)
    config_mass : (C,) float, kg
    config_com : (C, 3) float, object frame, metres
    attempt_config : (N,) int
    attempt_yaw : (N,) float, radians; attempt_translation : (N, 2) float, metres
        Object pose on the table: ``p_table = R(yaw) (p_obj − extent/2) + translation``.
    attempt_grasp : (N, 3) float, object frame — commanded grasp point on the top surface
    attempt_contact : (N, 3) float, object frame — where the cup sealed
    attempt_force, attempt_torque : (N, 3) float, table frame of the attempt's pose
    attempt_success : (N,) bool
    attempt_vacuum : (N,) float, Pa; attempt_lift_accel : (N,) float, m/s²
    """

    config_shape: np.ndarray
    config_filled: np.ndarray
    config_mass: np.ndarray
    config_com: np.ndarray
    attempt_config: np.ndarray
    attempt_yaw: np.ndarray
    attempt_translation: np.ndarray
    attempt_grasp: np.ndarray
    attempt_contact: np.ndarray
    attempt_force: np.ndarray
    attempt_torque: np.ndarray
    attempt_success: np.ndarray
    attempt_vacuum: np.ndarray
    attempt_lift_accel: np.ndarray
    parameters: dict = field(default_factory=dict)

    @property
    def n_configs(self) -> int:
        return len(self.config_shape)

    def shape(self, config: int) -> Shape:
        return SHAPES[SHAPE_NAMES[self.config_shape[config]]]

    def attempts_of(self, config: int) -> np.ndarray:
        """Attempt indices of one configuration, ``(n,)`` int, in recording order."""
        return np.flatnonzero(self.attempt_config == config)

    def pose(self, attempt: int) -> np.ndarray:
        """Object-to-table transform ``(4, 4)`` of one attempt."""
        T = np.eye(4)
        T[:3, :3] = yaw_matrices(self.attempt_yaw[attempt])
        centre = np.append(self.shape(self.attempt_config[attempt]).extent / 2, 0.0)
        T[:3, 3] = -T[:3, :3] @ centre
        T[:2, 3] += self.attempt_translation[attempt]
        return T

    def observation(self, attempt: int) -> np.ndarray:
        """Top-surface points seen before an attempt ``(n, 3)``, table frame, metres."""
        T = self.pose(attempt)
        pts = self.shape(self.attempt_config[attempt]).top_points()
        return pts @ T[:3, :3].T + T[:3, 3]

    def history(self, attempts: np.ndarray, frame_attempt: int) -> dict[str, np.ndarray]:
        """Attempts expressed in the table frame of another attempt's observation.

        The object moved between attempts; the robot relocates earlier grasps on the
        current observation ([Veres20] does it from the painted cells), so positions map
        through the object frame and the table-frame readings rotate with the object.

        Returns
        -------
        dict with ``position (k, 3)``, ``force (k, 3)``, ``torque (k, 3)``, ``success (k,)``.
        """
        attempts = np.asarray(attempts, dtype=int)
        T = self.pose(frame_attempt)
        R_rel = T[:3, :3] @ np.swapaxes(yaw_matrices(self.attempt_yaw[attempts]), -1, -2)
        return {
            "position": self.attempt_grasp[attempts] @ T[:3, :3].T + T[:3, 3],
            "force": np.einsum("kij,kj->ki", R_rel, self.attempt_force[attempts]),
            "torque": np.einsum("kij,kj->ki", R_rel, self.attempt_torque[attempts]),
            "success": self.attempt_success[attempts].copy(),
        }

    def save(self, path: Path) -> None:
        """Write one ``.npz``, byte-identical for identical data.

        No pickle (the parameters travel as a JSON string) and fixed zip timestamps, so a
        dataset simulated twice with one seed checksums the same.
        """
        arrays = {k: v for k, v in asdict(self).items() if k != "parameters"}
        arrays["parameters"] = np.array(json.dumps(self.parameters, sort_keys=True))
        with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            for name in sorted(arrays):
                info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
                info.compress_type = zipfile.ZIP_DEFLATED
                with zf.open(info, "w") as fh:
                    np.lib.format.write_array(fh, np.asarray(arrays[name]), allow_pickle=False)

    @classmethod
    def load(cls, path: Path) -> SuctionDataset:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files if k != "parameters"}
            parameters = json.loads(str(z["parameters"]))
        return cls(**arrays, parameters=parameters)


def simulate_attempts(
    shape: Shape,
    filled: np.ndarray,
    grasp_xy: np.ndarray,
    yaw: np.ndarray,
    rng: np.random.Generator,
    cup: CupModel = CupModel(),
    sensor: SensorModel = SensorModel(),
) -> dict[str, np.ndarray]:
    """Grasp attempts at commanded points of one configuration.

    Parameters
    ----------
    shape, filled : the configuration
    grasp_xy : (n, 2) float, object frame, metres — commanded grasp points
    yaw : (n,) float, radians — object yaw on the table at each attempt
    rng : numpy Generator

    Returns
    -------
    dict of ``contact (n, 3)`` object frame, ``success (n,)``, ``force``/``torque (n, 3)``
    table frame, ``vacuum (n,)`` Pa, ``lift_accel (n,)`` m/s².
    """
    n = len(grasp_xy)
    mass, com = mass_properties(shape, filled)
    contact_xy = grasp_xy + rng.normal(0, sensor.contact_sigma, (n, 2))
    vacuum = rng.uniform(*cup.vacuum_range, n)
    accel = rng.uniform(*cup.lift_accel_range, n)
    success = lift_holds(mass, com[:2], contact_xy, vacuum, accel, cup)
    contact = np.column_stack([contact_xy, np.full(n, HEIGHT)])
    force, torque = lift_readings(success, mass, com, contact, yaw_matrices(yaw), sensor, rng)
    return {"contact": contact, "success": success, "force": force, "torque": torque,
            "vacuum": vacuum, "lift_accel": accel}


def success_probability(
    shape: Shape,
    filled: np.ndarray,
    grasp_xy: np.ndarray,
    rng: np.random.Generator,
    n_draws: int = 256,
    cup: CupModel = CupModel(),
    sensor: SensorModel = SensorModel(),
) -> np.ndarray:
    """Monte-Carlo probability that a commanded grasp holds, ``(n, 2)`` object frame -> ``(n,)``.

    The ground-truth affordance map: the fraction of ``n_draws`` attempts (vacuum, lift
    acceleration and contact placement drawn as in :func:`simulate_attempts`) that hold.
    """
    mass, com = mass_properties(shape, filled)
    n = len(grasp_xy)
    contact = grasp_xy[:, None, :] + rng.normal(0, sensor.contact_sigma, (n, n_draws, 2))
    vacuum = rng.uniform(*cup.vacuum_range, (n, n_draws))
    accel = rng.uniform(*cup.lift_accel_range, (n, n_draws))
    return lift_holds(mass, com[:2], contact, vacuum, accel, cup).mean(axis=1)


def simulate_dataset(
    seed: int,
    attempts_per_config: int = ATTEMPTS_PER_CONFIGURATION,
    configs_per_shape: int | None = None,
    cup: CupModel = CupModel(),
    sensor: SensorModel = SensorModel(),
) -> SuctionDataset:
    """The [Veres20] §III dataset in simulation.

    Parameters
    ----------
    seed : int
        Same seed -> identical arrays. Configuration ``i`` of :func:`configurations` draws
        from its own generator ``default_rng([seed, i])``, so a reduced profile keeps the
        full dataset's configurations (not their attempts, whose count differs).
    attempts_per_config : int
        Grasp attempts per configuration ([Veres20]: 50).
    configs_per_shape : int, optional
        Keep this many configurations per shape (the empty one, then 1- and 2-cell ones
        alternately, in a seeded random order) — the reduction of the quick build profiles.
    """
    configs = configurations(seed)
    keep = (range(len(configs)) if configs_per_shape is None
            else _thin_configurations(configs, configs_per_shape, seed))
    rows: dict[str, list] = {k: [] for k in (
        "config", "yaw", "translation", "grasp", "contact", "force", "torque", "success",
        "vacuum", "lift_accel")}
    config_shape, config_filled, config_mass, config_com = [], [], [], []
    for c, full_index in enumerate(keep):
        name, cells = configs[full_index]
        shape = SHAPES[name]
        filled = np.zeros(9, dtype=bool)
        filled[list(cells)] = True
        mass, com = mass_properties(shape, filled)
        config_shape.append(SHAPE_NAMES.index(name))
        config_filled.append(filled)
        config_mass.append(mass)
        config_com.append(com)
        rng = np.random.default_rng([seed, full_index])
        region = shape.grasp_region()
        grasp_xy = region[rng.integers(0, len(region), attempts_per_config)]
        yaw = rng.uniform(0, 2 * np.pi, attempts_per_config)
        translation = rng.uniform(-WORKSPACE_HALF_WIDTH, WORKSPACE_HALF_WIDTH,
                                  (attempts_per_config, 2))
        sim = simulate_attempts(shape, filled, grasp_xy, yaw, rng, cup, sensor)
        rows["config"].append(np.full(attempts_per_config, c))
        rows["yaw"].append(yaw)
        rows["translation"].append(translation)
        rows["grasp"].append(np.column_stack([grasp_xy, np.full(attempts_per_config, HEIGHT)]))
        for key in ("contact", "force", "torque", "success", "vacuum", "lift_accel"):
            rows[key].append(sim[key])
    cat = {k: np.concatenate(v) for k, v in rows.items()}
    return SuctionDataset(
        config_shape=np.asarray(config_shape),
        config_filled=np.asarray(config_filled),
        config_mass=np.asarray(config_mass),
        config_com=np.asarray(config_com),
        attempt_config=cat["config"],
        attempt_yaw=cat["yaw"],
        attempt_translation=cat["translation"],
        attempt_grasp=cat["grasp"],
        attempt_contact=cat["contact"],
        attempt_force=cat["force"],
        attempt_torque=cat["torque"],
        attempt_success=cat["success"],
        attempt_vacuum=cat["vacuum"],
        attempt_lift_accel=cat["lift_accel"],
        # through JSON, so the parameters in memory equal those loaded back (tuples -> lists)
        parameters=json.loads(json.dumps({
            "seed": seed,
            "attempts_per_config": attempts_per_config,
            "configs_per_shape": configs_per_shape,
            "shapes": list(SHAPE_NAMES),
            "cup": asdict(cup),
            "sensor": asdict(sensor),
            "observation_pitch": OBSERVATION_PITCH,
            "height": HEIGHT,
        })),
    )


def _thin_configurations(configs: list, per_shape: int, seed: int) -> list[int]:
    """Indices of ``per_shape`` configurations per shape: the empty one, then 1-cell and
    2-cell ones alternately, each drawn in a seeded random order."""
    kept: list[int] = []
    for shape_index, name in enumerate(SHAPE_NAMES):
        rng = np.random.default_rng([seed, shape_index, 2])
        by_count = [[i for i, (n, cells) in enumerate(configs) if n == name and len(cells) == r]
                    for r in range(3)]
        ones, twos = (rng.permutation(by_count[r]).tolist() for r in (1, 2))
        interleaved = [c for pair in itertools.zip_longest(ones, twos) for c in pair if c is not None]
        kept += (by_count[0] + interleaved)[:per_shape]
    return kept
