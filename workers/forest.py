"""Random-forest template classifier over the store's exemplars (seed-000 §IV-B, §IV-C, §V-B).

An *exemplar* is one row of the store's consolidated ``exemplars/`` arrays: one base template
(one sampled surface point of one synthetic view of one object) under one roll of the hand.
Each exemplar carries one grasp per stand-off (``grasp_matrix (e, s, 4, 4)``, object frame),
each with the labeller's robust success probability and binary label.

:func:`exemplar_table` gathers those rows with their object's category, set and split;
:func:`exemplar_features` computes their 900-d probe features Φ (eq. 5–7) from the stored
base templates — a roll samples the base template at rotated probes
(:func:`workers.probes.probe_features`), so features are never stored, only recomputed;
:func:`fit_forest` trains one scikit-learn ``RandomForestClassifier`` (Gini, bootstrap,
§IV-C-2) for one stand-off's labels with the parameters of §V-B (:data:`FOREST_PARAMS`);
:func:`save_forest` / :func:`load_forest` store it with skops, never pickle.

Parallelism: forests are fitted with ``n_jobs=1`` unless the caller passes ``n_jobs``; the
service and the evaluations get parallelism from processes (Celery workers), and the build
machine's cores are shared.
"""
from __future__ import annotations

import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import skops.io as sio
from sklearn.ensemble import RandomForestClassifier

from models_store.catalog import EVAL_SETS, SETS, SPLITS, in_eval_set
from models_store.errors import InputError, StoreError
from models_store.store import Store
from workers.probes import probe_features

__all__ = [
    "FOREST_PARAMS", "SETS", "EVAL_SETS", "SPLITS", "ExemplarTable", "exemplar_table",
    "exemplar_features", "fit_forest", "positive_probability", "save_forest", "load_forest",
]

FOREST_PARAMS: dict = dict(n_estimators=15, criterion="gini", min_samples_leaf=5, max_features=60)
"""seed-000 §V-B: 15 trees, at least 5 training samples a leaf, 60 feature candidates a split."""

TRUSTED_TYPES: tuple[str, ...] = ("sklearn.tree._tree.Tree",)
"""The only non-default type a skops file of a RandomForestClassifier holds."""

FEATURE_CHUNK_ROWS = 8192
"""Exemplar rows per feature chunk: the gathered float32 templates of a chunk stay below ~250 MB."""


@dataclass(frozen=True)
class ExemplarTable:
    """The store's exemplars (one row per base template × roll) with their objects' catalog facts.

    Attributes
    ----------
    object_ids : (o,) str
        Manifest order; ``object`` indexes into it (and into the other ``object_*`` arrays).
    object_category, object_set, object_split : (o,) str
        Catalog category, seed-000 set (:data:`SETS`) and split (:data:`SPLITS`) of each object.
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
        """(e,) str, seed-000 set of each exemplar's object."""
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


def exemplar_features(store: Store, rows: np.ndarray | None = None) -> np.ndarray:
    """Probe features Φ (seed-000 eq. 5–7) of exemplar rows, from the stored base templates.

    Parameters
    ----------
    store : Store
    rows : (k,) int, optional
        Exemplar rows (any order, repeats allowed); every row when None.

    Returns
    -------
    (k, 3 · n_pairs) float32
        ``[φ_sur, φ_occ, φ_free]`` of each row's base template under its roll, metres, in the
        order of ``rows``.

    Notes
    -----
    Rows are processed per object and in chunks of :data:`FEATURE_CHUNK_ROWS` distinct base
    templates, so only the templates a chunk needs are read (memory-mapped float16) and the
    float32 work arrays stay bounded whatever ``len(rows)``.
    """
    pairs = np.asarray(store.manifest["probe_pairs"], dtype=np.float64)
    n_rolls = int(store.manifest["n_rolls"])
    template = store.array("exemplars/template")
    roll = store.array("exemplars/roll")
    offsets = np.asarray(store.array("exemplars/template_offsets"))
    rows = np.arange(len(template)) if rows is None else np.asarray(rows, dtype=np.int64).reshape(-1)
    if rows.size and (rows.min() < 0 or rows.max() >= len(template)):
        raise InputError("rows", f"exemplar rows must be in [0, {len(template)})")
    out = np.empty((len(rows), 3 * len(pairs)), dtype=np.float32)
    glob = np.asarray(template[rows], dtype=np.int64)
    rolls = np.asarray(roll[rows], dtype=np.int64)
    owner = np.searchsorted(offsets, glob, side="right") - 1
    object_ids = [o["id"] for o in store.manifest["objects"]]
    for i in np.unique(owner):
        mine = np.flatnonzero(owner == i)
        templates = store.object_array(object_ids[i], "templates")
        local = glob[mine] - offsets[i]
        for start in range(0, len(mine), FEATURE_CHUNK_ROWS):
            part = slice(start, start + FEATURE_CHUNK_ROWS)
            uniq, inverse = np.unique(local[part], return_inverse=True)
            phi = probe_features(np.asarray(templates[uniq], dtype=np.float32), pairs, n_rolls)
            out[mine[part]] = phi[inverse, rolls[mine[part]]]
    return out


