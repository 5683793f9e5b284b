"""The guarded approach: where the open hand stops above the table, and when a grasp is dropped."""
from __future__ import annotations

import numpy as np
import pytest

from workers.shared.execution import box_corners, guarded_stop, table_backoff
from workers.shared.gripper import Gripper

GRIPPER = Gripper()  # 45 mm fingers centred on the TCP: tips 22.5 mm ahead of it
UP = np.array([0.0, 0.0, 1.0])


def top_down(tcp_height: float) -> np.ndarray:
    """A hand approaching straight down (+z = −table normal), closing along x, TCP at the height given."""
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[2, 3] = tcp_height
    return T[None]


def test_a_hand_high_above_the_table_reaches_its_standoff():
    stop = guarded_stop(top_down(0.10), 0.02, GRIPPER, UP, 0.0, 0.003)
    assert stop.backoff[0] == 0.0 and stop.depth[0] == pytest.approx(0.02) and stop.reachable[0]
    np.testing.assert_allclose(stop.poses[0], top_down(0.10)[0])


def test_top_down_on_a_flat_object_stops_with_the_finger_tips_at_the_clearance():
    # surface 10 mm above the table, TCP planned 20 mm behind it: tips would be 32.5 mm below the surface
    stop = guarded_stop(top_down(0.01 - 0.02), 0.02, GRIPPER, UP, 0.0, 0.003)
    tips = stop.poses[0, 2, 3] - GRIPPER.finger_length / 2
    assert tips == pytest.approx(0.003)
    assert stop.depth[0] == pytest.approx(0.01 - 0.003 - 0.0225)  # the surface 15.5 mm above the TCP
    assert stop.reachable[0]  # still within the 22.5 mm half pad


def test_a_stop_that_leaves_the_surface_beyond_the_finger_pads_is_not_a_grasp():
    # with a 50 mm clearance the whole 45 mm pad stops above a surface 10 mm high: nothing to close on
    stop = guarded_stop(top_down(0.01 - 0.02), 0.02, GRIPPER, UP, 0.0, 0.05)
    assert stop.depth[0] == pytest.approx(0.01 - 0.05 - 0.0225)
    assert not stop.reachable[0]


def test_a_side_approach_with_a_corner_below_the_clearance_cannot_back_off():
    T = np.eye(4)
    T[:3, :3] = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # +z along x: horizontal
    T[2, 3] = 0.03  # the +x (here: down) finger's outer face 52.5 mm below the TCP
    assert table_backoff(T[None], GRIPPER, UP, 0.0, 0.003)[0] == np.inf
    assert not guarded_stop(T[None], 0.02, GRIPPER, UP, 0.0, 0.003).reachable[0]


def test_backoff_on_a_tilted_table_plane_is_the_lowest_corners_deficit_over_the_descent_rate():
    # plane z = 0.1 written as normal · p + offset = 0; a hand approaching 60° from the normal
    angle = np.deg2rad(60.0)
    z = np.array([np.sin(angle), 0.0, -np.cos(angle)])
    x = np.array([np.cos(angle), 0.0, np.sin(angle)])
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, np.cross(z, x), z, [0.0, 0.0, 0.12]
    delta = table_backoff(T[None], GRIPPER, UP, -0.1, 0.003)[0]
    moved = T.copy()
    moved[:3, 3] -= delta * z
    heights = (box_corners(GRIPPER.boxes()) @ moved[:3, :3].T + moved[:3, 3])[:, 2] - 0.1
    assert delta > 0 and heights.min() == pytest.approx(0.003, abs=1e-9)
