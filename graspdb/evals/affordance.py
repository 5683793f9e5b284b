"""``graspdb eval affordance``: [Veres20] Fig. 6, 7 and 9 on the simulated suction dataset.

Fig. 6: mean ± std AUROC for k = 0…5 supports of the three §IV-C variants (``baseline``,
``image``, ``force_torque``) under stratified 5-fold and leave-objects-out cross-validation;
Fig. 7 / 9: affordance maps of unseen shapes beside the simulator's Monte-Carlo success
probability; the centre-of-mass estimate's error (mm) and mass error (g) against k; and
exploration by ``next_best`` against random attempts. Frames: each configuration's object
frame, metres.

The dataset is simulated per seed, or read from ``--store``. Writes
``docs/results/affordance.md``, ``affordance.json`` and the ``affordance_*.png``. Protocols and
their decisions: docs/methods/evaluations.md "eval affordance".
"""
from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from sklearn.metrics import roc_auc_score
from sklearn.model_selection import StratifiedKFold
from tqdm import tqdm

from graspdb.evals import _common as common
from models_store.build.affordance import (
    HISTORIES_PER_QUERY,
    ConfigFrame,
    config_frame,
    fit_affordance_model,
    fit_variants,
    frame_features,
    nested_supports,
)
from models_store.build.suction import (
    GRAVITY,
    HEIGHT,
    SHAPE_NAMES,
    Shape,
    SuctionDataset,
    simulate_attempts,
    simulate_dataset,
    success_probability,
    yaw_matrices,
)
from workers.affordance.com import estimate_com
from workers.affordance.features import OBSERVATION_PITCH, Observation, feature_matrix
from workers.affordance.history import History, HistoryBatch
from workers.affordance.model import ALL_GROUPS, BOOSTER_PARAMS, VARIANTS, AffordanceModel
from workers.affordance.next_best import binary_entropy, next_best

K_EVAL = 5
PROTOCOLS = ("stratified", "objects")
PROTOCOL_TITLES = {"stratified": "seen shapes, unseen configurations (5-fold stratified CV)",
                   "objects": "unseen shapes (leave-objects-out CV)"}
VARIANT_TITLES = {"baseline": "baseline (no history)", "image": "image-only (positions + outcomes)",
                  "force_torque": "image + force/torque"}
PAPER_BASELINE = {"stratified": (0.67, 0.06), "objects": (0.64, 0.04)}
GOAL_UNSEEN_K5 = 0.9
CHI2_2D_95 = 5.991
GROUND_TRUTH_DRAWS = 256
POLICIES = ("next_best", "random")
MODELS = ("gbm", "guided")
GUIDED_EPOCHS = 40
# robustness of the served variant at k = K_EVAL, unseen shapes: per-attempt registration error
# (Gaussian, std per axis / about z) and systematic errors of the wrist readings
POSITION_ERRORS_MM = (0.0, 2.5, 5.0, 7.5, 10.0)
YAW_ERRORS_DEG = (0.0, 2.5, 5.0, 7.5, 10.0)
READING_ERRORS = {
    "as specified": "F on the gripper, τ about the grasp point, current table frame, end of lift",
    "F and τ negated": "the reaction convention (force on the object)",
    "τ negated": "r from the centre of mass to the grasp point",
    "not re-expressed": "each attempt's readings left in the table frame of its own pose",
    "during the lift": "F and τ at the lift's peak acceleration, ×(g + a)/g, a = 0.5…2.5 m/s²",
}
# planar shapes of 40 mm cells outside [Veres20]'s nine, every 0/1/2-cell configuration
NEW_SHAPES = (Shape("plus", ((1, 0), (0, 1), (1, 1), (2, 1), (1, 2))),
              Shape("U", ((0, 0), (1, 0), (2, 0), (0, 1), (2, 1))))
FIG8 = ("L", "S", "square", "long_L", "banana", "d")
# maps: (shape, number of filled cells) — Fig. 7 across shapes, Fig. 9 on the L as [Veres20] Fig. 4
FIG7 = (("L", 1), ("S", 2), ("square", 1), ("long_L", 2), ("banana", 1), ("d", 0))
FIG9 = (("L", 0), ("L", 1), ("L", 2))


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "affordance", help="[Veres20] Fig. 6/7/9: history-conditioned suction affordance",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--store", type=Path, default=None,
                        help="take the dataset of this store (default: simulate one per seed)")
    parser.add_argument("--out", type=Path, default=common.RESULTS_DIR,
                        help="output directory (docs/results)")
    parser.add_argument("--quick", action="store_true",
                        help="smoke run: 3 folds, 1 seed, 20 attempts a configuration")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1],
                        help="dataset, split and model seeds; results pooled (0 1)")
    parser.add_argument("--folds", type=int, default=5, help="CV folds of both protocols (5)")
    parser.add_argument("--explore-repeats", type=int, default=1,
                        help="exploration runs per unseen configuration and policy (1)")
    parser.add_argument("--model", choices=MODELS, default="gbm",
                        help="gbm: the boosted model (served); guided: also train [Veres20]'s guided "
                             "network (needs graspdb[guided]) on the first seed's folds and compare")
    parser.add_argument("--guided-epochs", type=int, default=GUIDED_EPOCHS,
                        help=f"training epochs of the guided network ({GUIDED_EPOCHS})")
    parser.set_defaults(func=run)


@dataclass(frozen=True)
class Settings:
    """Sizes of one evaluation run (``--quick`` shrinks them for a smoke run)."""

    quick: bool
    folds: int
    seeds: tuple[int, ...]
    attempts_per_config: int | None
    boosting_rounds: int
    explore_repeats: int
    explore_configs_per_fold: int | None
    model: str = "gbm"
    guided_epochs: int = GUIDED_EPOCHS


def _per_k() -> list[list]:
    return [[] for _ in range(K_EVAL + 1)]


@dataclass
class Scores:
    """Per-k results of one protocol, lists over folds × seeds (one value a fold).

    ``auroc`` pools a fold's queries; ``within`` is the mean over the fold's configurations of
    the AUROC among one configuration's queries (configurations with one outcome only are
    skipped); ``map_error`` is the mean |p − p*| over the graspable points of the fold's
    configurations; ``rate_auroc`` / ``truth_auroc`` / ``truth_within`` score the success-rate-only
    predictor and the simulator's own p*; ``robust`` maps an error and its level to the pooled
    and within AUROC of ``force_torque`` at k = K_EVAL.
    """

    auroc: dict[str, list[list[float]]] = field(default_factory=lambda: {v: _per_k() for v in VARIANTS})
    within: dict[str, list[list[float]]] = field(default_factory=lambda: {v: _per_k() for v in VARIANTS})
    map_error: dict[str, list[list[float]]] = field(default_factory=lambda: {v: _per_k() for v in VARIANTS})
    rate_auroc: list[float] = field(default_factory=list)
    truth_auroc: list[float] = field(default_factory=list)
    truth_within: list[float] = field(default_factory=list)
    robust: dict[tuple[str, str], dict[str, list[float]]] = field(default_factory=dict)
    com_error: list[list[np.ndarray]] = field(default_factory=_per_k)
    mass_error: list[list[np.ndarray]] = field(default_factory=_per_k)
    has_lift: list[list[np.ndarray]] = field(default_factory=_per_k)
    covered: list[list[np.ndarray]] = field(default_factory=_per_k)


@dataclass(frozen=True)
class Truth:
    """The simulator's success probability p* of one configuration (object frame).

    Attributes
    ----------
    at_attempts : (n,) float — p* at each attempt's commanded grasp point
    region : (g,) int — graspable points of the observation (``obs.graspable()``)
    at_region : (g,) float — p* there
    rate : float — the configuration's true success rate (mean p* over the graspable region,
        the region the attempts are drawn from)
    """

    at_attempts: np.ndarray
    region: np.ndarray
    at_region: np.ndarray

    @property
    def rate(self) -> float:
        return float(self.at_region.mean())


