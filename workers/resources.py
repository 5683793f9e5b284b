"""What a worker process loads once: the verified store and the models fitted into it.

``load_resources`` runs at worker start (``worker_init``, before the pool forks, so pool
processes share the loaded arrays copy-on-write). Models are loaded on first use and kept, so a
worker that never serves a kind never pays for its model. A store whose build is still running
opens partially and is reopened when its manifest changes (a stage done), keeping the models
already loaded: a stage's files do not change once written.
"""
from __future__ import annotations

import threading
from typing import Any, Callable

from graspdb.settings import Settings
from models_store.store import Store, manifest_version


class Resources:
    """The store and a cache of models loaded from it."""

    def __init__(self, store: Store, manifest: tuple | None = None):
        self.store = store
        self.manifest = manifest  # models_store.store.manifest_version of the manifest it was opened from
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
    """Open and verify the store, complete or partial (raises StoreError: none there yet)."""
    global _resources
    path = settings.store_path()
    version = manifest_version(path)  # before opening: a manifest rewritten meanwhile reopens next time
    _resources = Resources(Store.open(path, verify=True, partial=True), version)
    return _resources


def get_resources(settings: Settings) -> Resources:
    """The process's resources: loaded now if the worker start-up hook could not, and a partial
    store's reopened when its build has written more (the models loaded so far kept)."""
    if _resources is None:
        return load_resources(settings)
    if not _resources.store.complete and manifest_version(settings.store_path()) != _resources.manifest:
        models = _resources._models
        load_resources(settings)._models.update(models)
    return _resources
