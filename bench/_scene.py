"""The view both speed benchmarks measure on: a procedural mug on the table, one noisy render."""
from __future__ import annotations

import numpy as np
import trimesh

from models_store.build.catalog import generate_object
from models_store.build.sensor import View, render_view, sample_viewpoints
from workers.shared.resting import stable_poses


def mug_view(seed: int) -> tuple[trimesh.Trimesh, View, np.random.Generator]:
    """The mug (table frame), its rendered view and the generator, advanced past the render."""
    rng = np.random.default_rng(seed)
    mesh, _ = generate_object("mug", rng)
    T, _ = stable_poses(mesh, 1, rng)[0]
    mesh.apply_transform(T)
    target = mesh.bounds.mean(axis=0)
    view = render_view(mesh, sample_viewpoints(1, rng, target=target)[0], target, rng)
    return mesh, view, rng


#: Side of the table (m) of a full frame: wide enough that the table fills every pixel.
FRAME_TABLE_SIZE = 8.0


def mug_frame(seed: int) -> tuple[trimesh.Trimesh, View, np.random.Generator]:
    """The same mug as :func:`mug_view` in a full 640×480 frame: no crop, the table in every pixel.

    The camera is :func:`mug_view`'s (same generator draws), the table ``FRAME_TABLE_SIZE`` wide
    and the crop cylinder wider than it, so every return of the store's sensor model is kept
    (≥ 300,000 points: what a robot's depth camera sends).
    """
    rng = np.random.default_rng(seed)
    mesh, _ = generate_object("mug", rng)
    T, _ = stable_poses(mesh, 1, rng)[0]
    mesh.apply_transform(T)
    target = mesh.bounds.mean(axis=0)
    view = render_view(mesh, sample_viewpoints(1, rng, target=target)[0], target, rng,
                       table_size=FRAME_TABLE_SIZE, crop_radius=FRAME_TABLE_SIZE)
    return mesh, view, rng
