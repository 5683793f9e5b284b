"""``graspdb eval prototypes``: the [Detry13] dictionary (Fig. 4) and the success of its grasps (Table I).

The store's dictionary: prototypes per preshape and the eigengap criterion that chose them, a
2-D embedding like Fig. 4 (the PSD approximation of eq. 5) and a gallery of prototype parts.
Then, on the views ``graspdb eval topgrasp`` renders of every test object, the best-fitting
prototype's grasp, the template classifier's top grasp and a random surface grasp, each judged
on the full mesh by the store's labeller (the prototype's failure cause recorded), the wins per
prototype, and the mean best fit score at the old and the new search budget.

Writes ``docs/results/prototypes.md``, ``prototypes.json`` and the PNGs. Protocol and the
paper's anchor: docs/methods/evaluations.md "eval prototypes".
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from graspdb.defaults import DEFAULT_CANDIDATES
from graspdb.evals import _common as common
from graspdb.evals import topgrasp
from models_store.build.labeller import FAILURES
from models_store.errors import InputError
from models_store.sets import SETS
from workers.prototypes.artifacts import load_candidates, load_prototype_model
from workers.prototypes.fit import OLD_BUDGET, FitParams
from workers.prototypes.parts import ROI_NAMES
from workers.prototypes.service import PrototypeModel, fit_cloud
from workers.shared.geometry import pose_to_matrix

ANCHOR = (46, 55)
METHODS = ("prototype", "template", "random")
#: The prototype's outcome on a scene: a labeller failure (:data:`FAILURES` but ``ok``), ``not
#: robust`` (the nominal grasp holds, the perturbed ones mostly not), ``no fit``, or ``success``.
CAUSES = ("success", *(f.replace("_", " ") for f in FAILURES[1:]), "not robust", "no fit")


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("prototypes", help="prototype dictionary (Fig. 4) and its grasps on test objects",
                                   description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    common.add_arguments(parser)
    parser.add_argument("--poses", type=int, default=topgrasp.DEFAULT_POSES, help="resting poses per object")
    parser.add_argument("--views", type=int, default=topgrasp.DEFAULT_VIEWS, help="viewpoints per pose")
    common.add_candidates_argument(parser, DEFAULT_CANDIDATES, "template origins of the classifier per scene")
    common.add_judge_argument(parser, "the best-fitting prototype's grasp of every scene")
    parser.set_defaults(func=run)


@dataclass(frozen=True)
class Trial:
    """One rendered view of a test object and each method's top-1 outcome on it (labeller, full mesh)."""

    object_id: str
    object_set: str
    outcome: dict[str, float]
    prototype_ids: dict[str, str | None]
    cause: str = "success"
    best_score: float = 0.0
    best_score_old_budget: float = 0.0
    physics_top1: str | None = None

    @property
    def label(self) -> np.ndarray:
        """The prototype grasp's label as a one-grasp ranking (what the physics report reads)."""
        return np.array([self.outcome["prototype"] >= 0.5])


@dataclass(frozen=True)
class Judged:
    """The best-fitting prototype's grasp on one scene, judged (:func:`judge_fit`)."""

    label: float
    prototype_id: str | None
    cause: str
    score: float
    pose: np.ndarray | None = None
    depth: float = 0.0


def judge_fit(model: PrototypeModel, scene: topgrasp.RenderedScene, rng: np.random.Generator, *, seed: int,
              params: FitParams | None = None) -> Judged:
    """Label (0 when nothing fits), id, outcome (one of :data:`CAUSES`) and fit score of the best fit on one scene."""
    answer = fit_cloud(model, scene.view.points, scene.view.viewpoint, top_k=1, seed=seed, params=params)
    if not answer["fits"]:
        return Judged(0.0, None, "no fit", 0.0)
    best = answer["fits"][0]
    pose = best["grasp"]["pose"]
    T = pose_to_matrix(pose["position"], pose["orientation"])
    _, label, nominal = scene.labeller.label(T[None], rng)
    failure = int(nominal.failure[0])
    cause = "success" if label[0] else FAILURES[failure].replace("_", " ") if failure else "not robust"
    return Judged(float(label[0]), best["prototype_id"], cause, float(best["score"]), T, float(best["grasp"]["depth"]))


