"""Grasp examples: several positives on each train object, per preshape (top, side), objects stratified over categories ([Detry13] §III-A)."""
from __future__ import annotations

import numpy as np

from models_store.exemplars import exemplar_table
from models_store.store import Store
from workers.prototypes.examples import (
    MIN_PROBABILITY,
    PER_OBJECT,
    PRESHAPES,
    TOP_ANGLE_DEG,
    approach_preshape,
    select_examples,
    stratified_order,
)


def test_stratified_order_interleaves_groups_and_their_subgroups():
    groups = np.array(["a"] * 6 + ["b"] * 2)
    objects = np.array([0, 0, 0, 1, 1, 1, 2, 2])
    order = stratified_order(groups, objects, np.random.default_rng(0))
    assert sorted(order) == list(range(8))
    first = groups[order[:4]]
    assert sorted(first) == ["a", "a", "b", "b"]  # round-robin over groups
    a_rows = [i for i in order if groups[i] == "a"]
    assert len(set(objects[a_rows[:2]])) == 2  # and over a group's objects


def test_examples_are_four_high_probability_train_positives_on_each_object_of_a_preshape(tiny_store):
    store = Store.open(tiny_store)
    table = exemplar_table(store)
    ex = select_examples(store, 32, seed=0)
    assert (table.split[ex.row] == "train").all() and (ex.probability >= MIN_PROBABILITY).all()
    assert np.allclose(ex.probability, np.asarray(table.probability)[ex.row, ex.standoff])
    assert np.allclose(ex.T_object_hand, table.grasp_matrix[ex.row, ex.standoff])
    assert ex.preshape_names == PRESHAPES and set(ex.preshape) <= {0, 1}
    down = -(ex.T_table_object @ ex.T_object_hand)[:, 2, 2]  # approach axis · (−z), table frame
    assert ((down >= np.cos(np.radians(TOP_ANGLE_DEG))) == (ex.preshape == 0)).all()
    for s in (0, 1):
        objects, counts = np.unique(ex.object_id[ex.preshape == s], return_counts=True)
        assert 1 <= len(objects) <= 8 and (counts == PER_OBJECT).all()
        assert len(set(ex.row[ex.preshape == s])) == PER_OBJECT * len(objects)  # distinct templates
    assert np.allclose(ex.T_table_object[:, 3], [0, 0, 0, 1])
    assert np.allclose(approach_preshape(ex.T_table_object @ ex.T_object_hand), ex.preshape)
    again = select_examples(store, 32, seed=0)
    assert np.array_equal(ex.row, again.row) and np.array_equal(ex.standoff, again.standoff)


def test_a_grasp_is_top_within_45_degrees_of_straight_down_and_side_beyond():
    from scipy.spatial.transform import Rotation

    down = np.diag([1.0, -1.0, -1.0])  # hand +z along −z of the table
    poses = np.tile(np.eye(4), (4, 1, 1))
    for i, tilt in enumerate((0.0, 40.0, 50.0, 90.0)):
        poses[i, :3, :3] = Rotation.from_euler("x", tilt, degrees=True).as_matrix() @ down
    assert approach_preshape(poses).tolist() == [0, 0, 1, 1]
