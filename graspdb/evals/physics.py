"""``graspdb eval physics``: the store's labels against a MuJoCo grasp trial.

Per object set, ``--per-set`` executable store grasps, half of them labelled positive and half
negative (fewer where a set has fewer), drawn with ``--seed``; each is run by
:class:`models_store.build.physics.GraspTrial` in the resting pose of the view it was labelled
in, from its pre-grasp to where its guarded approach stopped, with the store's gripper and the
labeller's μ, density and table clearance. The convex parts of each object are cached under
``<store>/physics/<object id>/`` (keyed by mesh and coacd settings, checksummed; ``--quick``
uses the fast settings); the missing ones are decomposed first, one object a process. Reported:
the agreement matrix (label × physics outcome) per set, the agreement on positives (held) and
negatives (not held), the disagreements by the labeller's nominal verdict
and by category with the gravity moment about the closing axis (the torsion the labeller's
soft-finger test weighs), examples, and the solver sensitivity: how many outcomes of the first
``--sensitivity`` trials flip under other MuJoCo settings. Writes ``docs/results/physics.md``,
``physics.json`` and ``physics.png``.
"""
from __future__ import annotations

import argparse
import json
from collections import Counter
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
from joblib import Parallel, delayed
from tqdm import tqdm

from graspdb.evals import _common as common
from models_store.build.forests import BUILD_JOBS
from models_store.build.labeller import FAILURES, GRAVITY
from models_store.build.physics import (
    DECOMPOSITION,
    FAST_DECOMPOSITION,
    HELD,
    OUTCOMES,
    GraspTrial,
    TrialParams,
    cached_parts,
)
from models_store.labels import LabelParams
from models_store.sets import SETS
from models_store.store import Store
from workers.shared.geometry import invert
from workers.shared.gripper import Gripper

DEFAULT_PER_SET, QUICK_PER_SET = 300, 6
DEFAULT_SENSITIVITY, QUICK_SENSITIVITY = 100, 4
#: Other solver settings the sensitivity section runs the same grasps with.
VARIANTS = {
    "pyramidal cones, impratio 1": {"cone": "pyramidal", "impratio": 1.0},
    "no noslip iterations": {"noslip_iterations": 0},
    "condim 3 (no torsional friction)": {"condim": 3},
    "torsion radius 2 mm": {"torsion_radius": 0.002},
    "torsion radius 10 mm": {"torsion_radius": 0.010},
    "one contact per convex pair": {"multiccd": False},
    "timestep 2 ms": {"timestep": 0.002},
    "contact time constant 20 ms (MuJoCo's default)": {"contact_timeconst": 0.02},
}


