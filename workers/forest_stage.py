"""Store stage ``forests``: the served template classifiers and their leaf indexes (seed-000 §IV-C, D).

One :func:`workers.forest.fit_forest` per stand-off (seed-000 §V-B: "individually for each
stand-off"), with the paper's parameters, trained on every exemplar of the store, and the
leaf → exemplar index of each (:mod:`workers.leaf_index`). Layout under the store::

    forests/standoff_<s>.skops         RandomForestClassifier of stand-off s (skops, no pickle)
    forests/leaves_<s>/*.npy           its LeafIndex arrays
    forests/calibration_<s>/{x,y}.npy  its vote share -> success probability map (workers.calibration)

Calibration (issue 8): the map of stand-off s is fitted on out-of-fold votes — the objects
are split into ``CALIBRATION_FOLDS`` groups, a forest with the same parameters is trained on all
but one group and scores the executable grasps of that one (:func:`cross_fitted_calibration`)
— so every vote it learns from is out-of-sample, as a served forest's is on a new object, and
every object contributes. With a dozen objects a split, a map fitted on one split (the
validation objects only) learns that split's objects, not the population: measured on the test
split it came out *worse* than the raw votes. Simplification, named: the map is then applied to
the served forest, which has seen all the objects; the evaluation (``graspdb eval calibration``)
cross-fits over the train and validation objects and measures on the test split.

Simplification, named: the served forests learn from *every* object — all four sets and all
three splits. seed-000's "all" set (small ∪ medium ∪ large, train split) is for measuring; a
service has nothing to hold out, and bottles are household objects too. The evaluations
(``graspdb eval``) fit their own per-set forests on the train split.
"""
from __future__ import annotations

import time
from functools import partial
from pathlib import Path
from typing import Callable

import numpy as np
from tqdm import tqdm

from models_store.store import Store, load_array, save_arrays
from workers.calibration import Calibration, fit_calibration, object_folds
from workers.forest import FOREST_PARAMS, exemplar_features, exemplar_table, fit_forest, positive_probability, save_forest
from workers.leaf_index import build_leaf_index, save_leaf_index

STAGE = "forests"
#: Trees fitted in parallel while a store is built (-1: every core).
BUILD_JOBS = -1
#: Object folds of the calibration's cross-fitting.
CALIBRATION_FOLDS = 4
#: Fits a model on ``(X, y)`` and returns its p(l = 1 | X) function.
Scorer = Callable[[np.ndarray, np.ndarray], Callable[[np.ndarray], np.ndarray]]


def forest_file(root: Path, standoff: int) -> Path:
    """The skops file of stand-off ``standoff``'s forest in store ``root``."""
    return Path(root) / STAGE / f"standoff_{standoff}.skops"


def leaf_dir(root: Path, standoff: int) -> Path:
    """The leaf index directory of stand-off ``standoff``'s forest in store ``root``."""
    return Path(root) / STAGE / f"leaves_{standoff}"


def calibration_dir(root: Path, standoff: int) -> Path:
    """The calibration map directory of stand-off ``standoff`` in store ``root``."""
    return Path(root) / STAGE / f"calibration_{standoff}"


def load_calibration(root: Path, standoff: int) -> Calibration:
    """The stored calibration map of stand-off ``standoff``."""
    d = calibration_dir(root, standoff)
    return Calibration(np.asarray(load_array(d / "x.npy")), np.asarray(load_array(d / "y.npy")))


def forest_scorer(random_state: int, n_jobs: int = 1) -> Scorer:
    """A :data:`Scorer` of forests with :data:`workers.forest.FOREST_PARAMS` and their vote share."""
    return lambda X, y: partial(positive_probability, fit_forest(X, y, random_state=random_state, n_jobs=n_jobs))


