"""``graspdb eval fusion``: the collaborative planner against the naive one ([Brook11] §V, Fig. 7–9, Table I).

Each test object is rendered in its most probable resting poses and planned as a *database* and
as a *novel* object (its model excluded, a classifier that never saw it), by the naive planner
and the collaborative one (eq. 1, C(s|g,o) = Σ_r C(r|o)·C(s|g,r)); every returned grasp is
judged on the full mesh by the store's labeller. Reported: confidence against success (Fig. 7),
precision above a confidence threshold (Fig. 8), top-grasp success and precision at a 0.6
cutoff (Fig. 9 / Table I), a reliability diagram with its ECE, and the ablation over
representations.

Writes ``docs/results/fusion.md``, ``fusion.json`` and its PNGs. Protocol and the paper's
numbers: docs/methods/evaluations.md "eval fusion".
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass, replace

import numpy as np
from tqdm import tqdm

from graspdb.evals import _common as common
from graspdb.evals.calibration import reliability_plot
from graspdb.evals.topgrasp import train_classifier
from models_store.errors import InputError
from workers.classify.calibration import expected_calibration_error, reliability
from workers.fusion.fusion import fuse
from workers.fusion.model import FusionModel, load_fusion_model
from workers.fusion.observation import observe
from workers.fusion.planner import plan_naive
from workers.fusion.representations import BUILDERS, PlanInputs, default_names
from workers.shared.geometry import invert, pose_to_matrix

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
    confidence : (m,) float — planner confidence, best first
    truth : (m,) float — labeller success probability on the full mesh
    """

    object_id: str
    condition: str
    planner: str
    confidence: np.ndarray
    truth: np.ndarray

    @property
    def top_success(self) -> float:
        """1 if the first grasp holds (label), 0 if not or if nothing was returned."""
        return float(len(self.truth) > 0 and self.truth[0] >= LABEL_THRESHOLD)


def plan_variants(model: FusionModel, obs, exclude: set[str], seed: int) -> dict[str, np.ndarray]:
    """Table-frame poses ``(≤ TOP_K, 4, 4)`` and confidences of every planner variant on one scene."""
    shared = PlanInputs(obs=obs, names=list(FULL), exclude=exclude, seed=seed)
    independent = {n: BUILDERS[n](model, shared) for n in ("classify", "prototypes")}  # of the other representations
    out = {}
    for name, names in variants().items():
        inputs = PlanInputs(obs=obs, names=list(names), exclude=exclude, seed=seed, _matches=shared.matches(model))
        reps = [r for n in names for r in (independent[n] if n in independent else BUILDERS[n](model, inputs))]
        fused = fuse(reps)
        best = fused.ranked()[:TOP_K]
        out[name] = (fused.poses[best], fused.confidence[best])
    naive = plan_naive(model, shared, TOP_K)["grasps"]
    cloud = pose_to_matrix(np.array([g["pose"]["position"] for g in naive]).reshape(-1, 3),
                           np.array([g["pose"]["orientation"] for g in naive]).reshape(-1, 4))
    out["naive"] = (invert(obs.T_cloud_table) @ cloud, np.array([g["confidence"] for g in naive]))
    return out


def novel_model(model: FusionModel, seed: int) -> FusionModel:
    """``model`` with a template classifier that never saw a test object, for the novel condition.

    ``exclude_objects`` can only take a model out of recognition and regression; the served
    forests were fitted on every object's exemplars, the test objects' own grasps included. Here
    they are fitted on the train split with their held-out calibration, as ``eval topgrasp``
    fits them (:func:`graspdb.evals.topgrasp.train_classifier`).
    """
    return replace(model, _classifier=train_classifier(common.load_data(model.store), seed))


