"""``graspdb eval classify``: [Bohg16] Fig. 6 (accuracy and MCC) and Fig. 4–5 (ROC) on our test split.

Per object set (bottles, small, medium, large, all) and stand-off, a forest with the paper's
parameters is trained on the train split once per seed and scored on the test split's
executable grasps: accuracy and MCC at the majority vote (p > 0.5), ROC AUC, mean and standard
deviation over the seeds. Baseline on the same features: a gradient-boosted classifier
(:data:`BOOSTER_PARAMS`) in place of the CNN [Bohg16] compares with. MCC and AUC are undefined
(—) where a test split has no positives.

Writes ``docs/results/classify.md``, ``classify.json`` and ``classify_roc.png``. Decisions:
docs/methods/evaluations.md "eval classify".
"""
from __future__ import annotations

import argparse
import warnings
from functools import partial

import numpy as np
from sklearn.ensemble import HistGradientBoostingClassifier
from threadpoolctl import threadpool_limits
from tqdm import tqdm

from graspdb.evals import _common as common
from models_store.build.forests import FOREST_PARAMS, Scorer, fit_forest
from models_store.sets import EVAL_SETS
from workers.classify.forest import positive_probability

BOOSTER_PARAMS: dict = dict(max_iter=200, learning_rate=0.1, max_leaf_nodes=31, early_stopping=False)
QUICK_BOOSTER_PARAMS: dict = dict(max_iter=20, learning_rate=0.2, max_leaf_nodes=15, early_stopping=False)

