"""Grasp candidates of a scene: template origins and frames, and the hand poses linked to them.

Two sources (docs/methods/classify.md § Candidates, which says why):

- *sampled*: origins stratified over a voxel grid of the object clusters' observed points
  (:func:`stratified_sample`, as the store build draws them), frames from the normals oriented to
  the viewpoint, roll 0 fixed by the table normal; each origin gives ``n_rolls × n_standoffs``
  grasps (:func:`workers.shared.geometry.grasp_poses`: TCP ``standoff`` metres along +z behind it);
- *client poses*: a hand pose at closing is linked to the template whose origin is where its
  approach axis first meets the observed surface ([Bohg16] §IV-A), in the hand's frame, scored by
  the forest of the store stand-off nearest its TCP depth behind that origin.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from models_store.errors import InputError
from workers.shared.geometry import frames_from_normals, grasp_poses
from workers.shared.scene import MIN_TEMPLATE_POINTS, Segmentation


@dataclass(frozen=True)
class SampledCandidates:
    """Candidates sampled on a scene's objects.

    Attributes
    ----------
    index : (g,) int64
        Cloud indices of the template origins.
    origins : (g, 3) float, metres
    frames : (g, 3, 3) float
        Base (roll 0) template frames, columns x, y, z = approach = −normal.
    poses : (g, n_rolls, s, 4, 4) float
        Hand frames at closing per roll and stand-off.
    """

    index: np.ndarray
    origins: np.ndarray
    frames: np.ndarray
    poses: np.ndarray


@dataclass(frozen=True)
class ClientTemplates:
    """Templates linked to client hand poses.

    Attributes
    ----------
    origins : (k, 3) float, metres
        Where each approach axis meets the observed surface.
    frames : (k, 3, 3) float
        The hand's axes (columns x closing, y, z approach).
    depth : (k,) float, metres
        TCP depth behind the origin along +z (negative: the TCP is short of the surface).
    standoff : (k,) int
        Index of the store stand-off nearest ``depth``.
    """

    origins: np.ndarray
    frames: np.ndarray
    depth: np.ndarray
    standoff: np.ndarray


def stratified_sample(points: np.ndarray, n: int, voxel: float, rng: np.random.Generator) -> np.ndarray:
    """``min(n, len(points))`` distinct indices into ``points``, spread evenly over occupied voxels.

    Round robin over the voxels of a ``voxel``-sized grid in random order: every occupied voxel
    gives one random point before any gives a second. A uniform draw gives a part candidates
    in proportion to its observed points, so a handle, a rim or an edge seen by a few dozen
    points next to a face seen by thousands gets almost none; per voxel it gets its share of
    the object's extent, which is what a hand's graspable parts scale with.

    Parameters
    ----------
    points : (m, 3) float, metres
    n : int
    voxel : float, metres
        Grid cell edge; ``<= 0`` draws uniformly over the points.
    rng : np.random.Generator

    Returns
    -------
    (min(n, m),) int64, ascending
    """
    m = len(points)
    k = min(int(n), m)
    if voxel <= 0:
        return np.sort(rng.choice(m, size=k, replace=False))
    _, cell = np.unique(np.floor(np.asarray(points) / voxel).astype(np.int64), axis=0, return_inverse=True)
    cell = cell.reshape(-1)
    cell_priority = rng.permutation(int(cell.max()) + 1)[cell]
    point_priority = rng.random(m)
    by_cell = np.lexsort((point_priority, cell))
    start = np.searchsorted(cell[by_cell], np.arange(int(cell.max()) + 1))
    rank = np.empty(m, dtype=np.int64)
    rank[by_cell] = np.arange(m) - start[cell[by_cell]]  # 0 for each voxel's first point, 1 for its second …
    return np.sort(np.lexsort((cell_priority, rank))[:k])


def sample_origins(scene: Segmentation, points: np.ndarray, n: int, voxel: float,
                   rng: np.random.Generator) -> np.ndarray:
    """``min(n, object points)`` distinct indices of ``points`` (the segmented cloud) on the clusters, ascending.

    Drawn by :func:`stratified_sample` with the store's ``origin_voxel``.
    """
    objects = scene.object_points
    return objects[stratified_sample(points[objects], n, voxel, rng)]


def sampled_candidates(
    index: np.ndarray, origins: np.ndarray, normals: np.ndarray, table_normal: np.ndarray,
    standoffs: np.ndarray, n_rolls: int,
) -> SampledCandidates:
    """The grasps of sampled template origins.

    Parameters
    ----------
    index : (g,) int
        Cloud indices of the origins (:func:`sample_origins`).
    origins : (g, 3) float, metres
    normals : (g, 3) float
        Outward unit normals at the origins (oriented to the viewpoint).
    table_normal : (3,) float
        Fixes roll 0's closing direction (horizontal, as in the store).
    standoffs : (s,) float, metres
    n_rolls : int
    """
    frames = frames_from_normals(normals, up=table_normal)
    return SampledCandidates(index=np.asarray(index), origins=origins, frames=frames,
                             poses=grasp_poses(origins, frames, np.asarray(standoffs), n_rolls))


def link_templates(
    points: np.ndarray, poses: np.ndarray, standoffs: np.ndarray, *, reach: float, axis_radius: float,
    tree: cKDTree | None = None,
) -> tuple[ClientTemplates, list[str | None]]:
    """Link hand poses to templates on the observed surface where they can be.

    Parameters
    ----------
    points : (n, 3) float, metres
        The observed cloud, the poses' frame.
    poses : (k, 4, 4) float
        Hand frames at closing (TCP origin, +z approach).
    standoffs : (s,) float, metres
        The store's TCP depths.
    reach : float, metres
        The axis is searched for the surface within ``±reach`` of the TCP (the template height).
    axis_radius : float, metres
        Points this close to the approach axis count as on it.
    tree : cKDTree, optional
        Over ``points`` (built here when not given).

    Returns
    -------
    linked : ClientTemplates
        Every pose's template (origin and depth NaN where it has none).
    problems : list of str or None, (k,)
        Why a pose has no template: the approach axis meets no observed point within reach, or
        too few observed points lie around its origin; None where it has one.
    """
    origins, depth = np.full((len(poses), 3), np.nan), np.full(len(poses), np.nan)
    problems: list[str | None] = [None] * len(poses)
    tree = cKDTree(points) if tree is None else tree
    # the cylinder about the axis segment is covered by balls centred on it, axis_radius apart
    steps = np.linspace(-reach, reach, int(np.ceil(2 * reach / axis_radius)) + 1)
    centres = poses[:, None, :3, 3] + steps[None, :, None] * poses[:, None, :3, 2]
    balls = tree.query_ball_point(centres.reshape(-1, 3), float(np.hypot(axis_radius, axis_radius / 2)))
    lengths = np.fromiter(map(len, balls), dtype=np.int64, count=len(balls))
    found = np.fromiter(itertools.chain.from_iterable(balls), dtype=np.int64, count=int(lengths.sum()))
    pair = np.unique(np.repeat(np.arange(len(balls)) // len(steps), lengths) * len(points) + found)
    owner, index = pair // len(points), pair % len(points)
    local = np.einsum("pi,pij->pj", points[index] - poses[owner, :3, 3], poses[owner, :3, :3])
    on_axis = (np.hypot(local[:, 0], local[:, 1]) <= axis_radius) & (np.abs(local[:, 2]) <= reach)
    first = np.full(len(poses), np.inf)  # the surface the approaching hand meets first
    np.minimum.at(first, owner[on_axis], local[on_axis, 2])
    hit = np.isfinite(first)
    origins[hit] = poses[hit, :3, 3] + first[hit, None] * poses[hit, :3, 2]
    depth[hit] = -first[hit]
    for i in np.flatnonzero(~hit):
        problems[i] = f"the approach axis meets no observed point within {reach:g} m of the TCP"
    linked = np.flatnonzero(np.isfinite(depth))
    near = tree.query_ball_point(origins[linked], reach, return_length=True) if len(linked) else []
    for i, count in zip(linked, near):
        if count < MIN_TEMPLATE_POINTS:
            problems[i] = f"{int(count)} observed points around its template origin; a template needs at least {MIN_TEMPLATE_POINTS}"
            origins[i], depth[i] = np.nan, np.nan
    gap = np.abs(np.nan_to_num(depth, nan=np.inf)[:, None] - np.asarray(standoffs)[None, :])
    standoff = np.argmin(gap, axis=1)
    return ClientTemplates(origins=origins, frames=poses[:, :3, :3].copy(), depth=depth, standoff=standoff), problems


def client_templates(
    points: np.ndarray, poses: np.ndarray, standoffs: np.ndarray, *, reach: float, axis_radius: float
) -> ClientTemplates:
    """:func:`link_templates` for client poses, every one of which must link.

    Raises
    ------
    InputError
        ``grasps.{i}``: the first pose without a template, and why.
    """
    linked, problems = link_templates(points, poses, standoffs, reach=reach, axis_radius=axis_radius)
    for i, problem in enumerate(problems):
        if problem is not None:
            raise InputError(f"grasps.{i}", problem)
    return linked
