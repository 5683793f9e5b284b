"""The affordance request -> response function behind ``POST /v1/affordance`` and the CLI.

Pure: arrays and dicts in, a JSON-ready dict out; knows nothing of HTTP or Celery. Bad input
raises :class:`models_store.errors.InputError` naming the field (``object.points``,
``history[2].force``, ``query_points``, …), which the gateway turns into a 422.

Limits (decisions): a reading is absurd when |F| > 1 kN or |τ| > 100 N·m (1 kN at 10 cm); a
history point must lie within 2 cm of some object point (it was a grasp *on* this object);
clouds are capped at 200,000 points; an object needs at least 3 points.

Density (decision): the model sees the object at the dataset's 4 mm sampling — a denser cloud
is reduced to 4 mm voxel centroids, and more than 4,096 query points are scored at the centroids
of their 4 mm cells (docs/methods/affordance.md § The served request).
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from models_store.errors import InputError
from workers.affordance.com import estimate_com
from workers.affordance.features import OBSERVATION_PITCH, Observation, resample_surface, voxel_groups
from workers.affordance.history import History, HistoryBatch
from workers.affordance.model import AffordanceModel
from workers.affordance.next_best import next_best

MAX_FORCE = 1000.0
MAX_TORQUE = 100.0
MAX_OFF_OBJECT = 0.02
MAX_POINTS = 200_000
MIN_OBJECT_POINTS = 3
MAX_EXACT_QUERIES = 4096
HISTORY_KEYS = ("position", "force", "torque", "success")


def _points(value, field: str, minimum: int) -> np.ndarray:
    """A finite ``(n, 3)`` float array with ``minimum <= n <= MAX_POINTS``, else InputError."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(field, "must be a list of [x, y, z] points") from exc
    if arr.size == 0:
        raise InputError(field, "is empty")
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InputError(field, f"must have shape (n, 3), got {arr.shape}")
    if len(arr) < minimum:
        raise InputError(field, f"needs at least {minimum} points, got {len(arr)}")
    if len(arr) > MAX_POINTS:
        raise InputError(field, f"has {len(arr)} points, more than the limit {MAX_POINTS}")
    if not np.isfinite(arr).all():
        raise InputError(field, "contains NaN or infinite coordinates")
    return arr


def _vector(value, field: str, limit: float | None, unit: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(field, "must be a list of 3 numbers") from exc
    if arr.shape != (3,):
        raise InputError(field, f"must have 3 components, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise InputError(field, "contains NaN or infinite values")
    if limit is not None and np.linalg.norm(arr) > limit:
        raise InputError(field, f"magnitude {np.linalg.norm(arr):.4g} {unit} exceeds "
                                f"{limit:g} {unit}: not a plausible reading")
    return arr


def _records(history) -> list[Mapping]:
    """History as a list of per-attempt mappings (accepts a mapping of per-field arrays)."""
    if history is None:
        return []
    if isinstance(history, Mapping):
        missing = [k for k in HISTORY_KEYS if k not in history]
        if missing:
            raise InputError(f"history.{missing[0]}", "is required")
        success = np.asarray(history["success"])
        if success.ndim != 1:
            raise InputError("history.success", "must be a list of booleans")
        return [{k: (bool(success[i]) if k == "success" else np.asarray(history[k])[i])
                 for k in HISTORY_KEYS} for i in range(len(success))]
    if isinstance(history, (str, bytes)) or not isinstance(history, Sequence):
        raise InputError("history", "must be a list of attempts")
    return list(history)


def parse_history(history, points: np.ndarray) -> History:
    """Validated :class:`History` from records ``[{position, force, torque, success}]``.

    ``points (n, 3)`` is the object: every attempt must lie within 2 cm of one of them.
    """
    records = _records(history)
    if not records:
        return History.empty()
    cols = {k: [] for k in HISTORY_KEYS}
    for i, rec in enumerate(records):
        if not isinstance(rec, Mapping):
            raise InputError(f"history[{i}]", "must be an object with position, force, torque, "
                                              "success")
        for key in HISTORY_KEYS:
            if key not in rec:
                raise InputError(f"history[{i}].{key}", "is required")
        position = _vector(rec["position"], f"history[{i}].position", None, "m")
        nearest = float(np.min(np.linalg.norm(points - position, axis=1)))
        if nearest > MAX_OFF_OBJECT:
            raise InputError(f"history[{i}].position",
                             f"is {nearest * 100:.1f} cm from the nearest object point; "
                             f"attempts must lie on the object (within {MAX_OFF_OBJECT * 100:g} cm)")
        success = rec["success"]
        if not isinstance(success, (bool, np.bool_)):
            raise InputError(f"history[{i}].success", "must be true or false")
        cols["position"].append(position)
        cols["force"].append(_vector(rec["force"], f"history[{i}].force", MAX_FORCE, "N"))
        cols["torque"].append(_vector(rec["torque"], f"history[{i}].torque", MAX_TORQUE, "N·m"))
        cols["success"].append(bool(success))
    return History(*(np.asarray(cols[k]) for k in HISTORY_KEYS))


def predict_affordance(model: AffordanceModel, object_points, history,
                       query_points=None) -> dict:
    """Suction affordance, centre of mass, mass and next best attempt for one object.

    Parameters
    ----------
    model : AffordanceModel (``load_affordance_model``)
    object_points : (n, 3) float, metres, table frame (z up, table at z = 0) — the
        object's observed top surface
    history : list of ``{"position": [x, y, z], "force": [fx, fy, fz], "torque":
        [tx, ty, tz], "success": bool}`` (or a mapping of those fields to arrays), table
        frame; F is the force the object exerts on the gripper, τ = r × F about the grasp
        point; may be empty (k = 0)
    query_points : (m, 3) float, optional — where to predict (default: every object point)

    Returns
    -------
    dict ``{"probabilities": [p per query point], "com": {"position": [x, y, z],
    "covariance": 3×3}, "mass": {"value", "std"}, "next_best": [x, y, z]}`` (metres, m²,
    kg), plain Python floats.

    Raises
    ------
    InputError
        Naming the bad field: ``object.points``, ``history[i].<key>``, ``query_points``.
    """
    points = _points(object_points, "object.points", MIN_OBJECT_POINTS)
    queries = points if query_points is None else _points(query_points, "query_points", 1)
    obs = Observation(resample_surface(points, OBSERVATION_PITCH))
    if len(obs.points) < MIN_OBJECT_POINTS or obs.spacing <= 0:
        raise InputError("object.points", "covers fewer than 3 distinct 4 mm cells in x, y: "
                                          "not a top surface")
    hist = parse_history(history, points)
    est = estimate_com(obs.xy, obs.z_top, HistoryBatch.from_histories([hist]), model.prior)
    nearest = np.argmin(np.linalg.norm(points - next_best(model, obs, hist), axis=1))
    return {
        "probabilities": score_queries(model, obs, hist, queries).tolist(),
        "com": {"position": est.com[0].tolist(), "covariance": est.cov[0].tolist()},
        "mass": {"value": float(est.mass[0]), "std": float(est.mass_std[0])},
        "next_best": points[nearest].tolist(),
    }


def score_queries(model: AffordanceModel, obs: Observation, history: History,
                  queries: np.ndarray) -> np.ndarray:
    """Success probability per query point ``(m, 3) -> (m,)`` (per 4 mm cell beyond 4,096)."""
    if len(queries) <= MAX_EXACT_QUERIES:
        return model.predict(obs, history, queries[:, :2])
    centroids, cell = voxel_groups(queries, OBSERVATION_PITCH)
    return model.predict(obs, history, centroids[:, :2])[cell]
