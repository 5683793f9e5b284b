"""What the store stage ``forests`` wrote, and how a worker reads it ([Bohg16] §IV-C, D).

Layout under the store::

    forests/standoff_<s>.skops         RandomForestClassifier of stand-off s (skops, no pickle)
    forests/leaves_<s>/*.npy           its LeafIndex arrays
    forests/calibration_<s>/{x,y}.npy  its vote share -> success probability map

The stage that fits them: models_store.build.forests.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from models_store.store import load_array
from workers.classify.calibration import Calibration

STAGE = "forests"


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








