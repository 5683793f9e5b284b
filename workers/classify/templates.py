"""Local shape templates: circular height maps with surface, occlusion and free channels ([Bohg16] §IV-A).

A template sits on the plane through the grasp origin ``o`` with the outward normal ``n`` (x axis
the closing direction); cell ``(u, v)`` (metres in that plane) walks ``o + u·x + v·y + t·n``,
``t ∈ [−h, +h]``: *surface* = the largest ``t`` of the cell's observed points; *occlusion* = the
first ``t`` from ``+h`` where the line enters hidden space (:class:`workers.shared.visibility.Visibility`;
``+h`` when it starts hidden); *free* = ``free_value`` where it meets neither, else 0. Empty cells
hold ``−h``, values are clipped to ``[−h, +h]``, cells outside the disk of diameter ``D`` are empty.
Rolls are not re-extracted (:mod:`workers.classify.probes`). Batched numba extraction and the
``"exact"`` occlusion reference: docs/methods/classify.md § Templates.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numba
import numpy as np

from workers.jit import parallel_kernel
from workers.shared.visibility import Visibility

SURFACE, OCCLUSION, FREE = 0, 1, 2
CHANNELS = ("surface", "occlusion", "free")
OCCLUSION_METHODS = ("march", "exact")


@dataclass(frozen=True)
class TemplateSpec:
    """Template geometry (a store parameter, recorded in the manifest).

    Attributes
    ----------
    diameter : float, metres
        Disk diameter ``D`` ([Bohg16]: chosen from the hand size; default 0.12 m).
    cells : int
        Cells across (48 in [Bohg16] §IV-B).
    height : float, metres
        Half-length ``h`` of the walk along the normal.
    free_value : float
        Value of the free channel where the line meets neither surface nor occlusion.
    occlusion : {"march", "exact"}
        How the occlusion channel finds each line's first crossing of the range surface:
        ``march`` through the z-buffer (:meth:`workers.shared.visibility.Visibility.march_crossings`)
        or ``exact`` ray casts against its triangulation (the reference,
        :meth:`~workers.shared.visibility.Visibility.first_crossing`). Part of the store's
        configuration, so the served templates are extracted as the training ones were.
    march_step : float, metres
        Coarse step of the march (the bisection then halves it ``march_bisections`` times).
    march_bisections : int
    """

    diameter: float = 0.12
    cells: int = 48
    height: float = 0.06
    free_value: float = 0.06
    occlusion: str = "march"
    march_step: float = 0.0025
    march_bisections: int = 4

    def __post_init__(self):
        if self.occlusion not in OCCLUSION_METHODS:
            raise ValueError(f"occlusion: {self.occlusion!r} is not one of {', '.join(OCCLUSION_METHODS)}")

    @property
    def cell_size(self) -> float:
        return self.diameter / self.cells

    def cell_centres(self) -> np.ndarray:
        """``(cells, cells, 2)`` plane coordinates ``(u, v)`` of each cell centre; [row, col] = [v, u]."""
        c = (np.arange(self.cells) + 0.5) * self.cell_size - self.diameter / 2.0
        u, v = np.meshgrid(c, c)
        return np.stack([u, v], axis=-1)

    def disk(self) -> np.ndarray:
        """``(cells, cells)`` bool, cells whose centre is inside the disk."""
        return np.linalg.norm(self.cell_centres(), axis=-1) <= self.diameter / 2.0

    def to_dict(self) -> dict:
        return asdict(self)


class PointGrid:
    """The cloud bucketed into cubic voxels: all points within a radius of many centres, in compiled loops.

    Parameters
    ----------
    points : (n, 3) float, metres
    voxel : float, metres
        Voxel edge (enlarged if the cloud would need more than ``max_voxels`` voxels).
    max_voxels : int
    """

    def __init__(self, points: np.ndarray, voxel: float, max_voxels: int = 2_000_000):
        points = np.asarray(points, dtype=np.float64)
        self.lo = points.min(axis=0) if len(points) else np.zeros(3)
        extent = (points.max(axis=0) - self.lo) if len(points) else np.zeros(3)
        self.voxel = max(float(voxel), float(np.prod(extent + voxel) / max_voxels) ** (1 / 3))
        cell = np.floor((points - self.lo) / self.voxel).astype(np.int64)
        self.dims = cell.max(axis=0) + 1 if len(points) else np.ones(3, dtype=np.int64)
        key = (cell[:, 0] * self.dims[1] + cell[:, 1]) * self.dims[2] + cell[:, 2]
        order = np.argsort(key, kind="stable")
        self.points = np.ascontiguousarray(points[order])
        self.offsets = np.searchsorted(key[order], np.arange(int(np.prod(self.dims)) + 1))


@parallel_kernel
def _surface_max(points, offsets, lo, voxel, dims, origins, frames, radius, half, cell_size, cells, height, out):
    """Kernel of :func:`surface_channel`: per template, the largest ``t`` of the points in each cell."""
    r2 = radius * radius
    for g in numba.prange(origins.shape[0]):
        ox, oy, oz = origins[g, 0], origins[g, 1], origins[g, 2]
        a = np.empty(3, dtype=np.int64)
        b = np.empty(3, dtype=np.int64)
        for d in range(3):
            a[d] = max(int(np.floor((origins[g, d] - radius - lo[d]) / voxel)), 0)
            b[d] = min(int(np.floor((origins[g, d] + radius - lo[d]) / voxel)), dims[d] - 1)
        for i in range(a[0], b[0] + 1):
            for j in range(a[1], b[1] + 1):
                base = (i * dims[1] + j) * dims[2]
                for p in range(offsets[base + a[2]], offsets[base + b[2] + 1]):
                    px, py, pz = points[p, 0] - ox, points[p, 1] - oy, points[p, 2] - oz
                    if px * px + py * py + pz * pz > r2:
                        continue
                    u = px * frames[g, 0, 0] + py * frames[g, 1, 0] + pz * frames[g, 2, 0]
                    v = px * frames[g, 0, 1] + py * frames[g, 1, 1] + pz * frames[g, 2, 1]
                    t = -(px * frames[g, 0, 2] + py * frames[g, 1, 2] + pz * frames[g, 2, 2])
                    col = int(np.floor((u + half) / cell_size))
                    row = int(np.floor((v + half) / cell_size))
                    if 0 <= col < cells and 0 <= row < cells and abs(t) <= height:
                        if t > out[g, row, col]:
                            out[g, row, col] = t


def surface_channel(
    points: np.ndarray, origins: np.ndarray, frames: np.ndarray, spec: TemplateSpec, grid: PointGrid | None = None
) -> np.ndarray:
    """Surface height maps ([Bohg16] §IV-A), ``(g, cells, cells)`` float32, ``−h`` where empty.

    Parameters
    ----------
    points : (n, 3) float, metres
        Observed cloud, same frame as ``origins``.
    origins : (g, 3) float, metres
        Template origins.
    frames : (g, 3, 3) float
        Columns x (closing), y, z (approach = −normal).
    spec : TemplateSpec
    grid : PointGrid, optional
        :func:`point_grid` of ``points``, to reuse across calls.
    """
    g, c, h = len(origins), spec.cells, spec.height
    grid = point_grid(points, spec) if grid is None else grid
    half = spec.diameter / 2.0
    out = np.full((g, c, c), -np.inf)
    # the points within reach of a template's cells: a ball of radius hypot(D/2, h) about its origin
    _surface_max(grid.points, grid.offsets, grid.lo, grid.voxel, grid.dims, np.ascontiguousarray(origins, dtype=np.float64),
                 np.ascontiguousarray(frames, dtype=np.float64), float(np.hypot(half, h)), half, spec.cell_size, c, h, out)
    out = fill_gaps(out)
    out[:, ~spec.disk()] = -np.inf
    return np.where(np.isfinite(out), out, -h).astype(np.float32)


def point_grid(points: np.ndarray, spec: TemplateSpec) -> PointGrid:
    """The :class:`PointGrid` :func:`surface_channel` searches (voxels a quarter of its reach)."""
    return PointGrid(points, float(np.hypot(spec.diameter / 2.0, spec.height)) / 4.0)


def fill_gaps(heights: np.ndarray, min_neighbours: int = 5) -> np.ndarray:
    """Fill empty cells (``-inf``) enclosed by observed ones with their neighbours' mean height.

    A depth sensor samples a surface seen at a slant more sparsely than the 2.5 mm cells, which
    leaves isolated empty rows inside an observed face; they are sampling artefacts, not free
    space. An empty cell with at least ``min_neighbours`` of its 8 neighbours observed is
    filled (one pass, so real boundaries move by at most a cell).

    Parameters
    ----------
    heights : (g, c, c) float
        Surface heights, ``-inf`` where empty.
    """
    out = np.array(heights, dtype=np.float64)
    _fill_gaps(np.ascontiguousarray(heights, dtype=np.float64), int(min_neighbours), out)
    return out


@parallel_kernel
def _fill_gaps(heights: np.ndarray, min_neighbours: int, out: np.ndarray) -> None:
    """Kernel of :func:`fill_gaps`: ``out`` starts as a copy of ``heights``."""
    g, rows, cols = heights.shape
    for t in numba.prange(g):
        for i in range(rows):
            for j in range(cols):
                if np.isfinite(heights[t, i, j]):
                    continue
                n, total = 0, 0.0
                for a in range(max(i - 1, 0), min(i + 2, rows)):
                    for b in range(max(j - 1, 0), min(j + 2, cols)):
                        if np.isfinite(heights[t, a, b]):
                            n += 1
                            total += heights[t, a, b]
                if n >= min_neighbours:
                    out[t, i, j] = total / n


def occlusion_channel(
    origins: np.ndarray, frames: np.ndarray, visibility: Visibility, spec: TemplateSpec
) -> np.ndarray:
    """Occlusion height maps ([Bohg16] §IV-A), ``(g, cells, cells)`` float32, ``−h`` where never hidden.

    Each cell's line is followed from ``t = +h`` towards ``−h`` through the range surface: its
    first crossing is where the line enters hidden space; ``spec.occlusion`` says how it is
    found (z-buffer march or exact ray casts). A line whose start is already hidden scores ``+h``.
    """
    g, c, h = len(origins), spec.cells, spec.height
    disk = spec.disk()
    uv = spec.cell_centres()[disk]  # (k, 2)
    if spec.occlusion == "exact":
        normal = -frames[:, :, 2]  # (g, 3)
        on_plane = origins[:, None, :] + uv[None, :, 0:1] * frames[:, None, :, 0] + uv[None, :, 1:2] * frames[:, None, :, 1]
        starts = (on_plane + h * normal[:, None, :]).reshape(-1, 3)
        dirs = np.broadcast_to(-normal[:, None, :], on_plane.shape).reshape(-1, 3)
        t_cross = visibility.first_crossing(starts, dirs, 2.0 * h)
        start_hidden = visibility.hidden(starts)
    else:
        # the lines start h out along the normal (−z) and run along +z
        t_cross, start_hidden = visibility.march_line_grids(origins - h * frames[:, :, 2], frames, uv, 2.0 * h,
                                                            spec.march_step, spec.march_bisections)
    value = np.where(np.isfinite(t_cross), h - t_cross, -h).reshape(-1)
    value[start_hidden.reshape(-1)] = h
    out = np.full((g, c, c), -h, dtype=np.float32)
    out[:, disk] = np.clip(value, -h, h).reshape(g, -1)
    return out


def free_channel(surface: np.ndarray, occlusion: np.ndarray, spec: TemplateSpec) -> np.ndarray:
    """Free-space channel: ``free_value`` where neither surface nor occlusion was met, else 0."""
    empty = (surface <= -spec.height) & (occlusion <= -spec.height)
    return np.where(empty & spec.disk(), spec.free_value, 0.0).astype(np.float32)


def extract_templates(
    points: np.ndarray,
    origins: np.ndarray,
    frames: np.ndarray,
    visibility: Visibility,
    spec: TemplateSpec = TemplateSpec(),
    grid: PointGrid | None = None,
) -> np.ndarray:
    """Templates of many grasps on one view, vectorised.

    Parameters
    ----------
    points : (n, 3) float, metres
        Observed cloud (object and table), the frame of ``origins``.
    origins : (g, 3) float, metres
        Template origins on the observed surface.
    frames : (g, 3, 3) float
        Template frames, columns x (closing), y, z (approach = −outward normal).
    visibility : Visibility
        The view's range surface (built once per view).
    spec : TemplateSpec
    grid : PointGrid, optional
        Reused :func:`point_grid` of ``points``.

    Returns
    -------
    (g, 3, cells, cells) float32
        Channels surface, occlusion, free; heights in metres along the outward normal.
    """
    surface = surface_channel(points, origins, frames, spec, grid)
    occlusion = occlusion_channel(origins, frames, visibility, spec)
    free = free_channel(surface, occlusion, spec)
    return np.stack([surface, occlusion, free], axis=1)
