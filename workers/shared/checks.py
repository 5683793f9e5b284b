"""The checks every cloud gets, by the API on decoding and by a method called directly: one source of their messages."""
from __future__ import annotations

import numpy as np

from models_store.errors import InputError


def check_xyz(points: np.ndarray, field: str) -> None:
    """Refuse anything but finite ``(n, 3)`` coordinates, naming ``field`` (InputError).

    Parameters
    ----------
    points : array
        The cloud's points, metres, any frame.
    field : str
        The request field the points came in (``cloud``, ``cloud.points``, ``object.points``…).
    """
    if points.ndim != 2 or points.shape[1] != 3:
        raise InputError(field, f"expected N×3 coordinates, got shape {list(points.shape)}")
    if np.isfinite(points).all():
        return
    bad = ~np.isfinite(points).all(axis=1)
    if bad.any():
        raise InputError(field, f"{int(bad.sum())} points are NaN or infinite (first: #{int(np.argmax(bad))})")
