"""Recognition recovers a known store object and its pose from a newly rendered view of it."""
from __future__ import annotations

import numpy as np
import open3d as o3d
import pytest

from models_store.build.sensor import NoiseModel, render_view, sample_viewpoints
from models_store.store import Store
from tests.store_views import object_of
from workers.fusion.model import load_resting
from workers.fusion.observation import observe
from workers.fusion.recognition import load_models, mean_distance, prune, recognise
from workers.shared.resting import stable_poses


@pytest.fixture(scope="module")
def store(tiny_store):
    return Store.open(tiny_store)


@pytest.fixture(scope="module")
def models(store):
    return load_models(store, load_resting(store))


def symmetric_pose_error(mesh, T_true: np.ndarray, T_est: np.ndarray) -> float:
    """Mean distance of the truly placed vertices to the surface placed by the estimate (ADD-S), m."""
    est = mesh.copy()
    est.apply_transform(T_est)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.asarray(est.vertices, np.float32)),
                        o3d.core.Tensor(np.asarray(est.faces, np.uint32)))
    truth = np.asarray(mesh.vertices) @ T_true[:3, :3].T + T_true[:3, 3]
    return float(scene.compute_distance(o3d.core.Tensor(truth.astype(np.float32))).numpy().mean())


@pytest.mark.parametrize("category, seed", [("mug", 3), ("box", 5), ("hammer", 1)])
def test_a_rendered_view_is_recognised_as_its_store_object_in_its_pose(store, models, category, seed):
    object_id = object_of(store, category)
    mesh = store.load_mesh(object_id)
    rng = np.random.default_rng(seed)
    T_true, _ = stable_poses(mesh, 1, rng)[0]
    placed = mesh.copy()
    placed.apply_transform(T_true)
    target = placed.bounds.mean(axis=0)
    view = render_view(placed, sample_viewpoints(1, rng, target=target)[0], target, rng,
                       noise=NoiseModel(**store.manifest["sensor"]))
    obs = observe(view.points, view.viewpoint)
    matches = recognise(obs.cluster, models)
    assert matches[0].object_id == object_id
    T_est = obs.T_cloud_table @ matches[0].T_table_object  # view table frame
    assert symmetric_pose_error(mesh, T_true, T_est) < 0.006
    assert matches[0].score < 0.006


def test_the_prune_bounds_registration_by_max_models_and_drops_misfits(store, models):
    box_id = object_of(store, "box")
    box = next(m for m in models if m.object_id == box_id)
    T = box.poses[0].T_rest
    points = np.asarray(box.samples.points) @ T[:3, :3].T + T[:3, 3]
    points = points[points[:, 2] > 0.005]  # what a sensor could see: not the bottom
    kept = prune(points, models, max_models=3)
    assert len(kept) <= 3 and box_id in [m.object_id for m, _ in kept]
    height = box.poses[0].height
    misfits = [m.object_id for m in models if min(abs(p.height - height) for p in m.poses) > 0.05]
    assert misfits and not set(misfits) & {m.object_id for m, _ in kept}  # no resting pose of theirs is that tall


def test_mean_distance_is_zero_on_the_surface_and_the_offset_off_it(models):
    model = models[0]
    T = model.poses[0].T_rest
    surface = np.asarray(model.samples.points) @ T[:3, :3].T + T[:3, 3]
    assert mean_distance(model, surface[:200], T) < 1e-4
    lifted = T.copy()
    lifted[2, 3] += 0.5  # the model far above the points: the distance is about the offset
    assert mean_distance(model, surface[:200], lifted) > 0.3
