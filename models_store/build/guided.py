"""Training views of [Veres20]'s guided network from the simulated suction dataset.

Each attempt is seen in its own view: the top surface observed before it (its pose on the
table), centred on the surface's centroid, table axes, with its grasp point and its wrist
readings in that table frame ([Veres20] §IV-A crops and centres each image the same way).
Needs the optional ``graspdb[guided]`` extra (torch); the store does not build this model.
"""
from __future__ import annotations

import numpy as np

from models_store.build.affordance import fit_physics_prior
from models_store.build.suction import SuctionDataset
from workers.affordance.guided import GuidedModel, TrainParams, Views, fit_guided, raster, reading, to_pixels


def attempt_views(dataset: SuctionDataset, config: int) -> Views:
    """Every attempt of ``config`` in its own view (module docstring)."""
    idx = dataset.attempts_of(config)
    images, uv = [], []
    for a in idx:
        T = dataset.pose(a)
        xy = dataset.observation(a)[:, :2]
        centre = xy.mean(axis=0)
        images.append(raster(xy, centre))
        grasp = dataset.attempt_grasp[a] @ T[:3, :3].T + T[:3, 3]
        uv.append(to_pixels(grasp[:2], centre))
    return Views(np.stack(images), np.asarray(uv), reading(dataset.attempt_force[idx],
                                                           dataset.attempt_torque[idx]),
                 dataset.attempt_success[idx])


def object_frame_view(dataset: SuctionDataset, config: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The configuration's top surface at yaw 0 (its object frame), for maps.

    Returns
    -------
    image : (GRID, GRID) float32
    xy : (n, 2) float, object frame, metres — the surface points (``shape.top_points()``)
    uv : (n, 2) float — their pixels in the image
    """
    xy = dataset.shape(config).top_points()[:, :2]
    centre = xy.mean(axis=0)
    return raster(xy, centre), xy, to_pixels(xy, centre)


def fit_guided_model(dataset: SuctionDataset, configs: np.ndarray, seed: int,
                     params: TrainParams = TrainParams(),
                     views: dict[int, Views] | None = None) -> tuple[GuidedModel, list[float]]:
    """Train the guided network on ``configs`` (the same physics prior as the boosted model's)."""
    prior = fit_physics_prior(dataset, configs, seed)
    views = views or {}
    train = [views[c] if c in views else attempt_views(dataset, c) for c in configs]
    return fit_guided(train, prior, seed, params)
