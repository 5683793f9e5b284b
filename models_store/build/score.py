"""The ``fusion`` stage's score model: eq. 1's terms → P(success), chosen on validation objects.

Stored views of validation objects are planned as a served default plan would plan them, in
both of [Brook11]'s conditions (*database*: the object's model in recognition and the served
forests; *novel*: its model excluded and forests fitted on the train split), once per eq. 4
error model (:data:`workers.fusion.robustness.MODES`); every pooled grasp is judged on the full
mesh by the store's labeller. Each (error model, kind) pair is scored by log-loss out of fold
(folds by object) and the best is fitted on every sample. Why: docs/methods/fusion.md § The score.
"""
from __future__ import annotations

import tempfile
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import skops.io as sio
from scipy.stats import spearmanr
from sklearn.ensemble import HistGradientBoostingClassifier
from sklearn.isotonic import IsotonicRegression
from sklearn.linear_model import LogisticRegression
from sklearn.model_selection import GroupKFold
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler

from models_store.build.forests import BUILD_JOBS, fit_forest, save_forest
from models_store.build.views import NOVEL_FOREST, ViewJob, map_views, observed
from models_store.exemplars import exemplar_table
from models_store.store import Store
from workers.classify.forest import exemplar_features
from workers.fusion.fusion import fuse
from workers.fusion.representations import BUILDERS, PlanInputs, default_names
from workers.fusion.robustness import MODES
from workers.fusion.score import ScoreModel, score_features

CONDITIONS = ("database", "novel")
SAMPLES_FILE = "score_samples.npz"
KINDS = ("isotonic", "logistic", "boosted")
N_FOLDS = 4
#: The gradient-boosted candidate: depth-3 trees, 100 samples a leaf (of 4 settings, the least
#: out-of-fold log-loss on the small store's validation plans: docs/methods/fusion.md § The score).
BOOSTER = dict(max_iter=100, learning_rate=0.05, max_depth=3, min_samples_leaf=100, l2_regularization=1.0)
#: Probabilities are clipped this far from 0 and 1 in the log-loss.
EPS = 1e-6


@dataclass
class ScoreSamples:
    """Every labelled pooled grasp of the validation plans.

    Attributes
    ----------
    features : dict mode -> (n, f) float — :func:`workers.fusion.score.score_features` under each eq. 4 mode
    truth : (n,) float — labeller success probability on the full mesh
    group : (n,) str — the object
    scene : (n,) int — which plan (view × condition) it was pooled in
    condition : (n,) str
    """

    features: dict
    truth: np.ndarray
    group: np.ndarray
    scene: np.ndarray
    condition: np.ndarray


def novel_forests(store: Store, seed: int) -> list:
    """The served classifier's forests, one per stand-off, fitted on the train split only (with the
    served calibration maps, themselves fitted out of fold): what a validation object is to a novel plan."""
    table = exemplar_table(store)
    train = np.flatnonzero(table.object_split[table.object] == "train")
    X = exemplar_features(store, train)
    return [fit_forest(X, np.asarray(table.label[train, s]), random_state=seed + s,
                       n_jobs=BUILD_JOBS).set_params(n_jobs=1) for s in range(len(table.standoffs))]


def score_view(job: ViewJob, i: int, view) -> list[tuple[str, dict, np.ndarray]]:
    """One validation view planned in both conditions under every eq. 4 mode: ``(condition,
    {mode: (m, f) features}, (m,) truth)`` of each plan that pooled grasps (module text)."""
    ctx, obs = observed(job, view)
    if obs is None:
        return []
    object_id, _, _, T_table_object = view
    plans = []
    for c, (name, base) in enumerate(zip(CONDITIONS, ctx.planners)):
        planner = replace(base)  # its error model is set per mode below; the representations read it
        names = default_names(base.confidences)
        inputs = PlanInputs(obs=obs, names=names, exclude={object_id} if name == "novel" else set(), seed=job.seed)
        representations = [r for n in names for r in BUILDERS[n](planner, inputs)]
        pools = {}
        for mode in MODES:
            planner.robustness = mode
            pools[mode] = fuse(representations)
        poses = pools["none"].poses
        if not len(poses):
            continue
        truth = ctx.label(object_id, T_table_object, obs.to_cloud(poses), np.random.default_rng([job.seed, 16, i, c]))
        plans.append((name, {mode: score_features(fused) for mode, fused in pools.items()}, truth))
    return plans


