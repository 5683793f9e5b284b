"""Local shape templates: circular height maps with surface, occlusion and free channels.

seed-000 §IV-A (after Herzog et al. and Kappler et al.). A template sits on the plane through
the grasp origin whose normal is the outward surface normal ``n``; its x axis is the closing
direction. For the cell at plane coordinates ``(u, v)`` we walk the line
``o + u·x + v·y + t·n`` over ``t ∈ [−h, +h]``:

- *surface*: the largest ``t`` (nearest the viewer side) of the observed points in the cell;
- *occlusion*: the first ``t``, coming from ``+h``, at which the line enters the space hidden
  from the viewpoint (:class:`workers.visibility.Visibility`); ``+h`` when the line starts
  hidden;
- *free*: ``free_value`` where the line meets neither, else 0.

Cells where the surface / occlusion channel finds nothing hold ``−h`` (the far end of the walk);
every value is clipped to ``[−h, +h]``; cells outside the disk of diameter ``D`` hold the empty
values. Extraction is vectorised over all templates of a view: one k-d-tree ball query for the
surface channel, one batch of ray casts (one ray per cell) for the occlusion channel. Rolls are
not re-extracted: :mod:`workers.probes` samples the base template at rotated probe positions.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from workers.visibility import Visibility

SURFACE, OCCLUSION, FREE = 0, 1, 2
CHANNELS = ("surface", "occlusion", "free")


@dataclass(frozen=True)
class TemplateSpec:
    """Template geometry (a store parameter, recorded in the manifest).

    Attributes
    ----------
    diameter : float, metres
        Disk diameter ``D`` (seed-000: chosen from the hand size; default 0.12 m).
    cells : int
        Cells across (48 in seed-000 §IV-B).
    height : float, metres
        Half-length ``h`` of the walk along the normal.
    free_value : float
        Value of the free channel where the line meets neither surface nor occlusion.
    """

    diameter: float = 0.12
    cells: int = 48
    height: float = 0.06
    free_value: float = 0.06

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


def surface_channel(
    points: np.ndarray, origins: np.ndarray, frames: np.ndarray, spec: TemplateSpec, tree: cKDTree | None = None
) -> np.ndarray:
    """Surface height maps (seed-000 §IV-A), ``(g, cells, cells)`` float32, ``−h`` where empty.

    Parameters
    ----------
    points : (n, 3) float, metres
        Observed cloud, same frame as ``origins``.
    origins : (g, 3) float, metres
        Template origins.
    frames : (g, 3, 3) float
        Columns x (closing), y, z (approach = −normal).
    spec : TemplateSpec
    tree : cKDTree, optional
        A k-d tree over ``points`` to reuse across calls.
    """
    g, c, h = len(origins), spec.cells, spec.height
    out = np.full(g * c * c, -np.inf)
    tree = cKDTree(points) if tree is None else tree
    half = spec.diameter / 2.0
    neighbours = tree.query_ball_point(origins, float(np.hypot(half, h)), return_sorted=False)
    # One small (k, 3) @ (3, 3) product per template: gathering a frame per point instead
    # would allocate 72 bytes for each of millions of neighbour points.
    for i, nb in enumerate(neighbours):
        if not nb:
            continue
        local = (points[nb] - origins[i]) @ frames[i]
        cell = np.floor((local[:, :2] + half) / spec.cell_size).astype(np.int64)
        t = -local[:, 2]
        ok = (cell >= 0).all(axis=1) & (cell < c).all(axis=1) & (np.abs(t) <= h)
        np.maximum.at(out, (i * c + cell[ok, 1]) * c + cell[ok, 0], t[ok])
    out = fill_gaps(out.reshape(g, c, c))
    out[:, ~spec.disk()] = -np.inf
    return np.where(np.isfinite(out), out, -h).astype(np.float32)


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
    known = np.isfinite(heights)
    kernel = np.ones((1, 3, 3))
    kernel[0, 1, 1] = 0.0
    n = ndimage.convolve(known.astype(np.float64), kernel, mode="constant")
    total = ndimage.convolve(np.where(known, heights, 0.0), kernel, mode="constant")
    fill = ~known & (n >= min_neighbours)
    return np.where(fill, total / np.maximum(n, 1.0), heights)


def occlusion_channel(
    origins: np.ndarray, frames: np.ndarray, visibility: Visibility, spec: TemplateSpec
) -> np.ndarray:
    """Occlusion height maps (seed-000 §IV-A), ``(g, cells, cells)`` float32, ``−h`` where never hidden.

    Each cell's line is cast from ``t = +h`` towards ``−h`` against the range surface: its first
    crossing is where the line enters hidden space. A line whose start is already hidden scores
    ``+h``.
    """
    g, c, h = len(origins), spec.cells, spec.height
    disk = spec.disk()
    uv = spec.cell_centres()[disk]  # (k, 2)
    normal = -frames[:, :, 2]  # (g, 3)
    on_plane = origins[:, None, :] + uv[None, :, 0:1] * frames[:, None, :, 0] + uv[None, :, 1:2] * frames[:, None, :, 1]
    starts = (on_plane + h * normal[:, None, :]).reshape(-1, 3)
    dirs = np.broadcast_to(-normal[:, None, :], on_plane.shape).reshape(-1, 3)
    t_cross = visibility.first_crossing(starts, dirs, 2.0 * h)
    value = np.where(np.isfinite(t_cross), h - t_cross, -h)
    value[visibility.hidden(starts)] = h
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
    tree: cKDTree | None = None,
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
    tree : cKDTree, optional
        Reused k-d tree over ``points``.

    Returns
    -------
    (g, 3, cells, cells) float32
        Channels surface, occlusion, free; heights in metres along the outward normal.
    """
    surface = surface_channel(points, origins, frames, spec, tree)
    occlusion = occlusion_channel(origins, frames, visibility, spec)
    free = free_channel(surface, occlusion, spec)
    return np.stack([surface, occlusion, free], axis=1)
