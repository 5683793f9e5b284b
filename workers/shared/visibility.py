"""What the sensor could and could not see: the boundary of the space hidden from a viewpoint.

[Bohg16] §IV-A's occlusion channel needs, for any point in space (the cloud's frame, metres),
whether it lies beyond the observed range of its sensor ray. The observed ranges are a z-buffer
of a virtual pin-hole camera at the viewpoint, triangulated into a *range surface* whose
triangles across depth jumps lie along the silhouette rays: a line from the visible side enters
hidden space where it first crosses that mesh (open3d ``RaycastingScene``, one ray per cell).

Simplifications, named (docs/methods/shared.md § Visibility): the z-buffer is rebuilt from the
cloud, its holes filled conservatively; space outside the virtual camera's frustum is not hidden.
"""
from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
import open3d as o3d
from scipy import ndimage
from scipy.spatial import cKDTree

from workers.jit import inline_kernel, parallel_kernel, serial_kernel
from workers.shared.geometry import in_frame, normalize

#: Depth (metres) beyond the farthest observed point given to pixels through which the sensor
#: saw nothing: the mesh still closes there, and template lines (within h + D/2 ≈ 0.09 m of an
#: observed point) never reach it. Kept short because long sliver triangles slow the BVH.
FAR_MARGIN = 0.25
#: Hidden means beyond the observed depth by more than this (metres): absorbs sensor noise.
DEPTH_TOLERANCE = 0.004
#: Margin (metres) added around the region a windowed visibility model answers for
#: (:meth:`VirtualCamera.window`): the march's last step and bisection near the edge.
WINDOW_MARGIN = 0.01
#: Pixels added around that window's image: its z-buffer's hole filling (``fill_radius``) and rounding.
WINDOW_MARGIN_PX = 4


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
        Image size.
    cx, cy : float
        Principal point (column, row): the image centre, or where a :meth:`window` of a
        larger image puts it.
    """

    R: np.ndarray
    origin: np.ndarray
    f: float
    width: int
    height: int
    cx: float
    cy: float

    def window(self, lo: np.ndarray, hi: np.ndarray, margin_px: int = WINDOW_MARGIN_PX) -> "VirtualCamera":
        """The part of this image that sees the box ``[lo, hi]`` (metres), grown by ``margin_px``.

        Same pixels, same rays: a z-buffer of the window equals the whole image's there. The
        whole camera when part of the box is behind it.
        """
        corners = np.array(np.meshgrid(*zip(lo, hi), indexing="ij")).reshape(3, -1).T
        col, row, z = self.project(corners)
        if (z <= 1e-6).any():
            return self
        c0 = min(max(int(np.floor(col.min())) - margin_px, 0), self.width - 1)
        r0 = min(max(int(np.floor(row.min())) - margin_px, 0), self.height - 1)
        c1 = max(min(int(np.ceil(col.max())) + margin_px + 1, self.width), c0 + 1)
        r1 = max(min(int(np.ceil(row.max())) + margin_px + 1, self.height), r0 + 1)
        return VirtualCamera(R=self.R, origin=self.origin, f=self.f, width=c1 - c0, height=r1 - r0,
                             cx=self.cx - c0, cy=self.cy - r0)

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pixel column, row (float) and depth along the optical axis of ``points (n, 3)``."""
        pc = in_frame(points, self.R, self.origin)
        z = pc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            col = self.f * pc[:, 0] / z + self.cx
            row = self.f * pc[:, 1] / z + self.cy
        return col, row, z

    def pixel_points(self, depth: np.ndarray) -> np.ndarray:
        """Back-project a full depth image ``(height, width)`` to ``(height, width, 3)`` points."""
        rows, cols = np.mgrid[0 : self.height, 0 : self.width]
        x = (cols - self.cx) / self.f * depth
        y = (rows - self.cy) / self.f * depth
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
    axis = normalize(points.mean(axis=0) - viewpoint)
    up = np.array([0.0, 0.0, 1.0]) if abs(axis[2]) < 0.99 else np.array([1.0, 0.0, 0.0])
    x = normalize(np.cross(axis, up))
    y = np.cross(axis, x)
    R = np.stack([x, y, axis], axis=1)
    # Median nearest-neighbour spacing on the image plane of unit focal length.
    pc = in_frame(points if len(points) <= 20000 else points[:: len(points) // 20000 + 1], R, viewpoint)
    sample = pc[:, :2] / pc[:, 2:3]
    # exact either way: a sliding-midpoint tree builds in half the time, the query uses both cores
    d, _ = cKDTree(sample, balanced_tree=False).query(sample, k=2, workers=-1)
    spacing = float(np.median(d[:, 1])) if len(sample) > 1 else 1e-3
    spacing = max(spacing * pixel_pitch_factor, 1e-4)
    half = _tan_extent(np.ascontiguousarray(points, dtype=np.float64), R, viewpoint) + 3 * spacing
    f = 1.0 / spacing
    width, height = (np.ceil(2 * half * f).astype(int) + 1).tolist()
    if max(width, height) > max_pixels:
        f *= max_pixels / max(width, height)
        width, height = (np.ceil(2 * half * f).astype(int) + 1).tolist()
    return VirtualCamera(R=R, origin=viewpoint, f=float(f), width=int(width), height=int(height),
                         cx=(width - 1) / 2.0, cy=(height - 1) / 2.0)


@serial_kernel
def _tan_extent(points: np.ndarray, R: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """``(2,)``: the largest ``|x / z|`` and ``|y / z|`` of ``points (n, 3)`` in the camera frame ``(R, origin)``."""
    out = np.zeros(2)
    for i in range(points.shape[0]):
        a, b, c = points[i, 0] - origin[0], points[i, 1] - origin[1], points[i, 2] - origin[2]
        z = a * R[0, 2] + b * R[1, 2] + c * R[2, 2]
        out[0] = max(out[0], abs((a * R[0, 0] + b * R[1, 0] + c * R[2, 0]) / z))
        out[1] = max(out[1], abs((a * R[0, 1] + b * R[1, 1] + c * R[2, 1]) / z))
    return out


@serial_kernel
def _nearest_depths(points: np.ndarray, R: np.ndarray, origin: np.ndarray, f: float, cx: float, cy: float,
                    width: int, height: int, depth: np.ndarray) -> float:
    """Kernel of :func:`zbuffer`: the least depth of the points projected into each pixel of
    ``depth (height * width,)`` (as :meth:`VirtualCamera.project` and ``np.rint``); returns the
    largest depth of any point (in or out of the image)."""
    deepest = -np.inf
    for i in range(points.shape[0]):
        a, b, c = points[i, 0] - origin[0], points[i, 1] - origin[1], points[i, 2] - origin[2]
        z = a * R[0, 2] + b * R[1, 2] + c * R[2, 2]
        deepest = max(deepest, z)
        if not z > 0:
            continue
        col = np.rint(f * (a * R[0, 0] + b * R[1, 0] + c * R[2, 0]) / z + cx)
        row = np.rint(f * (a * R[0, 1] + b * R[1, 1] + c * R[2, 1]) / z + cy)
        if 0 <= col < width and 0 <= row < height:
            k = int(row) * width + int(col)
            if z < depth[k]:
                depth[k] = z
    return deepest


def zbuffer(points: np.ndarray, camera: VirtualCamera, fill_radius: int = 2) -> np.ndarray:
    """Nearest observed depth per pixel, ``(height, width)`` float, ``inf`` where nothing was seen.

    Empty pixels within ``fill_radius`` of an observed one take the minimum depth of that
    neighbourhood (docs/methods/shared.md § Visibility).
    """
    return _zbuffer(points, camera, fill_radius)[0]


def _zbuffer(points: np.ndarray, camera: VirtualCamera, fill_radius: int = 2) -> tuple[np.ndarray, float]:
    """:func:`zbuffer` and the largest depth of any point along the optical axis (one pass)."""
    depth = np.full(camera.height * camera.width, np.inf)
    deepest = _nearest_depths(np.ascontiguousarray(points, dtype=np.float64), np.ascontiguousarray(camera.R),
                              np.ascontiguousarray(camera.origin, dtype=np.float64), camera.f, camera.cx, camera.cy,
                              camera.width, camera.height, depth)
    depth = depth.reshape(camera.height, camera.width)
    if fill_radius > 0:
        filled = ndimage.minimum_filter(depth, size=2 * fill_radius + 1, mode="constant", cval=np.inf)
        depth = np.where(np.isinf(depth), filled, depth)
    return depth, float(deepest)


def far_depth(depth: np.ndarray) -> float:
    """The depth given to unseen pixels: ``FAR_MARGIN`` beyond the farthest observed one."""
    seen = np.isfinite(depth)
    return float(depth[seen].max() if seen.any() else 0.0) + FAR_MARGIN


def range_surface(depth: np.ndarray, camera: VirtualCamera, far: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Triangulate a z-buffer into the visible/hidden boundary mesh (unseen pixels at ``far``, default :func:`far_depth`).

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
    far = far_depth(depth) if far is None else far
    vertices = camera.pixel_points(np.where(seen, depth, far)).reshape(-1, 3)
    idx = np.arange(h * w).reshape(h, w)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    c, d = idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    flat = seen.ravel()
    lower, upper = flat[a] | flat[c] | flat[b], flat[b] | flat[c] | flat[d]
    triangles = np.concatenate([np.stack([a, c, b], 1)[lower], np.stack([b, c, d], 1)[upper]])
    return vertices.astype(np.float32), triangles.astype(np.uint32)


def triangle_planes(depth: np.ndarray, far: float | None = None) -> np.ndarray:
    """Inverse depth of :func:`range_surface`'s triangles as planes over the image (unseen pixels at ``far``).

    Parameters
    ----------
    depth : (h, w) float
        The z-buffer (``inf`` where nothing was seen).

    Returns
    -------
    (h-1, w-1, 2, 3) float
        Per pixel block ``(i, j)`` and triangle (0: ``a c b`` where ``fx + fy ≤ 1``, 1: ``b c d``),
        ``(α, β, γ)`` with ``1/z = α + β·fx + γ·fy`` at block-local pixel offsets ``(fx, fy)``;
        all zero where the triangle is left out (nothing is behind it).
    """
    seen = np.isfinite(depth)
    far = far_depth(depth) if far is None else far
    rho = 1.0 / np.where(seen, depth, far)
    ra, rb, rc, rd = rho[:-1, :-1], rho[:-1, 1:], rho[1:, :-1], rho[1:, 1:]
    sa, sb, sc, sd = seen[:-1, :-1], seen[:-1, 1:], seen[1:, :-1], seen[1:, 1:]
    lower = np.stack([ra, rb - ra, rc - ra], axis=-1) * (sa | sb | sc)[..., None]
    upper = np.stack([rb + rc - rd, rd - rc, rd - rb], axis=-1) * (sb | sc | sd)[..., None]
    return np.ascontiguousarray(np.stack([lower, upper], axis=2))


def max_pyramid(planes: np.ndarray) -> np.ndarray:
    """Upper bounds on the range surface's inverse depth over image blocks (to skip stretches of a line).

    Level 0 holds, per pixel block, the largest inverse depth of its triangles' corners (the
    planes' values there), so no point of the block's surface is nearer the camera; level ``l``
    the maximum over ``2^l × 2^l`` blocks.

    Parameters
    ----------
    planes : (h, w, 2, 3) float
        :func:`triangle_planes`.

    Returns
    -------
    (levels, h, w) float
        Level ``l`` in its top-left ``ceil(h / 2^l) × ceil(w / 2^l)`` corner; 0 elsewhere.
    """
    a, b, c = planes[..., 0], planes[..., 1], planes[..., 2]
    # the lower triangle's corners are at (fx, fy) = (0, 0), (1, 0), (0, 1); the upper's at (1, 0), (0, 1), (1, 1)
    lower, upper = (a[:, :, 0], a[:, :, 0] + b[:, :, 0], a[:, :, 0] + c[:, :, 0]), (a[:, :, 1] + b[:, :, 1], a[:, :, 1] + c[:, :, 1], a[:, :, 1] + b[:, :, 1] + c[:, :, 1])
    level = np.maximum.reduce([*lower, *upper])
    h, w = level.shape
    n_levels = int(np.ceil(np.log2(max(h, w, 1)))) + 1
    out = np.zeros((n_levels, h, w))
    out[0] = level
    for k in range(1, n_levels):
        level = np.pad(level, ((0, level.shape[0] % 2), (0, level.shape[1] % 2)))
        level = np.maximum.reduce([level[0::2, 0::2], level[0::2, 1::2], level[1::2, 0::2], level[1::2, 1::2]])
        out[k, : level.shape[0], : level.shape[1]] = level
    return out


@inline_kernel
def _in_front(c0: float, r0: float, c1: float, r1: float, z_far: float, pyramid: np.ndarray) -> bool:
    """A segment projecting from pixel ``(c0, r0)`` to ``(c1, r1)``, no farther than ``z_far``, is wholly in front of the range surface (conservative)."""
    height, width = pyramid.shape[1], pyramid.shape[2]
    j0 = max(int(np.floor(min(c0, c1))), 0)
    j1 = min(int(np.floor(max(c0, c1))), width - 1)
    i0 = max(int(np.floor(min(r0, r1))), 0)
    i1 = min(int(np.floor(max(r0, r1))), height - 1)
    if j0 > j1 or i0 > i1:
        return True  # wholly outside the image: nothing is behind there
    level = 0
    while (j1 >> level) - (j0 >> level) > 1 or (i1 >> level) - (i0 >> level) > 1:
        level += 1
    rho = 0.0
    for i in range(i0 >> level, (i1 >> level) + 1):
        for j in range(j0 >> level, (j1 >> level) + 1):
            rho = max(rho, pyramid[level, i, j])
    return z_far * rho <= 1.0


@inline_kernel
def _behind(x: float, y: float, z: float, f: float, cx: float, cy: float, planes: np.ndarray) -> bool:
    """Camera-frame point ``(x, y, z)`` lies beyond the range surface (outside the image: not)."""
    if z <= 0.0:
        return False
    iz = 1.0 / z
    col = f * x * iz + cx
    row = f * y * iz + cy
    if not (0.0 <= col < planes.shape[1] and 0.0 <= row < planes.shape[0]):
        return False
    j, i = int(col), int(row)
    fx, fy = col - j, row - i
    tri = 0 if fx + fy <= 1.0 else 1
    return z * (planes[i, j, tri, 0] + planes[i, j, tri, 1] * fx + planes[i, j, tri, 2] * fy) > 1.0


@parallel_kernel
def _march_grids(origins, axes, uv, length, step, n_bisect, chunk, f, cx, cy, planes, pyramid, depth, tolerance,
                 t_out, hidden_out):
    """Kernel of :meth:`Visibility.march_line_grids` (all vectors already in the camera frame).

    The line is taken ``chunk`` steps at a time: a stretch the max-pyramid proves in front of
    the surface is passed in one test; any other is stepped through.
    """
    n_steps = int(np.ceil(length / step))
    height, width = depth.shape
    for g in numba.prange(origins.shape[0]):
        dx, dy, dz = axes[g, 0, 2], axes[g, 1, 2], axes[g, 2, 2]
        for k in range(uv.shape[0]):
            x0 = origins[g, 0] + uv[k, 0] * axes[g, 0, 0] + uv[k, 1] * axes[g, 0, 1]
            y0 = origins[g, 1] + uv[k, 0] * axes[g, 1, 0] + uv[k, 1] * axes[g, 1, 1]
            z0 = origins[g, 2] + uv[k, 0] * axes[g, 2, 0] + uv[k, 1] * axes[g, 2, 1]
            # Visibility.hidden's nearest-pixel test of the start
            hidden_out[g, k] = False
            if z0 > 0.0:
                c, r = np.rint(f * x0 / z0 + cx), np.rint(f * y0 / z0 + cy)
                if 0 <= c < width and 0 <= r < height:
                    hidden_out[g, k] = z0 > depth[int(r), int(c)] + tolerance
            first = _behind(x0, y0, z0, f, cx, cy, planes)
            t_out[g, k] = np.inf
            m = 0
            while m < n_steps:
                end = min(m + chunk, n_steps)
                if not first:
                    ta, tb = m * step, min(end * step, length)
                    za, zb = z0 + ta * dz, z0 + tb * dz
                    if za > 0.0 and zb > 0.0 and _in_front(
                            f * (x0 + ta * dx) / za + cx, f * (y0 + ta * dy) / za + cy,
                            f * (x0 + tb * dx) / zb + cx, f * (y0 + tb * dy) / zb + cy, max(za, zb), pyramid):
                        m = end
                        continue
                while m < end:
                    lo, hi = m * step, min((m + 1) * step, length)
                    if _behind(x0 + hi * dx, y0 + hi * dy, z0 + hi * dz, f, cx, cy, planes) != first:
                        for _ in range(n_bisect):
                            mid = 0.5 * (lo + hi)
                            if _behind(x0 + mid * dx, y0 + mid * dy, z0 + mid * dz, f, cx, cy, planes) != first:
                                hi = mid
                            else:
                                lo = mid
                        t_out[g, k] = 0.5 * (lo + hi)
                        m = n_steps
                        break
                    m += 1


class Visibility:
    """The observed range surface of one view, queryable for hidden points and line crossings.

    Parameters
    ----------
    points : (n, 3) float, metres
        The observed cloud (object and surroundings), any frame.
    viewpoint : (3,) float, metres
        Sensor centre in the same frame.
    box : (2, 3) float, metres, optional
        Corners of the region the model is asked about: its z-buffer is then the window of the
        whole cloud's that sees the box (:meth:`VirtualCamera.window`, same pixels and depths,
        so the same answers there) and only the points seen through it are projected into it.
    """

    def __init__(self, points: np.ndarray, viewpoint: np.ndarray, box: np.ndarray | None = None):
        camera = fit_virtual_camera(points, viewpoint)
        self.camera = camera if box is None else camera.window(box[0], box[1])
        self.depth, deepest = _zbuffer(points, self.camera)
        self.far = deepest + FAR_MARGIN  # the deepest point's, window or not
        self._scene: o3d.t.geometry.RaycastingScene | None = None
        self._planes: np.ndarray | None = None
        self._pyramid: np.ndarray | None = None

    @property
    def scene(self) -> o3d.t.geometry.RaycastingScene:
        """The range surface in an open3d ray-casting scene, built on first use (the exact method's)."""
        if self._scene is None:
            vertices, triangles = range_surface(self.depth, self.camera, self.far)
            self._scene = o3d.t.geometry.RaycastingScene()
            self._scene.add_triangles(o3d.core.Tensor(vertices), o3d.core.Tensor(triangles))
        return self._scene

    @property
    def planes(self) -> np.ndarray:
        """:func:`triangle_planes` of the z-buffer, built on first use (the march's)."""
        if self._planes is None:
            self._planes = triangle_planes(self.depth, self.far)
        return self._planes

    @property
    def pyramid(self) -> np.ndarray:
        """:func:`max_pyramid` of :attr:`planes`, built on first use (the march's)."""
        if self._pyramid is None:
            self._pyramid = max_pyramid(self.planes)
        return self._pyramid

    def hidden(self, points: np.ndarray) -> np.ndarray:
        """``(n,)`` bool: the point lies beyond the observed depth of its pixel ([Bohg16] §IV-A)."""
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
        t = self.scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy().astype(np.float64)
        t[t > length] = np.inf
        return t

    def march_line_grids(self, origins: np.ndarray, axes: np.ndarray, uv: np.ndarray, length: float, step: float,
                         n_bisect: int = 4, chunk: int = 8) -> tuple[np.ndarray, np.ndarray]:
        """First crossings of the range surface of ``g`` grids of ``k`` parallel segments, by marching the z-buffer.

        Segment ``(i, j)`` starts at ``origins[i] + uv[j, 0]·axes[i, :, 0] + uv[j, 1]·axes[i, :, 1]``
        and runs ``length`` along ``axes[i, :, 2]``. It is walked in steps of ``step`` until
        a sample lies on the other side of the range surface than the start, and that step is
        bisected ``n_bisect`` times (answer: the final interval's midpoint, within
        ``step / 2**(n_bisect + 1)`` of the crossing). Stretches of ``chunk`` steps that
        :func:`max_pyramid` proves wholly in front of the surface are passed in one test (no
        crossing can be in them, so the answer is the same as stepping through them).

        Parameters
        ----------
        origins : (g, 3) float, metres
        axes : (g, 3, 3) float
            Columns: the two in-plane axes and the unit segment direction.
        uv : (k, 2) float, metres
        length, step : float, metres
        n_bisect : int
        chunk : int
            Steps per skip test.

        Returns
        -------
        t : (g, k) float
            Distance to the first crossing, ``inf`` where none was found.
        start_hidden : (g, k) bool
            :meth:`hidden` of each start.
        """
        cam = self.camera
        t = np.empty((len(origins), len(uv)))
        start_hidden = np.empty((len(origins), len(uv)), dtype=bool)
        _march_grids(np.ascontiguousarray((origins - cam.origin) @ cam.R),
                     np.ascontiguousarray(np.einsum("ji,gjk->gik", cam.R, axes)), np.ascontiguousarray(uv, dtype=np.float64),
                     float(length), float(step), int(n_bisect), int(chunk), cam.f, cam.cx,
                     cam.cy, self.planes, self.pyramid, self.depth, DEPTH_TOLERANCE, t, start_hidden)
        return t, start_hidden
