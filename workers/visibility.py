"""What the sensor could and could not see: the boundary of the space hidden from a viewpoint.

seed-000 §IV-A's occlusion channel needs, for any point in space, whether it lies behind the
observed surface as seen from the sensor. A depth sensor observes one range per ray; every
point on that ray beyond the observed range is hidden. We represent the observed ranges as a
z-buffer of a virtual pin-hole camera at the viewpoint and triangulate it into a *range
surface*: the mesh through the observed points of neighbouring pixels, *including* the
triangles that span depth discontinuities. Those spanning triangles lie (to pixel accuracy)
along the sensor rays through the silhouette, so the mesh is exactly the boundary between
visible and hidden space: a line coming from the visible side enters hidden space where it
first crosses the mesh. open3d's RaycastingScene then finds that crossing for thousands of
template cells at once (one ray per cell instead of marching samples along it).

Simplifications, named:
- The z-buffer is rebuilt from the cloud (an unorganised cloud is what most robot clients
  send), so the store's templates and a client's templates go through the same code. Its
  pixel pitch is set from the cloud's own angular density; empty pixels inside the cloud's
  footprint (sensor dropout, sparse sampling) are filled with the nearest-foreground minimum of
  a 5×5 neighbourhood, which makes silhouettes at most two pixels larger (conservative: a little
  more space counts as hidden). Pixels no point falls near count as "seen through" (free).
- Space outside the virtual camera's frustum is treated as not hidden.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d
from scipy import ndimage
from scipy.spatial import cKDTree

from workers.geometry import normalize

#: Depth (metres) beyond the farthest observed point given to pixels through which the sensor
#: saw nothing: the mesh still closes there, and template lines (within h + D/2 ≈ 0.09 m of an
#: observed point) never reach it. Kept short because long sliver triangles slow the BVH.
FAR_MARGIN = 0.25
#: Hidden means beyond the observed depth by more than this (metres): absorbs sensor noise.
DEPTH_TOLERANCE = 0.004


@dataclass(frozen=True)
class VirtualCamera:
    """A pin-hole camera at the viewpoint looking at the cloud.

    Attributes
    ----------
    R : (3, 3) float
        Rotation camera -> cloud frame; columns are the camera x (right), y (down), z (optical axis).
    origin : (3,) float, metres
        The viewpoint in the cloud's frame.
    f : float
        Focal length in pixels.
    width, height : int
        Image size; the principal point is the image centre.
    """

    R: np.ndarray
    origin: np.ndarray
    f: float
    width: int
    height: int

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pixel column, row (float) and depth along the optical axis of ``points (n, 3)``."""
        pc = (points - self.origin) @ self.R
        z = pc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            col = self.f * pc[:, 0] / z + (self.width - 1) / 2.0
            row = self.f * pc[:, 1] / z + (self.height - 1) / 2.0
        return col, row, z

    def pixel_points(self, depth: np.ndarray) -> np.ndarray:
        """Back-project a full depth image ``(height, width)`` to ``(height, width, 3)`` points."""
        rows, cols = np.mgrid[0 : self.height, 0 : self.width]
        x = (cols - (self.width - 1) / 2.0) / self.f * depth
        y = (rows - (self.height - 1) / 2.0) / self.f * depth
        pc = np.stack([x, y, depth], axis=-1)
        return pc @ self.R.T + self.origin


