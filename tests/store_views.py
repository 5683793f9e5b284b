"""Store objects by category and their stored views, for tests that plan on real store data."""
from __future__ import annotations

import numpy as np

from models_store.store import Store


def object_of(store: Store, category: str) -> str:
    """The first store object of ``category`` (catalog ids change with the catalog; categories do not)."""
    return next(o["id"] for o in store.manifest["objects"] if o["category"] == category)


def stored_view(store: Store, object_id: str, view: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``(points (n, 3), viewpoint (3,))`` of one of the object's stored views, table frame."""
    offsets = np.asarray(store.object_array(object_id, "view_offsets"))
    points = np.asarray(store.object_array(object_id, "view_points")[offsets[view]:offsets[view + 1]], dtype=np.float64)
    return points, np.asarray(store.object_array(object_id, "view_viewpoint")[view], dtype=np.float64)
