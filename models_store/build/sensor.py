"""Synthetic depth sensor: the store's partial views of objects resting on a table.

[Bohg16] §V-A renders its templates' clouds with "a realistic RGB-D sensor model"; this one is
a structured-light Kinect v1: :func:`sample_viewpoints` (camera centres on a spherical band),
:class:`Camera` (pin-hole 640×480, f = 525 px), :class:`NoiseModel` (axial σ growing with
depth², lateral jitter, a smooth correlated error field, disparity quantisation, shadows, edge
and grazing-angle dropout, range) and :func:`render_view` / :func:`render_views` (open3d ray
casting; organised, cropped cloud with ground-truth segmentation).

Frames: the table frame (origin on the table plane, +z up) and the ROS optical frame (+z
optical axis, +x right, +y down); ``T_a_b`` maps points in frame b to frame a. Depth is metres
along the optical axis, not the range along the ray. Details: docs/methods/store.md "Sensor";
stable poses: workers.shared.resting and docs/methods/store.md "Stable poses".
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import open3d as o3d
import trimesh
from scipy.ndimage import binary_dilation

from models_store.errors import InputError
from workers.shared.geometry import invert, normalize, transform_points
from workers.shared.resting import stable_poses

#: The crop keeps points down to this height (m, table frame) so noisy table points survive.
TABLE_CROP_Z = -0.01
#: Pixels added around the projected region of interest (before lateral jitter and edges).
ROI_MARGIN_PX = 2
#: How far (m) a noisy point may lie from the surface it was cast on, for the region of
#: interest: many times the axial and correlated noise at the sensor's working range.
ROI_NOISE_BAND = 0.02
#: Relative tolerance of the projector-shadow test (fraction of the projector–point distance)
#: so a point does not shadow itself through float32 round-off.
SHADOW_TOLERANCE = 1e-4


# --------------------------------------------------------------------------- stable poses
















# --------------------------------------------------------------------------- viewpoints


def sample_viewpoints(
    n: int,
    rng: np.random.Generator,
    *,
    target: np.ndarray,
    distance: tuple[float, float] = (0.5, 1.2),
    elevation_deg: tuple[float, float] = (20.0, 70.0),
) -> np.ndarray:
    """Camera centres on a spherical band around ``target``.

    Azimuths are stratified: one in each of ``n`` equal sectors (random offset and jitter),
    so the views surround the object. Elevation is drawn uniform in sin(elevation), i.e.
    uniform over the band's area; distance uniform.

    Parameters
    ----------
    n : int
        Number of viewpoints.
    rng : np.random.Generator
    target : (3,) float, metres, table frame
        The point the cameras look at (the object's centre).
    distance : (2,) float, metres
        Range of the camera–target distance.
    elevation_deg : (2,) float, degrees
        Range of the elevation of the camera above the target's horizontal plane.

    Returns
    -------
    (n, 3) float, metres, table frame
    """
    if n < 1:
        raise InputError("n", f"must be >= 1, got {n}")
    d_lo, d_hi = distance
    e_lo, e_hi = np.radians(elevation_deg)
    if not 0.0 < d_lo <= d_hi:
        raise InputError("distance", f"need 0 < min <= max, got {distance}")
    if not 0.0 <= e_lo <= e_hi <= np.pi / 2:
        raise InputError("elevation_deg", f"need 0 <= min <= max <= 90, got {elevation_deg}")
    azimuth = 2.0 * np.pi * (np.arange(n) + rng.random(n) + rng.random()) / n
    elevation = np.arcsin(rng.uniform(np.sin(e_lo), np.sin(e_hi), size=n))
    dist = rng.uniform(d_lo, d_hi, size=n)
    horizontal = np.cos(elevation)
    direction = np.stack(
        [horizontal * np.cos(azimuth), horizontal * np.sin(azimuth), np.sin(elevation)], axis=1
    )
    return np.asarray(target, dtype=np.float64) + dist[:, None] * direction


# --------------------------------------------------------------------------- camera


@dataclass(frozen=True)
class Camera:
    """Pin-hole depth camera (Kinect v1 geometry), ROS optical frame.

    Camera frame: +z optical axis, +x right, +y down; pixel (row v, column u) has its centre
    at integer coordinates, so the optical axis passes through (cy, cx).

    Attributes
    ----------
    width, height : int, pixels
    fx, fy : float, pixels
        Focal lengths.
    cx, cy : float, pixels
        Principal point (column, row).
    """

    width: int = 640
    height: int = 480
    fx: float = 525.0
    fy: float = 525.0
    cx: float = 319.5
    cy: float = 239.5

    def __post_init__(self):
        for name in ("width", "height", "fx", "fy"):
            if not getattr(self, name) > 0:
                raise InputError(f"camera.{name}", f"must be > 0, got {getattr(self, name)}")

    def to_dict(self) -> dict:
        """Parameters for the store manifest."""
        return dataclasses.asdict(self)

    def rays(
        self, extrinsics: np.ndarray, roi: tuple[int, int, int, int] | None = None
    ) -> np.ndarray:
        """open3d rays through the pixel centres.

        Parameters
        ----------
        extrinsics : (4, 4) float
            ``T_table_camera``.
        roi : (row0, row1, col0, col1) int, optional
            Half-open pixel window; default the whole image.

        Returns
        -------
        (h, w, 6) float32
            Origin (the camera centre) and direction, table frame. Directions have unit
            component along the optical axis, so a hit distance ``t`` *is* the depth.
        """
        r0, r1, c0, c1 = (0, self.height, 0, self.width) if roi is None else roi
        R = np.asarray(extrinsics[:3, :3], dtype=np.float32)
        cols = ((np.arange(c0, c1) - self.cx) / self.fx).astype(np.float32)
        rows = ((np.arange(r0, r1) - self.cy) / self.fy).astype(np.float32)
        out = np.empty((r1 - r0, c1 - c0, 6), dtype=np.float32)
        out[..., :3] = extrinsics[:3, 3]
        # d = R @ (col, row, 1): separable, so no (h, w, 3) camera-frame temporary.
        out[..., 3:] = cols[None, :, None] * R[:, 0] + rows[:, None, None] * R[:, 1] + R[:, 2]
        return out

    @staticmethod
    def look_at(
        eye: np.ndarray, target: np.ndarray, up: np.ndarray = (0.0, 0.0, 1.0)
    ) -> np.ndarray:
        """``T_table_camera`` of a camera at ``eye`` whose optical axis passes through ``target``.

        +x (right) is horizontal, perpendicular to ``up`` and the optical axis; +y points
        down (away from ``up``). When the optical axis is parallel to ``up`` (a camera looking
        straight down), table +y is used as the up reference instead.

        Parameters
        ----------
        eye, target : (3,) float, metres, table frame
        up : (3,) float

        Returns
        -------
        (4, 4) float
        """
        eye = np.asarray(eye, dtype=np.float64)
        z = np.asarray(target, dtype=np.float64) - eye
        if not np.linalg.norm(z) > 0:
            raise InputError("viewpoint", "camera centre coincides with the target")
        z = normalize(z)
        x = np.cross(z, np.asarray(up, dtype=np.float64))
        if np.linalg.norm(x) < 1e-9:
            x = np.cross(z, np.array([0.0, 1.0, 0.0]))
        x = normalize(x)
        T = np.eye(4)
        T[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
        T[:3, 3] = eye
        return T

    def project(
        self, points_table: np.ndarray, T_table_camera: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pin-hole projection.

        Parameters
        ----------
        points_table : (n, 3) float, metres, table frame
        T_table_camera : (4, 4) float

        Returns
        -------
        u : (n,) float, pixels — column coordinate.
        v : (n,) float, pixels — row coordinate.
        z : (n,) float, metres — depth along the optical axis (<= 0: behind the camera,
            where u and v are meaningless).
        """
        p = transform_points(invert(T_table_camera), np.asarray(points_table, dtype=np.float64))
        z = p[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = self.fx * p[:, 0] / z + self.cx
            v = self.fy * p[:, 1] / z + self.cy
        return u, v, z


# --------------------------------------------------------------------------- noise model


@dataclass(frozen=True)
class NoiseModel:
    """Structured-light depth-sensor errors (Kinect v1), each component named and switchable.

    Applied per frame in this order (:func:`render_view`):

    1. **Range** — returns outside ``[min_range, max_range]`` (depth, m) are missing.
       ``min_range`` is below the Kinect's ~0.5 m so close views of tall objects keep them.
    2. **Projector shadow** ("occlusion boundaries") — the IR projector sits ``baseline`` m
       along the camera's +x axis; a surface point the projector cannot see gets no pattern and
       no return, giving the one-sided missing band beside every foreground edge.
    3. **Grazing-angle dropout** — a return is missing with probability ramping linearly from
       0 at incidence ``grazing_start_deg`` to 1 at ``grazing_full_deg`` (angle between the
       ray and the surface normal).
    4. **Edge dropout** — pixels within ``edge_width_px`` of a depth discontinuity (a neighbour
       whose true depth differs by more than ``edge_jump_rel`` × depth, or has no return) are
       missing with probability ``edge_dropout_prob`` (mixed pixels the matcher rejects).
    5. **Lateral jitter** — each pixel reports the return of a neighbour displaced by
       round(N(0, ``lateral_sigma_px``²)) in row and column (Handa et al. 2014, ICL-NUIM),
       which frays silhouettes.
    6. **Axial noise** — Gaussian along the optical axis with Nguyen et al. (2012) eq. for the
       Kinect: σ_z(z, θ) = a + b (z − z0)² + c / √z · θ² / (π/2 − θ)², θ the incidence angle
       (clipped at ``axial_angle_cap_deg``). The paper fits the θ term only above 60°; below,
       it is < 0.03 mm at 1 m, so it is applied throughout.
    7. **Correlated noise** — a smooth random depth offset field ("Perlin noise", [Bohg16]
       §V-A): octaves of cubic B-spline value noise with node spacing ``correlated_cells_px``
       pixels, amplitudes falling by ``correlated_persistence`` an octave, normalised to unit
       standard deviation and scaled to ``correlated_sigma`` m.
    8. **Disparity quantisation** — disparity d = f·b / z is rounded to
       1 / ``disparity_subpixel`` px: z = f·b / (round(s·f·b / z) / s). With f = 525 px,
       b = 0.075 m, s = 8 the depth step is z² / 315 m⁻¹ (3.2 mm at 1 m).

    Attributes are in metres, pixels or degrees as named; every one is in :meth:`to_dict`.
    """

    min_range: float = 0.25
    max_range: float = 3.0
    baseline: float = 0.075
    projector_shadow: bool = True
    grazing_start_deg: float = 75.0
    grazing_full_deg: float = 80.0
    edge_jump_rel: float = 0.02
    edge_width_px: int = 1
    edge_dropout_prob: float = 0.5
    lateral_sigma_px: float = 0.5
    axial_a: float = 0.0012
    axial_b: float = 0.0019
    axial_z0: float = 0.4
    axial_angle_coeff: float = 0.0001
    axial_angle_cap_deg: float = 80.0
    correlated_sigma: float = 0.001
    correlated_cells_px: tuple[int, ...] = (128, 64, 32)
    correlated_persistence: float = 0.5
    quantise: bool = True
    disparity_subpixel: int = 8

    def __post_init__(self):
        nonneg = [f.name for f in dataclasses.fields(self) if f.type in ("float", "int")]
        for name in nonneg:
            if not getattr(self, name) >= 0:
                raise InputError(f"noise.{name}", f"must be >= 0, got {getattr(self, name)}")
        if not self.min_range < self.max_range:
            raise InputError("noise.max_range", "must exceed min_range")
        if not self.grazing_start_deg <= self.grazing_full_deg <= 90.0:
            raise InputError("noise.grazing_full_deg", "need grazing_start <= grazing_full <= 90")
        if not self.edge_dropout_prob <= 1.0:
            raise InputError("noise.edge_dropout_prob", "must be a probability in [0, 1]")
        if not self.axial_angle_cap_deg < 90.0:
            raise InputError("noise.axial_angle_cap_deg", "must be < 90")
        if self.quantise and (self.disparity_subpixel < 1 or self.baseline <= 0):
            raise InputError(
                "noise.disparity_subpixel", "quantisation needs >= 1 level and a baseline > 0"
            )
        if any(c < 1 for c in self.correlated_cells_px):
            raise InputError("noise.correlated_cells_px", "node spacings must be >= 1 px")

    @classmethod
    def ideal(cls) -> "NoiseModel":
        """A perfect sensor: exact depth for every ray inside the range, nothing dropped."""
        return cls(
            projector_shadow=False,
            grazing_start_deg=90.0,
            grazing_full_deg=90.0,
            edge_dropout_prob=0.0,
            lateral_sigma_px=0.0,
            axial_a=0.0,
            axial_b=0.0,
            axial_angle_coeff=0.0,
            correlated_sigma=0.0,
            quantise=False,
        )

    def to_dict(self) -> dict:
        """Parameters for the store manifest (JSON-ready)."""
        d = dataclasses.asdict(self)
        d["correlated_cells_px"] = list(self.correlated_cells_px)
        return d

    def axial_sigma(self, depth: np.ndarray, incidence: np.ndarray) -> np.ndarray:
        """σ_z (m) at ``depth`` (m) and ``incidence`` (rad), Nguyen et al. 2012; same shape."""
        theta = np.minimum(incidence, np.radians(self.axial_angle_cap_deg))
        angle_term = self.axial_angle_coeff / np.sqrt(depth) * theta**2 / (np.pi / 2 - theta) ** 2
        return self.axial_a + self.axial_b * (depth - self.axial_z0) ** 2 + angle_term

    def grazing_drop_probability(self, incidence: np.ndarray) -> np.ndarray:
        """Probability that a return at ``incidence`` (rad) is missing; same shape."""
        start, full = np.radians(self.grazing_start_deg), np.radians(self.grazing_full_deg)
        if full <= start:
            return (incidence > start).astype(np.float64)
        return np.clip((incidence - start) / (full - start), 0.0, 1.0)

    def quantise_depth(self, depth: np.ndarray, focal: float) -> np.ndarray:
        """Depth (m) after rounding the disparity to 1/``disparity_subpixel`` px; same shape."""
        fb = focal * self.baseline
        s = self.disparity_subpixel
        with np.errstate(divide="ignore"):
            return fb / (np.round(s * fb / depth) / s)


# --------------------------------------------------------------------------- rendering


@dataclass
class View:
    """One synthetic depth frame of an object on the table.

    Attributes
    ----------
    points : (n, 3) float32, metres, table frame
        Object and table returns inside the crop cylinder (radius ``crop_radius`` about the
        object's xy centre, z >= -0.01 m).
    object_mask : (n,) bool
        Ground-truth segmentation: the point's ray hit the object, not the table.
    normals_true : (n, 3) float32, table frame
        Outward normals of the hit mesh triangles (diagnostics and tests only; a client never
        has them).
    viewpoint : (3,) float, metres, table frame
        Camera centre.
    depth : (H, W) float32, metres
        Depth along the optical axis, NaN where there is no return *or* the pixel lies outside
        the cast region of interest (see :func:`render_view`).
    extrinsics : (4, 4) float
        ``T_table_camera``.
    camera : Camera
    pixels : (n, 2) int32
        (row, column) of each point in ``depth``: the cloud is organised.
    """

    points: np.ndarray
    object_mask: np.ndarray
    normals_true: np.ndarray
    viewpoint: np.ndarray
    depth: np.ndarray
    extrinsics: np.ndarray
    camera: Camera
    pixels: np.ndarray


@dataclass(frozen=True)
class _Scene:
    """An object mesh and the table quad in one open3d ray-casting scene."""

    scene: o3d.t.geometry.RaycastingScene
    object_id: int
    bounds: np.ndarray  # (2, 3) object's axis-aligned box, metres, table frame

    @property
    def centre_xy(self) -> np.ndarray:
        """(2,) axis of the crop cylinder: the object's box centre, table frame."""
        return self.bounds.mean(axis=0)[:2]


def _build_scene(mesh_table: trimesh.Trimesh, table_size: float) -> _Scene:
    """Scene of ``mesh_table`` (table frame) on a square table of side ``table_size`` (m) at
    z = 0, centred under the object."""
    bounds = np.asarray(mesh_table.bounds, dtype=np.float64)
    h = table_size / 2.0
    quad = np.array([[-h, -h, 0.0], [h, -h, 0.0], [h, h, 0.0], [-h, h, 0.0]])
    quad[:, :2] += bounds.mean(axis=0)[:2]
    scene = o3d.t.geometry.RaycastingScene()
    object_id = scene.add_triangles(
        o3d.core.Tensor(np.asarray(mesh_table.vertices, dtype=np.float32)),
        o3d.core.Tensor(np.asarray(mesh_table.faces, dtype=np.uint32)),
    )
    scene.add_triangles(
        o3d.core.Tensor(quad.astype(np.float32)),
        o3d.core.Tensor(np.array([[0, 1, 2], [0, 2, 3]], dtype=np.uint32)),
    )
    return _Scene(scene, object_id, bounds)


def _roi(
    camera: Camera,
    T_table_camera: np.ndarray,
    s: _Scene,
    radius: float,
    margin: int,
) -> tuple[int, int, int, int] | None:
    """Half-open pixel window ``(row0, row1, col0, col1)`` seeing the crop region, or None.

    A point survives the crop either on the table (z within a noise band about 0, inside the
    crop disc) or on the object (inside its bounding box), so the window is the image
    bounding box of the projected disc (a circumscribed polygon at both ends of the band) and
    of the object's box, both grown by :data:`ROI_NOISE_BAND`, plus ``margin`` pixels. The
    whole image when part of that region is behind the camera.
    """
    n = 48
    a = 2.0 * np.pi * np.arange(n) / n
    rim = (radius + ROI_NOISE_BAND) / np.cos(np.pi / n) * np.stack([np.cos(a), np.sin(a)], 1)
    disc = np.vstack([
        np.column_stack([rim + s.centre_xy, np.full(n, z)])
        for z in (TABLE_CROP_Z, ROI_NOISE_BAND)
    ])
    lo, hi = s.bounds[0] - ROI_NOISE_BAND, s.bounds[1] + ROI_NOISE_BAND
    box = np.array(np.meshgrid(*zip(lo, hi), indexing="ij")).reshape(3, -1).T
    u, v, z = camera.project(np.vstack([disc, box]), T_table_camera)
    if np.any(z <= 1e-6):
        return 0, camera.height, 0, camera.width
    r0 = max(int(np.floor(v.min())) - margin, 0)
    r1 = min(int(np.ceil(v.max())) + margin + 1, camera.height)
    c0 = max(int(np.floor(u.min())) - margin, 0)
    c1 = min(int(np.ceil(u.max())) + margin + 1, camera.width)
    return None if r0 >= r1 or c0 >= c1 else (r0, r1, c0, c1)


def _edge_mask(depth: np.ndarray, jump_rel: float, width: int) -> np.ndarray:
    """Pixels within ``width`` px (Chebyshev) of a depth discontinuity, ``(h, w)`` bool.

    ``depth`` is ``(h, w)`` with ``inf`` for no return. A jump is a pair of 8-neighbours whose
    depths differ by more than ``jump_rel`` × the nearer one (a no-return neighbour always
    is one); both pixels of the pair are edge pixels, then the mask is dilated by
    ``width - 1``. Nothing outside the window is known, so no jump crosses its border.
    """
    edge = np.zeros(depth.shape, dtype=bool)
    if width < 1:
        return edge
    h, w = depth.shape
    with np.errstate(invalid="ignore"):
        # (row, col) offsets of four neighbour directions cover all 8-neighbour pairs once.
        for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
            sa = slice(0, h - dr), slice(max(0, -dc), w - max(0, dc))
            sb = slice(dr, h), slice(max(0, dc), w - max(0, -dc))
            a, b = depth[sa], depth[sb]
            jump = np.abs(a - b) > jump_rel * np.minimum(a, b)
            edge[sa] |= jump
            edge[sb] |= jump
    if width > 1:
        edge = binary_dilation(edge, np.ones((3, 3), bool), iterations=width - 1)
    return edge


def _bspline_taps(coords: np.ndarray, spacing: int) -> tuple[np.ndarray, np.ndarray]:
    """Uniform cubic B-spline taps of pixel coordinates on nodes ``spacing`` px apart.

    Node k sits at pixel (k − 1)·spacing. Returns the first of the four nodes each coordinate
    depends on, ``(n,)`` int, and their weights ``(n, 4)``, scaled to unit sum of squares so
    that i.i.d. N(0, 1) node values interpolate to unit variance at every pixel.
    """
    g = coords / spacing + 1.0
    first = np.floor(g)
    f = (g - first)[:, None]
    w = np.hstack([(1 - f) ** 3, 3 * f**3 - 6 * f**2 + 4, -3 * f**3 + 3 * f**2 + 3 * f + 1, f**3])
    return first.astype(np.intp) - 1, w / np.sqrt((w**2).sum(axis=1, keepdims=True))


def _smooth_field(
    rng: np.random.Generator,
    image_shape: tuple[int, int],
    rows: np.ndarray,
    cols: np.ndarray,
    cells: tuple[int, ...],
    persistence: float,
) -> np.ndarray:
    """Multi-octave value noise at pixels ``(rows, cols)`` (each ``(n,)`` int), unit std, ``(n,)``.

    Per octave, N(0, 1) values on a node grid spanning the whole image (drawn whatever pixels
    are asked for, so the field at a pixel does not depend on them) are interpolated by a
    separable cubic B-spline; octaves are summed with weights ``persistence**k`` and
    renormalised to unit variance.
    """
    H, W = image_shape
    total = np.zeros(len(rows))
    weights = persistence ** np.arange(len(cells))
    for spacing, weight in zip(cells, weights):
        grid = rng.standard_normal(((H - 1) // spacing + 4, (W - 1) // spacing + 4))
        r_first, r_w = _bspline_taps(np.arange(H, dtype=np.float64), spacing)
        c_first, c_w = _bspline_taps(np.arange(W, dtype=np.float64), spacing)
        # Interpolate along rows for every image row (cheap: H × nodes), then along columns
        # only at the requested pixels.
        along_rows = sum(r_w[:, a, None] * grid[r_first + a] for a in range(4)).reshape(-1)
        flat, cw = rows * grid.shape[1] + c_first[cols], c_w.T[:, cols]
        total += weight * sum(cw[b] * along_rows[flat + b] for b in range(4))
    return total / np.sqrt((weights**2).sum())


def _shadowed(scene: o3d.t.geometry.RaycastingScene, projector: np.ndarray, points: np.ndarray):
    """Whether the segment from ``projector`` (3,) to each of ``points`` (k, 3) is blocked, (k,)."""
    rays = np.empty((len(points), 6), dtype=np.float32)
    rays[:, :3] = projector
    rays[:, 3:] = points - projector
    hit = scene.test_occlusions(o3d.core.Tensor(rays), tnear=0.0, tfar=1.0 - SHADOW_TOLERANCE)
    return hit.numpy().astype(bool)


def _returns(
    scene: o3d.t.geometry.RaycastingScene,
    rays: np.ndarray,
    t: np.ndarray,
    normals: np.ndarray,
    projector: np.ndarray,
    noise: NoiseModel,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """Which cast pixels give a return (:class:`NoiseModel` steps 1–4) and their incidence.

    Parameters
    ----------
    scene : RaycastingScene
    rays : (h, w, 6) float32
        The cast rays (:meth:`Camera.rays`), table frame.
    t : (h, w) float32, metres
        Hit depth, ``inf`` for a miss.
    normals : (h, w, 3) float32
        Hit triangle normals, table frame.
    projector : (3,) float, metres, table frame
        IR projector centre.
    noise : NoiseModel
    rng : np.random.Generator

    Returns
    -------
    keep : (h, w) bool
    incidence : (h, w) float32, radians (0 where nothing was hit)
    """
    returned = np.isfinite(t) & (t >= noise.min_range) & (t <= noise.max_range)
    idx = np.flatnonzero(returned)
    d = rays.reshape(-1, 6)[idx, 3:]
    n = normals.reshape(-1, 3)[idx]
    cos_inc = np.abs(np.einsum("ij,ij->i", n, d)) / np.linalg.norm(d, axis=1)
    inc = np.arccos(np.clip(cos_inc, 0.0, 1.0))
    ok = np.ones(len(idx), dtype=bool)
    if noise.projector_shadow:
        surface = rays.reshape(-1, 6)[idx, :3] + t.reshape(-1)[idx, None] * d
        ok &= ~_shadowed(scene, projector, surface)
    if noise.grazing_start_deg < 90.0:
        ok &= rng.random(len(idx)) >= noise.grazing_drop_probability(inc)
    keep = np.zeros(t.size, dtype=bool)
    keep[idx] = ok
    if noise.edge_dropout_prob > 0.0:
        edges = _edge_mask(np.where(returned, t, np.inf), noise.edge_jump_rel, noise.edge_width_px)
        e = np.flatnonzero(edges.reshape(-1) & keep)
        keep[e] = rng.random(len(e)) >= noise.edge_dropout_prob
    incidence = np.zeros(t.size, dtype=np.float32)
    incidence[idx] = inc
    return keep.reshape(t.shape), incidence.reshape(t.shape)


def _jitter_sources(
    shape: tuple[int, int], sigma_px: float, rng: np.random.Generator
) -> np.ndarray:
    """Flat index ``(h*w,)`` of the pixel whose return each pixel of an ``(h, w)`` window reports:
    itself displaced by round(N(0, ``sigma_px``²)) per axis, clipped to the window."""
    h, w = shape
    r, c = np.indices(shape)
    if sigma_px > 0.0:
        shift = np.rint(sigma_px * rng.standard_normal((2, h, w), dtype=np.float32)).astype(np.intp)
        r = np.clip(r + shift[0], 0, h - 1)
        c = np.clip(c + shift[1], 0, w - 1)
    return (r * w + c).reshape(-1)


def _render(
    s: _Scene,
    viewpoint: np.ndarray,
    target: np.ndarray,
    rng: np.random.Generator,
    camera: Camera,
    noise: NoiseModel,
    crop_radius: float,
) -> View:
    """Cast one frame of scene ``s`` and apply ``noise`` (see :func:`render_view`)."""
    T = Camera.look_at(viewpoint, target)
    depth_image = np.full((camera.height, camera.width), np.nan, dtype=np.float32)
    margin = ROI_MARGIN_PX + int(np.ceil(3.0 * noise.lateral_sigma_px)) + noise.edge_width_px
    roi = _roi(camera, T, s, crop_radius, margin)
    if roi is None:
        return View(
            points=np.zeros((0, 3), np.float32), object_mask=np.zeros(0, bool),
            normals_true=np.zeros((0, 3), np.float32), viewpoint=viewpoint, depth=depth_image,
            extrinsics=T, camera=camera, pixels=np.zeros((0, 2), np.int32),
        )
    r0, r1, c0, c1 = roi
    rays = camera.rays(T, roi)
    hit = s.scene.cast_rays(o3d.core.Tensor(rays))
    t = hit["t_hit"].numpy()
    normals = hit["primitive_normals"].numpy()
    projector = T[:3, 3] + noise.baseline * T[:3, 0]
    keep, incidence = _returns(s.scene, rays, t, normals, projector, noise, rng)

    # Steps 5-8 on the returning pixels only: pixel dst (window-flat) reports the return of
    # pixel src.
    src = _jitter_sources(t.shape, noise.lateral_sigma_px, rng)
    dst = np.flatnonzero(keep.reshape(-1)[src])
    src = src[dst]
    rows, cols = np.divmod(dst, c1 - c0)
    rows, cols = rows + r0, cols + c0
    z = t.reshape(-1)[src].astype(np.float64)
    if noise.axial_a > 0.0 or noise.axial_b > 0.0 or noise.axial_angle_coeff > 0.0:
        sigma = noise.axial_sigma(z, incidence.reshape(-1)[src].astype(np.float64))
        z = z + sigma * rng.standard_normal(len(z))
    if noise.correlated_sigma > 0.0:
        z = z + noise.correlated_sigma * _smooth_field(
            rng, (camera.height, camera.width), rows, cols,
            noise.correlated_cells_px, noise.correlated_persistence,
        )
    if noise.quantise:
        z = noise.quantise_depth(np.maximum(z, 1e-6), camera.fx)
    ok = (z >= noise.min_range) & (z <= noise.max_range)
    depth_image[rows[ok], cols[ok]] = z[ok]

    points = T[:3, 3] + z[:, None] * rays.reshape(-1, 6)[dst, 3:].astype(np.float64)
    rel_xy = points[:, :2] - s.centre_xy
    ok &= (np.einsum("ij,ij->i", rel_xy, rel_xy) <= crop_radius**2) & (
        points[:, 2] >= TABLE_CROP_Z
    )
    src = src[ok]
    return View(
        points=points[ok].astype(np.float32),
        object_mask=hit["geometry_ids"].numpy().reshape(-1)[src] == s.object_id,
        normals_true=normals.reshape(-1, 3)[src],
        viewpoint=viewpoint,
        depth=depth_image,
        extrinsics=T,
        camera=camera,
        pixels=np.stack([rows[ok], cols[ok]], axis=1).astype(np.int32),
    )


def render_view(
    mesh_table: trimesh.Trimesh,
    viewpoint: np.ndarray,
    target: np.ndarray,
    rng: np.random.Generator,
    *,
    camera: Camera = Camera(),
    noise: NoiseModel = NoiseModel(),
    table_size: float = 1.5,
    crop_radius: float = 0.3,
) -> View:
    """Render one noisy depth frame of an object resting on a table.

    The scene is the object mesh (already placed in the table frame) and a square table quad
    (z = 0, side ``table_size``, centred under the object), ray cast with open3d from a camera
    at ``viewpoint`` looking at ``target`` (:meth:`Camera.look_at`), then degraded by
    ``noise`` (:class:`NoiseModel`, steps 1–8) and back-projected along each pixel's ray.

    Simplification, for speed: only the pixels of a region of interest are cast — the image
    bounding box of the crop disc on the table and of the object's box, each grown by 2 cm,
    plus a margin for jitter and edges — and ``depth`` is NaN outside it. Every point that
    survives the crop (a table point inside the disc, or an object point) lies inside that
    region, so the cloud is the one a full frame would give (~60k points at 0.5–1.2 m).
    Returns outside the crop but inside the region stay in ``depth`` for occlusion reasoning.

    Parameters
    ----------
    mesh_table : trimesh.Trimesh
        Object mesh, table frame, metres (e.g. placed by :func:`stable_poses`).
    viewpoint, target : (3,) float, metres, table frame
        Camera centre and the point on its optical axis.
    rng : np.random.Generator
        Noise source; same state -> identical view.
    camera : Camera
    noise : NoiseModel
        :meth:`NoiseModel.ideal` for exact depth.
    table_size : float, metres
    crop_radius : float, metres
        Radius of the vertical crop cylinder around the object's xy centre.

    Returns
    -------
    View
    """
    viewpoint = _vec3(viewpoint, "viewpoint")
    target = _vec3(target, "target")
    if not crop_radius > 0:
        raise InputError("crop_radius", f"must be > 0, got {crop_radius}")
    return _render(_build_scene(mesh_table, table_size), viewpoint, target, rng, camera, noise,
                   crop_radius)


def render_views(
    mesh: trimesh.Trimesh,
    n_poses: int,
    n_views_per_pose: int,
    rng: np.random.Generator,
    *,
    distance: tuple[float, float] = (0.5, 1.2),
    elevation_deg: tuple[float, float] = (20.0, 70.0),
    camera: Camera = Camera(),
    noise: NoiseModel = NoiseModel(),
    table_size: float = 1.5,
    crop_radius: float = 0.3,
) -> list[tuple[int, np.ndarray, View]]:
    """Views of ``mesh`` in each of its most probable stable poses.

    For each pose of :func:`stable_poses` (at most ``n_poses``), the mesh is placed on the
    table and seen from ``n_views_per_pose`` viewpoints of :func:`sample_viewpoints` around its
    bounding-box centre; the scene is built once per pose.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Object mesh, object frame, metres.
    n_poses, n_views_per_pose : int
    rng : np.random.Generator
    distance, elevation_deg
        As :func:`sample_viewpoints`.
    camera, noise, table_size, crop_radius
        As :func:`render_view`.

    Returns
    -------
    list of (pose index, T_table_object (4, 4) float, View)
        Pose-major order.
    """
    if not crop_radius > 0:
        raise InputError("crop_radius", f"must be > 0, got {crop_radius}")
    out = []
    for i, (T, _) in enumerate(stable_poses(mesh, n_poses, rng)):
        placed = mesh.copy()
        placed.apply_transform(T)
        s = _build_scene(placed, table_size)
        target = placed.bounds.mean(axis=0)
        eyes = sample_viewpoints(
            n_views_per_pose, rng, target=target, distance=distance, elevation_deg=elevation_deg
        )
        out.extend((i, T, _render(s, eye, target, rng, camera, noise, crop_radius)) for eye in eyes)
    return out


def _vec3(x, name: str) -> np.ndarray:
    """``x`` as a finite (3,) float array, else an InputError naming ``name``."""
    a = np.asarray(x, dtype=np.float64)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise InputError(name, f"must be 3 finite numbers, got {x!r}")
    return a
