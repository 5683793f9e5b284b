"""The served affordance model a store holds (``<store>/affordance/model.skops`` + ``model.json``).

The stage that simulates the dataset and fits the model: models_store.build.affordance.
"""
from __future__ import annotations

from pathlib import Path

from models_store.errors import StoreError
from workers.affordance.model import AffordanceModel

SUBDIR = "affordance"






def load_affordance_model(store_dir: Path) -> AffordanceModel:
    """The serving model of a store built by :func:`write_affordance_artifacts`."""
    directory = Path(store_dir) / SUBDIR
    if not directory.is_dir():
        raise StoreError(f"{store_dir} has no affordance model (build the store first)")
    return AffordanceModel.load(directory)