@dataclass(frozen=True)
class Sample:
    """One store grasp to re-judge: ``(object, template, roll, stand-off)`` and its labeller facts."""

    object_id: str
    index: tuple[int, int, int]
    label: int
    probability: float
    failure: str


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("physics", help="store labels against a MuJoCo grasp trial, per set",
                                   description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    common.add_arguments(parser)
    parser.add_argument("--per-set", type=int, default=DEFAULT_PER_SET,
                        help=f"grasps per object set, half of each label ({DEFAULT_PER_SET}; {QUICK_PER_SET} with --quick)")
    parser.add_argument("--sensitivity", type=int, default=DEFAULT_SENSITIVITY,
                        help=f"trials re-run under each other solver setting ({DEFAULT_SENSITIVITY}; "
                             f"{QUICK_SENSITIVITY} with --quick)")
    parser.set_defaults(func=run)


def sample_grasps(store: Store, per_set: int, rng: np.random.Generator) -> dict[str, list[Sample]]:
    """``per_set`` executable grasps of every set, half positive and half negative where it has them.

    Returns
    -------
    dict
        Set name -> samples, in draw order (sets without objects are left out).
    """
    out = {}
    for name in SETS:
        pools: dict[int, list[tuple[str, tuple[int, int, int]]]] = {0: [], 1: []}
        for object_id in store.object_ids:
            if store.object(object_id)["set"] != name:
                continue
            depth = np.asarray(store.object_array(object_id, "grasp_depth"))
            label = np.asarray(store.object_array(object_id, "grasp_label"))
            for lab in (0, 1):
                pools[lab] += [(object_id, tuple(int(i) for i in ix))
                               for ix in np.argwhere(np.isfinite(depth) & (label == lab))]
        if not pools[0] and not pools[1]:
            continue
        n_pos = min(len(pools[1]), per_set // 2)
        counts = {1: n_pos, 0: min(len(pools[0]), per_set - n_pos)}
        picked = []
        for lab in (1, 0):
            for k in rng.choice(len(pools[lab]), counts[lab], replace=False):
                object_id, ix = pools[lab][int(k)]
                picked.append((object_id, ix, lab))
        out[name] = [_sample(store, object_id, ix, lab) for object_id, ix, lab in picked]
    return out


def _sample(store: Store, object_id: str, ix: tuple[int, int, int], label: int) -> Sample:
    probability = float(store.object_array(object_id, "grasp_probability")[ix])
    failure = FAILURES[int(store.object_array(object_id, "grasp_failure")[ix])]
    return Sample(object_id, ix, label, probability, failure)


class Judge:
    """Trials of store grasps: one :class:`GraspTrial` per object view, convex parts cached in the store.

    Parameters
    ----------
    store : Store
    params : TrialParams
    settings : dict
        coacd settings of the convex parts.
    """

    def __init__(self, store: Store, params: TrialParams, settings: dict):
        self.store, self.params, self.settings = store, params, settings
        self.gripper = Gripper.from_dict(store.manifest["gripper"])
        self._trials: dict[tuple, GraspTrial] = {}
        self._parts: dict[str, object] = {}

    def parts(self, object_id: str):
        if object_id not in self._parts:
            self._parts[object_id] = cached_parts(*self._cache_args(object_id))
        return self._parts[object_id]

    def prefetch(self, object_ids, progress: bool = True, n_jobs: int = BUILD_JOBS) -> None:
        """The parts of ``object_ids`` from the cache, or decomposed there in ``n_jobs`` processes
        (coacd holds one core an object), before the trials ask for them one by one."""
        todo = sorted(set(object_ids) - set(self._parts))
        runs = Parallel(n_jobs=n_jobs, return_as="generator")(delayed(cached_parts)(*self._cache_args(o)) for o in todo)
        for object_id, parts in zip(todo, tqdm(runs, total=len(todo), desc="eval physics: convex parts", unit="obj",
                                                disable=not progress)):
            self._parts[object_id] = parts

    def _cache_args(self, object_id: str) -> tuple:
        """:func:`cached_parts`' arguments for one object: its mesh, cache directory and settings."""
        return self.store.load_mesh(object_id), self.store.path / "physics" / object_id, self.settings

    def rest_pose(self, object_id: str, template: int) -> np.ndarray:
        """``T_table_object (4, 4)`` of the view a template of the object was extracted from."""
        view = int(self.store.object_array(object_id, "template_view")[template])
        return np.asarray(self.store.object_array(object_id, "view_pose")[view], dtype=np.float64)

    def __call__(self, s: Sample, params: TrialParams | None = None):
        params = params or self.params
        view = int(self.store.object_array(s.object_id, "template_view")[s.index[0]])
        key = (s.object_id, view, params)
        if key not in self._trials:
            self._trials[key] = GraspTrial(self.store.load_mesh(s.object_id), self.parts(s.object_id),
                                           self.rest_pose(s.object_id, s.index[0]), self.gripper, params)
        grasp = np.asarray(self.store.object_array(s.object_id, "grasp_matrix")[s.index], dtype=np.float64)
        depth = float(self.store.object_array(s.object_id, "grasp_depth")[s.index])
        return self._trials[key](grasp, depth)

    def scene(self, object_id: str, rest_pose: np.ndarray, pose: np.ndarray, depth: float):
        """The trial of a served grasp: ``pose (4, 4)`` at closing in the table frame of a scene whose
        object rests in ``rest_pose`` (``T_table_object``), TCP ``depth`` behind its template origin."""
        key = (object_id, np.asarray(rest_pose).tobytes(), self.params)
        if key not in self._trials:
            self._trials[key] = GraspTrial(self.store.load_mesh(object_id), self.parts(object_id),
                                           np.asarray(rest_pose, dtype=np.float64), self.gripper, self.params)
        return self._trials[key](invert(np.asarray(rest_pose, dtype=np.float64)) @ pose, depth)

    def moment(self, s: Sample) -> float:
        """|gravity moment about the closing axis| at the grasp's TCP, N·m (the labeller's Step 4 torsion).

        Object frame: ``((c − p) × m g) · x`` with c the centre of mass, p the TCP, x the closing
        axis and g the table's −z seen from the object in the view's resting pose."""
        record = self.store.object(s.object_id)
        grasp = np.asarray(self.store.object_array(s.object_id, "grasp_matrix")[s.index], dtype=np.float64)
        down = self.rest_pose(s.object_id, s.index[0])[:3, :3].T @ np.array([0.0, 0.0, -1.0])
        lever = np.asarray(record["com"]) - grasp[:3, 3]
        return float(abs(np.cross(lever, record["mass"] * GRAVITY * down) @ grasp[:3, 0]))


def scene_judge(store: Store, quick: bool) -> Judge:
    """The judge of served grasps (``eval topgrasp --judge physics``): the store labeller's trial, parts
    cached with the store settings (the fast ones with ``quick``)."""
    params = TrialParams.of(LabelParams.from_dict(store.manifest["labeller"]))
    return Judge(store, params, FAST_DECOMPOSITION if quick else DECOMPOSITION)


def first_grasp_lines(scenes: list, sets) -> list[str]:
    """Markdown: per set, the served first grasp's success by the labeller and in the MuJoCo trial."""
    rows = []
    for name in [*sets, "every test object"]:
        mine = [s for s in scenes if name == "every test object" or s.object_set == name]
        if mine:
            labeller = np.array([s.label[0] for s in mine], dtype=bool)
            physics = np.array([s.physics_top1 == HELD for s in mine])
            rows.append([name, len(mine), common.fmt(labeller.mean()), common.fmt(physics.mean()),
                         int((labeller & physics).sum()), int((labeller & ~physics).sum()),
                         int((~labeller & physics).sum()), dict(Counter(s.physics_top1 for s in mine))])
    return ["## The first grasp judged by physics (`--judge physics`)", "",
            "Each scene's first-ranked grasp also run by `models_store.build.physics.GraspTrial` on the object in the "
            "scene's resting pose (store labeller's μ, density, clearance; `graspdb eval physics`).", "",
            common.markdown_table(["set", "scenes", "top-1 labeller", "top-1 physics (held)", "both", "labeller only",
                                   "physics only", "physics outcomes"], rows)]


def evaluate(store: Store, per_set: int, sensitivity: int, seed: int, settings: dict,
             progress: bool = True) -> dict:
    """Sample, run and tabulate (module docstring); ``{"rows": [...], "sensitivity": {...}}``."""
    params = TrialParams.of(LabelParams.from_dict(store.manifest["labeller"]))
    judge = Judge(store, params, settings)
    samples = sample_grasps(store, per_set, np.random.default_rng([seed, 27]))
    every = [(name, s) for name, group in samples.items() for s in group]
    judge.prefetch([s.object_id for _, s in every], progress)
    rows = []
    for name, s in tqdm(every, desc="eval physics: trials", unit="grasp", disable=not progress):
        r = judge(s)
        record = store.object(s.object_id)
        rows.append({"set": name, "object_id": s.object_id, "category": record["category"], "split": record["split"],
                     "index": list(s.index), "label": s.label, "probability": s.probability, "failure": s.failure,
                     "outcome": r.outcome, "lift": r.lift, "slide": r.slide, "turn_deg": r.turn_deg,
                     "moment": judge.moment(s), "penetration": r.penetration, "wall_time": r.wall_time})
    first = [s for _, s in every][:sensitivity]
    base = [r["outcome"] for r in rows[:sensitivity]]
    flips = {}
    for variant, changes in tqdm(VARIANTS.items(), desc="eval physics: solver settings", disable=not progress):
        other = [judge(s, replace(params, **changes)).outcome for s in first]
        flips[variant] = {"trials": len(first), "outcome_flips": sum(a != b for a, b in zip(base, other)),
                          "held_flips": sum((a == HELD) != (b == HELD) for a, b in zip(base, other))}
    return {"rows": rows, "sensitivity": flips, "params": asdict(params), "settings": settings}


def agreement(rows: list[dict]) -> dict:
    """Counts per (label, outcome) and the agreement on positives (held) and on negatives (not held)."""
    matrix = {lab: Counter(r["outcome"] for r in rows if r["label"] == lab) for lab in (0, 1)}
    pos, neg = sum(matrix[1].values()), sum(matrix[0].values())
    return {"matrix": {str(lab): {o: matrix[lab][o] for o in OUTCOMES} for lab in (0, 1)},
            "positives": pos, "negatives": neg,
            "positive_agreement": matrix[1][HELD] / pos if pos else float("nan"),
            "negative_agreement": 1 - matrix[0][HELD] / neg if neg else float("nan")}


def disagreements(rows: list[dict]) -> list[dict]:
    """The rows where the label and the physics differ (positive not held, negative held)."""
    return [r for r in rows if (r["label"] == 1) != (r["outcome"] == HELD)]


def render(result: dict, store: Store, per_set: int, seed: int, quick: bool) -> str:
    rows = result["rows"]
    by_set = {name: agreement([r for r in rows if r["set"] == name]) for name in SETS if any(r["set"] == name for r in rows)}
    by_set["every set"] = agreement(rows)
    table = [[name, a["positives"], *(a["matrix"]["1"][o] for o in OUTCOMES), common.fmt(a["positive_agreement"]),
              a["negatives"], *(a["matrix"]["0"][o] for o in OUTCOMES), common.fmt(a["negative_agreement"])]
             for name, a in by_set.items()]
    wrong = disagreements(rows)
    causes = Counter((("positive" if r["label"] else "negative"), r["failure"], r["outcome"]) for r in wrong)
    cat_rows = []
    for category in sorted({r["category"] for r in rows}):
        mine = [r for r in rows if r["category"] == category]
        a = agreement(mine)
        slipped = [r["moment"] for r in mine if r["label"] == 1 and r["outcome"] != HELD]
        held = [r["moment"] for r in mine if r["label"] == 1 and r["outcome"] == HELD]
        cat_rows.append([category, a["positives"], common.fmt(a["positive_agreement"]), a["negatives"],
                         common.fmt(a["negative_agreement"]), common.fmt(common.mean_or_nan(held), 3),
                         common.fmt(common.mean_or_nan(slipped), 3)])
    examples = sorted(wrong, key=lambda r: -r["moment"])[:12]
    times = np.array([r["wall_time"] for r in rows])
    sunk = 1e3 * np.array([r["penetration"] for r in rows if np.isfinite(r["penetration"])])
    params = result["params"]
    sens = [[v, f["trials"], f["outcome_flips"], f["held_flips"]] for v, f in result["sensitivity"].items()]
    overall = by_set["every set"]
    return "\n".join([
        "# Labeller against physics: every label checked by a MuJoCo grasp trial",
        "",
        common.store_line(store),
        "",
        f"{len(rows)} executable store grasps ({per_set} per set asked, half of each label, seed {seed}), each run by "
        "`models_store.build.physics.GraspTrial` in the resting pose of the view it was labelled in: pre-grasp, "
        "guarded approach to the stored stop, closing under the store gripper's force limit, a "
        f"{params['lift']:g} m lift and a {params['hold']:g} s hold (μ {params['friction']:g}, density "
        f"{params['density']:g} kg/m³, torsional friction μ × {1e3 * params['torsion_radius']:g} mm, elliptic cones, "
        f"impratio {params['impratio']:g}, {params['noslip_iterations']} noslip iterations, "
        f"{1e3 * params['timestep']:g} ms steps, condim {params['condim']}, contacts with a "
        f"{1e3 * params['contact_timeconst']:g} ms time constant). Held = still between both pads, "
        f"slid ≤ {1e3 * params['max_slide']:g} mm and turned ≤ {params['max_turn_deg']:g}° in the hand. "
        f"Convex parts: coacd {result['settings']}. Command: `graspdb eval physics{' --quick' if quick else ''}`.",
        "",
        "## Agreement per set",
        "",
        common.markdown_table(["set", "positives", *(f"+ {o}" for o in OUTCOMES), "agree on positives",
                               "negatives", *(f"− {o}" for o in OUTCOMES), "agree on negatives"], table),
        "",
        f"Over every set the physics holds {common.fmt(overall['positive_agreement'])} of the labeller's positives "
        f"and drops {common.fmt(overall['negative_agreement'])} of its negatives. Trial time "
        f"{np.mean(times):.3f} s mean, {np.percentile(times, 95):.3f} s 95th percentile (one core)." + sunk_line(sunk),
        "",
        "## Disagreements by the labeller's nominal verdict",
        "",
        "The labeller's verdict is that of the nominal pose (`grasp_failure`); a label is the robust fraction over "
        "the perturbed poses, so a positive can carry a nominal failure and a negative a nominal `ok`.",
        "",
        common.markdown_table(["label", "labeller nominal", "physics", "grasps"],
                              [[*k, n] for k, n in causes.most_common()]),
        "",
        "## Per category, with the gravity moment about the closing axis",
        "",
        "*moment*: |(c − p) × m g · x| at the TCP p, N·m — what the soft-finger torsion of the labeller's Step 4 and "
        "the condim-4 torsional friction of the trial must carry.",
        "",
        common.markdown_table(["category", "positives", "agree on positives", "negatives", "agree on negatives",
                               "moment, positives held", "moment, positives not held"], cat_rows),
        "",
        "## Examples (the disagreements with the largest moment)",
        "",
        common.markdown_table(["object", "template, roll, stand-off", "label", "p", "labeller nominal", "physics",
                               "lift m", "turn °", "moment N·m"],
                              [[r["object_id"], tuple(r["index"]), r["label"], common.fmt(r["probability"], 2),
                                r["failure"], r["outcome"], common.fmt(r["lift"]), common.fmt(r["turn_deg"], 1),
                                common.fmt(r["moment"])] for r in examples]),
        "",
        "Re-run one: `graspdb store grasps OBJECT --json` gives each grasp's matrix (object frame), depth and "
        "rest pose; `GraspTrial(mesh, parts, rest_pose, gripper, TrialParams.of(labeller))(matrix, depth)`.",
        "",
        "## Solver sensitivity",
        "",
        "The first trials above re-run with one setting changed: how many outcomes (of the four) and how many "
        "held / not-held verdicts flip.",
        "",
        common.markdown_table(["setting", "trials", "outcomes flipped", "held verdicts flipped"], sens),
        "",
        "Figure: `physics.png` (agreement on positives and negatives per set).",
    ])


def sunk_line(sunk: np.ndarray) -> str:
    """The sentence on how deep the closed pads sink into the object, ``sunk`` in mm (may be empty)."""
    if not len(sunk):
        return ""
    return (f" Once the jaws have closed the pads sink {np.median(sunk):.2f} mm into the object (median; 95th "
            f"percentile {np.percentile(sunk, 95):.2f} mm, {len(sunk)} trials): the contact model's softness at "
            "the grip force.")


def plot(rows: list[dict]):
    plt = common.pyplot()
    names = [n for n in SETS if any(r["set"] == n for r in rows)]
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.5), sharey=True)
    for ax, lab, title in zip(axes, (1, 0), ("labeller positives", "labeller negatives")):
        bottom = np.zeros(len(names))
        for k, outcome in enumerate(OUTCOMES):
            share = []
            for n in names:
                mine = [r for r in rows if r["set"] == n and r["label"] == lab]
                share.append(sum(r["outcome"] == outcome for r in mine) / max(len(mine), 1))
            ax.bar(names, share, bottom=bottom, color=f"C{k}", label=outcome)
            bottom += share
        ax.set_title(f"physics outcome of the {title}")
        ax.set_ylim(0, 1)
    axes[0].set_ylabel("fraction of the set's sampled grasps")
    axes[1].legend(fontsize=8)
    return fig


