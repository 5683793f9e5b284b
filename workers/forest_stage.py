"""Store stage ``forests``: the served template classifiers and their leaf indexes (seed-000 §IV-C, D).

One :func:`workers.forest.fit_forest` per stand-off (seed-000 §V-B: "individually for each
stand-off"), with the paper's parameters, trained on every exemplar of the store, and the
leaf → exemplar index of each (:mod:`workers.leaf_index`). Layout under the store::

    forests/standoff_<s>.skops         RandomForestClassifier of stand-off s (skops, no pickle)
    forests/leaves_<s>/*.npy           its LeafIndex arrays
    forests/calibration_<s>/{x,y}.npy  its vote share -> success probability map (workers.calibration)

Calibration (issue 8): the map of stand-off s is fitted on the *validation* objects' executable
grasps, scored by a forest with the same parameters trained on the *train* objects only, so the
votes it learns from are out-of-sample as a served forest's are on a new object. Simplification,
named: it is then applied to the served forest, which has seen more data (all splits); the
evaluation (``graspdb eval calibration``) measures the map the same way on the test split.

Simplification, named: the served forests learn from *every* object — all four sets and all
three splits. seed-000's "all" set (small ∪ medium ∪ large, train split) is for measuring; a
service has nothing to hold out, and bottles are household objects too. The evaluations
(``graspdb eval``) fit their own per-set forests on the train split.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from models_store.store import Store
from models_store.store import load_array, save_arrays
from workers.calibration import Calibration, fit_calibration
from workers.forest import FOREST_PARAMS, exemplar_features, exemplar_table, fit_forest, positive_probability, save_forest
from workers.leaf_index import build_leaf_index, save_leaf_index

STAGE = "forests"
#: Trees fitted in parallel while a store is built (-1: every core).
BUILD_JOBS = -1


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


def held_out_calibration(X: np.ndarray, y: np.ndarray, fit_rows: np.ndarray, calibration_rows: np.ndarray,
                         random_state: int) -> Calibration:
    """A forest fitted on ``fit_rows``, its votes on ``calibration_rows`` mapped to their labels (isotonic).

    Parameters
    ----------
    X : (e, d) float32
        Exemplar features.
    y : (e,) {0, 1}
        Labels of one stand-off.
    fit_rows, calibration_rows : (k,) int
        Disjoint exemplar rows (by object: the train and validation splits).
    random_state : int
    """
    forest = fit_forest(X[fit_rows], y[fit_rows], random_state=random_state, n_jobs=BUILD_JOBS)
    return fit_calibration(positive_probability(forest, X[calibration_rows]), y[calibration_rows])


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
    split = table.split
    for s in tqdm(range(len(table.standoffs)), desc="store: forests", unit="forest", disable=not progress):
        y = np.asarray(table.label[:, s])
        # the build has the machine to itself: trees in parallel (same trees), then served single-threaded
        forest = fit_forest(X, y, random_state=forest_seed(config.seed, s), n_jobs=BUILD_JOBS).set_params(n_jobs=1)
        save_forest(forest, forest_file(root, s))
        save_leaf_index(build_leaf_index(forest, X), leaf_dir(root, s))
        executable = np.isfinite(np.asarray(table.depth[:, s]))
        held_out = np.flatnonzero(executable & (split == "validation"))
        calibration = held_out_calibration(X, y, np.flatnonzero(split == "train"), held_out, forest_seed(config.seed, s))
        save_arrays(calibration_dir(root, s), calibration.arrays())
        positives.append(int(y.sum()))
        calibration_rows.append(int(len(held_out)))
    return {
        "params": dict(FOREST_PARAMS),
        "standoffs": [float(s) for s in table.standoffs],
        "training_rows": int(len(X)),
        "training_positives": positives,
        "training": "every exemplar (all sets, all splits)",
        "calibration": "isotonic, on validation-split executable grasps scored by a train-split forest",
        "calibration_rows": calibration_rows,
        "seconds": round(time.time() - t0, 1),
    }
