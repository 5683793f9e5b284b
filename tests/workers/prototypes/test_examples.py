"""Grasp examples: stratified over categories, positive, train only ([Detry13] §III-A)."""
from __future__ import annotations

import numpy as np

from models_store.exemplars import exemplar_table
from models_store.store import Store
from workers.prototypes.examples import MIN_PROBABILITY, select_examples, stratified_order


def test_stratified_order_interleaves_groups_and_their_subgroups():
    groups = np.array(["a"] * 6 + ["b"] * 2)
    objects = np.array([0, 0, 0, 1, 1, 1, 2, 2])
    order = stratified_order(groups, objects, np.random.default_rng(0))
    assert sorted(order) == list(range(8))
    first = groups[order[:4]]
    assert sorted(first) == ["a", "a", "b", "b"]  # round-robin over groups
    a_rows = [i for i in order if groups[i] == "a"]
    assert len(set(objects[a_rows[:2]])) == 2  # and over a group's objects


def test_examples_are_high_probability_train_positives_of_every_train_category(tiny_store):
    store = Store.open(tiny_store)
    table = exemplar_table(store)
    ex = select_examples(store, 8, seed=0)
    assert len(ex) == 16 and sorted(set(ex.preshape)) == [0, 1]
    assert (table.split[ex.row] == "train").all() and (ex.probability >= MIN_PROBABILITY).all()
    for s in (0, 1):
        eligible = (table.split == "train") & (np.asarray(table.probability[:, s]) >= MIN_PROBABILITY)
        assert set(ex.category[ex.preshape == s]) == set(table.category[eligible])
        assert np.allclose(ex.T_object_hand[ex.preshape == s], table.grasp_matrix[ex.row[ex.preshape == s], s])
    assert np.allclose(ex.T_table_object[:, 3], [0, 0, 0, 1])
    again = select_examples(store, 8, seed=0)
    assert np.array_equal(ex.row, again.row)
