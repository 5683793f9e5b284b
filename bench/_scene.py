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
