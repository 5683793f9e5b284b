"""The affordance request function: answers with the wire shapes, refuses bad input by field."""
from __future__ import annotations

import numpy as np
import pytest

from models_store.build.suction import GRAVITY, SHAPES
from models_store.errors import InputError
from workers.affordance.service import predict_affordance

POINTS = SHAPES["L"].top_points() + np.array([0.3, -0.1, 0.0])  # on the table, z = 40 mm
CENTRE = POINTS.mean(axis=0)


def attempt(position=None, force=(0.0, 0.0, -0.8 * GRAVITY), torque=(0.0, 0.0, 0.0), success=True):
    return {"position": list(CENTRE if position is None else position), "force": list(force),
            "torque": list(torque), "success": success}


def test_answer_has_the_wire_shapes(affordance_model):
    answer = predict_affordance(affordance_model, POINTS, [attempt()], POINTS[:7])
    assert len(answer["probabilities"]) == 7
    assert all(0.0 <= p <= 1.0 for p in answer["probabilities"])
    cov = np.asarray(answer["com"]["covariance"])
    assert cov.shape == (3, 3) and np.allclose(cov, cov.T) and np.all(np.linalg.eigvalsh(cov) >= 0)
    # one exact lift with zero torque: the centre of mass is under the grasp, mid-height
    np.testing.assert_allclose(answer["com"]["position"], [CENTRE[0], CENTRE[1], 0.02], atol=1e-9)
    assert answer["mass"]["value"] == pytest.approx(0.8)
    assert np.min(np.linalg.norm(POINTS - answer["next_best"], axis=1)) < 1e-12


def test_without_query_points_every_object_point_is_scored(affordance_model):
    answer = predict_affordance(affordance_model, POINTS, [], None)
    assert len(answer["probabilities"]) == len(POINTS)


@pytest.mark.parametrize("points, field", [
    ([], "object.points"),
    (np.zeros((0, 3)), "object.points"),
    ([[0.0, 0.0]], "object.points"),
    ([[0.0, 0.0, np.nan]] * 4, "object.points"),
    ([[0.0, 0.0, 0.04]] * 5, "object.points"),  # all points coincide: no surface
])
def test_bad_or_empty_object_names_the_field(affordance_model, points, field):
    with pytest.raises(InputError) as err:
        predict_affordance(affordance_model, points, [], None)
    assert err.value.field == field


@pytest.mark.parametrize("history, field, message", [
    ([attempt(force=(0.0, 0.0, -1500.0))], "history[0].force", "exceeds 1000 N"),
    ([attempt(), attempt(torque=(150.0, 0.0, 0.0))], "history[1].torque", "exceeds 100 N·m"),
    ([attempt(force=(0.0, np.inf, 0.0))], "history[0].force", "NaN or infinite"),
    ([attempt(torque=(np.nan, 0.0, 0.0))], "history[0].torque", "NaN or infinite"),
    ([attempt(), attempt(position=CENTRE + [0.5, 0.0, 0.0])], "history[1].position", "cm from"),
    ([attempt(force=(0.0, -1.0))], "history[0].force", "3 components"),
    ([{"position": list(CENTRE), "force": [0, 0, -1], "torque": [0, 0, 0]}],
     "history[0].success", "required"),
    ([attempt(success="yes")], "history[0].success", "true or false"),
    (["not an attempt"], "history[0]", "must be an object"),
    ("nonsense", "history", "list of attempts"),
])
def test_bad_history_names_the_attempt_and_its_field(affordance_model, history, field, message):
    with pytest.raises(InputError) as err:
        predict_affordance(affordance_model, POINTS, history, None)
    assert err.value.field == field and message in err.value.message


def test_bad_query_points_name_the_field(affordance_model):
    with pytest.raises(InputError) as err:
        predict_affordance(affordance_model, POINTS, [], [[0.0, 1.0]])
    assert err.value.field == "query_points"


def test_history_as_columns_is_the_same_as_records(affordance_model):
    records = [attempt(), attempt(position=CENTRE + [0.02, 0.0, 0.0], force=(0, 0, 0), success=False)]
    columns = {k: [r[k] for r in records] for k in ("position", "force", "torque", "success")}
    a = predict_affordance(affordance_model, POINTS, records, POINTS[:5])
    b = predict_affordance(affordance_model, POINTS, columns, POINTS[:5])
    assert a == b


def test_dense_cloud_is_scored_at_the_training_density(affordance_model):
    coarse = SHAPES["square"].top_points(0.004)
    dense = SHAPES["square"].top_points(0.001)  # 6,400 points: resampled, queries per 4 mm cell
    history = [attempt(position=[0.05, 0.04, 0.04], force=(0, 0, -0.08 * GRAVITY),
                       torque=(0, -0.08 * GRAVITY * 0.01, 0))]
    a = predict_affordance(affordance_model, coarse, history, None)
    b = predict_affordance(affordance_model, dense, history, None)
    assert len(b["probabilities"]) == len(dense)
    np.testing.assert_allclose(b["com"]["position"], a["com"]["position"], atol=1e-9)
    nearest = np.argmin(np.linalg.norm(dense[:, None, :2] - coarse[None, :, :2], axis=2), axis=1)
    diff = np.abs(np.asarray(b["probabilities"]) - np.asarray(a["probabilities"])[nearest])
    assert diff.mean() < 0.05
    assert np.min(np.linalg.norm(dense - b["next_best"], axis=1)) < 1e-12