def served_rows(out: Path, store_name: str) -> list[list]:
    """Table rows of the served first grasps judged by physics in the reports ``eval topgrasp`` and
    ``eval fusion`` wrote with ``--judge physics`` into ``out`` (their store named ``store_name``)."""
    rows = []
    topgrasp = out / "topgrasp_physics.json"
    if topgrasp.is_file():
        scenes = json.loads(topgrasp.read_text())["scenes"]
        rows.append([store_name, "template classifier", "`graspdb eval topgrasp --judge physics`", len(scenes),
                     common.fmt(np.mean([s["top1"] for s in scenes])),
                     common.fmt(np.mean([s["physics_top1"] == HELD for s in scenes]))])
    fusion = out / "fusion_physics.json"
    if fusion.is_file():
        doc = json.loads(fusion.read_text())
        for condition in ("database", "novel"):
            mine = [r for r in doc["returned"] if r["condition"] == condition and r["planner"] == doc["default"]]
            rows.append([store_name, f"collaborative planner ({doc['default']}), {condition}",
                         "`graspdb eval fusion --judge physics`", len(mine),
                         common.fmt(np.mean([bool(r["truth"]) and r["truth"][0] >= 0.5 for r in mine])),
                         common.fmt(np.mean([r.get("physics_top1") == HELD for r in mine]))])
    return rows


