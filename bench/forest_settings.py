"""Forest fit time against quality per setting (issue 28): ``docs/results/bench_forest_settings.md``.

The ways to fit the template classifier's forests faster that change what they learn, each on
the ``all`` set of a store (train split → test split's executable grasps, both stand-offs,
forest seeds 0–2, binned features as the build fits them, every core): the paper's forest
(:data:`models_store.build.forests.FOREST_PARAMS`), bootstrap samples of a fraction of the rows
(``max_samples``), and the vote of the first *k* of its 15 trees (what a smaller forest of the
same seed votes: scikit-learn grows each tree from its own seed, independently of the others).
Fig. 6's MCC and AUC are those of ``graspdb eval classify``'s ``all`` column. Details:
docs/methods/bench.md "bench forest_settings".

Usage: ``python bench/forest_settings.py [--store models_store/data/small]``
"""
from __future__ import annotations

import argparse
import copy
import os
import platform
import time
from pathlib import Path

import numpy as np
from _report import default_store, write_report  # bench/ is on sys.path when a script runs

from graspdb.evals import _common as common
from models_store.build.forests import BUILD_JOBS, FOREST_PARAMS, fit_forest
from workers.classify.forest import positive_probability

SEEDS = (0, 1, 2)
SAMPLE_FRACTIONS = (0.5, 0.3)
TREE_COUNTS = (4, 6, 8, 10, 12)


def first_trees(forest, k: int):
    """The forest's first ``k`` trees as a forest of their own (same classes, votes averaged over ``k``)."""
    smaller = copy.copy(forest)
    smaller.estimators_ = forest.estimators_[:k]
    smaller.n_estimators = k
    return smaller


def measure(data: common.Data) -> dict:
    """``{setting: {standoff: {"mcc", "auc", "mcc_std", "fit_s"}}}`` over :data:`SEEDS` (module text)."""
    train, test = data.rows("all", "train"), data.rows("all", "test")
    settings = ["paper", *[f"max_samples {f}" for f in SAMPLE_FRACTIONS], *[f"first {k} trees" for k in TREE_COUNTS]]
    scores = {name: {} for name in settings}
    for s in range(len(data.table.standoffs)):
        scored = data.executable(test, s)
        X, y, Xt, yt = data.X[train], data.labels(train, s), data.X[scored], data.labels(scored, s)
        runs = {name: [] for name in settings}
        for seed in SEEDS:
            for fraction in (None, *SAMPLE_FRACTIONS):
                extra = {} if fraction is None else {"max_samples": fraction}
                t0 = time.perf_counter()
                forest = fit_forest(X, y, random_state=seed, n_jobs=BUILD_JOBS, **extra)
                fit_s = time.perf_counter() - t0
                name = "paper" if fraction is None else f"max_samples {fraction}"
                runs[name].append((common.binary_scores(yt, positive_probability(forest, Xt)), fit_s))
                if fraction is None:
                    for k in TREE_COUNTS:
                        p = positive_probability(first_trees(forest, k), Xt)
                        runs[f"first {k} trees"].append((common.binary_scores(yt, p), fit_s * k / len(forest)))
        for name, rs in runs.items():
            mcc = np.array([r["mcc"] for r, _ in rs])
            scores[name][s] = {"mcc": float(mcc.mean()), "mcc_std": float(mcc.std()),
                               "auc": float(np.mean([r["auc"] for r, _ in rs])),
                               "fit_s": float(np.mean([t for _, t in rs]))}
            print(name, s, scores[name][s], flush=True)
    return scores


def render(result: dict) -> list[str]:
    paper = result["settings"]["paper"]
    standoffs = sorted(paper, key=int)
    header = ["setting"] + [f"s-off {s}: {c}" for s in standoffs for c in ("MCC", "ΔMCC", "AUC", "ΔAUC", "fit, s")] + \
             ["fit vs paper"]
    rows = []
    for name, cells in result["settings"].items():
        row = [name]
        for s in standoffs:
            c, p = cells[s], paper[s]
            row += [f"{c['mcc']:.3f} ± {c['mcc_std']:.3f}", f"{c['mcc'] - p['mcc']:+.3f}", f"{c['auc']:.3f}",
                    f"{c['auc'] - p['auc']:+.3f}", f"{c['fit_s']:.1f}"]
        ratio = sum(paper[s]["fit_s"] for s in standoffs) / sum(cells[s]["fit_s"] for s in standoffs)
        rows.append(row + [f"{ratio:.1f}× faster" if name != "paper" else "1.0×"])
    return [
        "# Forest settings: fit time against Fig. 6 quality",
        "",
        f"`python bench/forest_settings.py --store {result['store']}` on {result['machine']}; store profile "
        f"`{result['profile']}`, the `all` set: forests on the train split ({result['train_rows']} exemplars), "
        f"scored on the test split's executable grasps, mean over forest seeds {list(SEEDS)} (± the seeds' "
        "standard deviation). *first k trees*: the paper's forest's first k trees voting alone; their fit time "
        "is k/15 of the forest's. Equal quality (issue 28): MCC and AUC within 0.01 of the paper's forest.",
        "",
        common.markdown_table(header, rows),
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--store", default=None, help="store directory (default: the settings' store, "
                                                     "else the tiny one)")
    args = parser.parse_args()
    path = Path(args.store) if args.store else default_store()
    store = common.open_store(path)
    data = common.load_data(store)
    result = {"machine": f"{platform.machine()}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}",
              "store": str(path), "profile": store.manifest["profile"],
              "train_rows": int(len(data.rows("all", "train"))), "forest": dict(FOREST_PARAMS),
              "settings": {}}
    result["settings"] = {name: {str(s): v for s, v in cells.items()} for name, cells in measure(data).items()}
    write_report("forest_settings", render(result), result)


if __name__ == "__main__":
    main()