def evaluate(model: FusionModel, *, seed: int, poses: int, views: int, progress: bool = True) -> dict:
    """Every test object's scenes in both conditions: ``{"returned": [Returned], "skipped", "scenes"}``."""
    models = {"database": model, "novel": novel_model(model, seed)}
    store = model.store
    test = [o["id"] for o in store.manifest["objects"] if o["split"] == "test"]
    returned, skipped, scenes = [], 0, 0
    for index, object_id in enumerate(tqdm(test, desc="eval fusion: test objects", unit="obj", disable=not progress)):
        rng = np.random.default_rng([seed, 17, index])
        for scene in common.rendered_scenes(store, object_id, rng, poses, views, margin=0.08):
            try:
                obs = observe(scene.view.points, scene.view.viewpoint, seed)
            except InputError:
                skipped += 1
                continue
            scenes += 1
            for condition in CONDITIONS:
                exclude = {object_id} if condition == "novel" else set()
                for planner, (P, confidence) in plan_variants(models[condition], obs, exclude, seed).items():
                    truth = scene.labeller.label(obs.to_cloud(P), rng)[0] if len(P) else np.zeros(0)
                    returned.append(Returned(object_id, condition, planner, np.asarray(confidence), np.asarray(truth)))
    return {"returned": returned, "skipped": skipped, "scenes": scenes, "objects": len(test)}


def pooled(returned: list[Returned], condition: str, planner: str) -> tuple[np.ndarray, np.ndarray]:
    mine = [r for r in returned if r.condition == condition and r.planner == planner]
    if not mine:
        return np.zeros(0), np.zeros(0)
    return np.concatenate([r.confidence for r in mine]), np.concatenate([r.truth for r in mine])


def precision_above(confidence: np.ndarray, truth: np.ndarray, cutoff: float, t: float) -> float:
    """Fraction of grasps with confidence ≥ ``cutoff`` whose ground-truth success exceeds ``t`` (NaN if none)."""
    keep = confidence >= cutoff
    return float((truth[keep] > t).mean()) if keep.any() else float("nan")


def summarise(result: dict) -> dict:
    """Per condition and planner: grasps, Table I precision, top-grasp success, ECE."""
    out = {}
    for condition in CONDITIONS:
        for planner in ["naive", *variants()]:
            mine = [r for r in result["returned"] if r.condition == condition and r.planner == planner]
            c, t = pooled(result["returned"], condition, planner)
            out[f"{condition}/{planner}"] = {
                "scenes": len(mine), "grasps": int(len(c)),
                "top_success": int(sum(r.top_success for r in mine)),
                "precision_at_cutoff": precision_above(c, t, CUTOFF, SUCCESS),
                "above_cutoff": int((c >= CUTOFF).sum()),
                "precision_all": common.mean_or_nan(t > SUCCESS),
                "mean_confidence": common.mean_or_nan(c),
                "mean_truth": common.mean_or_nan(t),
                "ece": expected_calibration_error(c, t, N_RELIABILITY_BINS) if len(c) else float("nan"),
            }
    return out


def default_variant(confidences: dict) -> str:
    """The variant a request naming no representation gets (:func:`default_names` of the store)."""
    names = tuple(n for n in default_names(confidences) if n in FULL)
    return next(name for name, fused in variants().items() if fused == names)


def render(result: dict, summary: dict, store_line: str, seed: int, poses: int, views: int,
           default: str = "collaborative") -> str:
    """The markdown report; ``default`` is the variant a request naming no representation gets."""
    head = ["condition", "planner", "scenes", "top grasp succeeds", "grasps returned", f"conf. ≥ {CUTOFF}",
            f"of those, truth > {SUCCESS}", f"all returned, truth > {SUCCESS}", "mean conf.", "mean truth", "ECE"]
    def row(key: str) -> list:
        s = summary[key]
        condition, planner = key.split("/", 1)
        return [condition, planner, s["scenes"], f"{s['top_success']}/{s['scenes']}", s["grasps"], s["above_cutoff"],
                common.fmt(s["precision_at_cutoff"]), common.fmt(s["precision_all"]), common.fmt(s["mean_confidence"]),
                common.fmt(s["mean_truth"]), common.fmt(s["ece"])]
    main_rows = [row(f"{c}/{p}") for c in CONDITIONS for p in dict.fromkeys(("naive", "collaborative", default))]
    ablation = [row(f"{c}/{p}") for c in CONDITIONS for p in variants() if p != "collaborative"]
    return "\n".join([
        "# Collaborative vs naive grasp planning ([Brook11] §V: Fig. 7–9, Table I)",
        "",
        store_line,
        "",
        f"{result['objects']} test objects × {poses} resting poses × {views} new viewpoints rendered with the store's "
        f"sensor model ({result['scenes']} scenes, {result['skipped']} skipped: nothing segmented). Every scene planned "
        f"with the object's model in the store (*database*) and without it (*novel*: out of recognition and regression, "
        f"and the template classifier's forests and calibration fitted on the train split only); the {TOP_K} best grasps of each "
        "planner judged on the full mesh by the store's labeller (robust success probability). Top grasp succeeds = "
        f"labeller success ≥ {LABEL_THRESHOLD}. Seed {seed}. Command: `graspdb eval fusion`.",
        "",
        "## Table I / Fig. 9 analogue",
        "",
        common.markdown_table(head, main_rows),
        "",
        f"*collaborative* fuses every representation; *{default}* is what a request naming none gets (the "
        "representations whose store-measured skill reaches `MIN_DEFAULT_SKILL`, docs/fusion.md).",
        "",
        "[Brook11] (PR2, 25 objects): top grasp collaborative 22/25 vs naive 18/25 (novel), 22/25 vs 21/25 (database); "
        "Fig. 9: the collaborative planner's grasps above 0.6 confidence mostly exceed 0.8 ground truth in both "
        "conditions, the naive planner's drop in the novel condition.",
        "",
        "## Ablation: which representation adds how much",
        "",
        common.markdown_table(head, ablation),
        "",
        "Figures: `fusion_fig7.png` (confidence vs ground truth), `fusion_fig8.png` (fraction above t per confidence "
        "threshold), `fusion_reliability.png` (reliability of the collaborative confidence, with its ECE).",
        "",
    ])