def config_truth(dataset: SuctionDataset, frame: ConfigFrame, seed: int) -> Truth:
    """p* of ``frame``'s configuration at its attempts and over its graspable points."""
    c = frame.config
    shape, filled = dataset.shape(c), dataset.config_filled[c]
    region = np.flatnonzero(frame.obs.graspable())
    rng = np.random.default_rng([seed, 13, c])
    at_region = success_probability(shape, filled, frame.obs.xy[region], rng, GROUND_TRUTH_DRAWS)
    at_attempts = success_probability(shape, filled, frame.position[:, :2], rng, GROUND_TRUTH_DRAWS)
    return Truth(at_attempts, region, at_region)


def within_auroc(labels: list[np.ndarray], scores: list[np.ndarray]) -> float:
    """Mean over configurations of the AUROC among one configuration's queries (NaN if none
    has both outcomes)."""
    values = [roc_auc_score(y, p) for y, p in zip(labels, scores) if 0 < y.sum() < len(y)]
    return float(np.mean(values)) if values else float("nan")


def map_history(frame: ConfigFrame, seed: int, k: int) -> np.ndarray:
    """Attempts of the map histories: the first k of one seeded order, ``(k,)`` int."""
    return np.random.default_rng([seed, 31, frame.config]).permutation(len(frame.success))[:k]


# -- folds ------------------------------------------------------------------------------------

def stratified_folds(dataset: SuctionDataset, n_folds: int, seed: int) -> list[np.ndarray]:
    """Test configurations of each fold, stratified by shape ([Veres20] §IV-C, protocol 1)."""
    configs = np.arange(dataset.n_configs)
    split = StratifiedKFold(n_folds, shuffle=True, random_state=seed)
    return [configs[test] for _, test in split.split(configs, dataset.config_shape)]


def object_folds(dataset: SuctionDataset, n_folds: int, seed: int) -> list[np.ndarray]:
    """Test configurations of each fold: all of a few held-out shapes (protocol 2)."""
    shapes = np.random.default_rng([seed, 11]).permutation(len(SHAPE_NAMES))
    return [np.flatnonzero(np.isin(dataset.config_shape, group))
            for group in np.array_split(shapes, n_folds)]


# -- Fig. 6 and the centre of mass ------------------------------------------------------------

def score_fold(models: dict[str, AffordanceModel], frames: list[ConfigFrame],
               dataset: SuctionDataset, test: np.ndarray, seed: int, scores: Scores,
               truths: dict[int, Truth]) -> None:
    """Append one fold's per-k pooled and within-configuration AUROC, map error, baselines and
    centre-of-mass errors to ``scores``."""
    prior = next(iter(models.values())).prior
    probabilities = {v: _per_k() for v in models}
    labels = _per_k()
    errors = {v: _per_k() for v in models}
    for c in test:
        frame = frames[c]
        query, order = nested_supports(len(frame.success), K_EVAL, np.random.default_rng([seed, 7, c]))
        region = frame.obs.xy[truths[c].region]
        for k in range(K_EVAL + 1):
            supports = np.where(np.arange(K_EVAL)[None] < k, order, -1)
            est = estimate_com(frame.obs.xy, frame.obs.z_top, frame.batch(supports), prior)
            X = frame_features(frame, query, supports, prior, estimate=est)
            h = history_of(frame, map_history(frame, seed, k))
            for v, model in models.items():
                probabilities[v][k].append(model.predict_features(X))
                errors[v][k].append(np.abs(model.predict(frame.obs, h, region) - truths[c].at_region).mean())
            labels[k].append(frame.success[query])
            err = est.com[:, :2] - dataset.config_com[c, :2]
            scores.com_error[k].append(np.linalg.norm(err, axis=1))
            scores.mass_error[k].append(np.abs(est.mass - dataset.config_mass[c]))
            scores.has_lift[k].append(est.n_lifts > 0)
            maha = np.einsum("ni,nij,nj->n", err, np.linalg.inv(est.cov[:, :2, :2]), err)
            scores.covered[k].append(maha <= CHI2_2D_95)
    for k in range(K_EVAL + 1):
        y = np.concatenate(labels[k])
        for v in models:
            scores.auroc[v][k].append(float(roc_auc_score(y, np.concatenate(probabilities[v][k]))))
            scores.within[v][k].append(within_auroc(labels[k], probabilities[v][k]))
            scores.map_error[v][k].append(float(np.mean(errors[v][k])))
    y = np.concatenate(labels[0])
    rate = np.concatenate([np.full(len(frames[c].success), truths[c].rate) for c in test])
    scores.rate_auroc.append(float(roc_auc_score(y, rate)))
    scores.truth_auroc.append(float(roc_auc_score(y, np.concatenate([truths[c].at_attempts for c in test]))))
    scores.truth_within.append(within_auroc(labels[0], [truths[c].at_attempts for c in test]))


def history_of(frame: ConfigFrame, attempts: np.ndarray) -> History:
    """The attempts ``(k,)`` of a configuration as a History in its object frame."""
    return History(frame.position[attempts], frame.force[attempts], frame.torque[attempts],
                   frame.success[attempts])


# -- robustness -------------------------------------------------------------------------------