def fit_judge_rng(seed: int, object_index: int) -> np.random.Generator:
    """The labeller's perturbations for the prototype's grasps on one test object's scenes: a stream of
    their own, so the classifier's draw what they draw in ``graspdb eval topgrasp`` (the same labels)."""
    return np.random.default_rng([seed, 17, object_index])


def evaluate(data: common.Data, model: PrototypeModel, *, seed: int, poses: int, views: int, candidates: int,
             progress: bool = True, physics=None) -> dict:
    """Every test object's scenes judged for every method: ``{"trials": [Trial], "skipped": int}``;
    ``physics`` (a :class:`graspdb.evals.physics.Judge`) also runs the best fit's grasp in MuJoCo."""
    classifier = topgrasp.train_classifier(data, seed)
    test = np.flatnonzero(data.table.object_split == "test")
    trials, skipped = [], 0
    for i in tqdm(test, desc="eval prototypes: test objects", unit="obj", disable=not progress):
        rng, judge = topgrasp.scene_object_rng(seed, int(i)), topgrasp.judge_rng(seed, int(i))
        fit_judge = fit_judge_rng(seed, int(i))
        for scene in topgrasp.rendered_scenes(data.store, data.table, classifier.spec, int(i), rng,
                                              poses=poses, views=views):
            try:
                classified = topgrasp.classify_scene(classifier, scene, int(rng.integers(2**31)), judge, candidates)
            except InputError:
                skipped += 1
                continue
            fit = judge_fit(model, scene, fit_judge, seed=seed)
            old = fit_cloud(model, scene.view.points, scene.view.viewpoint, top_k=1, seed=seed,
                            params=FitParams(**OLD_BUDGET))["fits"]
            outcome = {"template": float(classified.label[0]), "random": classified.random, "prototype": fit.label}
            trial = None if physics is None or fit.pose is None else physics.scene(
                scene.object_id, scene.T_table_object, fit.pose, fit.depth).outcome
            trials.append(Trial(scene.object_id, scene.object_set, outcome, {"prototype": fit.prototype_id}, fit.cause,
                                fit.score, old[0]["score"] if old else 0.0, trial))
    return {"trials": trials, "skipped": skipped, "objects": len(test)}


def summarise(trials: list[Trial]) -> dict:
    """Per method: mean top-1 success, its standard error, and the successes count."""
    out = {"scenes": len(trials), "objects": len({t.object_id for t in trials})}
    for m in METHODS:
        values = np.array([t.outcome[m] for t in trials])
        out[m] = common.mean_or_nan(values)
        out[f"{m} se"] = float(values.std() / np.sqrt(len(values))) if len(values) else float("nan")
        out[f"{m} successes"] = float(values.sum())
    out["prototype causes"] = causes(trials)
    out["mean best score"] = common.mean_or_nan(np.array([t.best_score for t in trials]))
    out["mean best score, old budget"] = common.mean_or_nan(np.array([t.best_score_old_budget for t in trials]))
    return out


def recurrence(model: PrototypeModel) -> dict:
    """Per prototype the objects its cluster's members come from, and the share of clusters with ≥ 2 objects."""
    d = model.dictionary
    objects = d.info["examples"]["object_id"]
    counts = [len({objects[m] for m in d.members[i]}) for i in range(len(d))]
    return {"objects_per_cluster": dict(zip(d.ids, counts)),
            "share_multi_object": float(np.mean([c >= 2 for c in counts])) if counts else float("nan")}


def wins(trials: list[Trial], model: PrototypeModel) -> dict[str, dict]:
    """Per prototype: scenes it won (was the best fit) and how many of those its grasp held."""
    out = {i: {"wins": 0, "successes": 0} for i in model.dictionary.ids}
    for t in trials:
        won = t.prototype_ids.get("prototype")
        if won is not None:
            out[won]["wins"] += 1
            out[won]["successes"] += int(t.outcome["prototype"])
    return out


