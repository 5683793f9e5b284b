"""The prototype fit as the service answers it: every prototype fitted to one snapshot, best first.

:func:`fit_cloud` is the one function behind ``graspdb prototypes fit``, the ``prototypes``
worker task and ``POST /v1/prototypes/fit``. Each fit's ``grasp`` has the classify answer's
shape, in the cloud's frame, metres: ``pose`` is the prototype's hand frame at closing placed by
the fitted part pose ``T_cloud_part · T_part_hand``, where the guarded approach stops above the
RANSAC table plane (:func:`workers.shared.execution.guarded_stop`); ``depth`` the TCP depth behind
the surface there; ``width`` the full aperture. Field by field: docs/methods/prototypes.md §
The served answer.

Simplification, named: ``score`` is the fit score s*·R in [0, 1] (eq. 7), not a calibrated
success probability as classify's is.
"""
from __future__ import annotations

import numpy as np

from graspdb.defaults import DEFAULT_PROTOTYPES_TOP_K
from models_store.errors import InputError
from workers.prototypes.fit import FitParams, FitResult, Snapshot, anneal, objective, prepare_snapshot, reachability
from workers.prototypes.model import PrototypeModel
from workers.shared.grasp import AnswerGrasp, pose_doc
from workers.shared.observation import SceneObservation
from workers.shared.threads import one_thread


def fit_all(model: PrototypeModel, snapshot: Snapshot, reach, params: FitParams, seed: int) -> list[FitResult]:
    """One annealed fit per prototype, in dictionary order.

    All prototypes' chains are one stacked array (:func:`workers.prototypes.fit.anneal`) with
    the generator ``[seed, 13]``, so one seed gives one answer; BLAS runs on one thread, as it is
    fastest for the search's small products (18 prototypes on the small store: 1.35 s, against
    2.4 s split over two threads).
    """
    rng = np.random.default_rng([seed, 13])
    with one_thread("blas"):
        return anneal(objective(model, range(len(model.dictionary)), snapshot, reach, params, rng), params, rng)


def fit_doc(model: PrototypeModel, i: int, fit: FitResult) -> dict:
    """The wire form of prototype ``i``'s fit (its grasp where the guarded approach stops)."""
    d = model.dictionary
    return {
        "prototype_id": d.ids[i],
        "preshape": d.preshape_names[int(d.preshape[i])],
        "score": min(1.0, fit.score),
        "fitted_pose": pose_doc(fit.T_cloud_part),
        "grasp": AnswerGrasp(fit.T_cloud_hand, fit.depth, min(1.0, fit.score), {
            "forest_probability": None,
            "depth": fit.depth,
            "standoff": int(d.info["standoff_index"][i]),
            "roll": None,
        }).doc(model.gripper),
    }


def fit_cloud(model: PrototypeModel, points: np.ndarray, viewpoint: np.ndarray, *, top_k: int = DEFAULT_PROTOTYPES_TOP_K,
              workspace: dict | None = None, approach_cone: dict | None = None, seed: int = 0,
              frame_id: str = "", params: FitParams | None = None) -> dict:
    """Fit every prototype to a snapshot; the ``top_k`` best fits with their grasps ([Detry13] eq. 7).

    Parameters
    ----------
    model : PrototypeModel
    points : (n, 3) float, metres
        The observed cloud (objects and table), any frame.
    viewpoint : (3,) float, metres, same frame
    top_k : int
    workspace : {"min": [x, y, z], "max": [x, y, z]}, optional
        Where the TCP may be (default: anywhere; the table test keeps the hand above the table).
    approach_cone : {"axis": [x, y, z], "max_angle_deg": a}, optional
        Allowed approach directions (default: not from below the table, 90° about −normal).
    seed : int
    frame_id : str
        Echoed.
    params : FitParams, optional
        The search budget (default :class:`workers.prototypes.fit.FitParams`).

    Returns
    -------
    dict
        ``{"fits": [{"prototype_id", "preshape", "score", "fitted_pose", "grasp"}, …], "frame_id",
        "reason"}``, best first, fits of score 0 (no collision-free reachable pose) left out;
        ``reason`` is null, or says why no fit is left.

    Raises
    ------
    InputError
        ``top_k``, ``cloud``, ``cloud.viewpoint``, ``workspace``, ``approach_cone.*``.
    """
    if int(top_k) < 1:
        raise InputError("top_k", f"must be at least 1, got {top_k}")
    params = params or FitParams()
    snapshot = prepare_snapshot(SceneObservation.checked(points, viewpoint, seed), min_points=model.min_points)
    reach = reachability(snapshot.table, workspace, approach_cone)
    if workspace is not None and not ((snapshot.object_points >= reach.lo)
                                      & (snapshot.object_points <= reach.hi)).all(axis=1).any():
        raise InputError("workspace", f"none of the {len(snapshot.object_points)} object points lies inside "
                                      "the box: no grasp can be reached")
    fits = fit_all(model, snapshot, reach, params, seed)
    order = sorted((i for i in range(len(fits)) if fits[i].score > 0), key=lambda i: (-fits[i].score, i))
    answer = {"fits": [fit_doc(model, i, fits[i]) for i in order[: int(top_k)]], "frame_id": frame_id, "reason": None}
    if not answer["fits"]:
        answer["reason"] = (f"no collision-free pose inside the workspace and approach cone was found for any of the "
                            f"{len(fits)} prototypes")
    return answer