def fit_virtual_camera(
    points: np.ndarray, viewpoint: np.ndarray, *, pixel_pitch_factor: float = 1.0, max_pixels: int = 1024
) -> VirtualCamera:
    """Choose a pin-hole camera at ``viewpoint`` whose frustum holds ``points`` at about one point a pixel.

    Parameters
    ----------
    points : (n, 3) float, metres
        The observed cloud (any frame; the camera lives in the same frame).
    viewpoint : (3,) float, metres
        Sensor centre.
    pixel_pitch_factor : float
        Pixel angular size as a multiple of the cloud's median angular point spacing.
    max_pixels : int
        Cap on image width/height.
    """
    viewpoint = np.asarray(viewpoint, dtype=np.float64)
    rays = points - viewpoint
    axis = normalize(rays.mean(axis=0))
    up = np.array([0.0, 0.0, 1.0]) if abs(axis[2]) < 0.99 else np.array([1.0, 0.0, 0.0])
    x = normalize(np.cross(axis, up))
    y = np.cross(axis, x)
    R = np.stack([x, y, axis], axis=1)
    pc = rays @ R
    tan = pc[:, :2] / pc[:, 2:3]
    # Median nearest-neighbour spacing on the image plane of unit focal length.
    sample = tan if len(tan) <= 20000 else tan[:: len(tan) // 20000 + 1]
    d, _ = cKDTree(sample).query(sample, k=2)
    spacing = float(np.median(d[:, 1])) if len(sample) > 1 else 1e-3
    spacing = max(spacing * pixel_pitch_factor, 1e-4)
    half = np.abs(tan).max(axis=0) + 3 * spacing
    f = 1.0 / spacing
    width, height = (np.ceil(2 * half * f).astype(int) + 1).tolist()
    if max(width, height) > max_pixels:
        f *= max_pixels / max(width, height)
        width, height = (np.ceil(2 * half * f).astype(int) + 1).tolist()
    return VirtualCamera(R=R, origin=viewpoint, f=float(f), width=int(width), height=int(height))


def zbuffer(points: np.ndarray, camera: VirtualCamera, fill_radius: int = 2) -> np.ndarray:
    """Nearest observed depth per pixel, ``(height, width)`` float, ``inf`` where nothing was seen.

    Empty pixels within ``fill_radius`` of an observed one take the minimum depth of that
    neighbourhood (see the module docstring).
    """
    col, row, z = camera.project(points)
    c = np.rint(col).astype(np.int64)
    r = np.rint(row).astype(np.int64)
    ok = (z > 0) & (c >= 0) & (c < camera.width) & (r >= 0) & (r < camera.height)
    depth = np.full(camera.height * camera.width, np.inf)
    np.minimum.at(depth, r[ok] * camera.width + c[ok], z[ok])
    depth = depth.reshape(camera.height, camera.width)
    if fill_radius > 0:
        filled = ndimage.minimum_filter(depth, size=2 * fill_radius + 1, mode="constant", cval=np.inf)
        depth = np.where(np.isinf(depth), filled, depth)
    return depth


def range_surface(depth: np.ndarray, camera: VirtualCamera) -> tuple[np.ndarray, np.ndarray]:
    """Triangulate a z-buffer into the visible/hidden boundary mesh.

    Returns
    -------
    vertices : (h*w, 3) float32
        Pixel centres back-projected to their depth (``FAR_MARGIN`` beyond the farthest
        observed depth along the ray where nothing was seen), cloud frame.
    triangles : (m, 3) uint32
        Two triangles per 2×2 pixel block, depth jumps included (they are the shadow walls);
        blocks wholly unseen are left out (no template line reaches that far).
    """
    h, w = depth.shape
    seen = np.isfinite(depth)
    far = (depth[seen].max() if seen.any() else 0.0) + FAR_MARGIN
    vertices = camera.pixel_points(np.where(seen, depth, far)).reshape(-1, 3)
    idx = np.arange(h * w).reshape(h, w)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    c, d = idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    flat = seen.ravel()
    lower, upper = flat[a] | flat[c] | flat[b], flat[b] | flat[c] | flat[d]
    triangles = np.concatenate([np.stack([a, c, b], 1)[lower], np.stack([b, c, d], 1)[upper]])
    return vertices.astype(np.float32), triangles.astype(np.uint32)


class Visibility:
    """The observed range surface of one view, queryable for hidden points and line crossings.

    Parameters
    ----------
    points : (n, 3) float, metres
        The observed cloud (object and surroundings), any frame.
    viewpoint : (3,) float, metres
        Sensor centre in the same frame.
    """

    def __init__(self, points: np.ndarray, viewpoint: np.ndarray):
        self.camera = fit_virtual_camera(points, viewpoint)
        self.depth = zbuffer(points, self.camera)
        vertices, triangles = range_surface(self.depth, self.camera)
        self._scene = o3d.t.geometry.RaycastingScene()
        self._scene.add_triangles(o3d.core.Tensor(vertices), o3d.core.Tensor(triangles))

    def hidden(self, points: np.ndarray) -> np.ndarray:
        """``(n,)`` bool: the point lies beyond the observed depth of its pixel (seed-000 §IV-A)."""
        col, row, z = self.camera.project(points)
        c = np.rint(col).astype(np.int64)
        r = np.rint(row).astype(np.int64)
        inside = (z > 0) & (c >= 0) & (c < self.camera.width) & (r >= 0) & (r < self.camera.height)
        observed = np.full(len(points), np.inf)
        observed[inside] = self.depth[r[inside], c[inside]]
        return inside & (z > observed + DEPTH_TOLERANCE)

    def first_crossing(self, starts: np.ndarray, directions: np.ndarray, length: float) -> np.ndarray:
        """Distance along each segment to its first crossing of the range surface.

        Parameters
        ----------
        starts : (n, 3) float, metres
        directions : (n, 3) float, unit
        length : float, metres
            Segment length.

        Returns
        -------
        (n,) float
            Distance in ``[0, length]``, ``inf`` where the segment does not cross.
        """
        rays = np.concatenate([starts, directions], axis=1).astype(np.float32)
        t = self._scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy().astype(np.float64)
        t[t > length] = np.inf
        return t