def causes(trials: list[Trial]) -> dict[str, int]:
    """How many of ``trials`` ended in each of :data:`CAUSES` (the prototype's grasp)."""
    return {c: sum(t.cause == c for t in trials) for c in CAUSES}


def by_set(trials: list[Trial]) -> dict[str, dict]:
    out = {name: summarise([t for t in trials if t.object_set == name]) for name in SETS}
    out = {k: v for k, v in out.items() if v["scenes"]}
    out["every test object"] = summarise(trials)
    return out


def dictionary_rows(model: PrototypeModel) -> list[list]:
    d = model.dictionary
    rows = []
    for s, name in enumerate(d.preshape_names):
        mine = np.flatnonzero(d.preshape == s)
        curve = d.info["curves"].get(name, {})
        ex = d.info["examples"]
        rows.append([name, int(np.sum(np.asarray(ex["preshape"]) == s)),
                     len({o for o, q in zip(ex["object_id"], ex["preshape"]) if q == s}),
                     int(d.cluster_size[mine].sum()), len(mine),
                     ", ".join(f"{d.ids[i]} ({ROI_NAMES[int(d.roi[i])]}, {int(d.cluster_size[i])} parts)" for i in mine),
                     ", ".join(f"k={k}: {g:.3f}" for k, g in zip(curve.get("k", []), curve.get("eigengap", [])))])
    return rows


def render(result: dict, data: common.Data, model: PrototypeModel, seed: int, poses: int, views: int) -> str:
    summary = by_set(result["trials"])
    rows = [[name, s["objects"], s["scenes"], *[f"{common.fmt(s[m])} ± {common.fmt(s[m + ' se'])}" for m in METHODS]]
            for name, s in summary.items()]
    every = summary["every test object"]
    profile = data.store.manifest["profile"]
    rec = recurrence(model)
    won = wins(result["trials"], model)
    cause_rows = [[name, s["scenes"], *[s["prototype causes"][c] for c in CAUSES]] for name, s in summary.items()]
    win_rows = [[i, ROI_NAMES[int(model.dictionary.roi[j])], int(model.dictionary.cluster_size[j]),
                 rec["objects_per_cluster"][i], won[i]["wins"], won[i]["successes"]]
                for j, i in enumerate(model.dictionary.ids)]
    winners = sorted((w["wins"] for w in won.values()), reverse=True)
    top_share = winners[0] / max(1, sum(winners)) if winners else float("nan")
    return "\n".join([
        "# Prototype dictionary and prototype grasps on unseen objects ([Detry13] Fig. 4, Table I)",
        "",
        common.store_line(data.store),
        "",
        *([f"**This run is on the `{profile}` store profile** — a handful of test objects and a small "
           "dictionary; its numbers are a smoke test of the pipeline, not a measurement.", ""]
          if profile == "tiny" else []),
        "## The dictionary",
        "",
        f"Learnt by the store's `prototypes` stage from train objects only; number of clusters per preshape by "
        f"{model.dictionary.info['criterion']} (argmax over k). Figures: `prototypes_criterion.png`, "
        "`prototypes_embedding.png` (Fig. 4: first two coordinates of the PSD embedding, cluster colours, "
        "prototypes black), `prototypes_gallery.png` (each prototype with the open gripper).",
        "",
        common.markdown_table(["preshape", "examples", "objects", "candidates", "prototypes",
                               "prototypes (ROI, cluster size)", "eigengap by k"], dictionary_rows(model)),
        "",
        f"Recurrence: {rec['share_multi_object']:.0%} of the {len(model.dictionary)} clusters have members from at least "
        "two objects (the table below: objects per cluster).",
        "",
        "## Top-1 grasp success on rendered views of test objects",
        "",
        f"{result['objects']} test objects × {poses} resting poses × {views} new viewpoints (the views of "
        f"`graspdb eval topgrasp`, seed {seed}); every method's first grasp judged on the full mesh by the store's "
        f"labeller (robust label). {result['skipped']} scenes skipped (nothing segmented). A scene where no "
        "prototype fits counts as a failure. Command: `graspdb eval prototypes`.",
        "",
        common.markdown_table(["set", "objects", "scenes", *[f"{m} top-1" for m in METHODS]], rows),
        "",
        "### Why the prototype's grasp failed",
        "",
        "The labeller's verdict on the best fit's grasp: the first failed step of the nominal grasp (collision of "
        "the closing hand, no contact on a pad, contact line outside a friction cone, gravity wrench not resisted, "
        "guarded stop off the pads), *not robust* when the nominal grasp holds but the perturbed ones mostly do "
        "not, *no fit* when no collision-free reachable pose was found.",
        "",
        common.markdown_table(["set", "scenes", *CAUSES], cause_rows),
        "",
        "### Wins per prototype",
        "",
        f"Scenes each prototype won (best fit score) and how many of those its grasp held; the most frequent winner "
        f"took {top_share:.0%} of the scenes, {sum(w > 0 for w in winners)} of {len(winners)} prototypes won at least "
        "one.",
        "",
        common.markdown_table(["prototype", "ROI", "cluster size", "objects", "wins", "held"], win_rows),
        "",
        "### Search budget",
        "",
        f"Mean best fit score over the {every['scenes']} scenes: {common.fmt(every['mean best score'])} with the "
        f"search of `FitParams` ({FitParams().n_chains} chains × {FitParams().n_steps} steps per prototype, "
        f"{FitParams().global_probability:.0%} global proposals, β {FitParams().beta_start:g} → "
        f"{FitParams().beta_end:g}), {common.fmt(every['mean best score, old budget'])} with the old budget "
        f"({OLD_BUDGET['n_chains']} chains × {OLD_BUDGET['n_steps']} steps, "
        f"{OLD_BUDGET['global_probability']:.0%} global, β 2 → {OLD_BUDGET['beta_end']:g}) on the same objective.",
        "",
        f"Over every test object the best-fitting prototype's grasp succeeds in {common.fmt(every['prototype'])} "
        f"of the scenes ({every['prototype successes']:.0f}/{every['scenes']}), against "
        f"{common.fmt(every['template'])} for the template classifier's top grasp and {common.fmt(every['random'])} "
        f"for a random surface grasp. [Detry13]'s anchor: {ANCHOR[0] / ANCHOR[1]:.0%} ({ANCHOR[0]}/{ANCHOR[1]}) on "
        "a real robot, with a three-finger hand, one novel object class and a looser success criterion (the object "
        "blocked between the fingers, slips counted as successes); here a parallel-jaw hand, synthetic views with "
        "sensor noise, and the labeller's robust test (contacts, friction cones, gravity wrench, perturbations).",
        "",
    ])