#: [Bohg16] Fig. 6, Random Forest, per set and stand-off (s-off 0, s-off 1).
PAPER: dict[str, dict[str, tuple[float, float]]] = {
    "acc": {"bottles": (0.977, 0.944), "small": (0.894, 0.935), "medium": (0.95, 0.919),
            "large": (0.982, 0.976), "all": (0.946, 0.941)},
    "mcc": {"bottles": (0.895, 0.748), "small": (0.524, 0.488), "medium": (0.629, 0.549),
            "large": (0.612, 0.364), "all": (0.585, 0.486)},
}
#: Test positives below which an MCC is reported but flagged as resting on too few positives.
FEW_POSITIVES = 30


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("classify", help="[Bohg16] Fig. 4–6: forest accuracy, MCC and ROC per set",
                                   description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    common.add_arguments(parser, seeds=(0, 1, 2))
    parser.set_defaults(func=run)


def fit_booster(X: np.ndarray, y: np.ndarray, params: dict) -> HistGradientBoostingClassifier:
    """The gradient-boosted baseline on one stand-off's labels (one OpenMP thread: shared cores)."""
    with threadpool_limits(limits=1, user_api="openmp"):
        return HistGradientBoostingClassifier(random_state=0, **params).fit(X, y)


def booster_probability(booster: HistGradientBoostingClassifier, X: np.ndarray) -> np.ndarray:
    """p(l = 1) of each row, ``(n,)``; 0 for a booster trained on negatives only."""
    if 1 not in booster.classes_:
        return np.zeros(len(X))
    with threadpool_limits(limits=1, user_api="openmp"):
        return booster.predict_proba(X)[:, list(booster.classes_).index(1)]


def booster_params_of(args: argparse.Namespace) -> dict:
    """The booster's parameters of an evaluation run: :data:`QUICK_BOOSTER_PARAMS` with ``--quick``."""
    return QUICK_BOOSTER_PARAMS if args.quick else BOOSTER_PARAMS


def booster_scorer(params: dict) -> Scorer:
    """``(X, y) -> (X -> p)``: fits the booster and returns its :func:`booster_probability`
    (the ``scorer`` of :func:`models_store.build.forests.cross_fitted_calibration`)."""
    return lambda X, y: partial(booster_probability, fit_booster(X, y, params))


def evaluate_cell(X_train: np.ndarray, y_train: np.ndarray, X_test: np.ndarray, y_test: np.ndarray,
                  seeds: list[int], booster_params: dict, bar: tqdm | None = None) -> dict:
    """Forest (per seed) and booster scores of one set and stand-off.

    Parameters
    ----------
    X_train, X_test : (n, f) float
        Probe features of the train and test exemplars.
    y_train, y_test : (n,) int
        Their labels at this stand-off.
    seeds : list of int
        Forest seeds.
    booster_params : dict

    Returns
    -------
    dict
        ``forest``: list of :func:`_common.binary_scores` per seed; ``booster``: one such dict;
        ``roc``: {"forest": (fpr, tpr) of the first seed or None, "booster": …};
        ``train_positives``, ``test_positives``.
    """
    forest_scores, first = [], None
    for seed in seeds:
        p = positive_probability(fit_forest(X_train, y_train, random_state=seed), X_test)
        forest_scores.append(common.binary_scores(y_test, p))
        first = p if first is None else first
        if bar is not None:
            bar.update()
    booster = booster_probability(fit_booster(X_train, y_train, booster_params), X_test)
    if bar is not None:
        bar.update()
    return {
        "forest": forest_scores,
        "booster": common.binary_scores(y_test, booster),
        "roc": {"forest": common.roc(y_test, first), "booster": common.roc(y_test, booster)},
        "train_positives": int(np.sum(y_train)),
        "test_positives": int(np.sum(y_test)),
    }


def evaluate(data: common.Data, *, seeds: list[int], booster_params: dict = BOOSTER_PARAMS,
             sets: tuple[str, ...] = EVAL_SETS, progress: bool = True) -> dict[tuple[str, int], dict]:
    """Every set × stand-off cell (:func:`evaluate_cell`), forests per set on its train split."""
    n_standoffs = len(data.table.standoffs)
    out = {}
    with tqdm(total=len(sets) * n_standoffs * (len(seeds) + 1), desc="eval classify: fits", unit="fit",
              disable=not progress) as bar:
        for name in sets:
            train, test = data.rows(name, "train"), data.rows(name, "test")
            for s in range(n_standoffs):
                bar.set_postfix_str(f"{name} s-off {s}")
                scored = data.executable(test, s)
                out[(name, s)] = evaluate_cell(data.X[train], data.labels(train, s), data.X[scored],
                                               data.labels(scored, s), seeds, booster_params, bar)
    return out


def seed_mean(scores: list[dict], key: str) -> tuple[float, float]:
    """Mean and standard deviation over seeds, ignoring seeds where the value is undefined."""
    values = np.array([s[key] for s in scores], dtype=np.float64)
    values = values[np.isfinite(values)]
    if not len(values):
        return float("nan"), float("nan")
    return float(values.mean()), float(values.std())


def render(cells: dict, data: common.Data, seeds: list[int], booster_params: dict) -> str:
    """The markdown report: the Fig. 6 table (with the paper's row), then notes derived from the numbers."""
    keys = list(cells)
    header = ["", *[f"{n} s-off {s}" for n, s in keys]]

    def row(label: str, values: list[str]) -> list[str]:
        return [label, *values]

    def forest(key: str) -> list[str]:
        return [f"{common.fmt(m)} ± {common.fmt(sd)}" if np.isfinite(m) else "—"
                for m, sd in (seed_mean(cells[k]["forest"], key) for k in keys)]

    rows = [
        row("Forest Acc", forest("acc")),
        row("Forest MCC", forest("mcc")),
        row("Forest AUC", forest("auc")),
        row("Paper forest Acc", [common.fmt(PAPER["acc"][n][s]) for n, s in keys]),
        row("Paper forest MCC", [common.fmt(PAPER["mcc"][n][s]) for n, s in keys]),
        row("Booster Acc", [common.fmt(cells[k]["booster"]["acc"]) for k in keys]),
        row("Booster MCC", [common.fmt(cells[k]["booster"]["mcc"]) for k in keys]),
        row("Booster AUC", [common.fmt(cells[k]["booster"]["auc"]) for k in keys]),
        row("test exemplars", [str(cells[k]["booster"]["n"]) for k in keys]),
        row("test positives", [str(cells[k]["test_positives"]) for k in keys]),
        row("test positive fraction", [common.fmt(cells[k]["booster"]["positive_fraction"]) for k in keys]),
        row("train positives", [str(cells[k]["train_positives"]) for k in keys]),
        row("forest predicted positive fraction",
            [common.fmt(seed_mean(cells[k]["forest"], "predicted_positive_fraction")[0]) for k in keys]),
    ]
    test_objects = {n: len(np.unique(data.table.object[data.rows(n, "test")])) for n, _ in keys}
    notes = []
    for n, s in keys:
        c = cells[(n, s)]
        acc, mcc = seed_mean(c["forest"], "acc")[0], seed_mean(c["forest"], "mcc")[0]
        where = f"{n} s-off {s} ({test_objects[n]} test objects, {c['test_positives']} test positives)"
        if c["test_positives"] == 0:
            notes.append(f"- {where}: no positives in the test split — MCC and AUC are undefined; the "
                         f"accuracy {common.fmt(acc)} only measures how rarely the forest predicts a positive.")
            continue
        few = " — too few positives for a stable MCC" if c["test_positives"] < FEW_POSITIVES else ""
        none = seed_mean(c["forest"], "predicted_positive_fraction")[0] == 0
        if none:
            notes.append(f"- {where}: the forest predicts no positive at p > 0.5 (MCC 0){few}; its ROC AUC "
                         f"is {common.fmt(seed_mean(c['forest'], 'auc')[0])}.")
            continue
        dm, da = mcc - PAPER["mcc"][n][s], acc - PAPER["acc"][n][s]
        better = " The booster's MCC is higher." if c["booster"]["mcc"] > mcc else ""
        notes.append(f"- {where}: forest MCC {common.fmt(mcc)} is {'below' if dm < 0 else 'at or above'} the "
                     f"paper's {common.fmt(PAPER['mcc'][n][s])} by {abs(dm):.3f}, accuracy "
                     f"{common.fmt(acc)} ({'+' if da >= 0 else '−'}{abs(da):.3f}){few}.{better}")
    params = " / ".join(str(FOREST_PARAMS[p]) for p in ("n_estimators", "min_samples_leaf", "max_features"))
    return "\n".join([
        "# Template classification ([Bohg16] Fig. 4–6), test split",
        "",
        common.store_line(data.store),
        "",
        f"Forests: {params} (trees / min samples a leaf / features a split), Gini, one per set and "
        f"stand-off, trained on the set's train split; mean ± std over seeds {seeds}. Booster: "
        f"HistGradientBoostingClassifier {booster_params} on the same 900-d probe features. "
        "Positive at p > 0.5. Command: `graspdb eval classify`.",
        "",
        common.markdown_table(header, rows),
        "",
        "## Notes (generated from the numbers above)",
        "",
        *notes,
        "",
        "The paper's database had ~500k templates of >700 objects; this store has "
        f"{len(data.table)} exemplars of {len(data.table.object_ids)} objects, so each test split holds only a "
        "few objects and its score depends on which objects they are (object-level variance, not "
        "seed variance, dominates; the ± is over forest seeds only). ROC curves: `classify_roc.png`.",
        "",
    ])


def plot_roc(cells: dict):
    """[Bohg16] Fig. 4–5: ROC per set, forest dashed and booster solid, one colour per stand-off."""
    plt = common.pyplot()
    names = list(dict.fromkeys(n for n, _ in cells))
    fig, axes = plt.subplots(1, len(names), figsize=(3.2 * len(names), 3.4), squeeze=False)
    for ax, name in zip(axes[0], names):
        for (n, s), c in cells.items():
            if n != name:
                continue
            for model, style in (("forest", "--"), ("booster", "-")):
                curve = c["roc"][model]
                if curve is not None:
                    ax.plot(*curve, style, color=f"C{s}", label=f"{model} s-off {s}")
        if not ax.lines:
            ax.text(0.5, 0.5, "no test positives", ha="center", va="center", transform=ax.transAxes)
        ax.plot([0, 1], [0, 1], ":", color="0.6", lw=0.8)
        ax.set_title(name)
        ax.set_xlabel("false positive rate")
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1)
        if ax.lines and len(ax.lines) > 1:
            ax.legend(fontsize=7, loc="lower right")
    axes[0][0].set_ylabel("true positive rate")
    fig.suptitle("[Bohg16] Fig. 4–5 on our test split: forest (dashed) vs gradient boosting (solid)", fontsize=9)
    fig.tight_layout()
    return fig


def run(args: argparse.Namespace) -> int:
    booster_params = booster_params_of(args)
    data = common.load_data(common.open_store(args.store))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        cells = evaluate(data, seeds=list(args.seeds), booster_params=booster_params)
    paths = common.write_outputs(args.out, "classify", render(cells, data, list(args.seeds), booster_params),
                                 {"classify_roc": plot_roc(cells)})
    doc = {"seeds": list(args.seeds), "forest_params": FOREST_PARAMS, "booster_params": booster_params,
           "cells": {f"{n}/{s}": {k: v for k, v in c.items() if k != "roc"} for (n, s), c in cells.items()}}
    return common.printed([*paths, common.write_json(args.out, "classify", doc)])
