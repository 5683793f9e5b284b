"""Random-forest template classifier over the store's exemplars ([Bohg16] §IV-B, §IV-C, §V-B).

An *exemplar* is one row of the store's consolidated ``exemplars/`` arrays: one base template
(one sampled surface point of one synthetic view of one object) under one roll of the hand.
Each exemplar carries one grasp per stand-off (``grasp_matrix (e, s, 4, 4)``, object frame),
each with the labeller's robust success probability and binary label.

Their 900-d probe features Φ (eq. 5–7) are recomputed from the stored base templates, never
stored; :func:`fit_forest` trains one scikit-learn ``RandomForestClassifier`` (Gini, bootstrap,
§IV-C-2) per stand-off with §V-B's parameters (:data:`FOREST_PARAMS`), ``n_jobs=1`` by default;
skops, never pickle. Why: docs/methods/classify.md § The forests.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from sklearn.ensemble import RandomForestClassifier

from models_store.errors import InputError
from models_store.skops_file import load_trusted
from models_store.store import Store
from workers.classify.probes import probe_features

TRUSTED_TYPES: tuple[str, ...] = ("sklearn.tree._tree.Tree",)
"""The only non-default type a skops file of a RandomForestClassifier holds."""

FEATURE_CHUNK_ROWS = 8192
"""Exemplar rows per feature chunk: the gathered float32 templates of a chunk stay below ~250 MB."""


def exemplar_features(store: Store, rows: np.ndarray | None = None) -> np.ndarray:
    """Probe features Φ ([Bohg16] eq. 5–7) of exemplar rows, from the stored base templates.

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


def positive_probability(forest: RandomForestClassifier, X: np.ndarray) -> np.ndarray:
    """p(l = 1 | Φ) ([Bohg16] eq. 2, 8) of each row, ``(n,)`` float64 in [0, 1].

    sklearn averages the trees' leaf class fractions; a forest trained on one class only has
    one column, which this maps to 0 or 1.
    """
    proba = forest.predict_proba(X)
    classes = list(forest.classes_)
    if 1 in classes:
        return proba[:, classes.index(1)]
    return np.zeros(len(proba))


def load_forest(path: Path) -> RandomForestClassifier:
    """Read a forest written by :func:`save_forest`, trusting only :data:`TRUSTED_TYPES`.

    Raises
    ------
    StoreError
        The file is missing or unreadable, holds types other than a forest's, or is not a
        ``RandomForestClassifier``.
    """
    return load_trusted(path, TRUSTED_TYPES, RandomForestClassifier)
