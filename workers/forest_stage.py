"""Store stage ``forests``: the served template classifiers and their leaf indexes (seed-000 §IV-C, D).

One :func:`workers.forest.fit_forest` per stand-off (seed-000 §V-B: "individually for each
stand-off"), with the paper's parameters, trained on every exemplar of the store, and the
leaf → exemplar index of each (:mod:`workers.leaf_index`). Layout under the store::

    forests/standoff_<s>.skops         RandomForestClassifier of stand-off s (skops, no pickle)
    forests/leaves_<s>/*.npy           its LeafIndex arrays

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
from workers.forest import FOREST_PARAMS, exemplar_features, exemplar_table, fit_forest, save_forest
from workers.leaf_index import build_leaf_index, save_leaf_index

STAGE = "forests"


def forest_file(root: Path, standoff: int) -> Path:
    """The skops file of stand-off ``standoff``'s forest in store ``root``."""
    return Path(root) / STAGE / f"standoff_{standoff}.skops"


def leaf_dir(root: Path, standoff: int) -> Path:
    """The leaf index directory of stand-off ``standoff``'s forest in store ``root``."""
    return Path(root) / STAGE / f"leaves_{standoff}"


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
    positives = []
    for s in tqdm(range(len(table.standoffs)), desc="store: forests", unit="forest", disable=not progress):
        y = np.asarray(table.label[:, s])
        forest = fit_forest(X, y, random_state=forest_seed(config.seed, s))
        save_forest(forest, forest_file(root, s))
        save_leaf_index(build_leaf_index(forest, X), leaf_dir(root, s))
        positives.append(int(y.sum()))
    return {
        "params": dict(FOREST_PARAMS),
        "standoffs": [float(s) for s in table.standoffs],
        "training_rows": int(len(X)),
        "training_positives": positives,
        "training": "every exemplar (all sets, all splits)",
        "seconds": round(time.time() - t0, 1),
    }
