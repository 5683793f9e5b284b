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
    fit_variants,
    frame_features,
    nested_supports,
)
from models_store.build.suction import (
    HEIGHT,
    SHAPE_NAMES,
    Shape,
    SuctionDataset,
    simulate_attempts,
    simulate_dataset,
    success_probability,
)
from workers.affordance.com import estimate_com
from workers.affordance.features import OBSERVATION_PITCH
from workers.affordance.history import History, HistoryBatch
from workers.affordance.model import BOOSTER_PARAMS, VARIANTS, AffordanceModel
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


@dataclass
class Scores:
    """Per-k results pooled over the folds of one protocol (lists over folds × seeds)."""

    auroc: dict[str, list[list[float]]] = field(
        default_factory=lambda: {v: [[] for _ in range(K_EVAL + 1)] for v in VARIANTS})
    com_error: list[list[np.ndarray]] = field(default_factory=lambda: [[] for _ in range(K_EVAL + 1)])
    mass_error: list[list[np.ndarray]] = field(default_factory=lambda: [[] for _ in range(K_EVAL + 1)])
    has_lift: list[list[np.ndarray]] = field(default_factory=lambda: [[] for _ in range(K_EVAL + 1)])
    covered: list[list[np.ndarray]] = field(default_factory=lambda: [[] for _ in range(K_EVAL + 1)])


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
               dataset: SuctionDataset, test: np.ndarray, seed: int, scores: Scores) -> None:
    """Append one fold's per-k AUROC of every variant and centre-of-mass errors to ``scores``."""
    prior = next(iter(models.values())).prior
    probabilities = {v: [[] for _ in range(K_EVAL + 1)] for v in models}
    labels = [[] for _ in range(K_EVAL + 1)]
    for c in test:
        frame = frames[c]
        query, order = nested_supports(len(frame.success), K_EVAL, np.random.default_rng([seed, 7, c]))
        for k in range(K_EVAL + 1):
            supports = np.where(np.arange(K_EVAL)[None] < k, order, -1)
            est = estimate_com(frame.obs.xy, frame.obs.z_top, frame.batch(supports), prior)
            X = frame_features(frame, query, supports, prior, estimate=est)
            for v, model in models.items():
                probabilities[v][k].append(model.predict_features(X))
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

    def history_of(frame, attempts):
        return History(frame.position[attempts], frame.force[attempts], frame.torque[attempts],
                       frame.success[attempts])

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


def report(settings: Settings, scores: dict[str, Scores], curves: dict, best: list[float],
           dataset_line: str, seconds: float, cpu_seconds: float) -> str:
    unseen = mean_std(scores["objects"].auroc["force_torque"][K_EVAL])
    seen = mean_std(scores["stratified"].auroc["force_torque"][K_EVAL])
    base_o = mean_std(scores["objects"].auroc["baseline"][0])
    base_s = mean_std(scores["stratified"].auroc["baseline"][0])
    verdict = "meets" if unseen[0] >= GOAL_UNSEEN_K5 else "falls short of"
    final = {p: {m: curves[p][m][:, -1].mean() for m in curves[p]} for p in POLICIES}
    seeds = " ".join(map(str, settings.seeds))
    return f"""# Exploration-history affordance ([Veres20]) on the simulated suction dataset

`graspdb eval affordance --folds {settings.folds} --seeds {seeds}{' --quick' if settings.quick else ''}`
— {dataset_line}; {seconds / 60:.1f} min wall clock on the shared 2-core machine
({cpu_seconds / 60:.1f} min of CPU: everything runs on one core; the rest was other jobs).

**Headline.** With k = 5 earlier attempts, image + force/torque reaches AUROC
**{unseen[0]:.3f} ± {unseen[1]:.3f} on unseen shapes** (leave-objects-out) and
{seen[0]:.3f} ± {seen[1]:.3f} on seen shapes with unseen configurations; the issue's goal of
≥ {GOAL_UNSEEN_K5} on unseen shapes at k = 5 it {verdict}. Our baseline (no history) scores
{base_s[0]:.3f} ± {base_s[1]:.3f} and {base_o[0]:.3f} ± {base_o[1]:.3f} ([Veres20]'s:
0.67 ± 0.06 and 0.64 ± 0.04).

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
                        boosting_rounds=80, explore_repeats=1, explore_configs_per_fold=2)
    return Settings(quick=False, folds=args.folds, seeds=tuple(args.seeds), attempts_per_config=None,
                    boosting_rounds=BOOSTER_PARAMS["max_iter"],
                    explore_repeats=args.explore_repeats, explore_configs_per_fold=None)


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
    params = {**BOOSTER_PARAMS, "max_iter": settings.boosting_rounds}
    scores = {p: Scores() for p in PROTOCOLS}
    curves = {p: {m: [] for m in ("map_error", "chosen_success", "com_error", "entropy")}
              for p in POLICIES}
    figures, best, dataset_line = {}, [], ""
    total = len(settings.seeds) * len(PROTOCOLS) * settings.folds
    with tqdm(total=total, desc="affordance eval", unit="fold") as bar:
        for seed in settings.seeds:
            dataset = load_dataset(args, settings, seed)
            dataset_line = (f"{dataset.n_configs} configurations × "
                            f"{dataset.parameters['attempts_per_config']} attempts "
                            f"(success rate {dataset.attempt_success.mean():.3f})")
            frames = [config_frame(dataset, c) for c in range(dataset.n_configs)]
            for protocol in PROTOCOLS:
                folds = (stratified_folds if protocol == "stratified" else object_folds)(
                    dataset, settings.folds, seed)
                fold_models = []
                for i, test in enumerate(folds):
                    bar.set_postfix_str(f"seed {seed} {protocol} fold {i + 1}: fit")
                    train = np.setdiff1d(np.arange(dataset.n_configs), test)
                    models = fit_variants(dataset, train, seed, booster_params=params,
                                          frames=[frames[c] for c in train])
                    bar.set_postfix_str(f"seed {seed} {protocol} fold {i + 1}: score")
                    score_fold(models, frames, dataset, test, seed, scores[protocol])
                    if protocol == "objects":
                        best += explore_fold(models["force_torque"], dataset, frames, test,
                                             seed, settings, curves)
                    fold_models.append(models)
                    bar.update()
                if protocol == "objects" and seed == settings.seeds[0]:
                    figures.update(map_panels(dataset, frames, fold_models, folds, seed))
    curves = {p: {m: np.asarray(v) for m, v in c.items()} for p, c in curves.items()}
    figures = {"affordance_fig6_auroc": plot_auroc(scores),
               "affordance_com_error": plot_com(scores["objects"]),
               "affordance_next_best": plot_exploration(curves, float(np.mean(best))), **figures}
    markdown = report(settings, scores, curves, best, dataset_line, time.time() - t0,
                      time.process_time() - cpu0)
    paths = common.write_outputs(args.out, "affordance", markdown, figures)
    summary = {p: {v: [mean_std(a) for a in scores[p].auroc[v]] for v in VARIANTS} for p in PROTOCOLS}
    (args.out / "affordance.json").write_text(json.dumps(common.jsonable({
        "settings": dataclasses.asdict(settings), "auroc_mean_std": summary,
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