def served_lines(out: Path, store_name: str) -> list[str]:
    """Markdown: the served first grasps judged by physics, this store's from ``out`` and the ``full``
    store's from ``out/full`` (where ``--store …/full --out <out>/full`` writes them); none
    written: a line saying how to make them."""
    rows = served_rows(out, store_name) + (served_rows(out / "full", "full") if store_name != "full" else [])
    if not rows:
        return ["## The served first grasp", "", "Run `graspdb eval topgrasp --judge physics` and `graspdb eval fusion "
                "--judge physics` (same `--out`) to add the served first grasps here.", ""]
    return ["## The served first grasp", "",
            "Each test scene's first served grasp, judged by the store's labeller and run as a MuJoCo trial "
            "(the scenes of `eval topgrasp`; from the reports the commands below wrote next to this one, and "
            "for `full` with `--store models_store/data/full --out <this directory>/full`).", "",
            common.markdown_table(["store", "served by", "command", "scenes", "held (labeller)", "held (physics)"],
                                  rows), ""]


def run(args: argparse.Namespace) -> int:
    store = common.open_store(args.store)
    per_set = min(args.per_set, QUICK_PER_SET) if args.quick else args.per_set
    sensitivity = min(args.sensitivity, QUICK_SENSITIVITY) if args.quick else args.sensitivity
    settings = FAST_DECOMPOSITION if args.quick else DECOMPOSITION
    result = evaluate(store, per_set, sensitivity, args.seed, settings)
    report = (render(result, store, per_set, args.seed, args.quick) + "\n"
              + "\n".join(served_lines(Path(args.out), store.manifest["profile"])))
    paths = common.write_outputs(args.out, "physics", report, {"physics": plot(result["rows"])})
    rows = result["rows"]
    doc = {"seed": args.seed, "per_set": per_set, "params": result["params"], "settings": settings,
           "summary": {**{n: agreement([r for r in rows if r["set"] == n]) for n in SETS},
                       "every set": agreement(rows)},
           "sensitivity": result["sensitivity"], "trials": rows}
    return common.printed([*paths, common.write_json(args.out, "physics", doc)])
