"""``graspdb eval topgrasp``: success of the top classified grasp on unseen objects ([Bohg16] eq. 3).

Forests trained on the train split score newly rendered scenes of each test object (its most
probable resting poses, the store's sensor model) through the served classify pipeline; every
candidate is judged on the full mesh by the store's labeller. Reported per set and overall:
top-1 success (eq. 3, what the service returns), the random-candidate expectation, precision of
the top 5 / 10, whether any candidate holds, ROC AUC, and the expected calibration error of the
served score and of the raw vote share over each scene's 20 best. ``--ranker booster`` ranks
the same candidates with the gradient-boosted baseline; ``--pad-compliance M`` relabels with
pads of compliance M metres. Frames: table frame, metres.

Writes ``docs/results/topgrasp*.md`` / ``.json`` / ``.png``. Protocol and its decisions:
docs/methods/evaluations.md "eval topgrasp".
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass, replace

import numpy as np
from scipy.stats import binomtest
from tqdm import tqdm

from graspdb.defaults import DEFAULT_CANDIDATES
from graspdb.evals import _common as common
from graspdb.evals.calibration import reliability_plot
from graspdb.evals.classify import BOOSTER_PARAMS, booster_params_of, booster_scorer
from models_store.build.forests import fit_forest
from models_store.build.labeller import GraspLabeller
from models_store.errors import InputError
from models_store.labels import LabelParams, pads_name
from models_store.sets import SETS
from workers.classify.calibration import expected_calibration_error
from workers.classify.leaf_index import build_leaf_index
from workers.classify.service import ScoredGrasps, TemplateClassifier, assemble_classifier, score_scene
from workers.classify.templates import TemplateSpec
from workers.shared.observation import SceneObservation

TOP_K = (1, 5, 10)
DEFAULT_POSES, DEFAULT_VIEWS = 2, 2


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("topgrasp", help="top classified grasp vs random grasps on test objects",
                                   description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    common.add_arguments(parser)
    common.add_scene_arguments(parser, DEFAULT_POSES, DEFAULT_VIEWS)
    common.add_candidates_argument(parser, DEFAULT_CANDIDATES)
    common.add_pad_compliance_argument(parser, "topgrasp")
    common.add_ranker_argument(parser, "topgrasp")
    common.add_judge_argument(parser, "the served first grasp of every scene")
    parser.set_defaults(func=run)


def train_classifier(data: common.Data, seed: int) -> TemplateClassifier:
    """The served classifier's structure with forests fitted on the train split of every set only.

    Each forest's calibration is :meth:`graspdb.evals._common.Data.held_out_calibration`: the
    test objects stay unseen by forests and calibrations alike.
    """
    table = data.table
    split = table.object_split[table.object]
    train = np.flatnonzero(split == "train")
    forests = [fit_forest(data.X[train], data.labels(train, s), random_state=seed) for s in range(len(table.standoffs))]
    calibrations = [data.held_out_calibration(s, seed) for s in range(len(table.standoffs))]
    return assemble_classifier(data.store, forests, [build_leaf_index(f, data.X[train], exemplar=train) for f in forests],
                               calibrations)


@dataclass(frozen=True)
class BoosterRanker:
    """The gradient-boosted baseline of ``graspdb eval classify`` as a ranker of a scene's candidates.

    Attributes
    ----------
    probability : list of callable ``(X) -> (n,) p(l = 1)``
        One per stand-off: a booster fitted on the train split's labels of that stand-off
        (:func:`graspdb.evals.classify.booster_scorer`).
    """

    probability: list

    @classmethod
    def fit(cls, data: common.Data, params: dict = BOOSTER_PARAMS) -> "BoosterRanker":
        train = np.flatnonzero(data.table.object_split[data.table.object] == "train")
        return cls([booster_scorer(params)(data.X[train], np.asarray(data.table.label[:, s])[train])
                    for s in range(len(data.table.standoffs))])

    def __call__(self, scored: ScoredGrasps) -> np.ndarray:
        """p(l = 1) of each candidate, ``(m,)``, by the booster of its stand-off."""
        p = np.zeros(len(scored.standoff))
        for s, probability in enumerate(self.probability):
            mine = np.flatnonzero(scored.standoff == s)
            if len(mine):
                p[mine] = probability(scored.features[scored.feature_row[mine]])
        return p


@dataclass(frozen=True)
class SceneResult:
    """One rendered scene of a test object, its ranked candidates judged on the full mesh.

    Attributes
    ----------
    object_id, object_set : str
    probability : (m,) float
        What ranked the candidates, in ranked order (best first): the served calibrated score,
        or a :class:`BoosterRanker`'s probability.
    forest_probability : (m,) float
        Its raw vote share, same order.
    label : (m,) uint8
        Labeller verdict of each candidate, same order.
    robust : (m,) float
        Labeller success probability, same order.
    served_top1 : int
        Label of the candidate the served score ranks first (``label[0]`` unless another ranker ranked).
    physics_top1 : str or None
        Outcome of the first-ranked candidate in the MuJoCo trial (``--judge physics``), else None.
    """

    object_id: str
    object_set: str
    probability: np.ndarray
    forest_probability: np.ndarray
    label: np.ndarray
    robust: np.ndarray
    served_top1: int
    physics_top1: str | None = None

    def precision(self, k: int) -> float:
        """Success fraction of the ``k`` best-ranked candidates."""
        return float(self.label[:k].mean())

    @property
    def random(self) -> float:
        """Expected success of a uniformly random candidate."""
        return float(self.label.mean())


@dataclass(frozen=True)
class RenderedScene:
    """One rendered view of a test object resting on the table.

    Attributes
    ----------
    object_id, object_set : str
    view : models_store.build.sensor.View
        The noisy cloud (table frame) and its viewpoint.
    labeller : GraspLabeller
        The object's labeller in this resting pose (full mesh, store parameters).
    pose : int
        Rank of the resting pose (0: the object's most probable).
    T_table_object : (4, 4) float
        That resting pose.
    """

    object_id: str
    object_set: str
    view: object
    labeller: GraspLabeller
    pose: int
    T_table_object: np.ndarray | None = None


def rendered_scenes(store, table, spec: TemplateSpec, object_index: int, rng: np.random.Generator,
                    *, poses: int, views: int):
    """Yield every :class:`RenderedScene` of one object: its most probable resting poses × new viewpoints.

    The scenes every evaluation of unseen objects judges on (here, ``graspdb eval prototypes``
    and, through :func:`graspdb.evals._common.rendered_scenes`, ``graspdb eval fusion``); ``rng``
    (seeded per object by the caller) draws poses, viewpoints and sensor noise, and the caller
    may draw from it between scenes.
    """
    object_id = str(table.object_ids[object_index])
    for scene in common.rendered_scenes(store, object_id, rng, poses, views, spec.diameter / 2 + 0.02):
        yield RenderedScene(object_id, str(table.object_set[object_index]), scene.view, scene.labeller, scene.pose,
                            scene.T_table_object)


def scene_object_rng(seed: int, object_index: int) -> np.random.Generator:
    """The generator of one test object's scenes: its views and one segmentation seed per scene.

    The evaluations on these scenes (topgrasp, coverage, prototypes) draw nothing else from it, so
    they judge the same views whatever they judge on them and however many candidates.
    """
    return np.random.default_rng([seed, 7, object_index])


def judge_rng(seed: int, object_index: int) -> np.random.Generator:
    """The generator of the labeller's perturbations on one test object's scenes (apart from the views)."""
    return np.random.default_rng([seed, 11, object_index])


def classify_scene(model: TemplateClassifier, scene: RenderedScene, seed: int, judge: np.random.Generator,
                   candidates: int, ranker: BoosterRanker | None = None, physics=None) -> SceneResult:
    """Classify one rendered scene (segmentation and sampling ``seed``) and judge every candidate
    with perturbations from ``judge`` (InputError when nothing segments).

    The candidates are judged in their sampled order and then ranked, by the served score or,
    given ``ranker``, by its probability (which then stands in the result's ``probability``).
    ``physics`` (a :class:`graspdb.evals.physics.Judge`) also runs the first-ranked one as a MuJoCo trial.
    """
    view = scene.view
    scored = score_scene(model, SceneObservation.checked(view.points, view.viewpoint, seed), max_candidates=candidates)
    robust, label, _ = scene.labeller.label(scored.poses, judge)
    order = served = scored.ranked()
    if ranker is not None:
        scored = replace(scored, probability=ranker(scored))
        order = scored.ranked()
    trial = None if physics is None else physics.scene(scene.object_id, scene.T_table_object, scored.poses[order[0]],
                                                        float(scored.depth[order[0]])).outcome
    return SceneResult(scene.object_id, scene.object_set, scored.probability[order], scored.forest_probability[order],
                       label[order], robust[order], int(label[served[0]]), trial)


def object_scenes(model: TemplateClassifier, object_index: int, *, seed: int, poses: int, views: int,
                  candidates: int, params: LabelParams | None = None,
                  ranker: BoosterRanker | None = None, physics=None) -> tuple[list[SceneResult], int]:
    """Render, classify and judge every scene of one object (with labeller ``params``, default the
    store's; ranked as :func:`classify_scene` ranks with ``ranker``).

    Returns
    -------
    scenes : list of SceneResult
    skipped : int
        Scenes the pipeline refused (InputError: e.g. nothing segmented above the table).
    """
    rng, judge = scene_object_rng(seed, object_index), judge_rng(seed, object_index)
    out, skipped = [], 0
    for scene in rendered_scenes(model.store, model.exemplars, model.spec, object_index, rng, poses=poses, views=views):
        if params is not None:
            scene = replace(scene, labeller=scene.labeller.with_params(params))
        try:
            out.append(classify_scene(model, scene, int(rng.integers(2**31)), judge, candidates, ranker, physics))
        except InputError:
            skipped += 1
    return out, skipped


def evaluate(data: common.Data, *, seed: int, poses: int = DEFAULT_POSES, views: int = DEFAULT_VIEWS,
             candidates: int = DEFAULT_CANDIDATES, progress: bool = True, params: LabelParams | None = None,
             ranker: BoosterRanker | None = None, physics=None) -> dict:
    """Every test object's scenes: ``{"scenes": [SceneResult], "skipped": int, "objects": int}``,
    judged with labeller ``params`` (default: the store's, which ``data``'s labels should match)
    and ranked by ``ranker`` (default: the served score)."""
    model = train_classifier(data, seed)
    test = np.flatnonzero(data.table.object_split == "test")
    scenes, skipped = [], 0
    for i in tqdm(test, desc="eval topgrasp: test objects", unit="obj", disable=not progress):
        s, k = object_scenes(model, int(i), seed=seed, poses=poses, views=views, candidates=candidates, params=params,
                             ranker=ranker, physics=physics)
        scenes += s
        skipped += k
    return {"scenes": scenes, "skipped": skipped, "objects": len(test)}


def summarise(scenes: list[SceneResult]) -> dict:
    """Mean over scenes of top-k precision, random-candidate and any-candidate success, and pooled AUC."""
    if not scenes:
        return {"scenes": 0}
    feasible = [s.precision(1) for s in scenes if s.label.any()]
    probability = np.concatenate([s.probability for s in scenes])
    label = np.concatenate([s.label for s in scenes])
    return {
        "scenes": len(scenes),
        "objects": len({s.object_id for s in scenes}),
        **{f"top{k}": float(np.mean([s.precision(k) for s in scenes])) for k in TOP_K},
        "top1_robust": float(np.mean([s.robust[0] for s in scenes])),
        "random": float(np.mean([s.random for s in scenes])),
        "random_robust": float(np.mean([s.robust.mean() for s in scenes])),
        "any": float(np.mean([s.label.any() for s in scenes])),
        "top1_feasible": common.mean_or_nan(feasible),
        "candidates": int(np.mean([len(s.label) for s in scenes])),
        "auc": common.binary_scores(label, probability)["auc"],
        "ece_top20": expected_calibration_error(*top_scores(scenes, "probability")),
        "ece_top20_raw": expected_calibration_error(*top_scores(scenes, "forest_probability")),
        "top1_se": float(np.std([s.precision(1) for s in scenes]) / np.sqrt(len(scenes))),
    }


def top_scores(scenes: list[SceneResult], field: str, k: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """The ``field`` scores and labels of the ``k`` best-ranked candidates of every scene, pooled."""
    return (np.concatenate([getattr(s, field)[:k] for s in scenes]),
            np.concatenate([s.label[:k] for s in scenes]).astype(np.float64))


def by_set(scenes: list[SceneResult]) -> dict[str, dict]:
    """:func:`summarise` per object set present, and ``"every test object"``."""
    out = {name: summarise([s for s in scenes if s.object_set == name]) for name in SETS}
    out = {k: v for k, v in out.items() if v["scenes"]}
    out["every test object"] = summarise(scenes)
    return out


def paired_lines(scenes: list[SceneResult]) -> list[str]:
    """Whose first grasp holds, scene by scene: this report's ranker against the served score."""
    ours = np.array([s.label[0] for s in scenes], dtype=bool)
    served = np.array([s.served_top1 for s in scenes], dtype=bool)
    wins, losses = int((ours & ~served).sum()), int((served & ~ours).sum())
    test = (f"sign test, two-sided p = {binomtest(wins, wins + losses).pvalue:.3f}" if wins + losses
            else "no scene where they differ")
    return [f"Paired with the served score on the same candidates: its first grasp holds in {common.fmt(served.mean())} "
            f"of the scenes, this ranker's in {common.fmt(ours.mean())}. This ranker's holds where the served one "
            f"fails in {wins} scenes and fails where it holds in {losses} ({test})."]


def render(result: dict, data: common.Data, seed: int, poses: int, views: int, candidates: int,
           compliance: float | None = None, ranker: str = "forest") -> str:
    """The markdown report (``compliance``: the exemplars were relabelled with pads that deep, metres;
    ``ranker``: what ranked the candidates)."""
    summary = by_set(result["scenes"])
    rows = [[name, s["objects"], s["scenes"], s["candidates"], common.fmt(s["top1"]), common.fmt(s["top1_se"]),
             common.fmt(s["top5"]), common.fmt(s["top10"]), common.fmt(s["random"]), common.fmt(s["any"]),
             common.fmt(s["top1_feasible"]),
             common.fmt(s["top1_robust"]), common.fmt(s["random_robust"]), common.fmt(s["auc"]),
             common.fmt(s["ece_top20_raw"]), common.fmt(s["ece_top20"])]
            for name, s in summary.items() if s["scenes"]]
    every = summary["every test object"]
    ratio = every["top1"] / every["random"] if every.get("random") else float("nan")
    command = common.eval_command("topgrasp", compliance, ranker)
    name = common.output_name("topgrasp", compliance, ranker)
    served = ranker == "forest"
    score = "score" if served else "booster p"
    return "\n".join([
        "# Top-grasp success on unseen test objects ([Bohg16] eq. 3, judged by the labeller)",
        "",
        common.store_line(data.store),
        "",
        *common.pads_note(data, compliance, "topgrasp"),
        f"Forests trained on the train split of every set (seed {seed}); {result['objects']} test objects × "
        f"{poses} resting poses × {views} new viewpoints rendered with the store's sensor model; "
        f"{candidates} template origins × 8 rolls × 2 stand-offs per scene through `workers.classify.service.score_scene`"
        f"{' (the classify default)' if candidates == DEFAULT_CANDIDATES else ''}; "
        "every candidate judged on the full mesh by `GraspLabeller` (robust label, store parameters"
        f"{'' if compliance is None else f' but {pads_name(compliance)}'}), in sampled order, before ranking. "
        f"{result['skipped']} scenes skipped (nothing segmented). Command: `{command}`.",
        "",
        *([] if served else [
            "**Ranked by the booster, not by the served score**: the gradient-boosted baseline of "
            "`graspdb eval classify` (one per stand-off, same train split, same features) ranks the candidates by "
            "its own probability (*booster p*, not calibrated). Scenes, candidates and labels are those of "
            f"`{common.output_name('topgrasp', compliance)}.md`, so the two reports pair scene by scene. "
            "A measurement for planning: the service ranks by [Bohg16]'s forest.", "",
            *paired_lines(result["scenes"]), ""]),
        common.markdown_table(
            ["set", "objects", "scenes", "candidates / scene", "top-1 success", "± s.e.", "top-5 precision",
             "top-10 precision", "random candidate", "any candidate", "top-1 where any succeeds", "top-1 robust p", "random robust p",
             f"{score} AUC", "ECE top-20, vote share", f"ECE top-20, {score}"], rows),
        "",
        f"Over every test object the classifier's first grasp succeeds in {common.fmt(every['top1'])} of the "
        f"scenes against {common.fmt(every['random'])} for a random surface grasp ({ratio:.1f}×); "
        f"{common.fmt(every['any'])} of the scenes have at least one successful candidate, and in those the "
        f"first grasp succeeds in {common.fmt(every['top1_feasible'])}. "
        "*random candidate* is the exact expectation over the scene's candidates (mean label), not a draw.",
        "",
        "*ECE top-20*: expected calibration error (10 equal bins) of the 20 best-ranked candidates of every "
        "scene pooled, for the raw vote share and for "
        + ("the served `score` (isotonic map cross-fitted on the train and validation objects, "
           "`models_store.build.forests.cross_fitted_calibration`)." if served else "the booster's own probability."),
        "",
        f"Figures: `{name}.png` (precision of the k best-ranked candidates vs the random-candidate rate), "
        f"`{name}_reliability.png` (reliability of the top-20 candidates' scores).",
        "",
    ])


def plot(result: dict):
    """Precision of the top k (k = 1…20) per set against the random-candidate success."""
    plt = common.pyplot()
    fig, ax = plt.subplots(figsize=(6, 4))
    ks = np.arange(1, 21)
    for i, (name, scenes) in enumerate(
            [(n, [s for s in result["scenes"] if s.object_set == n]) for n in SETS] + [("every", result["scenes"])]):
        if not scenes:
            continue
        colour = "k" if name == "every" else f"C{i}"
        ax.plot(ks, [np.mean([s.precision(k) for s in scenes]) for k in ks], color=colour, marker=".",
                label=f"{name}: top-k")
        ax.axhline(np.mean([s.random for s in scenes]), color=colour, ls=":", lw=1)
    ax.set_xlabel("k best-ranked candidates")
    ax.set_ylabel("success fraction (labeller, full mesh)")
    ax.set_title("Top-k precision (solid) vs random candidate (dotted), test objects")
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return fig


def run(args: argparse.Namespace) -> int:
    poses, views = common.scene_counts(args)
    candidates = common.candidate_count(args)
    data = common.load_data(common.open_store(args.store))
    name = common.output_name("topgrasp", args.pad_compliance, args.ranker)
    data, params = common.with_pads(data, args.pad_compliance, args.seed)
    ranker = None if args.ranker == "forest" else BoosterRanker.fit(data, booster_params_of(args))
    physics = None
    if args.judge == "physics":
        from graspdb.evals.physics import scene_judge

        physics, name = scene_judge(data.store, args.quick), f"{name}_physics"
    result = evaluate(data, seed=args.seed, poses=poses, views=views, candidates=candidates, params=params,
                      ranker=ranker, physics=physics)
    report = render(result, data, args.seed, poses, views, candidates, args.pad_compliance, args.ranker)
    if physics is not None:
        from graspdb.evals.physics import first_grasp_lines

        report += "\n" + "\n".join(first_grasp_lines(result["scenes"], SETS)) + "\n"
    paths = common.write_outputs(args.out, name, report,
                                 {name: plot(result),
                                  f"{name}_reliability": reliability_plot(
                                      {"vote share": top_scores(result["scenes"], "forest_probability"),
                                       "score (calibrated)" if ranker is None else "booster p":
                                           top_scores(result["scenes"], "probability")},
                                      "Top-20 candidates of test scenes")})
    doc = {"seed": args.seed, "poses": poses, "views": views, "candidates": candidates,
           "pad_compliance": args.pad_compliance, "ranker": args.ranker, "skipped": result["skipped"],
           "summary": by_set(result["scenes"]),
           "scenes": [{"object_id": s.object_id, "set": s.object_set, "top1": int(s.label[0]),
                       "random": s.random, "candidates": int(len(s.label)),
                       **({} if ranker is None else {"served_top1": s.served_top1}),
                       **({} if physics is None else {"physics_top1": s.physics_top1})} for s in result["scenes"]]}
    return common.printed([*paths, common.write_json(args.out, name, doc)])
