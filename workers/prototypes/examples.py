"""Grasp examples, [Detry13] §III-A's "teacher": positive, high-probability store grasps on train objects.

An example is one store grasp with its object (mesh id, category), the object's resting pose in
the view it was sampled from (``T_table_object``), the hand pose at closing in the object frame
(``T_object_hand``, metres), its stand-off and its *preshape*, an index into :data:`PRESHAPES`:
how the hand is used, ``top`` (approach within :data:`TOP_ANGLE_DEG` of straight down) or
``side``. :func:`select_examples` takes train grasps with robust success probability ≥
``min_probability``, :data:`PER_OBJECT` on each of ``n_per_preshape / PER_OBJECT`` objects per
preshape, objects round-robin over categories in a seeded order, so parts can recur on an
object and across a category. Why: docs/methods/prototypes.md § Grasp examples.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from models_store.exemplars import ExemplarTable, exemplar_table
from models_store.store import Store

#: Robust success probability an example needs (the labeller's 8 perturbations + nominal:
#: 0.9 means at most one of nine poses failed).
MIN_PROBABILITY = 0.9
#: The two uses of the parallel-jaw hand the dictionary is learnt per (docs/methods/prototypes.md
#: § Preshapes): from above (rims, caps, box tops; the table never in the way) and from the side
#: (around a body, the lower finger near the table).
PRESHAPES = ("top", "side")
#: A grasp is ``top`` when its approach axis is within this angle of straight down (degrees).
TOP_ANGLE_DEG = 45.0
#: Examples per object: several grasps on one object, so a part recurs ([Detry13] §IV-A: 32 on 8).
PER_OBJECT = 4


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
        Index into ``preshape_names`` (:data:`PRESHAPES`).
    preshape_names : tuple of str
    standoff : (n,) int64
        Index of the store stand-off of the grasp.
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
    standoff: np.ndarray
    T_object_hand: np.ndarray
    T_table_object: np.ndarray
    probability: np.ndarray

    def __len__(self) -> int:
        return len(self.row)


def approach_preshape(T_table_hand: np.ndarray) -> np.ndarray:
    """Preshape index ``(n,)`` (:data:`PRESHAPES`) of hand poses ``(n, 4, 4)`` in the table frame (+z up).

    ``top`` (0) when the approach axis (hand +z) is within :data:`TOP_ANGLE_DEG` of −z, else ``side`` (1).
    """
    return np.where(-T_table_hand[:, 2, 2] >= np.cos(np.radians(TOP_ANGLE_DEG)), 0, 1).astype(np.int64)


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
                    per_object: int = PER_OBJECT, table: ExemplarTable | None = None) -> GraspExamples:
    """The grasp examples of the module docstring.

    Parameters
    ----------
    store : Store
    n_per_preshape : int
        Examples per preshape: ``per_object`` on each of ``n_per_preshape // per_object`` train
        objects (fewer when fewer objects have ``per_object`` qualifying grasps of the preshape).
    seed : int
    min_probability : float
    per_object : int
    table : ExemplarTable, optional
        The store's exemplar table, if already loaded.
    """
    table = exemplar_table(store) if table is None else table
    rng = np.random.default_rng(np.random.SeedSequence([seed, 9, 1]))
    probability = np.asarray(table.probability)
    rows = np.flatnonzero((table.split == "train") & (probability.max(axis=1) >= min_probability))
    standoff = np.argmax(probability[rows], axis=1)  # a template's better stand-off (the first on ties)
    T_table_object = np.stack([store.object_array(str(table.object_ids[table.object[r]]), "view_pose")[int(table.view[r])]
                               for r in rows]) if len(rows) else np.zeros((0, 4, 4))
    T_object_hand = np.asarray(table.grasp_matrix[rows, standoff], dtype=np.float64)
    preshape = approach_preshape(T_table_object @ T_object_hand)
    pick = []
    for s in range(len(PRESHAPES)):
        mine = np.flatnonzero(preshape == s)
        objects, counts = np.unique(table.object[rows[mine]], return_counts=True)
        eligible = objects[counts >= per_object]
        categories = np.asarray(table.object_category)[eligible]
        chosen = eligible[stratified_order(categories, eligible, rng)[: n_per_preshape // per_object]]
        for o in chosen:
            own = mine[table.object[rows[mine]] == o]
            pick += sorted(rng.choice(own, size=per_object, replace=False).tolist())
    pick = np.asarray(pick, dtype=np.int64)
    row = rows[pick]
    obj = np.asarray(table.object[row], dtype=np.int64)
    return GraspExamples(
        row=row.astype(np.int64),
        object_index=obj,
        object_id=np.asarray(table.object_ids)[obj],
        category=np.asarray(table.object_category)[obj],
        preshape=preshape[pick],
        preshape_names=PRESHAPES,
        standoff=standoff[pick].astype(np.int64),
        T_object_hand=T_object_hand[pick],
        T_table_object=np.asarray(T_table_object[pick], dtype=np.float64),
        probability=probability[row, standoff[pick]].astype(np.float64),
    )