def cross_fitted_calibration(X: np.ndarray, y: np.ndarray, group: np.ndarray, fit_rows: np.ndarray,
                             calibration_rows: np.ndarray, random_state: int, n_folds: int = 4,
                             n_jobs: int = 1, scorer: Scorer | None = None) -> Calibration:
    """Isotonic map of out-of-fold forest votes to labels, folds by object.

    The objects of ``calibration_rows`` are dealt into ``n_folds`` folds (random order from
    ``random_state``); for each fold a forest is trained on the ``fit_rows`` of the other folds'
    objects (and of objects in no fold) and scores the fold's ``calibration_rows``; the pooled
    (vote, label) pairs are fitted by :func:`workers.calibration.fit_calibration`.

    Parameters
    ----------
    X : (e, d) float32
        Exemplar features.
    y : (e,) {0, 1}
        Labels of one stand-off.
    group : (e,) int
        Object of each exemplar.
    fit_rows : (k,) int
        Rows the forests may train on.
    calibration_rows : (m,) int
        Rows the map is fitted on (e.g. the executable grasps).
    random_state : int
        Seed of the fold assignment and of the forests.
    n_folds : int
    n_jobs : int
        Trees fitted in parallel.
    scorer : callable ``(X_fit, y_fit) -> (X -> (n,) probability)``, optional
        The model whose out-of-fold probabilities are mapped, fitted per fold; default:
        :func:`forest_scorer` (``random_state``, ``n_jobs``).
    """
    scorer = scorer or forest_scorer(random_state, n_jobs)
    objects = np.unique(group[calibration_rows])
    fold = object_folds(group, objects, n_folds, random_state)
    votes, labels = [], []
    for f in range(min(n_folds, len(objects))):
        train = fit_rows[fold[fit_rows] != f]
        held = calibration_rows[fold[calibration_rows] == f]
        votes.append(scorer(X[train], y[train])(X[held]))
        labels.append(y[held])
    if not votes:
        return fit_calibration(np.array([]), np.array([]))
    return fit_calibration(np.concatenate(votes), np.concatenate(labels))


def forest_seed(seed: int, standoff: int) -> int:
    """The forest's ``random_state``, derived from the store seed (builds are reproducible)."""
    return int(np.random.SeedSequence([seed, 3, standoff]).generate_state(1)[0])


def forests_stage(root: Path, config, manifest: dict, progress: bool) -> dict:
    """Fit, save and index one forest per stand-off (a :data:`models_store.build.Stage`).

    Parameters
    ----------
    root : Path
        The store being built (exemplars consolidated, manifest not yet written).
    config : BuildConfig
    manifest : dict
        The manifest in progress (objects, probe pairs, stand-offs).
    progress : bool
        Show a progress bar.

    Returns
    -------
    dict
        The manifest's ``models.forests`` entry: parameters, training rows and positives per
        stand-off, fit seconds.
    """
    t0 = time.time()
    store = Store(root, manifest)  # the build verifies everything once the manifest is written
    table = exemplar_table(store)
    X = exemplar_features(store)
    positives, calibration_rows = [], []
    every = np.arange(len(X))
    for s in tqdm(range(len(table.standoffs)), desc="store: forests", unit="forest", disable=not progress):
        y = np.asarray(table.label[:, s])
        # the build has the machine to itself: trees in parallel (same trees), then served single-threaded
        forest = fit_forest(X, y, random_state=forest_seed(config.seed, s), n_jobs=BUILD_JOBS).set_params(n_jobs=1)
        save_forest(forest, forest_file(root, s))
        save_leaf_index(build_leaf_index(forest, X), leaf_dir(root, s))
        executable = np.flatnonzero(np.isfinite(np.asarray(table.depth[:, s])))
        calibration = cross_fitted_calibration(X, y, np.asarray(table.object), every, executable,
                                               forest_seed(config.seed, s), CALIBRATION_FOLDS, BUILD_JOBS)
        save_arrays(calibration_dir(root, s), calibration.arrays())
        positives.append(int(y.sum()))
        calibration_rows.append(int(len(executable)))
    return {
        "params": dict(FOREST_PARAMS),
        "standoffs": [float(s) for s in table.standoffs],
        "training_rows": int(len(X)),
        "training_positives": positives,
        "training": "every exemplar (all sets, all splits)",
        "calibration": f"isotonic, on out-of-fold votes ({CALIBRATION_FOLDS} folds by object) of every executable grasp",
        "calibration_rows": calibration_rows,
        "seconds": round(time.time() - t0, 1),
    }