def plot_fig7(result: dict):
    plt = common.pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for ax, condition in zip(axes, CONDITIONS):
        for planner, colour in (("naive", "tab:red"), ("collaborative", "tab:green")):
            c, t = pooled(result["returned"], condition, planner)
            ax.scatter(c, t, s=8, alpha=0.5, color=colour, label=planner)
        ax.plot([0, 1], [0, 1], "k:", lw=1)
        ax.set_title(f"{condition} objects")
        ax.set_xlabel("planner confidence")
        ax.set_xlim(0, 1.02)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("ground-truth success (labeller, full mesh)")
    axes[0].legend()
    return fig


def plot_fig8(result: dict):
    plt = common.pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    cutoffs = np.linspace(0, 0.95, 20)
    for ax, condition in zip(axes, CONDITIONS):
        for planner, style in (("collaborative", "-"), ("naive", "--")):
            c, t = pooled(result["returned"], condition, planner)
            for k, threshold in enumerate(THRESHOLDS):
                ax.plot(cutoffs, [precision_above(c, t, x, threshold) for x in cutoffs], style, color=f"C{k}",
                        label=f"{planner}, truth > {threshold}")
        ax.set_title(f"{condition} objects")
        ax.set_xlabel("confidence threshold")
        ax.set_ylim(0, 1.02)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("fraction of grasps above the threshold")
    axes[0].legend(fontsize=7)
    return fig


def plot_reliability(result: dict):
    """The collaborative confidence's reliability diagram, one line per condition (with its ECE)."""
    return reliability_plot({condition: pooled(result["returned"], condition, "collaborative")
                             for condition in CONDITIONS}, "collaborative confidence vs labeller success")


def run(args: argparse.Namespace) -> int:
    poses, views = common.scene_counts(args)
    store = common.open_store(args.store)
    model = load_fusion_model(store)
    result = evaluate(model, seed=args.seed, poses=poses, views=views)
    summary = summarise(result)
    default = default_variant(model.confidences)
    paths = common.write_outputs(args.out, "fusion", render(result, summary, common.store_line(store), args.seed,
                                                            poses, views, default),
                                 {"fusion_fig7": plot_fig7(result), "fusion_fig8": plot_fig8(result),
                                  "fusion_reliability": plot_reliability(result)})
    doc = {"seed": args.seed, "poses": poses, "views": views, "top_k": TOP_K, "cutoff": CUTOFF, "success": SUCCESS,
           "scenes": result["scenes"], "skipped": result["skipped"], "summary": summary,
           "reliability": {c: {k: v.tolist() for k, v in reliability(*pooled(result["returned"], c, "collaborative"),
                                                                     N_RELIABILITY_BINS).items()}
                           for c in CONDITIONS},
           "returned": [{"object_id": r.object_id, "condition": r.condition, "planner": r.planner,
                         "confidence": r.confidence.tolist(), "truth": r.truth.tolist()} for r in result["returned"]]}
    return common.printed([*paths, common.write_json(args.out, "fusion", doc)])
