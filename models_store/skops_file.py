"""Reading a store's scikit-learn models: skops archives, never pickle, trusting named types only."""
from __future__ import annotations

import zipfile
from pathlib import Path

import skops.io as sio

from models_store.errors import StoreError


def load_trusted(path: Path, trusted: tuple[str, ...], expected: type | tuple[type, ...]):
    """The estimator in skops file ``path``, loaded only if its non-default types are in ``trusted``.

    Raises
    ------
    StoreError
        The file is missing or unreadable, holds other types, or is not an ``expected``.
    """
    path = Path(path)
    try:
        untrusted = sio.get_untrusted_types(file=path)
    except (OSError, ValueError, KeyError, zipfile.BadZipFile) as exc:
        raise StoreError(f"{path}: not a readable skops file ({exc})") from exc
    unexpected = sorted(set(untrusted) - set(trusted))
    if unexpected:
        raise StoreError(f"{path}: refuses to load types {unexpected}")
    try:
        estimator = sio.load(path, trusted=list(untrusted))
    except Exception as exc:  # skops raises assorted errors for a corrupt archive
        raise StoreError(f"{path}: cannot load its model ({exc})") from exc
    if not isinstance(estimator, expected):
        names = expected.__name__ if isinstance(expected, type) else " or ".join(t.__name__ for t in expected)
        raise StoreError(f"{path}: holds {type(estimator).__name__}, not a {names}")
    return estimator