def plot_criterion(model: PrototypeModel):
    plt = common.pyplot()
    d = model.dictionary
    fig, ax = plt.subplots(figsize=(5, 3.5))
    for s, name in enumerate(d.preshape_names):
        curve = d.info["curves"].get(name)
        if not curve or not curve["k"]:
            continue
        ax.plot(curve["k"], curve["eigengap"], marker="o", color=f"C{s}", label=f"{name}: chose k={curve['chosen']}")
        ax.axvline(curve["chosen"], color=f"C{s}", ls=":")
    ax.set_xlabel("number of clusters k")
    ax.set_ylabel("eigengap λ_{k+1} − λ_k")
    ax.set_title("Cluster count criterion (normalised Laplacian)")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    return fig


def plot_embedding(model: PrototypeModel, candidates: dict):
    plt = common.pyplot()
    names = model.dictionary.preshape_names
    fig, axes = plt.subplots(1, len(names), figsize=(5 * len(names), 4), squeeze=False)
    for s, (ax, name) in enumerate(zip(axes[0], names)):
        if f"embedding_{s}" not in candidates:
            continue
        X, labels, centres = candidates[f"embedding_{s}"], candidates[f"labels_{s}"], candidates[f"centres_{s}"]
        ax.scatter(X[:, 0], X[:, 1], c=[f"C{int(c) % 10}" for c in labels], s=25)
        ax.scatter(X[centres, 0], X[centres, 1], c="k", s=60, marker="o", label="prototypes")
        ax.set_title(f"{name}: {len(X)} candidates, {len(centres)} clusters")
        ax.set_xlabel("1st coordinate")
        ax.set_ylabel("2nd coordinate")
        ax.legend(fontsize=7)
    fig.suptitle("Part candidates in the dissimilarity embedding (cf. [Detry13] Fig. 4)")
    return fig


