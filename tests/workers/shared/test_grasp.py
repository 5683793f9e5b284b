"""One grasp type for every answer: its wire form, and the API schemas checked against it."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from api.classify import GraspOut
from api.plan import PlannedGrasp
from api.prototypes import PrototypeGraspOut
from workers.shared.geometry import pose_to_matrix
from workers.shared.grasp import GRASP_FIELDS, AnswerGrasp
from workers.shared.gripper import Gripper

GOLDEN = Path(__file__).parents[2] / "integration" / "golden"


def test_the_pregrasp_backs_off_along_minus_z_and_the_width_is_the_aperture():
    T = np.eye(4)
    T[:3, 3] = [0.1, 0.2, 0.3]
    gripper = Gripper()
    doc = AnswerGrasp(T, 0.02, 0.7, {"roll": 3}).doc(gripper)
    assert list(doc)[:4] == list(GRASP_FIELDS) and doc["roll"] == 3
    assert doc["width"] == gripper.max_aperture == 0.085
    assert doc["score"] == 0.7 and doc["pose"]["position"] == pytest.approx([0.1, 0.2, 0.3])
    back = pose_to_matrix(doc["pregrasp"]["position"], doc["pregrasp"]["orientation"])
    assert back[:3, :3] == pytest.approx(np.eye(3))
    assert back[:3, 3] == pytest.approx(gripper.pregrasp(T, 0.02)[:3, 3])
    assert back[2, 3] < 0.3  # behind the grasp along its approach axis


@pytest.mark.parametrize("schema", [GraspOut, PrototypeGraspOut, PlannedGrasp])
def test_every_grasp_schema_has_the_common_fields(schema):
    assert set(GRASP_FIELDS) <= set(schema.model_fields)


@pytest.mark.parametrize("name, grasps, schema", [
    ("classify", lambda a: a["grasps"], GraspOut),
    ("prototypes", lambda a: [f["grasp"] for f in a["fits"]], PrototypeGraspOut),
    ("plan", lambda a: a["grasps"], PlannedGrasp),
])
def test_each_methods_answer_grasp_is_exactly_its_schema(name, grasps, schema):
    # the pinned answers (tests/integration/test_golden.py) are what AnswerGrasp.doc built
    answer = json.loads((GOLDEN / f"{name}.json").read_text())
    docs = grasps(answer)
    assert docs, f"the pinned {name} answer has no grasp"
    for doc in docs:
        assert set(doc) == set(schema.model_fields), name
        schema.model_validate(doc)
