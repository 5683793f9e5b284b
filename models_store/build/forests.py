"""Store stage ``forests``: fit the template classifiers, their leaf indexes and calibration maps.

One forest per stand-off ([Bohg16] §IV-C, §V-B: "individually for each stand-off"), trained on
every exemplar of the store, with its leaf → exemplar index (§IV-D) and an isotonic map of
out-of-fold votes to success (cross-fitted by object). What the stage writes and how a worker
reads it: workers.classify.artifacts. Why every object and why cross-fitted:
docs/methods/classify.md.
"""
from __future__ import annotations

from functools import partial
from pathlib import Path
from typing import Callable

import numpy as np
import skops.io as sio
from sklearn.ensemble import RandomForestClassifier
from sklearn.isotonic import IsotonicRegression
from tqdm import tqdm

from models_store.errors import InputError
from models_store.exemplars import exemplar_table
from models_store.store import Store, save_arrays
from workers.classify.artifacts import calibration_dir, forest_file, leaf_dir
from workers.classify.calibration import Calibration, object_folds
from workers.classify.forest import exemplar_features, positive_probability
from workers.classify.leaf_index import build_leaf_index, save_leaf_index

FOREST_PARAMS: dict = dict(n_estimators=15, criterion="gini", min_samples_leaf=5, max_features=60)
"""[Bohg16] §V-B: 15 trees, at least 5 training samples a leaf, 60 feature candidates a split."""

FEATURE_GRID = 0.0005
"""Metres. Forests are fitted on probe features rounded to this grid (binned); they predict on
raw features. Why 0.5 mm and what it costs: docs/methods/classify.md § Fitting on binned features."""

CALIBRATION_TREES = 4
"""Trees of each fold forest whose out-of-fold votes the isotonic map is fitted on
(docs/methods/classify.md § Calibration: the served forest keeps its 15)."""


def binned(X: np.ndarray, grid: float) -> np.ndarray:
    """``X`` rounded to multiples of ``grid`` (same units), float32; ``X`` itself when ``grid`` is 0.

    A tree fitted on binned features splits midway between two grid values its node holds:
    between neighbours that is a bin edge, where a raw feature goes the way its binned value does.
    """
    if not grid:
        return X
    return (np.round(np.asarray(X, dtype=np.float32) / np.float32(grid)) * np.float32(grid)).astype(np.float32)


def fit_forest(X: np.ndarray, y: np.ndarray, *, random_state: int, grid: float = FEATURE_GRID,
               **params) -> RandomForestClassifier:
    """Train one template classifier ([Bohg16] §IV-C-2) on one stand-off's labels.

    Parameters
    ----------
    X : (n, f) float
        Probe features (:func:`exemplar_features`), metres.
    y : (n,) int
        Binary grasp labels of one stand-off.
    random_state : int
        Seed of the bootstrap samples and the feature candidates.
    grid : float
        The trees are fitted on :func:`binned` features of this grid, metres (0: raw features).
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
    return RandomForestClassifier(random_state=random_state, **settings).fit(binned(X, grid), y)


def save_forest(forest: RandomForestClassifier, path: Path) -> None:
    """Write a forest with skops (no pickle) to ``path`` (parent directories are created)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    sio.dump(forest, path)



def fit_calibration(score: np.ndarray, success: np.ndarray) -> Calibration:
    """Isotonic fit of success on raw score.

    Parameters
    ----------
    score : (n,) float
        Raw scores of held-out grasps (e.g. forest vote shares).
    success : (n,) {0, 1}
        Their ground-truth outcomes (labeller).

    Returns
    -------
    Calibration
        The identity when ``n == 0`` or the outcomes are all equal to one value (nothing to learn
        a shape from: that value everywhere).
    """
    score = np.asarray(score, dtype=np.float64).reshape(-1)
    success = np.asarray(success, dtype=np.float64).reshape(-1)
    if not len(score):
        return Calibration(np.array([0.0, 1.0]), np.array([0.0, 1.0]))
    iso = IsotonicRegression(y_min=0.0, y_max=1.0, out_of_bounds="clip").fit(score, success)
    return Calibration(np.asarray(iso.X_thresholds_, dtype=np.float64), np.asarray(iso.y_thresholds_, dtype=np.float64))



#: Trees fitted in parallel while a store is built (-1: every core).
BUILD_JOBS = -1


#: Object folds of the calibration's cross-fitting.
CALIBRATION_FOLDS = 4


#: Fits a model on ``(X, y)`` and returns its p(l = 1 | X) function.
Scorer = Callable[[np.ndarray, np.ndarray], Callable[[np.ndarray], np.ndarray]]


def forest_scorer(random_state: int, n_jobs: int = 1, n_estimators: int = CALIBRATION_TREES,
                  grid: float = FEATURE_GRID) -> Scorer:
    """A :data:`Scorer` of forests of ``n_estimators`` trees fitted on ``grid``-binned features,
    otherwise :data:`FOREST_PARAMS`, and their vote share."""
    return lambda X, y: partial(positive_probability, fit_forest(X, y, random_state=random_state, n_jobs=n_jobs,
                                                                 n_estimators=n_estimators, grid=grid))


