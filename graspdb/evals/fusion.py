"""``graspdb eval fusion``: the collaborative planner against the naive one ([Brook11] §V, Fig. 7–9, Table I).

Each test object is rendered in its most probable resting poses — the scenes ``eval topgrasp``
draws, the same views and segmentation seeds — and planned as a *database* and as a *novel*
object (its model excluded, a classifier that never saw it), by the naive planner and the
collaborative one (eq. 1 and the calibrated ``score`` it is ranked by); every returned grasp is
judged on the full mesh by the store's labeller (``--judge physics``: the first also in MuJoCo).
Reported per planner: top grasp succeeds, any of the 10, the within-scene Spearman of ``score``
and of ``confidence`` against the labeller's truth, the ECE of each, precision above a 0.6
cutoff (Fig. 9 / Table I), Fig. 7–8, the reliability of ``score``, and the ablation.

Writes ``fusion.md``, ``fusion.json`` and its PNGs under ``--out`` (any store: ``--store``).
Protocol and the paper's numbers: docs/methods/evaluations.md "eval fusion".
"""
from __future__ import annotations

import argparse
import json
from dataclasses import dataclass, replace

import numpy as np
from tqdm import tqdm

from graspdb.evals import _common as common
from graspdb.evals import topgrasp
from graspdb.evals.calibration import reliability_plot
from models_store.build.score import rank_correlation
from models_store.errors import InputError
from models_store.sets import SETS
from workers.classify.calibration import expected_calibration_error, reliability
from workers.fusion.fusion import fuse
from workers.fusion.model import CALIBRATION_FILE, STAGE, FusionModel, load_fusion_model
from workers.fusion.observation import observe
from workers.fusion.planner import naive_grasps, scored
from workers.fusion.representations import BUILDERS, PlanInputs, default_names