def fit_forest(X: np.ndarray, y: np.ndarray, *, random_state: int, **params) -> RandomForestClassifier:
    """Train one template classifier (seed-000 §IV-C-2) on one stand-off's labels.

    Parameters
    ----------
    X : (n, f) float
        Probe features (:func:`exemplar_features`).
    y : (n,) int
        Binary grasp labels of one stand-off.
    random_state : int
        Seed of the bootstrap samples and the feature candidates.
    **params
        Override :data:`FOREST_PARAMS` (e.g. from the grid search) or pass other
        ``RandomForestClassifier`` arguments (``n_jobs``). An integer ``max_features`` larger
        than ``f`` is clipped to ``f`` (every feature a candidate), so small synthetic feature
        sets work with the paper's defaults.

    Returns
    -------
    RandomForestClassifier
    """
    X = np.asarray(X)
    y = np.asarray(y).reshape(-1)
    if X.ndim != 2 or len(X) != len(y) or not len(y):
        raise InputError("X", f"need a non-empty (n, f) matrix and (n,) labels, got {X.shape} and {y.shape}")
    settings = {"n_jobs": 1} | FOREST_PARAMS | params
    if isinstance(settings["max_features"], (int, np.integer)):
        settings["max_features"] = int(min(settings["max_features"], X.shape[1]))
    return RandomForestClassifier(random_state=random_state, **settings).fit(X, y)


def positive_probability(forest: RandomForestClassifier, X: np.ndarray) -> np.ndarray:
    """p(l = 1 | Φ) (seed-000 eq. 2, 8) of each row, ``(n,)`` float64 in [0, 1].

    sklearn averages the trees' leaf class fractions; a forest trained on one class only has
    one column, which this maps to 0 or 1.
    """
    proba = forest.predict_proba(X)
    classes = list(forest.classes_)
    if 1 in classes:
        return proba[:, classes.index(1)]
    return np.zeros(len(proba))


def save_forest(forest: RandomForestClassifier, path: Path) -> None:
    """Write a forest with skops (no pickle) to ``path`` (parent directories are created)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    sio.dump(forest, path)


def load_forest(path: Path) -> RandomForestClassifier:
    """Read a forest written by :func:`save_forest`, trusting only :data:`TRUSTED_TYPES`.

    Raises
    ------
    StoreError
        The file is missing or unreadable, holds types other than a forest's, or is not a
        ``RandomForestClassifier``.
    """
    path = Path(path)
    try:
        untrusted = sio.get_untrusted_types(file=path)
    except (OSError, ValueError, KeyError, zipfile.BadZipFile) as exc:
        raise StoreError(f"{path}: not a readable skops file ({exc})") from exc
    unexpected = sorted(set(untrusted) - set(TRUSTED_TYPES))
    if unexpected:
        raise StoreError(f"{path}: refuses to load types {unexpected}")
    try:
        forest = sio.load(path, trusted=list(untrusted))
    except Exception as exc:  # skops raises assorted errors for a corrupt archive
        raise StoreError(f"{path}: cannot load forest ({exc})") from exc
    if not isinstance(forest, RandomForestClassifier):
        raise StoreError(f"{path}: holds {type(forest).__name__}, not a RandomForestClassifier")
    return forest