def perturbed_readings(frame: ConfigFrame, dataset: SuctionDataset, error: str,
                       level: float, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    """The attempts of ``frame`` as a robot with one kind of error would report them.

    Parameters
    ----------
    frame : ConfigFrame — the truth, object frame (the current view)
    dataset : SuctionDataset — the attempts' own poses and lift accelerations
    error : ``"position"`` (level: std per axis, mm), ``"yaw"`` (level: std, degrees; positions
        about the surface's centroid and the readings rotate together) or a key of
        :data:`READING_ERRORS` (level unused)
    rng : per-attempt error draws

    Returns
    -------
    position, force, torque : (n, 3) float — what the history would hold
    """
    n = len(frame.success)
    position, force, torque = frame.position.copy(), frame.force.copy(), frame.torque.copy()
    idx = dataset.attempts_of(frame.config)
    unit = rng.standard_normal((n, 3))
    if error == "position":
        position[:, :2] += unit[:, :2] * level / 1000
    elif error == "yaw":
        R = yaw_matrices(np.deg2rad(level) * unit[:, 2])
        centre = np.append(frame.obs.centre, 0.0)
        position = np.einsum("nij,nj->ni", R, position - centre) + centre
        force, torque = (np.einsum("nij,nj->ni", R, a) for a in (force, torque))
    elif error == "F and τ negated":
        force, torque = -force, -torque
    elif error == "τ negated":
        torque = -torque
    elif error == "not re-expressed":
        force, torque = dataset.attempt_force[idx].copy(), dataset.attempt_torque[idx].copy()
    elif error == "during the lift":
        scale = (GRAVITY + dataset.attempt_lift_accel[idx]) / GRAVITY
        force, torque = force * scale[:, None], torque * scale[:, None]
    elif error != "as specified":
        raise ValueError(f"unknown error {error!r}")
    return position, force, torque


def robustness_cases() -> list[tuple[str, str, float]]:
    """``(error, level label, level)`` of every robustness case."""
    cases = [("position", f"{v:g} mm", v) for v in POSITION_ERRORS_MM]
    cases += [("yaw", f"{v:g}°", v) for v in YAW_ERRORS_DEG]
    return cases + [(name, "", 0.0) for name in READING_ERRORS]


def score_robustness(model: AffordanceModel, frames: list[ConfigFrame], dataset: SuctionDataset,
                     test: np.ndarray, seed: int, scores: Scores) -> None:
    """Pooled and within-configuration AUROC at k = K_EVAL under each error of
    :func:`robustness_cases`; the queries stay exact (they are points of the current view)."""
    for error, label, level in robustness_cases():
        probabilities, labels = [], []
        for c in test:
            frame = frames[c]
            query, order = nested_supports(len(frame.success), K_EVAL, np.random.default_rng([seed, 7, c]))
            position, force, torque = perturbed_readings(
                frame, dataset, error, level, np.random.default_rng([seed, 37, c]))
            batch = HistoryBatch.from_indices(position, force, torque, frame.success, order)
            X = feature_matrix(frame.obs, batch, np.arange(len(query)), frame.position[:, :2], query,
                               model.prior, ALL_GROUPS)
            probabilities.append(model.predict_features(X))
            labels.append(frame.success[query])
        entry = scores.robust.setdefault((error, label), {"pooled": [], "within": []})
        entry["pooled"].append(float(roc_auc_score(np.concatenate(labels), np.concatenate(probabilities))))
        entry["within"].append(within_auroc(labels, probabilities))


def new_shape_frames(seed: int, attempts: int) -> list[tuple[Shape, np.ndarray, ConfigFrame]]:
    """Every 0/1/2-cell configuration of :data:`NEW_SHAPES`, ``attempts`` each, yaw 0 (object
    frame = current view), drawn as the dataset's (§III-C region, same cup and sensor)."""
    out = []
    for shape in NEW_SHAPES:
        for r in range(3):
            for cells in itertools.combinations(range(shape.n_cells), r):
                filled = np.zeros(9, dtype=bool)
                filled[list(cells)] = True
                rng = np.random.default_rng([seed, 43, len(out)])
                region = shape.grasp_region()
                grasp_xy = region[rng.integers(0, len(region), attempts)]
                sim = simulate_attempts(shape, filled, grasp_xy, np.zeros(attempts), rng)
                position = np.column_stack([grasp_xy, np.full(attempts, HEIGHT)])
                frame = ConfigFrame(len(out), Observation(shape.top_points()), position,
                                    sim["force"], sim["torque"], sim["success"])
                out.append((shape, filled, frame))
    return out


def score_new_shapes(model: AffordanceModel, seed: int, attempts: int) -> dict[str, list[float]]:
    """Pooled and within-configuration AUROC per k on :data:`NEW_SHAPES` of a model trained on
    all nine shapes."""
    probabilities, labels = _per_k(), _per_k()
    for _, _, frame in new_shape_frames(seed, attempts):
        query, order = nested_supports(len(frame.success), K_EVAL,
                                       np.random.default_rng([seed, 47, frame.config]))
        for k in range(K_EVAL + 1):
            supports = np.where(np.arange(K_EVAL)[None] < k, order, -1)
            probabilities[k].append(model.predict_features(frame_features(frame, query, supports,
                                                                          model.prior)))
            labels[k].append(frame.success[query])
    return {"pooled": [float(roc_auc_score(np.concatenate(y), np.concatenate(p)))
                       for y, p in zip(labels, probabilities)],
            "within": [within_auroc(y, p) for y, p in zip(labels, probabilities)]}


# -- the guided network beside the boosted model ---------------------------------------------

def compare_guided(dataset: SuctionDataset, frames: list[ConfigFrame], folds: dict[str, list[np.ndarray]],
                   truths: dict[int, Truth], seed: int, params: dict, epochs: int) -> dict:
    """[Veres20]'s guided network and the boosted ``force_torque`` model on the same folds.

    Both are fitted on each fold's training configurations (timed: wall clock and process CPU)
    and scored on its test configurations as :func:`score_fold` does: pooled and
    within-configuration AUROC per k — the guided network sees every attempt in its own view —
    and the map error over the graspable points of the object-frame view; predict time is one
    map of a test configuration at k = K_EVAL.

    Returns
    -------
    dict ``{protocol: {model: {"auroc", "within", "map_error": per-k lists over folds,
    "fit_s", "fit_cpu_s", "predict_ms": lists over folds}}}``, plus ``"models"``: the guided
    network of each configuration's leave-objects-out fold (for Fig. 8) and ``"losses"``.
    """
    from models_store.build.guided import attempt_views, fit_guided_model, object_frame_view
    from workers.affordance.guided import TrainParams

    views = {c: attempt_views(dataset, c) for c in range(dataset.n_configs)}
    out: dict = {"models": {}, "losses": []}
    for protocol, protocol_folds in folds.items():
        result = {m: {"auroc": _per_k(), "within": _per_k(), "map_error": _per_k(), "fit_s": [],
                      "fit_cpu_s": [], "predict_ms": []} for m in MODELS}
        for test in protocol_folds:
            train = np.setdiff1d(np.arange(dataset.n_configs), test)
            t0, c0 = time.perf_counter(), time.process_time()
            gbm = fit_affordance_model(dataset, train, seed, booster_params=params,
                                       frames=[frames[c] for c in train])
            t1, c1 = time.perf_counter(), time.process_time()
            guided, losses = fit_guided_model(dataset, train, seed, TrainParams(epochs=epochs), views)
            t2, c2 = time.perf_counter(), time.process_time()
            out["losses"].append(losses)
            for m, (wall, cpu) in {"gbm": (t1 - t0, c1 - c0), "guided": (t2 - t1, c2 - c1)}.items():
                result[m]["fit_s"].append(wall)
                result[m]["fit_cpu_s"].append(cpu)
            if protocol == "objects":
                out["models"].update({int(c): guided for c in test})
            probs = {m: _per_k() for m in MODELS}
            labels, errors, predict_s = _per_k(), {m: _per_k() for m in MODELS}, {m: 0.0 for m in MODELS}
            for c in test:
                frame, v, truth = frames[c], views[c], truths[c]
                query, order = nested_supports(len(frame.success), K_EVAL, np.random.default_rng([seed, 7, c]))
                image, _, uv = object_frame_view(dataset, c)
                region = frame.obs.xy[truth.region]
                for k in range(K_EVAL + 1):
                    supports = np.where(np.arange(K_EVAL)[None] < k, order, -1)
                    labels[k].append(frame.success[query])
                    probs["gbm"][k].append(gbm.predict_features(frame_features(frame, query, supports, gbm.prior)))
                    probs["guided"][k].append(
                        guided.predict_views(v, supports, v.images[query], v.uv[query][:, None])[:, 0])
                    attempts = map_history(frame, seed, k)
                    t = time.perf_counter()
                    p_gbm = gbm.predict(frame.obs, history_of(frame, attempts), region)
                    t_gbm = time.perf_counter() - t
                    p_guided = guided.predict_views(v, attempts[None] if k else -np.ones((1, 1), int),
                                                    image[None], uv[truth.region][None])[0]
                    if k == K_EVAL:
                        predict_s["gbm"] += t_gbm
                        predict_s["guided"] += time.perf_counter() - t - t_gbm
                    for m, p in (("gbm", p_gbm), ("guided", p_guided)):
                        errors[m][k].append(np.abs(p - truth.at_region).mean())
            for m in MODELS:
                for k in range(K_EVAL + 1):
                    y = np.concatenate(labels[k])
                    result[m]["auroc"][k].append(float(roc_auc_score(y, np.concatenate(probs[m][k]))))
                    result[m]["within"][k].append(within_auroc(labels[k], probs[m][k]))
                    result[m]["map_error"][k].append(float(np.mean(errors[m][k])))
                result[m]["predict_ms"].append(predict_s[m] / len(test) * 1000)
        out[protocol] = result
    return out


# -- exploration: next_best against random ---------------------------------------------------

@dataclass(frozen=True)
class Target:
    """One unseen configuration to explore, in its object frame (yaw 0: readings = object frame)."""

    shape: Shape
    filled: np.ndarray
    com: np.ndarray
    frame: ConfigFrame
    region: np.ndarray
    truth: np.ndarray


def make_target(dataset: SuctionDataset, frame: ConfigFrame, seed: int) -> Target:
    """The configuration of ``frame`` with its ground-truth map over the graspable points."""
    c = frame.config
    shape = dataset.shape(c)
    region = np.flatnonzero(frame.obs.graspable())
    truth = success_probability(shape, dataset.config_filled[c], frame.obs.xy[region],
                                np.random.default_rng([seed, 13, c]), GROUND_TRUTH_DRAWS)
    return Target(shape, dataset.config_filled[c], dataset.config_com[c], frame, region, truth)


def explore(model: AffordanceModel, target: Target, policy: str, steps: int,
            physics: np.random.Generator, choice: np.random.Generator) -> dict[str, np.ndarray]:
    """Metrics after 0…``steps`` attempts chosen by ``policy``, each ``(steps + 1,)``.

    ``physics`` draws each attempt's vacuum, lift, contact scatter and sensor noise;
    ``choice`` draws the random policy's points.
    """
    obs = target.frame.obs
    history = History.empty()
    rows = {"map_error": [], "chosen_success": [], "com_error": [], "entropy": []}
    for step in range(steps + 1):
        p = model.predict(obs, history, obs.xy[target.region])
        est = estimate_com(obs.xy, obs.z_top, HistoryBatch.from_histories([history]), model.prior)
        rows["map_error"].append(np.abs(p - target.truth).mean())
        rows["chosen_success"].append(target.truth[np.argmax(p)])
        rows["com_error"].append(np.linalg.norm(est.com[0, :2] - target.com[:2]))
        rows["entropy"].append(binary_entropy(p).mean())
        if step == steps:
            break
        x = (next_best(model, obs, history) if policy == "next_best"
             else obs.points[target.region[choice.integers(len(target.region))]])
        sim = simulate_attempts(target.shape, target.filled, x[None, :2], np.zeros(1), physics)
        history = history.plus(np.append(x[:2], HEIGHT), sim["force"][0], sim["torque"][0],
                               bool(sim["success"][0]))
    return {k: np.asarray(v) for k, v in rows.items()}


# -- maps (Fig. 7 and Fig. 9) -----------------------------------------------------------------

def find_config(dataset: SuctionDataset, name: str, n_filled: int) -> int | None:
    """A configuration of shape ``name`` with ``n_filled`` filled cells, None if not simulated.

    The last one listed: for the tetrominoes that fills the far cells, off the centroid.
    """
    hits = np.flatnonzero((dataset.config_shape == SHAPE_NAMES.index(name))
                          & (dataset.config_filled.sum(axis=1) == n_filled))
    return int(hits[-1]) if len(hits) else None


def as_image(shape: Shape, values: np.ndarray) -> np.ndarray:
    """Per-point values of ``shape.top_points()`` on its raster, NaN off the object ``(h, w)``."""
    _, cells = shape.raster(OBSERVATION_PITCH)
    image = np.full(cells.shape, np.nan)
    image[cells >= 0] = values
    return image


def draw_map(ax, shape: Shape, values: np.ndarray, history: History | None = None,
             com: np.ndarray | None = None, filled: np.ndarray | None = None,
             title: str = "") -> None:
    """One affordance map (red = likely to hold, as [Veres20]) with supports and centre of mass."""
    extent = (0, shape.extent[0] * 1000, 0, shape.extent[1] * 1000)
    cmap = common.pyplot().get_cmap("hot_r").with_extremes(bad="#d9d9d9")  # grey: off the object
    ax.imshow(as_image(shape, values), origin="lower", extent=extent, cmap=cmap, vmin=0, vmax=1)
    if filled is not None:
        for i in np.flatnonzero(filled[: shape.n_cells]):
            ax.plot(*shape.cell_centroids[i] * 1000, "o", ms=10, mfc="none", mec="gold", mew=2)
    if history is not None and len(history):
        ok = history.success
        ax.scatter(history.position[ok, 0] * 1000, history.position[ok, 1] * 1000, c="lime",
                   edgecolors="k", s=30, zorder=3)
        ax.scatter(history.position[~ok, 0] * 1000, history.position[~ok, 1] * 1000, c="red",
                   marker="X", edgecolors="k", s=40, zorder=3)
    if com is not None:
        ax.plot(com[0] * 1000, com[1] * 1000, "+", color="deepskyblue", ms=12, mew=2)
    ax.set_title(title, fontsize=8)
    ax.set_xticks([])
    ax.set_yticks([])


def map_panels(dataset: SuctionDataset, frames: list[ConfigFrame], fold_models: list[dict],
               folds: list[np.ndarray], seed: int) -> dict[str, object]:
    """Fig. 7 (k = 5 maps across shapes) and Fig. 9 (maps as k grows on the L) figures."""
    plt = common.pyplot()
    model_of = {int(c): models for models, test in zip(fold_models, folds) for c in test}

    def setup(name, n_filled):
        c = find_config(dataset, name, n_filled)
        if c is None:
            return None
        frame = frames[c]
        order = np.random.default_rng([seed, 17, c]).permutation(len(frame.success))[:K_EVAL]
        truth = success_probability(dataset.shape(c), dataset.config_filled[c], frame.obs.xy,
                                    np.random.default_rng([seed, 13, c]), GROUND_TRUTH_DRAWS)
        return c, frame, order, truth

    picks7 = [s for s in (setup(*p) for p in FIG7) if s is not None]
    fig7, axes = plt.subplots(len(picks7), 3, figsize=(8.5, 2.1 * len(picks7)), squeeze=False)
    for row, (c, frame, order, truth) in zip(axes, picks7):
        shape, filled, h = dataset.shape(c), dataset.config_filled[c], history_of(frame, order)
        label = f"{SHAPE_NAMES[dataset.config_shape[c]]}, {int(filled.sum())} filled"
        draw_map(row[0], shape, truth, com=dataset.config_com[c], filled=filled,
                 title=f"{label}: ground truth")
        for ax, v in zip(row[1:], ("image", "force_torque")):
            p = model_of[c][v].predict(frame.obs, h, frame.obs.xy)
            draw_map(ax, shape, p, h, title=f"{VARIANT_TITLES[v]}, k = {K_EVAL}")
    fig7.suptitle("Affordances of unseen shapes with k = 5 attempts (cf. [Veres20] Fig. 7)\n"
                  "red = likely to hold; ○ filled cells; + true centre of mass; "
                  "green ● held, red ✕ dropped", fontsize=9)

    picks9 = [s for s in (setup(*p) for p in FIG9) if s is not None]
    fig9, axes = plt.subplots(2 * len(picks9), K_EVAL + 1, figsize=(13, 2.0 * 2 * len(picks9)),
                              squeeze=False)
    for i, (c, frame, order, truth) in enumerate(picks9):
        shape, filled = dataset.shape(c), dataset.config_filled[c]
        for j, v in enumerate(("image", "force_torque")):
            row = axes[2 * i + j]
            draw_map(row[0], shape, truth, com=dataset.config_com[c], filled=filled,
                     title="ground truth")
            row[0].set_ylabel(f"{int(filled.sum())} filled\n{VARIANT_TITLES[v].split(' (')[0]}",
                              fontsize=9)
            for k in range(1, K_EVAL + 1):
                h = history_of(frame, order[:k])
                p = model_of[c][v].predict(frame.obs, h, frame.obs.xy)
                draw_map(row[k], shape, p, h, title=f"k = {k}")
    fig9.suptitle("Predictions as k = 1…5 attempts arrive, L shape unseen in training "
                  "(cf. [Veres20] Fig. 9)", fontsize=10)
    return {"affordance_fig7_maps": fig7, "affordance_fig9_k": fig9}


def fig8_panel(dataset: SuctionDataset, frames: list[ConfigFrame], gbm_of: dict[int, dict],
               guided_of: dict[int, object] | None, seed: int):
    """[Veres20] Fig. 8: the k = 0 "default" maps of unseen shapes beside the empty configuration's
    truth (at k = 0 nothing tells the fill; the guided network's supports are zeroed)."""
    from models_store.build.guided import object_frame_view

    plt = common.pyplot()
    picks = [c for c in (find_config(dataset, name, 0) for name in FIG8) if c is not None]
    columns = 2 + (guided_of is not None)
    fig, axes = plt.subplots(len(picks), columns, figsize=(3.0 * columns, 2.0 * len(picks)), squeeze=False)
    for row, c in zip(axes, picks):
        shape, frame = dataset.shape(c), frames[c]
        truth = success_probability(shape, dataset.config_filled[c], frame.obs.xy,
                                    np.random.default_rng([seed, 13, c]), GROUND_TRUTH_DRAWS)
        draw_map(row[0], shape, truth, com=dataset.config_com[c],
                 title=f"{SHAPE_NAMES[dataset.config_shape[c]]}: truth, nothing filled")
        draw_map(row[1], shape, gbm_of[c]["force_torque"].predict(frame.obs, History.empty(), frame.obs.xy),
                 title="boosted model, k = 0")
        if guided_of is not None:
            image, _, uv = object_frame_view(dataset, c)
            p = guided_of[c].predict_views(guided_of[c].empty_views(), -np.ones((1, 1), int),
                                           image[None], uv[None])[0]
            draw_map(row[2], shape, p, title="guided network, k = 0")
    fig.suptitle("Default affordances with k = 0 attempts, shapes unseen in training "
                 "(cf. [Veres20] Fig. 8)", fontsize=9)
    return fig


# -- plots and report -------------------------------------------------------------------------

def mean_std(values: list[float]) -> tuple[float, float]:
    return float(np.mean(values)), float(np.std(values))


def plot_auroc(scores: dict[str, Scores]):
    plt = common.pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    ks = np.arange(K_EVAL + 1)
    for ax, protocol in zip(axes, PROTOCOLS):
        for v in VARIANTS:
            m, s = np.array([mean_std(a) for a in scores[protocol].auroc[v]]).T
            ax.plot(ks, m, "o-", label=VARIANT_TITLES[v])
            ax.fill_between(ks, m - s, m + s, alpha=0.2)
        pm, ps = PAPER_BASELINE[protocol]
        ax.axhspan(pm - ps, pm + ps, color="gray", alpha=0.15)
        ax.axhline(pm, color="gray", ls="--", label=f"[Veres20] baseline {pm:.2f} ± {ps:.2f}")
        if protocol == "objects":
            ax.axhline(GOAL_UNSEEN_K5, color="k", ls=":", label=f"goal {GOAL_UNSEEN_K5} at k = 5")
        ax.set_title(PROTOCOL_TITLES[protocol], fontsize=10)
        ax.set_xlabel("k (supports at inference)")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("AUROC (mean ± std over folds × seeds)")
    axes[1].legend(fontsize=8, loc="lower right")
    fig.suptitle("[Veres20] Fig. 6 on the simulated suction dataset")
    return fig


def plot_com(scores: Scores):
    plt = common.pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    ks = np.arange(K_EVAL + 1)
    err = [np.concatenate(e) * 1000 for e in scores.com_error]
    axes[0].plot(ks, [e.mean() for e in err], "o-", label="mean")
    axes[0].plot(ks, [np.median(e) for e in err], "s--", label="median")
    axes[0].fill_between(ks, [np.percentile(e, 25) for e in err],
                         [np.percentile(e, 75) for e in err], alpha=0.2, label="25–75 %")
    axes[0].set_ylabel("centre-of-mass error (mm)")
    mass = [np.concatenate(e) * 1000 for e in scores.mass_error]
    axes[1].plot(ks, [m.mean() for m in mass], "o-", label="mean")
    axes[1].plot(ks, [np.median(m) for m in mass], "s--", label="median")
    axes[1].set_ylabel("mass error (g)")
    for ax in axes:
        ax.set_xlabel("k (earlier attempts)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Centre of mass and mass from the wrist readings (unseen shapes)")
    return fig


def plot_exploration(curves: dict[str, dict[str, np.ndarray]], best: float):
    plt = common.pyplot()
    titles = {"map_error": "mean |p − p*| over the graspable points",
              "chosen_success": "p* of the map's best grasp",
              "com_error": "centre-of-mass error (mm)", "entropy": "mean map entropy (nats)"}
    fig, axes = plt.subplots(1, 4, figsize=(15, 3.4))
    for ax, (metric, title) in zip(axes, titles.items()):
        for policy in POLICIES:
            values = curves[policy][metric] * (1000 if metric == "com_error" else 1)
            m = values.mean(axis=0)
            se = values.std(axis=0) / np.sqrt(len(values))
            steps = np.arange(len(m))
            ax.plot(steps, m, "o-", label=policy)
            ax.fill_between(steps, m - se, m + se, alpha=0.2)
        if metric == "chosen_success":
            ax.axhline(best, color="k", ls=":", label="best grasp on the object")
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("attempts made")
        ax.grid(alpha=0.3)
    axes[0].legend()
    axes[1].legend(fontsize=8)
    fig.suptitle("Exploring unseen shapes: next_best vs random attempts (± standard error)")
    return fig


def auroc_table(scores: dict[str, Scores]) -> str:
    rows = []
    for protocol in PROTOCOLS:
        for v in VARIANTS:
            cells = ["{:.3f} ± {:.3f}".format(*mean_std(a)) for a in scores[protocol].auroc[v]]
            rows.append([protocol, VARIANT_TITLES[v], *cells])
    return common.markdown_table(["protocol", "variant", *(f"k = {k}" for k in range(K_EVAL + 1))],
                                 rows)


def of_lifted(values: np.ndarray, lift: np.ndarray, reduce, digits: int) -> str:
    """``reduce`` of the values of histories with a lift, as a table cell (— if none)."""
    return common.fmt(reduce(values[lift]) if lift.any() else np.nan, digits)


def com_table(scores: Scores) -> str:
    rows = []
    for k in range(K_EVAL + 1):
        e = np.concatenate(scores.com_error[k]) * 1000
        m = np.concatenate(scores.mass_error[k]) * 1000
        lift = np.concatenate(scores.has_lift[k])
        covered = np.concatenate(scores.covered[k])
        rows.append([k, f"{lift.mean():.2f}", f"{e.mean():.1f}", f"{np.median(e):.1f}",
                     f"{np.percentile(e, 90):.1f}", of_lifted(e, lift, np.median, 1),
                     f"{m.mean():.1f}", of_lifted(m, lift, np.median, 1),
                     f"{covered.mean():.2f}", of_lifted(covered, lift, np.mean, 2)])
    return common.markdown_table(
        ["k", "histories with a lift", "CoM error mean (mm)", "median", "90 %",
         "median, with a lift", "mass error mean (g)", "median, with a lift",
         "true CoM in 95 % ellipse", "with a lift"], rows)


def exploration_table(curves: dict[str, dict[str, np.ndarray]]) -> str:
    rows = []
    for step in range(curves["random"]["map_error"].shape[1]):
        cells = [step]
        for metric, scale, digits in (("map_error", 1, 3), ("chosen_success", 1, 3),
                                      ("com_error", 1000, 1), ("entropy", 1, 3)):
            cells += [common.fmt(curves[p][metric][:, step].mean() * scale, digits) for p in POLICIES]
        rows.append(cells)
    header = ["attempts"]
    for name in ("mean abs(p − p*)", "p* of best grasp", "CoM error (mm)", "mean entropy"):
        header += [f"{name}: next_best", "random"]
    return common.markdown_table(header, rows)


def ms(values: list[float], digits: int = 3) -> str:
    """``mean ± std`` of per-fold values as a table cell (NaN folds left out)."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    return f"{v.mean():.{digits}f} ± {v.std():.{digits}f}" if len(v) else "—"


def spatial_table(scores: dict[str, Scores]) -> str:
    """Within-configuration AUROC and map error per k, with the success-rate-only baseline and
    the simulator's p*."""
    rows = []
    for protocol in PROTOCOLS:
        sc = scores[protocol]
        for v in VARIANTS:
            rows.append([protocol, VARIANT_TITLES[v], "within AUROC", *(ms(a) for a in sc.within[v])])
            rows.append([protocol, VARIANT_TITLES[v], "map error", *(ms(a) for a in sc.map_error[v])])
        rows.append([protocol, "success rate only (true rate of the configuration)", "pooled AUROC",
                     *[ms(sc.rate_auroc)] * (K_EVAL + 1)])
        rows.append([protocol, "simulator's p* (ceiling)", "pooled AUROC", *[ms(sc.truth_auroc)] * (K_EVAL + 1)])
        rows.append([protocol, "simulator's p* (ceiling)", "within AUROC", *[ms(sc.truth_within)] * (K_EVAL + 1)])
    return common.markdown_table(["protocol", "predictor", "measure", *(f"k = {k}" for k in range(K_EVAL + 1))],
                                 rows)


def robustness_table(scores: Scores) -> str:
    rows = [[error if error in ("position", "yaw") else f"readings: {error}",
             label or READING_ERRORS[error], ms(v["pooled"]), ms(v["within"])]
            for (error, label), v in scores.robust.items()]
    return common.markdown_table(["error", "level", "pooled AUROC, k = 5", "within AUROC, k = 5"], rows)


def new_shapes_table(new: list[dict[str, list[float]]], objects: Scores) -> str:
    rows = []
    for measure in ("pooled", "within"):
        rows.append([f"{'/'.join(s.name for s in NEW_SHAPES)} (outside the nine)", measure,
                     *(ms([n[measure][k] for n in new]) for k in range(K_EVAL + 1))])
        ref = objects.auroc if measure == "pooled" else objects.within
        rows.append(["unseen of the nine (objects protocol)", measure,
                     *(ms(a) for a in ref["force_torque"])])
    return common.markdown_table(["shapes", "AUROC", *(f"k = {k}" for k in range(K_EVAL + 1))], rows)


def guided_table(guided: dict) -> str:
    rows = []
    for protocol in PROTOCOLS:
        for m, title in (("gbm", "boosted model (force_torque)"), ("guided", "guided network")):
            r = guided[protocol][m]
            rows.append([protocol, title, ms(r["auroc"][0]), ms(r["auroc"][K_EVAL]), ms(r["within"][K_EVAL]),
                         ms(r["map_error"][0]), ms(r["map_error"][K_EVAL]),
                         f"{np.mean(r['fit_s']):.0f} ({np.mean(r['fit_cpu_s']):.0f} CPU)",
                         f"{np.mean(r['predict_ms']):.1f}"])
    return common.markdown_table(
        ["protocol", "model", "pooled AUROC k = 0", "pooled k = 5", "within k = 5", "map error k = 0",
         "map error k = 5", "fit s a fold (CPU s)", "predict ms a map"], rows)


def served_choice(guided: dict | None) -> tuple[str, float, float]:
    """The model that measures better within configurations at k = K_EVAL, averaged over the
    protocols: ``(name, gbm's, guided's)`` (guided's NaN when it was not run)."""
    if guided is None:
        return "gbm", float("nan"), float("nan")
    within = {m: float(np.mean([np.nanmean(guided[p][m]["within"][K_EVAL]) for p in PROTOCOLS])) for m in MODELS}
    return max(MODELS, key=lambda m: within[m]), within["gbm"], within["guided"]


def plot_robustness(scores: Scores):
    plt = common.pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(15, 3.8))
    for ax, error, unit in ((axes[0], "position", "mm"), (axes[1], "yaw", "°")):
        cases = [(lab, v) for (e, lab), v in scores.robust.items() if e == error]
        x = [float(lab.split()[0].rstrip("°")) for lab, _ in cases]
        for measure in ("pooled", "within"):
            m = [np.nanmean(v[measure]) for _, v in cases]
            sd = [np.nanstd(v[measure]) for _, v in cases]
            ax.errorbar(x, m, yerr=sd, marker="o", capsize=3, label=f"{measure} AUROC")
        ax.set_xlabel(f"registration error of each earlier attempt, std ({unit})")
        ax.set_title(f"{error} error", fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    names = list(READING_ERRORS)
    for i, measure in enumerate(("pooled", "within")):
        m = [np.nanmean(scores.robust[(n, "")][measure]) for n in names]
        axes[2].barh(np.arange(len(names)) + 0.4 * i, m, height=0.4, label=f"{measure} AUROC")
    axes[2].set_yticks(np.arange(len(names)) + 0.2, names, fontsize=8)
    axes[2].set_xlim(0.5, 1.0)
    axes[2].set_title("wrist readings", fontsize=10)
    axes[2].legend(fontsize=8, loc="upper left", bbox_to_anchor=(0.0, -0.08), ncol=2)
    axes[0].set_ylabel("AUROC, k = 5 (unseen shapes)")
    fig.suptitle("Robustness of the served model (image + force/torque, k = 5, leave-objects-out)")
    fig.tight_layout()
    return fig


def spatial_section(settings: Settings, scores: dict[str, Scores]) -> str:
    o = scores["objects"]
    return f"""## Within a configuration: where to grasp, not how heavy the object is

{spatial_table(scores)}

The pooled AUROC of Fig. 6 mixes configurations: much of it says *which* object is heavy
(its success rate), not *where* on it a grasp holds. A predictor that knows only each test
configuration's true success rate (the mean p* over its graspable region) and ignores the
position already scores {ms(o.rate_auroc)} pooled on unseen shapes. **Within one
configuration** (the AUROC among one configuration's queries, averaged over the fold's
configurations that have both outcomes) that predictor scores 0.5 by construction, and the
question is only the map's shape: image + force/torque reaches {ms(o.within['force_torque'][K_EVAL])}
at k = {K_EVAL} on unseen shapes, image-only {ms(o.within['image'][K_EVAL])}, no history
{ms(o.within['baseline'][K_EVAL])}; the simulator's own p* (the ceiling: the outcome's
remaining randomness is vacuum, lift and contact scatter) scores {ms(o.truth_within)}.
**Map error** is the mean |p − p*| over the graspable points of the test configurations'
object-frame view, the history being the first k of one seeded order of its attempts.
"""


def fig8_section(settings: Settings) -> str:
    return f"""## Fig. 8: default maps (k = 0)

![k = 0 maps](affordance_fig8_default.png)

With no attempt nothing tells where the fill is: both models fall back on a shape prior
learned from the training configurations (the boosted model from its query features, the
guided network with its support representations zeroed, as [Veres20] Fig. 8 does). Shapes
from the leave-objects-out folds of seed {settings.seeds[0]}, so each was unseen; the truth
shown is the configuration with nothing filled, the map a k = 0 prior would ideally give
for an empty object.
"""


def robustness_section(settings: Settings, scores: dict[str, Scores], new: list[dict]) -> str:
    return f"""## Robustness (served model, k = {K_EVAL}, unseen shapes)

![robustness](affordance_robustness.png)

{robustness_table(scores["objects"])}

Each earlier attempt of a test history is reported with its own error (drawn once per
attempt, seeded); the query points are exact (they are points of the current view).
*Position*: Gaussian error of the grasp point, std per horizontal axis. *Yaw*: the attempt
re-registered with a rotation about the surface's centroid of Gaussian std δ — its grasp
point and its readings turn together, as a mis-registered pose would turn them. *Readings*:
{"; ".join(f"{k} — {v}" for k, v in READING_ERRORS.items())}.

### A shape outside the training set

{new_shapes_table(new, scores["objects"])}

The boosted model fitted on all nine shapes of a seed, scored on every 0/1/2-cell
configuration of shapes it never saw (a plus and a U of five 40 mm cells, the same cup, sensor and §III-C sampling), beside the
leave-objects-out numbers of the nine.
"""


def guided_section(settings: Settings, guided: dict) -> str:
    served, w_gbm, w_guided = served_choice(guided)
    losses = np.asarray(guided["losses"])
    return f"""## The guided network beside the boosted model (seed {settings.seeds[0]}, both protocols)

{guided_table(guided)}

`--model guided`: [Veres20]'s guided network (`workers/affordance/guided.py`, CPU PyTorch,
the optional `graspdb[guided]` extra) trained on each fold's training configurations at
k = 5 with flips for {settings.guided_epochs} epochs (final training loss
{losses[:, -1].mean():.3f} ± {losses[:, -1].std():.3f}), every attempt in its own view,
beside the boosted model fitted on the same fold. Fit and predict are wall-clock seconds
on the shared two-core machine (the network on 2 threads, the booster on 1); predict is
one map over a test configuration's graspable points at k = 5. **Within configurations at
k = 5 (mean of the protocols): boosted {w_gbm:.3f}, guided {w_guided:.3f} — the served model
is `{served}`.**{LEAVE_ONE_OUT if w_guided < 0.5 else ""}
"""


LEAVE_ONE_OUT = """ A within-configuration AUROC below 0.5 is what a predictor that reads only
its supports' success fraction gets: a query's supports are drawn from the other attempts of
its configuration, which hold one success fewer when the query itself succeeded. The
network has learnt how well the object holds (its pooled AUROC) but not yet where."""


def report(settings: Settings, scores: dict[str, Scores], curves: dict, best: list[float],
           dataset_line: str, seconds: float, cpu_seconds: float, new: list[dict],
           guided: dict | None) -> str:
    unseen = mean_std(scores["objects"].auroc["force_torque"][K_EVAL])
    seen = mean_std(scores["stratified"].auroc["force_torque"][K_EVAL])
    base_o = mean_std(scores["objects"].auroc["baseline"][0])
    base_s = mean_std(scores["stratified"].auroc["baseline"][0])
    verdict = "meets" if unseen[0] >= GOAL_UNSEEN_K5 else "falls short of"
    final = {p: {m: curves[p][m][:, -1].mean() for m in curves[p]} for p in POLICIES}
    seeds = " ".join(map(str, settings.seeds))
    return f"""# Exploration-history affordance ([Veres20]) on the simulated suction dataset

`graspdb eval affordance --folds {settings.folds} --seeds {seeds}{' --model guided' if guided else ''}{f' --guided-epochs {settings.guided_epochs}' if guided and settings.guided_epochs != GUIDED_EPOCHS else ''}{' --quick' if settings.quick else ''}`
— {dataset_line}; {seconds / 60:.1f} min wall clock on the shared 2-core machine
({cpu_seconds / 60:.1f} min of CPU: everything runs on one core; the rest was other jobs).

**Headline.** With k = 5 earlier attempts, image + force/torque reaches AUROC
**{unseen[0]:.3f} ± {unseen[1]:.3f} on unseen shapes** (leave-objects-out) and
{seen[0]:.3f} ± {seen[1]:.3f} on seen shapes with unseen configurations; the issue's goal of
≥ {GOAL_UNSEEN_K5} on unseen shapes at k = 5 it {verdict}. Our baseline (no history) scores
{base_s[0]:.3f} ± {base_s[1]:.3f} and {base_o[0]:.3f} ± {base_o[1]:.3f} ([Veres20]'s:
0.67 ± 0.06 and 0.64 ± 0.04). The pooled AUROC partly measures how heavy each object is: a
predictor knowing only each configuration's true success rate scores
{ms(scores["objects"].rate_auroc)} pooled on unseen shapes; **within one configuration** the
model reaches {ms(scores["objects"].within["force_torque"][K_EVAL])} at k = 5 (the simulator's
own p*: {ms(scores["objects"].truth_within)}), with a map error abs(p − p*) of
{ms(scores["objects"].map_error["force_torque"][K_EVAL])}.

The numbers are not the paper's experiment: the dataset is our simulation of §III
(`models_store/build/suction.py`: rigid-lip peel model, per-attempt vacuum and lift acceleration,
contact scatter, wrist-sensor noise), the observation is the exact top surface, and the
model is gradient boosting over explicit support/physics features instead of the guided
CNN (`workers/affordance/model.py` says how they map). A simulation whose physics the
model's centre-of-mass solver shares is easier than the real cell; read the AUROC as what
this design achieves on data with the paper's structure, not as a reproduction.

## Fig. 6: AUROC against k (mean ± std over {settings.folds} folds × {len(settings.seeds)} seed(s))

![AUROC vs k](affordance_fig6_auroc.png)

{auroc_table(scores)}

Every query of a test fold is scored once per k with the first k of one random order of
the other attempts of its configuration; the AUROC pools the fold's queries against their
recorded outcomes. The baseline is constant in k by construction. Models are trained with
k ∈ {{0…8}} ({HISTORIES_PER_QUERY} histories per query attempt, {settings.boosting_rounds}
boosting rounds).

{spatial_section(settings, scores)}
{fig8_section(settings)}
{robustness_section(settings, scores, new)}
{guided_section(settings, guided) if guided else ''}
## Fig. 7 and Fig. 9: affordance maps

![k = 5 maps](affordance_fig7_maps.png)

![maps as k grows](affordance_fig9_k.png)

Maps come from the leave-objects-out models of seed {settings.seeds[0]} (the shape was not in
training). Ground truth: the simulator's success probability (256 Monte-Carlo draws a point).

## Centre of mass and mass against k (unseen shapes, every test history)

![CoM error vs k](affordance_com_error.png)

{com_table(scores["objects"])}

At k = 0 the estimate is the centroid of the observed top surface (uniform density). A
history whose attempts all failed has no torque equation: its estimate is the surface
weighted by the learned peel curve of the failures, with the spread of those weights as
its covariance (wide: it covers the truth almost always, and says little). Once one lift
exists, the error is set by the torque noise over the lever (≈ 6 mN·m / m·g, so lighter
objects are located worse) and the contact's scatter about the reported point (1.5 mm),
and it falls as 1/√(lifts). The mass of a lifted history is |F_z| / g (σ ≈ 14 g a lift, the
sensor's 0.13 N); without a lift it is the training configurations' mean, hence the large
mean error while many histories (those on 2-cell configurations) have no lift yet.

## next_best against random exploration ({len(best)} unseen configurations over {len(settings.seeds)} seed(s), {settings.explore_repeats} run(s) each per policy)

![exploration](affordance_next_best.png)

{exploration_table(curves)}

After 5 attempts: map error {final['next_best']['map_error']:.3f} (next_best) vs
{final['random']['map_error']:.3f} (random); success probability of the grasp the map
would choose {final['next_best']['chosen_success']:.3f} vs {final['random']['chosen_success']:.3f}
(the best grasp on these objects holds with {np.mean(best):.3f});
centre-of-mass error {final['next_best']['com_error'] * 1000:.1f} mm vs
{final['random']['com_error'] * 1000:.1f} mm; mean map entropy
{final['next_best']['entropy']:.3f} vs {final['random']['entropy']:.3f} nats.
`next_best` maximises the one-step expected drop of the map's summed entropy under the
model's own predictions (`workers/affordance/next_best.py`); random draws uniformly from
the graspable region, which is how the dataset's attempts were drawn (§III-C).
"""


# -- driver -----------------------------------------------------------------------------------

def settings_from(args: argparse.Namespace) -> Settings:
    if args.quick:
        return Settings(quick=True, folds=min(args.folds, 3), seeds=tuple(args.seeds[:1]), attempts_per_config=20,
                        boosting_rounds=80, explore_repeats=1, explore_configs_per_fold=2,
                        model=args.model, guided_epochs=min(args.guided_epochs, 2))
    return Settings(quick=False, folds=args.folds, seeds=tuple(args.seeds), attempts_per_config=None,
                    boosting_rounds=BOOSTER_PARAMS["max_iter"],
                    explore_repeats=args.explore_repeats, explore_configs_per_fold=None,
                    model=args.model, guided_epochs=args.guided_epochs)


def load_dataset(args: argparse.Namespace, settings: Settings, seed: int) -> SuctionDataset:
    if args.store is not None:
        from models_store.build.affordance import load_affordance_dataset

        return load_affordance_dataset(args.store)
    if settings.attempts_per_config is None:
        return simulate_dataset(seed)
    return simulate_dataset(seed, settings.attempts_per_config)


def run(args: argparse.Namespace) -> int:
    t0, cpu0 = time.time(), time.process_time()
    settings = settings_from(args)
    if settings.model == "guided":
        try:
            import torch  # noqa: F401
        except ImportError:
            raise SystemExit("--model guided needs PyTorch: pip install 'graspdb[guided]' "
                             "(or .venv/bin/pip install torch==2.13.0, the CPU build)") from None
    params = {**BOOSTER_PARAMS, "max_iter": settings.boosting_rounds}
    scores = {p: Scores() for p in PROTOCOLS}
    curves = {p: {m: [] for m in ("map_error", "chosen_success", "com_error", "entropy")}
              for p in POLICIES}
    figures, best, dataset_line, new_shapes, guided = {}, [], "", [], None
    gbm_of: dict[int, dict] = {}
    total = len(settings.seeds) * len(PROTOCOLS) * settings.folds
    with tqdm(total=total, desc="affordance eval", unit="fold") as bar:
        for seed in settings.seeds:
            dataset = load_dataset(args, settings, seed)
            dataset_line = (f"{dataset.n_configs} configurations × "
                            f"{dataset.parameters['attempts_per_config']} attempts "
                            f"(success rate {dataset.attempt_success.mean():.3f})")
            frames = [config_frame(dataset, c) for c in range(dataset.n_configs)]
            truths = {c: config_truth(dataset, frames[c], seed) for c in range(dataset.n_configs)}
            seed_folds = {}
            for protocol in PROTOCOLS:
                folds = (stratified_folds if protocol == "stratified" else object_folds)(
                    dataset, settings.folds, seed)
                seed_folds[protocol] = folds
                fold_models = []
                for i, test in enumerate(folds):
                    bar.set_postfix_str(f"seed {seed} {protocol} fold {i + 1}: fit")
                    train = np.setdiff1d(np.arange(dataset.n_configs), test)
                    models = fit_variants(dataset, train, seed, booster_params=params,
                                          frames=[frames[c] for c in train])
                    bar.set_postfix_str(f"seed {seed} {protocol} fold {i + 1}: score")
                    score_fold(models, frames, dataset, test, seed, scores[protocol], truths)
                    if protocol == "objects":
                        score_robustness(models["force_torque"], frames, dataset, test, seed,
                                         scores[protocol])
                        best += explore_fold(models["force_torque"], dataset, frames, test,
                                             seed, settings, curves)
                        if seed == settings.seeds[0]:
                            gbm_of.update({int(c): models for c in test})
                    fold_models.append(models)
                    bar.update()
                if protocol == "objects" and seed == settings.seeds[0]:
                    figures.update(map_panels(dataset, frames, fold_models, folds, seed))
            bar.set_postfix_str(f"seed {seed}: shapes outside the nine")
            everything = fit_affordance_model(dataset, np.arange(dataset.n_configs), seed,
                                              booster_params=params, frames=frames)
            new_shapes.append(score_new_shapes(everything, seed, dataset.parameters["attempts_per_config"]))
            if settings.model == "guided" and seed == settings.seeds[0]:
                bar.set_postfix_str(f"seed {seed}: guided network")
                guided = compare_guided(dataset, frames, seed_folds, truths, seed, params,
                                        settings.guided_epochs)
                fig8_dataset, fig8_frames = dataset, frames
            elif seed == settings.seeds[0]:
                fig8_dataset, fig8_frames = dataset, frames
    curves = {p: {m: np.asarray(v) for m, v in c.items()} for p, c in curves.items()}
    figures = {"affordance_fig6_auroc": plot_auroc(scores),
               "affordance_com_error": plot_com(scores["objects"]),
               "affordance_next_best": plot_exploration(curves, float(np.mean(best))),
               "affordance_robustness": plot_robustness(scores["objects"]),
               "affordance_fig8_default": fig8_panel(fig8_dataset, fig8_frames, gbm_of,
                                                     guided["models"] if guided else None,
                                                     settings.seeds[0]),
               **figures}
    markdown = report(settings, scores, curves, best, dataset_line, time.time() - t0,
                      time.process_time() - cpu0, new_shapes, guided)
    paths = common.write_outputs(args.out, "affordance", markdown, figures)
    summary = {p: {v: [mean_std(a) for a in scores[p].auroc[v]] for v in VARIANTS} for p in PROTOCOLS}
    spatial = {p: {"within_mean_std": {v: [mean_std(a) for a in scores[p].within[v]] for v in VARIANTS},
                   "map_error_mean_std": {v: [mean_std(a) for a in scores[p].map_error[v]] for v in VARIANTS},
                   "success_rate_only_auroc": mean_std(scores[p].rate_auroc),
                   "truth_auroc": mean_std(scores[p].truth_auroc),
                   "truth_within": mean_std(scores[p].truth_within)} for p in PROTOCOLS}
    robust = [{"error": e, "level": lab, "pooled": mean_std(v["pooled"]), "within": mean_std(v["within"])}
              for (e, lab), v in scores["objects"].robust.items()]
    served, w_gbm, w_guided = served_choice(guided)
    (args.out / "affordance.json").write_text(json.dumps(common.jsonable({
        "settings": dataclasses.asdict(settings), "auroc_mean_std": summary, "spatial": spatial,
        "robustness_objects_k5": robust,
        "new_shapes": {"shapes": [s.name for s in NEW_SHAPES],
                       **{m: [mean_std([n[m][k] for n in new_shapes]) for k in range(K_EVAL + 1)]
                          for m in ("pooled", "within")}},
        "guided": None if guided is None else {
            p: {m: {key: ([mean_std(a) for a in val] if key in ("auroc", "within", "map_error") else val)
                    for key, val in guided[p][m].items()} for m in MODELS} for p in PROTOCOLS},
        "guided_losses": None if guided is None else guided["losses"],
        "served": {"model": served, "within_k5_gbm": w_gbm, "within_k5_guided": w_guided},
        "exploration": {p: {m: v.mean(axis=0).tolist() for m, v in c.items()} for p, c in curves.items()},
    }), indent=2) + "\n")
    for path in paths + [args.out / "affordance.json"]:
        print(path)
    return 0


def explore_fold(model: AffordanceModel, dataset: SuctionDataset, frames: list[ConfigFrame],
                 test: np.ndarray, seed: int, settings: Settings, curves: dict) -> list[float]:
    """Run both policies on the fold's unseen configurations, appending to ``curves``.

    Returns the best ground-truth success probability of each explored configuration (what
    a perfect map would let the robot grasp with).
    """
    chosen = test if settings.explore_configs_per_fold is None else \
        np.random.default_rng([seed, 19]).permutation(test)[: settings.explore_configs_per_fold]
    best = []
    for c in chosen:
        target = make_target(dataset, frames[c], seed)
        best.append(float(target.truth.max()))
        for r in range(settings.explore_repeats):
            for policy in POLICIES:
                # both policies' r-th runs start from the same physics stream
                physics = np.random.default_rng([seed, 23, int(c), r])
                choice = np.random.default_rng([seed, 29, int(c), r])
                for metric, values in explore(model, target, policy, K_EVAL, physics,
                                              choice).items():
                    curves[policy][metric].append(values)
    return best
