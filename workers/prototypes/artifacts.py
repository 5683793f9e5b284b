"""What the store stage ``prototypes`` wrote, and how a worker loads it ([Detry13]).

Files under ``<store>/prototypes/``: ``dictionary.npz`` + ``dictionary.json``, the prototypes
(PrototypeDictionary); ``candidates.npz``, every candidate's example, ROI and preshape, each
preshape's dissimilarity matrix, labels, 2-D embedding and criterion curve (what ``graspdb eval
prototypes`` plots). The stage that learns them: models_store.build.prototypes.
"""
from __future__ import annotations

import numpy as np

from models_store.errors import StoreError
from models_store.store import Store
from workers.prototypes.model import PrototypeDictionary, PrototypeModel
from workers.prototypes.similarity import SimilarityParams
from workers.shared.gripper import Gripper

STAGE = "prototypes"
CANDIDATES_FILE = "candidates.npz"


def stage_entry(store: Store) -> dict:
    """The stage's manifest entry (StoreError when the store was built without the stage)."""
    entry = store.manifest.get("models", {}).get(STAGE)
    if entry is None:
        raise StoreError(f"{store.path}: no prototype dictionary (rebuild the store with `graspdb store build`)")
    return entry


def load_dictionary(store: Store) -> PrototypeDictionary:
    """The prototypes alone, what a listing needs (StoreError when the store has none)."""
    stage_entry(store)
    return PrototypeDictionary.load(store.path / STAGE)


def load_prototype_model(store: Store) -> PrototypeModel:
    """The served prototype model of ``store``, its kernels tabulated (StoreError when it has no dictionary)."""
    entry = stage_entry(store)
    return PrototypeModel(dictionary=load_dictionary(store),
                          gripper=Gripper.from_dict(store.manifest["gripper"]),
                          similarity=SimilarityParams(**entry["similarity"]),
                          min_points=int(entry["parts"]["min_points"]),
                          table_clearance=float(store.manifest["labeller"]["table_clearance"]))


def load_candidates(store: Store) -> dict[str, np.ndarray]:
    """The candidate arrays the stage wrote (``candidates.npz``)."""
    path = store.path / STAGE / CANDIDATES_FILE
    if not path.is_file():
        raise StoreError(f"{path}: missing (rebuild the store with `graspdb store build`)")
    with np.load(path, allow_pickle=False) as data:
        return {k: data[k] for k in data.files}
