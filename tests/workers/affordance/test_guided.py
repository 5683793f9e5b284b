"""[Veres20]'s guided network: views, mirrored physics, pooling, and the shared predict API.

Skipped without the optional ``graspdb[guided]`` extra (torch); the training here is one
epoch on a few small configurations (seconds), enough to check the plumbing, not the quality
(that is ``graspdb eval affordance --model guided``).
"""
from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from models_store.build.guided import attempt_views, fit_guided_model, object_frame_view  # noqa: E402
from models_store.build.suction import GRAVITY, SHAPES, simulate_dataset  # noqa: E402
from workers.affordance.features import Observation  # noqa: E402
from workers.affordance.guided import (  # noqa: E402
    GRID,
    PITCH,
    GuidedModel,
    TrainParams,
    Views,
    flip_views,
    pool,
    raster,
    to_pixels,
)
from workers.affordance.history import History  # noqa: E402
from workers.affordance.service import predict_affordance  # noqa: E402


@pytest.fixture(scope="module")
def small_dataset():
    return simulate_dataset(seed=0, attempts_per_config=8, configs_per_shape=2)


@pytest.fixture(scope="module")
def guided(small_dataset):
    model, losses = fit_guided_model(small_dataset, np.arange(small_dataset.n_configs), seed=0,
                                     params=TrainParams(epochs=1, threads=1))
    assert len(losses) == 1 and np.isfinite(losses[0])
    return model


def test_raster_centres_the_surface_and_marks_its_pixels():
    xy = SHAPES["square"].top_points()[:, :2]  # 80 × 80 mm
    centre = xy.mean(axis=0)
    image = raster(xy, centre)
    assert image.shape == (GRID, GRID) and set(np.unique(image)) == {-1.0, 1.0}
    # 80 mm at 8 mm a pixel: 10 × 10 occupied pixels, give or take the 0.75-pitch margin
    assert 100 <= (image > 0).sum() <= 144
    np.testing.assert_allclose(to_pixels(centre, centre), [GRID / 2 - 0.5] * 2)
    np.testing.assert_allclose(to_pixels(centre + [PITCH, 0.0], centre), [GRID / 2 + 0.5, GRID / 2 - 0.5])


def test_every_attempt_is_grasped_on_its_own_view(small_dataset):
    views = attempt_views(small_dataset, 3)
    ij = np.round(views.uv).astype(int)
    assert (views.images[np.arange(len(ij)), ij[:, 1], ij[:, 0]] > 0).all()
    # the views differ: the object lies at another yaw before each attempt
    assert not np.array_equal(views.images[0], views.images[1])


def test_a_flip_mirrors_the_readings_as_physics_does():
    r, force = np.array([0.03, -0.02, 0.01]), np.array([0.0, 0.0, -0.3 * GRAVITY])
    views = Views(np.zeros((1, GRID, GRID), np.float32), np.array([[3.0, 7.0]]),
                  np.concatenate([force, np.cross(r, force)])[None].astype(np.float32), np.array([True]))
    for horizontal, vertical, mirror in ((True, False, [-1, 1, 1]), (False, True, [1, -1, 1])):
        flipped = flip_views(views, horizontal, vertical)
        r_m, f_m = r * mirror, force * mirror
        np.testing.assert_allclose(flipped.ft[0], np.concatenate([f_m, np.cross(r_m, f_m)]), rtol=1e-6)
    both = flip_views(flip_views(views, True, True), True, True)
    np.testing.assert_array_equal(both.ft, views.ft)
    np.testing.assert_array_equal(both.uv, views.uv)
    np.testing.assert_array_equal(flip_views(views, True, False).uv, [[GRID - 1 - 3.0, 7.0]])


def test_pooling_averages_each_class_and_zeroes_an_empty_one():
    vectors = torch.tensor([[1.0, 0.0], [3.0, 2.0], [-4.0, 8.0]])
    index = np.array([[0, 1, 2], [2, -1, -1]])
    success = np.array([[True, True, False], [True, False, False]])
    pos, neg = pool(vectors, index, success)
    np.testing.assert_allclose(pos.numpy(), [[2.0, 1.0], [-4.0, 8.0]])
    np.testing.assert_allclose(neg.numpy(), [[-4.0, 8.0], [0.0, 0.0]])


def test_the_served_request_runs_on_the_guided_network(guided):
    points = SHAPES["L"].top_points() + np.array([0.3, -0.1, 0.0])
    centre = points.mean(axis=0)
    history = [{"position": list(centre), "force": [0, 0, -0.4 * GRAVITY], "torque": [0, 0, 0],
                "success": True}]
    answer = predict_affordance(guided, points, history, points[:9])
    assert len(answer["probabilities"]) == 9 and all(0 < p < 1 for p in answer["probabilities"])
    # the centre of mass and the mass come from the same physics prior as the boosted model's
    np.testing.assert_allclose(answer["com"]["position"][:2], centre[:2], atol=1e-9)
    assert answer["mass"]["value"] == pytest.approx(0.4)


def test_predict_rows_match_predict_and_saved_weights_load_back(guided, small_dataset, tmp_path):
    obs = Observation(small_dataset.shape(1).top_points())
    h = History(obs.points[[5, 40]], np.array([[0, 0, -2.0], [0, 0, 0]]),
                np.array([[0.01, 0.0, 0.0], [0, 0, 0]]), np.array([True, False]))
    p = guided.predict(obs, h, obs.xy)
    assert p.shape == (len(obs.xy),) and np.isfinite(p).all()
    guided.save(tmp_path)
    loaded = GuidedModel.load(tmp_path)
    np.testing.assert_array_equal(loaded.predict(obs, h, obs.xy), p)
    assert loaded.prior == guided.prior
    # the same map through the own-view API: one query view = the object frame, supports absent
    image, _, uv = object_frame_view(small_dataset, 1)
    np.testing.assert_allclose(guided.predict_views(guided.empty_views(), -np.ones((1, 1), int),
                                                    image[None], uv[None])[0],
                               guided.predict(obs, History.empty(), obs.xy), atol=1e-6)