TOP_K = 10
CUTOFF = 0.6
SUCCESS = 0.8
LABEL_THRESHOLD = 0.5
THRESHOLDS = (0.5, 0.8, 0.9)
CONDITIONS = ("database", "novel")
FULL = ("cluster", "recognition", "classify", "prototypes")
DEFAULT_POSES, DEFAULT_VIEWS = 2, 2
N_RELIABILITY_BINS = 10


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("fusion", help="collaborative vs naive planner on test objects ([Brook11] §V)",
                                   description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    common.add_arguments(parser)
    common.add_scene_arguments(parser, DEFAULT_POSES, DEFAULT_VIEWS)
    common.add_judge_argument(parser, "the first grasp of the naive, default and collaborative planners")
    parser.set_defaults(func=run)


def variants() -> dict[str, tuple[str, ...]]:
    """Planner name → representations fused: the full planner, leave-one-out and singles."""
    out = {"collaborative": FULL}
    out |= {f"without {name}": tuple(n for n in FULL if n != name) for name in FULL}
    out |= {f"{name} only": (name,) for name in FULL}
    return out


@dataclass
class Returned:
    """Grasps one planner returned on one scene, ranked, with their ground truth.

    Attributes
    ----------
    object_id, condition, planner : str
    score : (m,) float — the served ``score``, best first (the naive planner: its store label)
    confidence : (m,) float — eq. 1's C(s|g, o) of the same grasps
    truth : (m,) float — labeller success probability on the full mesh
    object_set : str
    physics_top1 : str or None — the first grasp's MuJoCo outcome (``--judge physics``)
    """

    object_id: str
    condition: str
    planner: str
    score: np.ndarray
    confidence: np.ndarray
    truth: np.ndarray
    object_set: str = ""
    physics_top1: str | None = None

    @property
    def top_success(self) -> float:
        """1 if the first grasp holds (label), 0 if not or if nothing was returned."""
        return float(len(self.truth) > 0 and self.truth[0] >= LABEL_THRESHOLD)

    @property
    def label(self) -> np.ndarray:
        """Each returned grasp's label (truth ≥ ``LABEL_THRESHOLD``)."""
        return self.truth >= LABEL_THRESHOLD

    def spearman(self, field: str) -> float:
        """Within-scene Spearman of ``field`` (``"score"`` / ``"confidence"``) against the truth; NaN when either is constant."""
        return rank_correlation(getattr(self, field), self.truth)


@dataclass(frozen=True)
class Plan:
    """One planner variant's ranked answer on one scene (table frame)."""

    poses: np.ndarray
    depth: np.ndarray
    score: np.ndarray
    confidence: np.ndarray


def plan_variants(model: FusionModel, obs, exclude: set[str], seed: int) -> dict[str, Plan]:
    """The ``≤ TOP_K`` best grasps of every planner variant on one scene, by ``score``."""
    shared = PlanInputs(obs=obs, names=list(FULL), exclude=exclude, seed=seed)
    independent = {n: BUILDERS[n](model, shared) for n in ("classify", "prototypes")}  # of the other representations
    out = {}
    for name, names in variants().items():
        inputs = PlanInputs(obs=obs, names=list(names), exclude=exclude, seed=seed, _matches=shared.matches(model))
        reps = [r for n in names for r in (independent[n] if n in independent else BUILDERS[n](model, inputs))]
        fused = scored(model, fuse(reps))
        best = fused.ranked()[:TOP_K]
        out[name] = Plan(fused.poses[best], fused.depth[best], fused.score[best], fused.confidence[best])
    if shared.matches(model):
        naive, quality = naive_grasps(model, shared, TOP_K)
        out["naive"] = Plan(naive.poses, naive.depth, quality, quality)
    else:
        out["naive"] = Plan(np.zeros((0, 4, 4)), np.zeros(0), np.zeros(0), np.zeros(0))
    return out


def novel_model(model: FusionModel, seed: int, data: common.Data | None = None) -> FusionModel:
    """``model`` with a template classifier that never saw a test object, for the novel condition.

    ``exclude_objects`` can only take a model out of recognition and regression; the served
    forests were fitted on every object's exemplars, the test objects' own grasps included. Here
    they are fitted on the train split with their held-out calibration, as ``eval topgrasp``
    fits them (:func:`graspdb.evals.topgrasp.train_classifier`).
    """
    return replace(model, _classifier=topgrasp.train_classifier(data or common.load_data(model.store), seed))


def evaluate(model: FusionModel, *, seed: int, poses: int, views: int, physics=None, progress: bool = True) -> dict:
    """Every test object's scenes in both conditions: ``{"returned": [Returned], "skipped", "scenes"}``.

    The scenes are ``eval topgrasp``'s (:func:`graspdb.evals.topgrasp.rendered_scenes` with its
    per-object generators and segmentation seeds); ``physics`` (a
    :class:`graspdb.evals.physics.Judge`) also runs each planner's first grasp as a MuJoCo trial.
    """
    data = common.load_data(model.store)
    models = {"database": model, "novel": novel_model(model, seed, data)}
    spec = models["novel"].classifier().spec
    tried = {"naive", "collaborative", default_variant(model.confidences)}
    test = np.flatnonzero(data.table.object_split == "test")
    returned, skipped, scenes = [], 0, 0
    for i in tqdm(test, desc="eval fusion: test objects", unit="obj", disable=not progress):
        rng, judge = topgrasp.scene_object_rng(seed, int(i)), topgrasp.judge_rng(seed, int(i))
        for scene in topgrasp.rendered_scenes(model.store, data.table, spec, int(i), rng, poses=poses, views=views):
            segmentation_seed = int(rng.integers(2**31))
            try:
                obs = observe(scene.view.points, scene.view.viewpoint, segmentation_seed)
            except InputError:
                skipped += 1
                continue
            scenes += 1
            for condition in CONDITIONS:
                exclude = {scene.object_id} if condition == "novel" else set()
                for planner, plan in plan_variants(models[condition], obs, exclude, segmentation_seed).items():
                    cloud = obs.to_cloud(plan.poses)
                    truth = scene.labeller.label(cloud, judge)[0] if len(plan.poses) else np.zeros(0)
                    trial = None
                    if physics is not None and len(plan.poses) and planner in tried:
                        trial = physics.scene(scene.object_id, scene.T_table_object, cloud[0], float(plan.depth[0])).outcome
                    returned.append(Returned(scene.object_id, condition, planner, np.asarray(plan.score),
                                             np.asarray(plan.confidence), np.asarray(truth), scene.object_set, trial))
    return {"returned": returned, "skipped": skipped, "scenes": scenes, "objects": len(test)}


def pooled(returned: list[Returned], condition: str, planner: str, field: str = "score") -> tuple[np.ndarray, np.ndarray]:
    """``field`` (``"score"`` / ``"confidence"``) and truth of every grasp one planner returned in one condition."""
    mine = [r for r in returned if r.condition == condition and r.planner == planner]
    if not mine:
        return np.zeros(0), np.zeros(0)
    return np.concatenate([getattr(r, field) for r in mine]), np.concatenate([r.truth for r in mine])


def precision_above(confidence: np.ndarray, truth: np.ndarray, cutoff: float, t: float) -> float:
    """Fraction of grasps with confidence ≥ ``cutoff`` whose ground-truth success exceeds ``t`` (NaN if none)."""
    keep = confidence >= cutoff
    return float((truth[keep] > t).mean()) if keep.any() else float("nan")


def summarise(result: dict) -> dict:
    """Per condition and planner: top grasp and any of the 10, within-scene Spearman and ECE of
    ``score`` and of ``confidence``, Table I precision (of ``score``)."""
    out = {}
    for condition in CONDITIONS:
        for planner in ["naive", *variants()]:
            mine = [r for r in result["returned"] if r.condition == condition and r.planner == planner]
            c, t = pooled(result["returned"], condition, planner)
            q, _ = pooled(result["returned"], condition, planner, "confidence")
            out[f"{condition}/{planner}"] = {
                "scenes": len(mine), "grasps": int(len(c)),
                "top_success": int(sum(r.top_success for r in mine)),
                "any_success": int(sum(bool(r.label.any()) for r in mine)),
                "spearman_score": nanmean([r.spearman("score") for r in mine]),
                "spearman_confidence": nanmean([r.spearman("confidence") for r in mine]),
                "precision_at_cutoff": precision_above(c, t, CUTOFF, SUCCESS),
                "above_cutoff": int((c >= CUTOFF).sum()),
                "precision_all": common.mean_or_nan(t > SUCCESS),
                "mean_score": common.mean_or_nan(c),
                "mean_confidence": common.mean_or_nan(q),
                "mean_truth": common.mean_or_nan(t),
                "ece": expected_calibration_error(c, t, N_RELIABILITY_BINS) if len(c) else float("nan"),
                "ece_confidence": expected_calibration_error(q, t, N_RELIABILITY_BINS) if len(q) else float("nan"),
            }
    return out


def nanmean(values: list[float]) -> float:
    """Mean over the finite values (NaN if none): scenes whose truth or ranking is constant have no Spearman."""
    finite = [v for v in values if np.isfinite(v)]
    return float(np.mean(finite)) if finite else float("nan")


def default_variant(confidences: dict) -> str:
    """The variant a request naming no representation gets (:func:`default_names` of the store)."""
    names = tuple(n for n in default_names(confidences) if n in FULL)
    return next(name for name, fused in variants().items() if fused == names)


def render(result: dict, summary: dict, store_line: str, seed: int, poses: int, views: int,
           default: str = "collaborative", robustness: str = "", score_kind: str = "") -> str:
    """The markdown report; ``default`` is the variant a request naming no representation gets."""
    head = ["condition", "planner", "scenes", "top grasp succeeds", "any of 10 succeeds", "Spearman score",
            "Spearman conf.", "ECE score", "ECE conf.", "mean score", "mean conf.", "mean truth",
            f"score ≥ {CUTOFF}", f"of those, truth > {SUCCESS}"]

    def row(key: str) -> list:
        s = summary[key]
        condition, planner = key.split("/", 1)
        return [condition, planner, s["scenes"], f"{s['top_success']}/{s['scenes']}", f"{s['any_success']}/{s['scenes']}",
                common.fmt(s["spearman_score"]), common.fmt(s["spearman_confidence"]), common.fmt(s["ece"]),
                common.fmt(s["ece_confidence"]), common.fmt(s["mean_score"]), common.fmt(s["mean_confidence"]),
                common.fmt(s["mean_truth"]), s["above_cutoff"], common.fmt(s["precision_at_cutoff"])]
    main_rows = [row(f"{c}/{p}") for c in CONDITIONS for p in dict.fromkeys(("naive", default, "collaborative"))]
    ablation = [row(f"{c}/{p}") for c in CONDITIONS for p in variants() if p not in ("collaborative", default)]
    return "\n".join([
        "# Collaborative vs naive grasp planning ([Brook11] §V: Fig. 7–9, Table I)",
        "",
        store_line,
        "",
        f"{result['objects']} test objects × {poses} resting poses × {views} new viewpoints rendered with the store's "
        f"sensor model — the scenes of `graspdb eval topgrasp` ({result['scenes']} scenes, {result['skipped']} skipped: "
        "nothing segmented). Every scene planned with the object's model in the store (*database*) and without it "
        "(*novel*: out of recognition and regression, and the template classifier's forests and calibration fitted on "
        f"the train split only); the {TOP_K} best grasps of each planner, ranked by the served `score`, judged on the "
        "full mesh by the store's labeller (robust success probability). Top grasp succeeds = labeller success ≥ "
        f"{LABEL_THRESHOLD}; Spearman = within one scene, of the returned grasps' `score` (or eq. 1's `confidence`) "
        "against that truth, averaged over scenes; ECE over every returned grasp, 10 bins. The score model: "
        f"`{score_kind}`, eq. 4 error model `{robustness}`, both chosen by the store's `fusion` stage on validation "
        f"objects. Seed {seed}. Command: `graspdb eval fusion`.",
        "",
        "## Table I / Fig. 9 analogue",
        "",
        common.markdown_table(head, main_rows),
        "",
        f"*{default}* is what a request naming no representation gets (the representations whose store-measured "
        "skill reaches `MIN_DEFAULT_SKILL`, docs/methods/fusion.md); *collaborative* fuses every representation. "
        "The naive planner's score is its store label.",
        "",
        "[Brook11] (PR2, 25 objects): top grasp collaborative 22/25 vs naive 18/25 (novel), 22/25 vs 21/25 (database); "
        "Fig. 9: the collaborative planner's grasps above 0.6 confidence mostly exceed 0.8 ground truth in both "
        "conditions, the naive planner's drop in the novel condition.",
        "",
        "## Ablation: which representation adds how much",
        "",
        common.markdown_table(head, ablation),
        "",
        "Figures: `fusion_fig7.png` (score vs ground truth), `fusion_fig8.png` (fraction above t per score "
        "threshold), `fusion_reliability.png` (reliability of the served score, with its ECE).",
        "",
    ])


def plot_fig7(result: dict, planner: str):
    plt = common.pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for ax, condition in zip(axes, CONDITIONS):
        for name, colour in (("naive", "tab:red"), (planner, "tab:green")):
            c, t = pooled(result["returned"], condition, name)
            ax.scatter(c, t, s=8, alpha=0.5, color=colour, label=name)
        ax.plot([0, 1], [0, 1], "k:", lw=1)
        ax.set_title(f"{condition} objects")
        ax.set_xlabel("planner score")
        ax.set_xlim(0, 1.02)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("ground-truth success (labeller, full mesh)")
    axes[0].legend()
    return fig


def plot_fig8(result: dict, planner: str):
    plt = common.pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    cutoffs = np.linspace(0, 0.95, 20)
    for ax, condition in zip(axes, CONDITIONS):
        for name, style in ((planner, "-"), ("naive", "--")):
            c, t = pooled(result["returned"], condition, name)
            for k, threshold in enumerate(THRESHOLDS):
                ax.plot(cutoffs, [precision_above(c, t, x, threshold) for x in cutoffs], style, color=f"C{k}",
                        label=f"{name}, truth > {threshold}")
        ax.set_title(f"{condition} objects")
        ax.set_xlabel("score threshold")
        ax.set_ylim(0, 1.02)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("fraction of grasps above the threshold")
    axes[0].legend(fontsize=7)
    return fig


def plot_reliability(result: dict, planner: str):
    """The served score's reliability diagram, one line per condition (with its ECE)."""
    return reliability_plot({condition: pooled(result["returned"], condition, planner) for condition in CONDITIONS},
                            f"{planner} score vs labeller success")


def choice_lines(doc: dict) -> list[str]:
    """Markdown: the store ``fusion`` stage's comparison of eq. 4 error models × score models on
    validation plans (its ``calibration.json``), the chosen pair marked."""
    score = doc["score"]
    rows = [[mode, kind, c["log_loss"], common.fmt(c["top_success"]), common.fmt(c["spearman"]),
             "**chosen**" if (mode, kind) == (doc["robustness"], score["kind"]) else ""]
            for mode, per in sorted(score["comparison"].items()) for kind, c in sorted(per.items())]
    return ["## The score model the store chose (validation objects, out of fold)", "",
            f"The store's `fusion` stage planned {score['scenes']} validation scenes (both conditions; "
            f"{score['samples']} pooled grasps labelled, mean truth {score['mean_truth']}) and scored every "
            "(eq. 4 error model, model kind) pair out of fold, 4 folds by object; the least log-loss is served "
            "(docs/methods/fusion.md § The score). Top grasp and Spearman here are over each scene's whole pool.", "",
            common.markdown_table(["eq. 4 error model", "score model", "log-loss", "top grasp succeeds",
                                   "Spearman (pool)", ""], rows), ""]


def run(args: argparse.Namespace) -> int:
    poses, views = common.scene_counts(args)
    store = common.open_store(args.store)
    model = load_fusion_model(store)
    physics, name = None, "fusion"
    if args.judge == "physics":
        from graspdb.evals.physics import scene_judge

        physics, name = scene_judge(store, args.quick), "fusion_physics"
    result = evaluate(model, seed=args.seed, poses=poses, views=views, physics=physics)
    summary = summarise(result)
    default = default_variant(model.confidences)
    report = render(result, summary, common.store_line(store), args.seed, poses, views, default, model.robustness,
                    model.score_model.kind)
    report += "\n".join(choice_lines(json.loads((store.path / STAGE / CALIBRATION_FILE).read_text())))
    if physics is not None:
        from graspdb.evals.physics import first_grasp_lines

        for condition in CONDITIONS:
            for planner in dict.fromkeys(("naive", default, "collaborative")):
                mine = [r for r in result["returned"] if r.condition == condition and r.planner == planner and len(r.truth)]
                report += f"\n### {condition}, {planner}\n\n" + "\n".join(first_grasp_lines(mine, SETS)[2:]) + "\n"
    paths = common.write_outputs(args.out, name, report,
                                 {f"{name}_fig7": plot_fig7(result, default), f"{name}_fig8": plot_fig8(result, default),
                                  f"{name}_reliability": plot_reliability(result, default)})
    doc = {"seed": args.seed, "poses": poses, "views": views, "top_k": TOP_K, "cutoff": CUTOFF, "success": SUCCESS,
           "scenes": result["scenes"], "skipped": result["skipped"], "default": default,
           "robustness": model.robustness, "score_model": model.score_model.kind, "summary": summary,
           "reliability": {c: {k: v.tolist() for k, v in reliability(*pooled(result["returned"], c, default),
                                                                     N_RELIABILITY_BINS).items()}
                           for c in CONDITIONS},
           "returned": [{"object_id": r.object_id, "condition": r.condition, "planner": r.planner,
                         "score": r.score.tolist(), "confidence": r.confidence.tolist(), "truth": r.truth.tolist(),
                         **({} if r.physics_top1 is None else {"physics_top1": r.physics_top1})}
                        for r in result["returned"]]}
    return common.printed([*paths, common.write_json(args.out, name, doc)])
