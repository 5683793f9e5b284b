"""``graspdb eval grid``: the forest grid search of [Bohg16] §V-B on the validation split.

Per object set and stand-off, forests trained on the train split over a grid of tree count,
minimum samples a leaf and feature candidates a split are scored by validation MCC at the
majority vote (ties: ROC AUC). Reported: the per-cell winners, their median and the single
setting with the best mean MCC, next to the paper's 15 / 5 / 60. One forest of the largest tree
count gives every smaller count (:func:`first_trees`).

Writes ``docs/results/grid.md``, ``grid.json`` and ``grid.png``. Why this criterion:
docs/methods/evaluations.md "eval grid".
"""
from __future__ import annotations

import argparse
import copy
import itertools

import numpy as np
from sklearn.ensemble import RandomForestClassifier
from tqdm import tqdm

from graspdb.evals import _common as common
from models_store.build.forests import FOREST_PARAMS, fit_forest
from models_store.sets import EVAL_SETS
from workers.classify.forest import positive_probability

GRID: dict[str, tuple[int, ...]] = {
    "n_estimators": (5, 10, 15, 25),
    "min_samples_leaf": (2, 5, 20),
    "max_features": (20, 60, 120),
}
QUICK_GRID: dict[str, tuple[int, ...]] = {
    "n_estimators": (2, 4),
    "min_samples_leaf": (2, 5),
    "max_features": (10, 60),
}
PARAMS = ("n_estimators", "min_samples_leaf", "max_features")


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("grid", help="[Bohg16] §V-B forest grid search on the validation split",
                                   description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    common.add_arguments(parser)
    parser.set_defaults(func=run)


def first_trees(forest: RandomForestClassifier, k: int) -> RandomForestClassifier:
    """The forest of ``forest``'s first ``k`` trees (sklearn's fit with ``n_estimators=k``, same seed)."""
    sub = copy.copy(forest)
    sub.estimators_ = forest.estimators_[:k]
    sub.n_estimators = k
    return sub


def search_cell(X_train: np.ndarray, y_train: np.ndarray, X_val: np.ndarray, y_val: np.ndarray,
                grid: dict[str, tuple[int, ...]], seed: int, bar: tqdm | None = None) -> list[dict]:
    """Validation scores of every grid point for one set and stand-off.

    Parameters
    ----------
    X_train, X_val : (n, f) float
        Probe features of the train and validation exemplars.
    y_train, y_val : (n,) int
        Their labels at this stand-off.
    grid : dict
        Values of ``n_estimators``, ``min_samples_leaf``, ``max_features``.
    seed : int
        Every forest's ``random_state``.

    Returns
    -------
    list of dict
        One per grid point: the three parameters and :func:`_common.binary_scores` keys.
    """
    out = []
    largest = max(grid["n_estimators"])
    for leaf, features in itertools.product(grid["min_samples_leaf"], grid["max_features"]):
        forest = fit_forest(X_train, y_train, random_state=seed, n_estimators=largest,
                            min_samples_leaf=leaf, max_features=features)
        for k in grid["n_estimators"]:
            scores = common.binary_scores(y_val, positive_probability(first_trees(forest, k), X_val))
            out.append({"n_estimators": k, "min_samples_leaf": leaf, "max_features": features} | scores)
        if bar is not None:
            bar.update()
    return out


def rank_key(entry: dict) -> tuple[float, float]:
    """Sort key, best first: validation MCC (undefined counts lowest), then AUC."""
    mcc, auc = entry["mcc"], entry["auc"]
    return (-(mcc if np.isfinite(mcc) else -2.0), -(auc if np.isfinite(auc) else -1.0))


def summarise(cells: dict[tuple[str, int], list[dict]], grid: dict[str, tuple[int, ...]]) -> dict:
    """Per-cell winners, their median setting (on the grid) and the best mean-MCC setting.

    Returns
    -------
    dict
        ``best`` {"set/s": entry}, ``median_of_best`` {param: value} over the cells with a
        defined MCC, ``mean_mcc``
        [{params, mean_mcc, mean_auc}] best first, ``paper`` (the 15 / 5 / 60 entry of that list).
    """
    best = {f"{name}/{s}": min(entries, key=rank_key) for (name, s), entries in cells.items()}
    # a cell without any defined MCC ranks nothing; its "winner" is just the first grid point
    informative = [b for b in best.values() if np.isfinite(b["mcc"])] or list(best.values())
    median = {}
    for p in PARAMS:
        m = float(np.median([b[p] for b in informative]))
        median[p] = int(min(grid[p], key=lambda v: (abs(v - m), v)))
    by_setting: dict[tuple[int, ...], list[dict]] = {}
    for entries in cells.values():
        for e in entries:
            by_setting.setdefault(tuple(e[p] for p in PARAMS), []).append(e)
    mean = []
    for setting, entries in by_setting.items():
        mccs = [e["mcc"] for e in entries if np.isfinite(e["mcc"])]
        aucs = [e["auc"] for e in entries if np.isfinite(e["auc"])]
        mean.append(dict(zip(PARAMS, setting)) | {"mean_mcc": common.mean_or_nan(mccs),
                                                  "mean_auc": common.mean_or_nan(aucs),
                                                  "cells": len(entries)})
    mean.sort(key=lambda e: (-(e["mean_mcc"] if np.isfinite(e["mean_mcc"]) else -2.0), -e["mean_auc"]))
    paper = tuple(FOREST_PARAMS[p] for p in PARAMS)
    return {"best": best, "median_of_best": median, "mean_mcc": mean,
            "paper": next((e for e in mean if tuple(e[p] for p in PARAMS) == paper), None)}


def evaluate(data: common.Data, *, seed: int, grid: dict[str, tuple[int, ...]] = GRID,
             sets: tuple[str, ...] = EVAL_SETS, progress: bool = True) -> dict:
    """The grid search over every set and stand-off (train → validation).

    Returns
    -------
    dict
        ``cells`` {(set, standoff): [grid entries]} and :func:`summarise`'s keys.
    """
    n_standoffs = len(data.table.standoffs)
    fits = len(sets) * n_standoffs * len(grid["min_samples_leaf"]) * len(grid["max_features"])
    cells = {}
    with tqdm(total=fits, desc="eval grid: forests", unit="fit", disable=not progress) as bar:
        for name in sets:
            train, val = data.rows(name, "train"), data.rows(name, "validation")
            for s in range(n_standoffs):
                bar.set_postfix_str(f"{name} s-off {s}")
                cells[(name, s)] = search_cell(data.X[train], data.labels(train, s), data.X[val],
                                               data.labels(val, s), grid, seed, bar)
    return {"cells": cells} | summarise(cells, grid)


def _setting(entry: dict) -> str:
    return " / ".join(str(entry[p]) for p in PARAMS)


def render(result: dict, data: common.Data, grid: dict, seed: int) -> str:
    """The markdown report."""
    n_val = {name: data.rows(name, "validation") for name, _ in result["cells"]}
    rows = []
    for (name, s), entries in result["cells"].items():
        b = result["best"][f"{name}/{s}"]
        default = next(e for e in entries if all(e[p] == FOREST_PARAMS[p] for p in PARAMS)) \
            if all(FOREST_PARAMS[p] in grid[p] for p in PARAMS) else None
        rows.append([name, s, len(n_val[name]), common.fmt(data.labels(n_val[name], s).mean()),
                     _setting(b), common.fmt(b["mcc"]), common.fmt(b["auc"]), common.fmt(b["acc"]),
                     common.fmt(default["mcc"]) if default else "—"])
    top = result["mean_mcc"][:5]
    lines = [
        "# Forest grid search ([Bohg16] §V-B), validation split",
        "",
        common.store_line(data.store),
        "",
        f"Grid: trees {list(grid['n_estimators'])} × min samples a leaf {list(grid['min_samples_leaf'])} × "
        f"features a split {list(grid['max_features'])}; forests seeded {seed}; trained on each set's "
        "train split, scored on its validation split at the majority vote (p > 0.5). Criterion: "
        "validation MCC, then ROC AUC. Command: `graspdb eval grid`.",
        "",
        "## Best setting per set and stand-off (trees / min leaf / features)",
        "",
        common.markdown_table(
            ["set", "s-off", "val. exemplars", "val. positive fraction", "best", "MCC", "AUC", "Acc",
             "MCC at 15 / 5 / 60"], rows),
        "",
        "## Chosen parameters",
        "",
        f"- Median of the per-cell winners with a defined MCC (the paper's \"average of the best\"): "
        f"**{_setting(result['median_of_best'])}**.",
        f"- Best single setting by mean validation MCC over the {len(result['cells'])} cells: "
        f"**{_setting(top[0])}** (mean MCC {common.fmt(top[0]['mean_mcc'])}, mean AUC {common.fmt(top[0]['mean_auc'])}).",
    ]
    if result["paper"] is not None:
        p = result["paper"]
        rank = result["mean_mcc"].index(p) + 1
        lines.append(f"- The paper's 15 / 5 / 60: mean MCC {common.fmt(p['mean_mcc'])}, mean AUC "
                     f"{common.fmt(p['mean_auc'])}, rank {rank} of {len(result['mean_mcc'])}.")
    lines += ["", "Top settings by mean validation MCC:", "",
              common.markdown_table(["trees / min leaf / features", "mean MCC", "mean AUC"],
                                    [[_setting(e), common.fmt(e["mean_mcc"]), common.fmt(e["mean_auc"])] for e in top]),
              "", "Undefined MCC (—): the validation split has no positives; such cells are excluded from "
              "the means and the median. `workers.classify.forest.FOREST_PARAMS` stays at the paper's "
              "15 / 5 / 60 for serving and for `graspdb eval classify`.", ""]
    return "\n".join(lines)


def plot(result: dict, grid: dict):
    """Mean validation MCC over the cells against the tree count, one line per (min leaf, features)."""
    plt = common.pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for leaf, features in itertools.product(grid["min_samples_leaf"], grid["max_features"]):
        ys = [next(e["mean_mcc"] for e in result["mean_mcc"]
                   if (e["n_estimators"], e["min_samples_leaf"], e["max_features"]) == (k, leaf, features))
              for k in grid["n_estimators"]]
        ax.plot(grid["n_estimators"], ys, marker="o", label=f"min leaf {leaf}, features {features}")
    ax.set_xlabel("trees")
    ax.set_ylabel("mean validation MCC over sets × stand-offs")
    ax.set_title("[Bohg16] §V-B grid search")
    ax.legend(fontsize=7, ncol=2)
    ax.grid(alpha=0.3)
    return fig


def run(args: argparse.Namespace) -> int:
    grid = QUICK_GRID if args.quick else GRID
    data = common.load_data(common.open_store(args.store))
    result = evaluate(data, seed=args.seed, grid=grid)
    paths = common.write_outputs(args.out, "grid", render(result, data, grid, args.seed), {"grid": plot(result, grid)})
    doc = {"seed": args.seed, "grid": grid, "median_of_best": result["median_of_best"],
           "best_mean_mcc": result["mean_mcc"][0], "paper": result["paper"],
           "cells": {f"{n}/{s}": entries for (n, s), entries in result["cells"].items()}}
    return common.printed([*paths, common.write_json(args.out, "grid", doc)])
