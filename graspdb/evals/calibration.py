"""``graspdb eval calibration``: are the served scores success probabilities? (issue 8)

Per stand-off, a forest trained on the train objects and an isotonic map fitted on out-of-fold
votes over the train and validation objects (4 folds by object), as the store builds them; on
the test objects' executable grasps, the reliability diagram and the expected calibration error
ECE = Σ_b w_b |rate_b − mean score_b| (10 equal-width bins) of the raw vote share (*before*) and
of the calibrated score (*after*), per stand-off and pooled. ``--pad-compliance M`` and
``--ranker booster`` measure the same for relabelled pads and for the gradient-boosted baseline.

Writes ``docs/results/calibration*.md`` / ``.json`` / ``_reliability.png``. Details:
docs/methods/evaluations.md "eval calibration".
"""
from __future__ import annotations

import argparse

import numpy as np

from graspdb.evals import _common as common
from graspdb.evals.classify import booster_params_of, booster_scorer
from models_store.build.forests import FOREST_PARAMS, Scorer, forest_scorer
from workers.classify.calibration import expected_calibration_error, reliability

N_BINS = 10


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("calibration", help="reliability diagram and ECE of the scores, test split",
                                   description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    common.add_arguments(parser)
    common.add_pad_compliance_argument(parser, "calibration")
    common.add_ranker_argument(parser, "calibration")
    parser.set_defaults(func=run)


def evaluate(data: common.Data, seed: int, scorer: Scorer | None = None) -> dict:
    """Scores and labels of the test split's executable grasps, per stand-off.

    Parameters
    ----------
    data : Data
    seed : int
        Seed of the forests and of the calibration's object folds.
    scorer : Scorer, optional
        The model in the forest's place (e.g. :func:`graspdb.evals.classify.booster_scorer`);
        default: the forest, fitted and calibrated as :func:`graspdb.evals.topgrasp.train_classifier`
        fits and calibrates it.

    Returns
    -------
    dict
        ``{standoff index: {"vote": (n,), "score": (n,), "label": (n,), "fitted_label": (k,)}}``:
        the model's raw probability (the forest's vote share), its calibrated score, the labels,
        and the labels of the grasps the map was fitted on (:meth:`Data.calibration_rows`).
    """
    fit = scorer or forest_scorer(seed, n_estimators=FOREST_PARAMS["n_estimators"])  # the served forest
    table = data.table
    split = table.object_split[table.object]
    train = np.flatnonzero(split == "train")
    out = {}
    for s in range(len(table.standoffs)):
        calibration = data.held_out_calibration(s, seed, scorer)  # None: the store's fold forests
        rows = data.executable(np.flatnonzero(split == "test"), s)
        vote = fit(data.X[train], data.labels(train, s))(data.X[rows])
        out[s] = {"vote": vote, "score": calibration(vote), "label": data.labels(rows, s).astype(np.float64),
                  "fitted_label": data.labels(data.calibration_rows(s), s).astype(np.float64)}
    return out


def reliability_plot(series: dict[str, tuple[np.ndarray, np.ndarray]], title: str):
    """Reliability diagram: success rate against mean score per bin, one line per ``{name: (score, success)}``."""
    plt = common.pyplot()
    fig, (ax, hist) = plt.subplots(2, 1, figsize=(5.5, 6), sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    ax.plot([0, 1], [0, 1], color="0.6", ls="--", lw=1, label="perfectly calibrated")
    for i, (name, (score, success)) in enumerate(series.items()):
        r = reliability(score, success, N_BINS)
        used = r["count"] > 0
        ece = expected_calibration_error(score, success, N_BINS)
        ax.plot(r["mean_score"][used], r["success_rate"][used], marker="o", color=f"C{i}",
                label=f"{name} (ECE {ece:.3f})")
        centres = (r["edges"][:-1] + r["edges"][1:]) / 2
        hist.bar(centres + (i - 0.5) * 0.04, r["count"], width=0.04, color=f"C{i}")
    ax.set_ylabel("observed success rate (labeller)")
    ax.set_title(title)
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    hist.set_yscale("log")
    hist.set_xlabel("predicted success probability")
    hist.set_ylabel("grasps")
    return fig


def pooled(result: dict) -> dict[str, np.ndarray]:
    """Every stand-off's ``vote``, ``score``, ``label`` and ``fitted_label`` arrays concatenated."""
    return {k: np.concatenate([v[k] for v in result.values()]) for k in ("vote", "score", "label", "fitted_label")}


def ece_floor(score: np.ndarray, success: np.ndarray) -> float:
    """``|mean score − success rate|``, below which no binning's expected calibration error goes.

    ECE = Σ_b w_b |rate_b − mean score_b| ≥ |Σ_b w_b (rate_b − mean score_b)|: where the scores
    are too low (or too high) on average, the bins' gaps cannot cancel. An isotonic map keeps the
    mean of what it was fitted on (pool-adjacent-violators averages labels within blocks): over
    the out-of-fold votes of its grasps its mean is their success rate. On other grasps its mean
    moves only as far as their votes do, so where test objects hold more often than the map's
    for reasons the features do not show, the scores stay near the map's rate and are too low on
    average.
    """
    return abs(common.mean_or_nan(score) - common.mean_or_nan(success))


def summary_rows(result: dict, standoffs: np.ndarray) -> list[dict]:
    """ECE before/after per stand-off and pooled."""
    parts = [(f"stand-off {1000 * standoffs[s]:.0f} mm", v) for s, v in result.items()]
    rows = []
    for name, v in parts + [("both stand-offs", pooled(result))]:
        rows.append({"name": name, "grasps": int(len(v["label"])), "positives": int(v["label"].sum()),
                     "ece_vote": expected_calibration_error(v["vote"], v["label"], N_BINS),
                     "ece_score": expected_calibration_error(v["score"], v["label"], N_BINS),
                     "ece_floor": ece_floor(v["score"], v["label"]),
                     "mean_score": common.mean_or_nan(v["score"]), "success_rate": common.mean_or_nan(v["label"]),
                     "fitted_success_rate": common.mean_or_nan(v["fitted_label"])})
    return rows


def raw_name(ranker: str) -> str:
    """What the uncalibrated probability of ``ranker`` is called in the report."""
    return "vote share" if ranker == "forest" else "booster p"


def render(rows: list[dict], data: common.Data, seed: int, compliance: float | None = None,
           ranker: str = "forest") -> str:
    """The markdown report (``compliance``: the exemplars were relabelled with pads that deep, metres;
    ``ranker``: whose probabilities)."""
    name = common.output_name("calibration", compliance, ranker)
    command = common.eval_command("calibration", compliance, ranker)
    raw = raw_name(ranker)
    table = common.markdown_table(
        ["test grasps", "grasps", "positives", "success rate", "mean score", f"ECE {raw} (before)",
         "ECE score (after)", "ECE floor", "success rate, map's grasps"],
        [[r["name"], r["grasps"], r["positives"], common.fmt(r["success_rate"]), common.fmt(r["mean_score"]),
          common.fmt(r["ece_vote"]), common.fmt(r["ece_score"]), common.fmt(r["ece_floor"]),
          common.fmt(r["fitted_success_rate"])] for r in rows])
    every = rows[-1]
    return "\n".join([
        "# Score calibration on the test split (issue 8)",
        "",
        common.store_line(data.store),
        "",
        *common.pads_note(data, compliance, "calibration"),
        *([] if ranker == "forest" else [
            "**The booster in the forest's place**: the gradient-boosted baseline of `graspdb eval classify` "
            "(one per stand-off, same train split, same features) and an isotonic map of its out-of-fold "
            "probabilities, cross-fitted as the forest's; *before* is its own probability. A measurement for "
            "planning: the service scores with [Bohg16]'s forest.", ""]),
        f"{'Forests' if ranker == 'forest' else 'Boosters'} trained on the train split (seed {seed}), "
        "isotonic maps fitted on out-of-fold votes "
        "(4 folds by object) over the train and validation objects' executable grasps, measured on every "
        "executable grasp of the test objects' stored views. "
        f"ECE: 10 equal-width bins. Command: `{command}`.",
        "",
        table,
        "",
        f"Pooled over both stand-offs the expected calibration error goes from {common.fmt(every['ece_vote'])} "
        f"(raw {raw}) to {common.fmt(every['ece_score'])} "
        f"({'served `score`' if ranker == 'forest' else 'calibrated booster p'}). Goal: ≤ 0.05.",
        "",
        "*ECE floor*: |mean score − success rate|, which no binning's ECE goes below (the bins' gaps "
        "cannot cancel where the scores are too low, or too high, on average). *Success rate, map's "
        "grasps*: that of the train and validation objects' executable grasps the isotonic map was "
        "fitted on. The map's mean over their out-of-fold votes is that rate, and on the test grasps it moves "
        "only as far as their votes do: where the test objects hold more often for reasons the features do "
        "not show, the scores stay near the map's rate and are too low on average (pooled: "
        f"{common.fmt(every['fitted_success_rate'])} on the map's grasps, {common.fmt(every['success_rate'])} "
        f"on the test grasps, mean score {common.fmt(every['mean_score'])}, floor {common.fmt(every['ece_floor'])}).",
        "",
        f"Figure: `{name}_reliability.png`.",
        "",
    ])


def run(args: argparse.Namespace) -> int:
    name = common.output_name("calibration", args.pad_compliance, args.ranker)
    data, _ = common.with_pads(common.load_data(common.open_store(args.store)), args.pad_compliance, args.seed)
    result = evaluate(data, args.seed, None if args.ranker == "forest" else booster_scorer(booster_params_of(args)))
    rows = summary_rows(result, data.table.standoffs)
    both = pooled(result)
    raw = raw_name(args.ranker)
    figure = reliability_plot({f"{raw} (before)": (both["vote"], both["label"]),
                               "score (after)": (both["score"], both["label"])},
                              "Test-split grasps, both stand-offs")
    paths = common.write_outputs(args.out, name, render(rows, data, args.seed, args.pad_compliance, args.ranker),
                                 {f"{name}_reliability": figure})
    doc = {"seed": args.seed, "pad_compliance": args.pad_compliance, "ranker": args.ranker, "rows": rows}
    return common.printed([*paths, common.write_json(args.out, name, doc)])
