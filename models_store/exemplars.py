"""The store's exemplars: one row per base template × roll, with its object's catalog facts."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from models_store.errors import InputError
from models_store.sets import SPLITS, in_eval_set
from models_store.store import Store


@dataclass(frozen=True)
class ExemplarTable:
    """The store's exemplars (one row per base template × roll) with their objects' catalog facts.

    Attributes
    ----------
    object_ids : (o,) str
        Manifest order; ``object`` indexes into it (and into the other ``object_*`` arrays).
    object_category, object_set, object_split : (o,) str
        Catalog category, [Bohg16] set (:data:`SETS`) and split (:data:`SPLITS`) of each object.
    object : (e,) int32
        Object index of each exemplar.
    template : (e,) int32
        Global base-template index (``template_offsets`` of the store maps it to the object's
        ``objects/<id>/templates.npy`` row).
    view : (e,) int16
        View index within the object.
    roll : (e,) int8
        Roll index, ``roll · 2π / n_rolls`` about the template's +z.
    grasp_matrix : (e, s, 4, 4) float32
        Hand pose at closing per stand-off where the guarded approach stops, metres,
        **object frame**.
    depth : (e, s) float32
        TCP depth of that pose behind the template origin, metres (NaN: unreachable, not a grasp).
    label : (e, s) uint8
        Binary grasp label per stand-off (labeller, full mesh).
    probability : (e, s) float32
        Robust success probability per stand-off.
    standoffs : (s,) float, metres
    """

    object_ids: np.ndarray
    object_category: np.ndarray
    object_set: np.ndarray
    object_split: np.ndarray
    object: np.ndarray
    template: np.ndarray
    view: np.ndarray
    roll: np.ndarray
    grasp_matrix: np.ndarray
    depth: np.ndarray
    label: np.ndarray
    probability: np.ndarray
    standoffs: np.ndarray

    def __len__(self) -> int:
        return len(self.object)

    @property
    def category(self) -> np.ndarray:
        """(e,) str, category of each exemplar's object."""
        return self.object_category[self.object]

    @property
    def set(self) -> np.ndarray:
        """(e,) str, [Bohg16] set of each exemplar's object."""
        return self.object_set[self.object]

    @property
    def split(self) -> np.ndarray:
        """(e,) str, split of each exemplar's object."""
        return self.object_split[self.object]

    def rows(self, eval_set: str = "all", split: str | None = None) -> np.ndarray:
        """Exemplar rows of one evaluation set (``"all"`` = small ∪ medium ∪ large) and split.

        Parameters
        ----------
        eval_set : str
            One of :data:`EVAL_SETS`.
        split : str, optional
            One of :data:`SPLITS`; every split when None.

        Returns
        -------
        (k,) int64, ascending.
        """
        if split is not None and split not in SPLITS:
            raise InputError("split", f"unknown split {split!r}; known: {', '.join(SPLITS)}")
        keep = np.array([in_eval_set(s, eval_set) for s in self.object_set], dtype=bool)
        if split is not None:
            keep &= self.object_split == split
        return np.flatnonzero(keep[self.object])


def exemplar_table(store: Store) -> ExemplarTable:
    """All exemplars of a store with their objects' category, set and split.

    Parameters
    ----------
    store : Store

    Returns
    -------
    ExemplarTable
        Arrays memory-mapped from ``exemplars/`` where the store keeps them.
    """
    objects = store.manifest["objects"]
    return ExemplarTable(
        object_ids=np.array([o["id"] for o in objects]),
        object_category=np.array([o["category"] for o in objects]),
        object_set=np.array([o["set"] for o in objects]),
        object_split=np.array([o["split"] for o in objects]),
        object=store.array("exemplars/object"),
        template=store.array("exemplars/template"),
        view=store.array("exemplars/view"),
        roll=store.array("exemplars/roll"),
        grasp_matrix=store.array("exemplars/grasp_matrix"),
        depth=store.array("exemplars/depth"),
        label=store.array("exemplars/label"),
        probability=store.array("exemplars/probability"),
        standoffs=np.asarray(store.manifest["standoffs"], dtype=np.float64),
    )