def score_samples(job: ViewJob, store: Store, views, progress: bool, n_jobs: int = BUILD_JOBS) -> ScoreSamples:
    """Plan every view in both conditions under every eq. 4 mode and label the pools (module text).

    Parameters
    ----------
    job : ViewJob — with ``doc``, the planner being built (no score model yet), its classifier the served one
    store : Store — the store in progress (its train split fits the novel condition's forests)
    views : iterable of ``(object_id, points, viewpoint, T_table_object)`` of validation objects
    n_jobs : int — processes the views are dealt to
    """
    with tempfile.TemporaryDirectory(prefix="graspdb-novel-") as novel:
        for s, forest in enumerate(novel_forests(store, job.seed)):
            save_forest(forest, Path(novel) / NOVEL_FOREST.format(s))
        views = list(views)
        plans = [(view[0], plan) for view, done in zip(views, map_views(score_view, replace(job, novel=novel), views,
                                                                        "store: fusion score", progress, n_jobs))
                 for plan in done]
    stack = (lambda parts: np.concatenate(parts) if parts else np.zeros(0))
    return ScoreSamples({m: np.concatenate([f[m] for _, (_, f, _) in plans]) if plans else np.zeros((0, 0))
                         for m in MODES},
                        stack([t for _, (_, _, t) in plans]),
                        np.array([o for o, (_, _, t) in plans for _ in t]),
                        np.array([j for j, (_, (_, _, t)) in enumerate(plans) for _ in t], dtype=np.int64),
                        np.array([n for _, (n, _, t) in plans for _ in t]))


def fit_kind(kind: str, X: np.ndarray, y: np.ndarray, seed: int):
    """A score model of ``kind`` fitted to soft outcomes ``y (n,)`` in [0, 1] (each row counted as a
    success with weight y and a failure with weight 1 − y)."""
    if kind == "isotonic":
        return IsotonicRegression(y_min=0.0, y_max=1.0, out_of_bounds="clip").fit(X[:, 0], y)
    X2, y2, w2 = np.vstack([X, X]), np.r_[np.ones(len(y)), np.zeros(len(y))], np.r_[y, 1.0 - y]
    if kind == "logistic":
        pipeline = make_pipeline(StandardScaler(), LogisticRegression(C=1.0, max_iter=2000))
        return pipeline.fit(X2, y2, logisticregression__sample_weight=w2)
    return HistGradientBoostingClassifier(**BOOSTER, random_state=seed).fit(X2, y2, sample_weight=w2)


def log_loss(p: np.ndarray, y: np.ndarray) -> float:
    """Mean log-loss of probabilities ``p`` against soft outcomes ``y``."""
    p = np.clip(p, EPS, 1 - EPS)
    return float(-np.mean(y * np.log(p) + (1 - y) * np.log(1 - p)))


def out_of_fold(kind: str, X: np.ndarray, y: np.ndarray, groups: np.ndarray, seed: int) -> np.ndarray:
    """Each sample's score from the model of ``kind`` fitted on the other objects' folds."""
    out = np.empty(len(y))
    folds = GroupKFold(n_splits=min(N_FOLDS, len(np.unique(groups))))
    for fit_on, held in folds.split(X, y, groups):
        out[held] = ScoreModel(kind, fit_kind(kind, X[fit_on], y[fit_on], seed)).predict(X[held])
    return out


def rank_correlation(score: np.ndarray, truth: np.ndarray) -> float:
    """Spearman's ρ of ``score`` against ``truth`` (one scene's grasps); NaN with fewer than
    three grasps or either constant (no ranking to compare)."""
    if len(score) < 3 or not np.ptp(score) > 0 or not np.ptp(truth) > 0:
        return float("nan")
    return float(spearmanr(score, truth).statistic)


def scene_report(score: np.ndarray, samples: ScoreSamples) -> dict:
    """Within-scene ranking quality of ``score``: top grasp succeeds (share), mean Spearman."""
    top, rho = [], []
    for s in np.unique(samples.scene):
        mine = samples.scene == s
        t, p = samples.truth[mine], score[mine]
        top.append(float(t[np.lexsort((np.arange(len(p)), -p))[0]] >= 0.5))
        rho.append(rank_correlation(p, t))
    rho = [r for r in rho if np.isfinite(r)]
    return {"top_success": round(float(np.mean(top)), 4), "spearman": round(float(np.mean(rho)), 4) if rho else None}


def choose_score_model(samples: ScoreSamples, seed: int) -> tuple[str, ScoreModel, dict]:
    """The (eq. 4 mode, score model) of least out-of-fold log-loss, fitted on every sample, and the
    comparison: ``{mode: {kind: {"log_loss", "top_success", "spearman"}}}``."""
    comparison, best = {}, None
    for mode, X in samples.features.items():
        comparison[mode] = {}
        for kind in KINDS:
            p = out_of_fold(kind, X, samples.truth, samples.group, seed)
            entry = {"log_loss": round(log_loss(p, samples.truth), 5), **scene_report(p, samples)}
            comparison[mode][kind] = entry
            if best is None or entry["log_loss"] < best[0]:
                best = (entry["log_loss"], mode, kind)
    _, mode, kind = best
    fitted = ScoreModel(kind, fit_kind(kind, samples.features[mode], samples.truth, seed))
    return mode, fitted, comparison


def save_score_model(model: ScoreModel, path) -> None:
    """Write ``model``'s estimator as a skops file (no pickle)."""
    sio.dump(model.estimator, path)


def save_samples(samples: ScoreSamples, path) -> None:
    """Write the labelled validation pools (npz, no pickle) for re-analysis: ``features_<mode>``,
    ``truth``, ``group``, ``scene``, ``condition``."""
    np.savez_compressed(path, truth=samples.truth, group=samples.group.astype(str), scene=samples.scene,
                        condition=samples.condition.astype(str),
                        **{f"features_{mode}": X for mode, X in samples.features.items()})