def cross_fitted_calibration(X: np.ndarray, y: np.ndarray, group: np.ndarray, fit_rows: np.ndarray,
                             calibration_rows: np.ndarray, random_state: int, n_folds: int = 4,
                             n_jobs: int = 1, scorer: Scorer | None = None,
                             fit_X: np.ndarray | None = None) -> Calibration:
    """Isotonic map of out-of-fold forest votes to labels, folds by object.

    The objects of ``calibration_rows`` are dealt into ``n_folds`` folds (random order from
    ``random_state``); for each fold a forest is trained on the ``fit_rows`` of the other folds'
    objects (and of objects in no fold) and scores the fold's ``calibration_rows``; the pooled
    (vote, label) pairs are fitted by :func:`workers.classify.calibration.fit_calibration`.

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
    fit_X : (e, d) float32, optional
        The features the fold models are fitted on, if not ``X`` (the store stage passes ``X``
        binned once for all its fits; the folds still score raw features, as a served forest does).
    """
    scorer = scorer or forest_scorer(random_state, n_jobs)
    objects = np.unique(group[calibration_rows])
    fold = object_folds(group, objects, n_folds, random_state)
    votes, labels = [], []
    for f in range(min(n_folds, len(objects))):
        train = fit_rows[fold[fit_rows] != f]
        held = calibration_rows[fold[calibration_rows] == f]
        votes.append(scorer((X if fit_X is None else fit_X)[train], y[train])(X[held]))
        labels.append(y[held])
    if not votes:
        return fit_calibration(np.array([]), np.array([]))
    return fit_calibration(np.concatenate(votes), np.concatenate(labels))


def forest_seed(seed: int, standoff: int) -> int:
    """The forest's ``random_state``, derived from the store seed (builds are reproducible)."""
    return int(np.random.SeedSequence([seed, 3, standoff]).generate_state(1)[0])


def forests_stage(root: Path, config, manifest: dict, progress: bool, grid: float = FEATURE_GRID,
                  calibration_trees: int = CALIBRATION_TREES) -> dict:
    """Fit, save and index one forest per stand-off (a :data:`models_store.build.pipeline.Stage`).

    Parameters
    ----------
    root : Path
        The store being built (exemplars consolidated, manifest not yet written).
    config : BuildConfig
    manifest : dict
        The manifest in progress (objects, probe pairs, stand-offs).
    progress : bool
        Show a progress bar.
    grid, calibration_trees : float, int
        :data:`FEATURE_GRID` and :data:`CALIBRATION_TREES`; other values only for the build bench's
        baseline (raw features, 15-tree fold forests: bench/build_scaling.py --stages).

    Returns
    -------
    dict
        The manifest's ``models.forests`` entry: parameters, training rows and positives per
        stand-off (:func:`models_store.build.pipeline.run_stage` adds its seconds).
    """
    store = Store(root, manifest)  # the build verifies everything once the manifest is written
    table = exemplar_table(store)
    X = exemplar_features(store)
    positives, calibration_rows = [], []
    X_fit = binned(X, grid)  # once for the stage's ten fits (same trees as binning in each)
    every = np.arange(len(X))
    for s in tqdm(range(len(table.standoffs)), desc="store: forests", unit="forest", disable=not progress):
        y = np.asarray(table.label[:, s])
        # the build has the machine to itself: trees in parallel (same trees), then served single-threaded
        forest = fit_forest(X_fit, y, random_state=forest_seed(config.seed, s), grid=0,
                            n_jobs=BUILD_JOBS).set_params(n_jobs=1)
        save_forest(forest, forest_file(root, s))
        save_leaf_index(build_leaf_index(forest, X), leaf_dir(root, s))
        executable = np.flatnonzero(np.isfinite(np.asarray(table.depth[:, s])))
        fold_forests = forest_scorer(forest_seed(config.seed, s), BUILD_JOBS, calibration_trees, grid=0)
        calibration = cross_fitted_calibration(X, y, np.asarray(table.object), every, executable,
                                               forest_seed(config.seed, s), CALIBRATION_FOLDS, scorer=fold_forests,
                                               fit_X=X_fit)
        save_arrays(calibration_dir(root, s), calibration.arrays())
        positives.append(int(y.sum()))
        calibration_rows.append(int(len(executable)))
    return {
        "params": dict(FOREST_PARAMS),
        "standoffs": [float(s) for s in table.standoffs],
        "training_rows": int(len(X)),
        "training_positives": positives,
        "training": "every exemplar (all sets, all splits)",
        "feature_grid": grid,
        "calibration": f"isotonic, on out-of-fold votes ({CALIBRATION_FOLDS} folds by object, fold forests of "
                       f"{calibration_trees} trees) of every executable grasp",
        "calibration_rows": calibration_rows,
    }

