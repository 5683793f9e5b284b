"""The object sets and splits every method and evaluation shares ([Bohg16] §V-B).

``bottles`` (the "toy" set) holds the bottle category; every other object is ``small``,
``medium`` or ``large`` by its largest extent (the catalog decides, models_store.build.catalog).
The evaluation set ``all`` is small ∪ medium ∪ large, bottles excluded as in the paper. Each set
is split per object instance into train / validation / test.
"""
from __future__ import annotations

from models_store.errors import InputError

SETS: tuple[str, ...] = ("bottles", "small", "medium", "large")
SPLITS: tuple[str, ...] = ("train", "validation", "test")
EVAL_SETS: tuple[str, ...] = SETS + ("all",)


def in_eval_set(obj_set: str, eval_set: str) -> bool:
    """Whether an object of set ``obj_set`` belongs to evaluation set ``eval_set``.

    ``eval_set`` is one of :data:`EVAL_SETS`; ``"all"`` is small ∪ medium ∪ large (bottles
    excluded, [Bohg16] §V-B).
    """
    if eval_set not in EVAL_SETS:
        raise InputError("eval_set", f"unknown set {eval_set!r}; known: {', '.join(EVAL_SETS)}")
    if eval_set == "all":
        return obj_set in ("small", "medium", "large")
    return obj_set == eval_set
