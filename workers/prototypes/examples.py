"""Grasp examples, [Detry13] §III-A's "teacher": positive, high-probability store grasps on train objects.

An example is one store grasp with its object (mesh id, category), the object's resting pose in
the view it was sampled from (``T_table_object``), the hand pose at closing in the object frame
(``T_object_hand``, metres) and its *preshape*: an index into ``preshape_names``, here the
hand's stand-offs. :func:`select_examples` takes train rows with robust success probability ≥
``min_probability``, ``n_per_preshape`` per preshape, round-robin over categories and objects in
a seeded order. Why: docs/methods/prototypes.md § Grasp examples.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from models_store.exemplars import ExemplarTable, exemplar_table
from models_store.store import Store

#: Robust success probability an example needs (the labeller's 8 perturbations + nominal:
#: 0.9 means at most one of nine poses failed).
MIN_PROBABILITY = 0.9


@dataclass(frozen=True)
class GraspExamples:
    """Selected grasp examples (one row each).

    Attributes
    ----------
    row : (n,) int64
        Exemplar row of the store (``exemplars/*``).
    object_index : (n,) int64
        Manifest index of the object.
    object_id, category : (n,) str
    preshape : (n,) int64
        Index into ``preshape_names``.
    preshape_names : tuple of str
    T_object_hand : (n, 4, 4) float
        Hand frame at closing, metres, object frame.
    T_table_object : (n, 4, 4) float
        The object's resting pose on the table in the grasp's view.
    probability : (n,) float
        Robust success probability.
    """

    row: np.ndarray
    object_index: np.ndarray
    object_id: np.ndarray
    category: np.ndarray
    preshape: np.ndarray
    preshape_names: tuple[str, ...]
    T_object_hand: np.ndarray
    T_table_object: np.ndarray
    probability: np.ndarray

    def __len__(self) -> int:
        return len(self.row)


def preshape_names(standoffs: np.ndarray) -> tuple[str, ...]:
    """One preshape name per stand-off, e.g. ``"standoff-0.008"`` (metres)."""
    return tuple(f"standoff-{float(s):.3f}" for s in standoffs)


def stratified_order(groups: np.ndarray, subgroups: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Indices ``(n,)`` interleaving groups round-robin, and within each group its subgroups.

    Parameters
    ----------
    groups, subgroups : (n,) array-like
        E.g. category and object of each candidate row.
    """
    def round_robin(lists: list[list[int]]) -> list[int]:
        out, depth = [], max((len(x) for x in lists), default=0)
        for k in range(depth):
            out += [x[k] for x in lists if k < len(x)]
        return out

    per_group = []
    for g in np.unique(groups):
        members = np.flatnonzero(groups == g)
        per_sub = [list(rng.permutation(members[subgroups[members] == s])) for s in np.unique(subgroups[members])]
        per_group.append(round_robin([per_sub[i] for i in rng.permutation(len(per_sub))]))
    return np.asarray(round_robin([per_group[i] for i in rng.permutation(len(per_group))]), dtype=np.int64)


def select_examples(store: Store, n_per_preshape: int, seed: int, *, min_probability: float = MIN_PROBABILITY,
                    table: ExemplarTable | None = None) -> GraspExamples:
    """The stratified grasp examples of the module docstring.

    Parameters
    ----------
    store : Store
    n_per_preshape : int
        Examples per preshape (fewer when the store has fewer qualifying rows).
    seed : int
    min_probability : float
    table : ExemplarTable, optional
        The store's exemplar table, if already loaded.
    """
    table = exemplar_table(store) if table is None else table
    rng = np.random.default_rng(np.random.SeedSequence([seed, 9, 1]))
    train = table.split == "train"
    chosen_rows, chosen_preshape = [], []
    for s in range(len(table.standoffs)):
        rows = np.flatnonzero(train & (np.asarray(table.probability[:, s]) >= min_probability))
        order = stratified_order(table.category[rows], table.object[rows], rng)
        pick = rows[order[:n_per_preshape]]
        chosen_rows.append(pick)
        chosen_preshape.append(np.full(len(pick), s, dtype=np.int64))
    row = np.concatenate(chosen_rows).astype(np.int64)
    preshape = np.concatenate(chosen_preshape)
    obj = np.asarray(table.object[row], dtype=np.int64)
    T_table_object = np.stack([store.object_array(str(table.object_ids[o]), "view_pose")[int(table.view[r])]
                               for o, r in zip(obj, row)]) if len(row) else np.zeros((0, 4, 4))
    return GraspExamples(
        row=row,
        object_index=obj,
        object_id=np.asarray(table.object_ids)[obj],
        category=np.asarray(table.object_category)[obj],
        preshape=preshape,
        preshape_names=preshape_names(table.standoffs),
        T_object_hand=np.asarray(table.grasp_matrix[row, preshape], dtype=np.float64),
        T_table_object=np.asarray(T_table_object, dtype=np.float64),
        probability=np.asarray(table.probability[row, preshape], dtype=np.float64),
    )