def box_edges(lo: np.ndarray, hi: np.ndarray) -> list[np.ndarray]:
    """The 12 edges of an axis-aligned box, each ``(2, 3)``."""
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    return [corners[[a, b]] for a in range(8) for b in range(a + 1, 8) if np.sum(corners[a] != corners[b]) == 1]


def plot_gallery(model: PrototypeModel):
    plt = common.pyplot()
    d = model.dictionary
    n = len(d)
    cols = min(n, 4)
    rows = int(np.ceil(n / cols))
    fig = plt.figure(figsize=(3.6 * cols, 3.4 * rows))
    for i in range(n):
        ax = fig.add_subplot(rows, cols, i + 1, projection="3d")
        points, _ = d.part(i)
        hand = points @ np.eye(3) - d.T_part_hand[i][:3, 3]  # part frame → hand frame (axes shared)
        ax.scatter(hand[:, 0], hand[:, 1], hand[:, 2], s=2, c="C0")
        for lo, hi in d.hand_boxes[i]:
            for e in box_edges(lo, hi):
                ax.plot(e[:, 0], e[:, 1], e[:, 2], color="k", lw=0.8)
        ax.set_title(f"{d.ids[i]}\n{ROI_NAMES[int(d.roi[i])]} ROI, {int(d.cluster_size[i])} parts", fontsize=8)
        ax.view_init(elev=20, azim=-60)
        ax.set_box_aspect((1, 1, 1))
        lim = 0.08
        ax.set_xlim(-lim, lim)
        ax.set_ylim(-lim, lim)
        ax.set_zlim(-0.06, 0.1)
        ax.tick_params(labelsize=5)
    fig.suptitle("Prototypes (hand frame: +z approach, +x closing) with the open gripper")
    return fig


def run(args: argparse.Namespace) -> int:
    poses, views = common.scene_counts(args)
    candidates = common.candidate_count(args)
    store = common.open_store(args.store)
    data = common.load_data(store)
    model = load_prototype_model(store)
    physics, name = None, "prototypes"
    if args.judge == "physics":
        from graspdb.evals.physics import scene_judge

        physics, name = scene_judge(store, args.quick), "prototypes_physics"
    result = evaluate(data, model, seed=args.seed, poses=poses, views=views, candidates=candidates, physics=physics)
    figures = {"prototypes_criterion": plot_criterion(model), "prototypes_embedding": plot_embedding(model, load_candidates(store)),
               "prototypes_gallery": plot_gallery(model)}
    report = render(result, data, model, args.seed, poses, views)
    if physics is not None:
        from graspdb.evals.physics import first_grasp_lines

        report += "\n" + "\n".join(first_grasp_lines(result["trials"], SETS)) + "\n"
    paths = common.write_outputs(args.out, name, report, figures)
    doc = {"seed": args.seed, "poses": poses, "views": views, "candidates": candidates, "skipped": result["skipped"],
           "anchor": {"successes": ANCHOR[0], "trials": ANCHOR[1]},
           "dictionary": {"ids": model.dictionary.ids, "cluster_size": model.dictionary.cluster_size.tolist(),
                          "curves": model.dictionary.info["curves"]},
           "summary": by_set(result["trials"]),
           "recurrence": recurrence(model), "wins": wins(result["trials"], model),
           "trials": [{"object_id": t.object_id, "set": t.object_set, **t.outcome, "prototype_ids": t.prototype_ids,
                       "prototype_outcome": t.cause, "best_score": t.best_score,
                       "best_score_old_budget": t.best_score_old_budget,
                       **({} if t.physics_top1 is None else {"physics_top1": t.physics_top1})} for t in result["trials"]]}
    return common.printed([*paths, common.write_json(args.out, name, doc)])
