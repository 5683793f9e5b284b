"""What a worker process loads once: the verified store and the models fitted into it.

``load_resources`` runs at worker start (``worker_init``, before the pool forks, so pool
processes share the loaded arrays copy-on-write). Models are loaded on first use and kept, so a
worker that never serves a kind never pays for its model.
"""
from __future__ import annotations

import threading
from typing import Any, Callable

from graspdb.settings import Settings
from models_store.store import Store


class Resources:
    """The store and a cache of models loaded from it."""

    def __init__(self, store: Store):
        self.store = store
        self._models: dict[str, Any] = {}
        self._lock = threading.Lock()

    def model(self, name: str, loader: Callable[[Store], Any]) -> Any:
        """The model ``name``, loaded with ``loader(store)`` the first time it is asked for."""
        with self._lock:
            if name not in self._models:
                self._models[name] = loader(self.store)
            return self._models[name]


_resources: Resources | None = None


def load_resources(settings: Settings) -> Resources:
    """Open and verify the store (raises StoreError, which stops the worker with its message)."""
    global _resources
    _resources = Resources(Store.open(settings.store_path(), verify=True))
    return _resources


def get_resources(settings: Settings) -> Resources:
    """The process's resources (loaded now if the worker start-up hook did not run)."""
    return _resources if _resources is not None else load_resources(settings)
