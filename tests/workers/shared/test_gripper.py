"""Gripper model: the default hand geometry, description files, pre-grasp poses."""
from __future__ import annotations

import json

import numpy as np
import pytest

from models_store.errors import GripperError
from workers.shared.gripper import Gripper


def test_default_boxes_match_the_design_hand():
    fingers_and_palm = Gripper().boxes()
    left, right, palm = fingers_and_palm
    np.testing.assert_allclose(left, [[-0.0525, -0.01, -0.0225], [-0.0425, 0.01, 0.0225]])
    np.testing.assert_allclose(right, [[0.0425, -0.01, -0.0225], [0.0525, 0.01, 0.0225]])
    np.testing.assert_allclose(palm, [[-0.0525, -0.01, -0.0425], [0.0525, 0.01, -0.0225]])


def test_partly_closed_fingers_move_and_the_palm_stays():
    boxes = Gripper().boxes(aperture=0.04)
    assert boxes[0, 1, 0] == pytest.approx(-0.02) and boxes[1, 0, 0] == pytest.approx(0.02)
    np.testing.assert_allclose(boxes[2], Gripper().boxes()[2])


def test_pregrasp_backs_off_along_the_approach_axis_by_standoff_half_finger_and_clearance():
    pose = np.eye(4)
    pose[:3, :3] = [[0, 0, 1], [0, 1, 0], [-1, 0, 0]]  # columns x, y, z: approach (z) along world +x
    pose[:3, 3] = [0.1, 0.2, 0.3]
    pre = Gripper().pregrasp(pose, 0.02)
    np.testing.assert_allclose(pre[:3, 3], [0.1 - (0.02 + 0.0225 + 0.01), 0.2, 0.3])
    np.testing.assert_allclose(pre[:3, :3], pose[:3, :3])


def test_yaml_and_json_files_round_trip(tmp_path):
    hand = Gripper(max_aperture=0.1, finger_width=0.025, finger_thickness=0.012, finger_length=0.05,
                   palm_depth=0.03, grip_force=60.0)
    (tmp_path / "hand.json").write_text(json.dumps(hand.to_dict()))
    (tmp_path / "hand.yaml").write_text("\n".join(f"{k}: {v}" for k, v in hand.to_dict().items()))
    assert Gripper.from_file(tmp_path / "hand.json") == hand
    assert Gripper.from_file(tmp_path / "hand.yaml") == hand


@pytest.mark.parametrize(
    "text, message",
    [
        ("max_aperture: 0.085\nfinger_width: 0.02\nfinger_thickness: 0.01\nfinger_length: 0.045\n", "palm_depth"),
        ("max_aperture: -0.085\nfinger_width: 0.02\nfinger_thickness: 0.01\nfinger_length: 0.045\npalm_depth: 0.02\n",
         "max_aperture: must be a finite number > 0"),
        ("max_aperture: 85\nfinger_width: 0.02\nfinger_thickness: 0.01\nfinger_length: 0.045\npalm_depth: 0.02\n",
         "millimetres"),
        ("max_aperture: 0.085\nfinger_width: 0.02\nfinger_thickness: 0.01\nfinger_length: 0.045\npalm_depth: 0.02\n"
         "fingers: 3\n", "unknown gripper field"),
        ("[1, 2", "not valid YAML"),
    ],
)
def test_bad_gripper_files_are_refused_naming_the_file_and_the_problem(tmp_path, text, message):
    path = tmp_path / "hand.yaml"
    path.write_text(text)
    with pytest.raises(GripperError, match=message) as err:
        Gripper.from_file(path)
    assert str(path) in str(err.value)
