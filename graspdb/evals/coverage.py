"""``graspdb eval coverage``: which candidate grasps would hold on unseen objects, by approach and stand-off.

Issue 8's next step, measured before the store is changed for it. The classifier can only rank
the candidates it is given, and on the `small` store's test objects a third of the scenes have
no candidate that holds (``topgrasp.md``, *any candidate*). This evaluation asks which wider
candidate set would cover them, with no forest involved: on the scenes ``graspdb eval
topgrasp`` renders (test objects in their most probable resting poses, new viewpoints, the
store's sensor model), origins are sampled and guarded-stopped exactly as the service samples
and stops them (:func:`workers.candidates.sample_origins`, the store's ``origin_voxel``,
:func:`workers.execution.guarded_stop` against the RANSAC table), and every reachable candidate
of four sets is judged on the full mesh by the store's labeller:

* approach along the estimated surface normal (the store's templates) or straight down
  (against the table normal: the approach a flat handle or a banana lying on the table takes);
* the store's stand-offs, or a *fingertip* stand-off (TCP ``FINGERTIP_STANDOFF`` short of the
  surface point, so the pads pinch a rim or an edge with their tips).

Reported per set of objects: the fraction of scenes where some candidate of a set holds (the
ceiling of top-1 success with that set) and the fraction of candidates that hold, for each set
and for their unions. The scenes are drawn as topgrasp's are, but labelling draws from its own
generator, so scenes after an object's first are not topgrasp's (topgrasp's labels draw from
the scene generator); today's set (normal × store stand-offs) is the comparison within this run.
Writes ``docs/results/coverage.md``, ``coverage.json`` and ``coverage.png``.
"""
from __future__ import annotations

import argparse
from typing import NamedTuple

import numpy as np
from tqdm import tqdm

from graspdb.evals import _common as common
from graspdb.evals.topgrasp import DEFAULT_POSES, DEFAULT_VIEWS, RenderedScene, rendered_scenes, scene_object_rng
from models_store.catalog import SETS
from models_store.errors import InputError
from models_store.labeller import FAILURES
from workers.candidates import sample_origins
from workers.classify import TemplateClassifier, assemble_classifier, normals_at
from workers.execution import guarded_stop
from workers.geometry import frames_from_normals, grasp_poses
from workers.scene import check_cloud, segment_scene

MAX_CANDIDATES = 200  # the classify endpoint's default max_candidates: what a robot gets unasked
FINGERTIP_STANDOFF = -0.012  # m: the TCP 12 mm short of the surface (issue 8 notes: bowls held at −10 … −15 mm)
APPROACHES = ("normal", "vertical")
STANDOFF_SETS = ("store", "fingertip")
CELLS = tuple((a, s) for a in APPROACHES for s in STANDOFF_SETS)
UNIONS = {
    "today: normal × store": [("normal", "store")],
    "+ fingertip": [("normal", "store"), ("normal", "fingertip")],
    "+ vertical": [("normal", "store"), ("vertical", "store")],
    "all four": list(CELLS),
}


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("coverage", help="which candidate sets hold on test objects (approach × stand-off)",
                                   description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    common.add_arguments(parser)
    common.add_scene_arguments(parser, DEFAULT_POSES, DEFAULT_VIEWS)
    common.add_candidates_argument(parser, MAX_CANDIDATES)
    parser.set_defaults(func=run)


def vertical_frames(n: int, table_normal: np.ndarray) -> np.ndarray:
    """``(n, 3, 3)`` template frames approaching straight down: z = −``table_normal``, roll 0's
    closing axis horizontal (the rolls cover the rest)."""
    return frames_from_normals(np.broadcast_to(np.asarray(table_normal, dtype=np.float64), (n, 3)), up=table_normal)


class Judged(NamedTuple):
    """The labeller on one cell's reachable candidates of a scene.

    Attributes
    ----------
    label : (m,) uint8
        Robust label.
    failure : (m,) int8
        First failed step of the nominal execution (index into
        :data:`models_store.labeller.FAILURES`; 0 = ok).
    """

    label: np.ndarray
    failure: np.ndarray


def cell_labels(model: TemplateClassifier, scene: RenderedScene, rng: np.random.Generator, candidates: int,
                seed: int) -> dict[tuple[str, str], Judged]:
    """The labeller's verdicts (:class:`Judged`) on the reachable candidates of each cell of one scene.

    The origins are the service's (segmentation, stratified sample, normals); each cell gives
    ``origins × n_rolls × its stand-offs`` planned grasps, stopped above the RANSAC table as the
    service stops them; unreachable ones (the stop leaves the origin outside the pads) are no
    candidates. InputError when nothing segments.
    """
    points, viewpoint = check_cloud(scene.view.points, scene.view.viewpoint)
    segmentation = segment_scene(points, viewpoint, seed)
    table = segmentation.table
    index = sample_origins(segmentation, points, candidates, model.origin_voxel, np.random.default_rng([seed, 1]))
    frames = {"normal": frames_from_normals(normals_at(points, index, viewpoint), up=table.normal),
              "vertical": vertical_frames(len(index), table.normal)}
    standoffs = {"store": model.standoffs, "fingertip": np.array([FINGERTIP_STANDOFF])}
    out = {}
    for approach, which in CELLS:
        planned = standoffs[which]
        poses = grasp_poses(points[index], frames[approach], planned, model.n_rolls).reshape(-1, 4, 4)
        stop = guarded_stop(poses, np.tile(planned, len(poses) // len(planned)), model.gripper, table.normal,
                            table.offset, model.table_clearance)
        reachable = stop.poses[stop.reachable]
        if len(reachable):
            _, label, nominal = scene.labeller.label(reachable, rng)
            out[(approach, which)] = Judged(label, nominal.failure)
        else:
            out[(approach, which)] = Judged(np.zeros(0, dtype=np.uint8), np.zeros(0, dtype=np.int8))
    return out


def evaluate(data: common.Data, *, seed: int, poses: int = DEFAULT_POSES, views: int = DEFAULT_VIEWS,
             candidates: int = MAX_CANDIDATES, progress: bool = True) -> dict:
    """Every test object's scenes: ``{"scenes": [{"object_id", "set", "cells"}], "skipped", "objects"}``."""
    model = assemble_classifier(data.store, [], [])  # the store's parameters; no forest is consulted
    test = np.flatnonzero(data.table.object_split == "test")
    scenes, skipped = [], 0
    for i in tqdm(test, desc="eval coverage: test objects", unit="obj", disable=not progress):
        rng = scene_object_rng(seed, int(i))
        label_rng = np.random.default_rng([seed, 11, int(i)])
        for scene in rendered_scenes(data.store, data.table, model.spec, int(i), rng, poses=poses, views=views):
            try:
                cells = cell_labels(model, scene, label_rng, candidates, int(rng.integers(2**31)))
            except InputError:
                skipped += 1
                continue
            scenes.append({"object_id": scene.object_id, "set": scene.object_set, "cells": cells})
    return {"scenes": scenes, "skipped": skipped, "objects": len(test)}


def summarise(scenes: list[dict]) -> dict:
    """Per cell and union: scenes where some candidate holds, the fraction of candidates that
    hold, candidates per scene."""
    out = {"scenes": len(scenes), "objects": len({s["object_id"] for s in scenes})}
    if not scenes:
        return out
    for name, cells in {**{f"{a} × {s}": [(a, s)] for a, s in CELLS}, **UNIONS}.items():
        labels = [np.concatenate([s["cells"][c].label for c in cells]) for s in scenes]
        out[name] = {"any": float(np.mean([lab.any() for lab in labels])),
                     "holding": float(np.concatenate(labels).mean()) if sum(map(len, labels)) else 0.0,
                     "candidates": float(np.mean([len(lab) for lab in labels]))}
    return out


def by_set(scenes: list[dict]) -> dict[str, dict]:
    out = {name: summarise([s for s in scenes if s["set"] == name]) for name in SETS}
    out = {k: v for k, v in out.items() if v["scenes"]}
    out["every test object"] = summarise(scenes)
    return out


def covered(scene: dict) -> bool:
    """Whether some candidate of some cell of ``scene`` holds."""
    return any(j.label.any() for j in scene["cells"].values())


def uncovered(scenes: list[dict]) -> list[tuple[str, int, int]]:
    """``(object id, scenes where no candidate of any cell holds, its scenes)`` of each object with such a scene."""
    out: dict[str, list[int]] = {}
    for s in scenes:
        tally = out.setdefault(s["object_id"], [0, 0])
        tally[0] += not covered(s)
        tally[1] += 1
    return [(object_id, none, n) for object_id, (none, n) in out.items() if none]


def failure_shares(scenes: list[dict]) -> dict[str, float]:
    """Share of each first failed step (:data:`FAILURES`) over every candidate of ``scenes``, all four cells."""
    failure = np.concatenate([j.failure for s in scenes for j in s["cells"].values()])
    counts = np.bincount(failure, minlength=len(FAILURES)) if len(failure) else np.zeros(len(FAILURES))
    return dict(zip(FAILURES, counts / max(len(failure), 1)))


def render(result: dict, data: common.Data, seed: int, poses: int, views: int, candidates: int) -> str:
    summary = by_set(result["scenes"])
    bare_objects = uncovered(result["scenes"])
    missing = ", ".join(f"{o} ({none} of {n})" for o, none, n in bare_objects) or "none"
    bare = [s for s in result["scenes"] if not covered(s)]
    why = [[o, *(common.fmt(v) for v in failure_shares([s for s in bare if s["object_id"] == o]).values())]
           for o, _, _ in bare_objects]
    why.append(["every covered scene",
                *(common.fmt(v) for v in failure_shares([s for s in result["scenes"] if covered(s)]).values())])
    names = [f"{a} × {s}" for a, s in CELLS] + list(UNIONS)
    rows = [[set_name, s["objects"], s["scenes"], *(common.fmt(s[n]["any"]) for n in names)]
            for set_name, s in summary.items()]
    holding = [[set_name, *(f"{common.fmt(s[n]['holding'])} ({s[n]['candidates']:.0f})" for n in names[:4])]
               for set_name, s in summary.items()]
    every = summary["every test object"]
    return "\n".join([
        "# Which candidates hold on unseen objects: approach × stand-off (issue 8)",
        "",
        common.store_line(data.store),
        "",
        f"{result['objects']} test objects × {poses} resting poses × {views} new viewpoints (topgrasp's scenes); "
        f"{candidates} template origins per scene sampled as the service samples them; each origin × "
        f"{int(data.store.manifest['n_rolls'])} rolls × the cell's stand-offs, stopped above the RANSAC table, "
        "unreachable ones dropped, every other one judged on the full mesh by `GraspLabeller` (robust label, "
        f"store parameters). Stand-offs: *store* {', '.join(f'{1e3 * s:g}' for s in data.table.standoffs)} mm, "
        f"*fingertip* {1e3 * FINGERTIP_STANDOFF:g} mm (TCP short of the surface). Approaches: *normal* (the "
        "store's, along the estimated surface normal) and *vertical* (straight down). "
        f"{result['skipped']} scenes skipped (nothing segmented). No forest is involved. "
        "Command: `graspdb eval coverage`.",
        "",
        "## Scenes where some candidate holds (the ceiling of top-1 success)",
        "",
        common.markdown_table(["set", "objects", "scenes", *names], rows),
        "",
        f"Today's candidates (normal × store) hold somewhere in {common.fmt(every['today: normal × store']['any'])} "
        f"of the scenes; adding fingertip stand-offs gives {common.fmt(every['+ fingertip']['any'])}, adding "
        f"vertical approaches {common.fmt(every['+ vertical']['any'])}, all four sets "
        f"{common.fmt(every['all four']['any'])} (issue 8 asks for 0.9).",
        "",
        f"Objects with scenes where no candidate of any set holds (scenes): {missing}.",
        "",
        "## Why: the nominal execution's first failed step, all four sets",
        "",
        "Over every candidate of the scenes where none holds, per object, against the scenes where some do "
        "(`ok` is a nominal success that failed the robustness test).",
        "",
        common.markdown_table(["object (uncovered scenes)", *FAILURES], why),
        "",
        "## Fraction of candidates that hold (candidates per scene)",
        "",
        common.markdown_table(["set", *names[:4]], holding),
        "",
        "Figure: `coverage.png`.",
        "",
    ])


def plot(result: dict):
    plt = common.pyplot()
    summary = by_set(result["scenes"])
    fig, ax = plt.subplots(figsize=(7, 4))
    names = list(UNIONS)
    width = 0.8 / len(names)
    for k, name in enumerate(names):
        ax.bar(np.arange(len(summary)) + k * width, [s[name]["any"] for s in summary.values()], width, label=name)
    ax.set_xticks(np.arange(len(summary)) + 0.4 - width / 2, list(summary), fontsize=8)
    ax.axhline(0.9, color="k", ls=":", lw=1)
    ax.set_ylabel("scenes with a candidate that holds")
    ax.set_ylim(0, 1)
    ax.set_title("Candidate coverage on test objects (dotted: issue 8's 0.9)")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3, axis="y")
    return fig


def run(args: argparse.Namespace) -> int:
    poses, views = common.scene_counts(args)
    candidates = common.candidate_count(args)
    data = common.load_data(common.open_store(args.store))
    result = evaluate(data, seed=args.seed, poses=poses, views=views, candidates=candidates)
    paths = common.write_outputs(args.out, "coverage", render(result, data, args.seed, poses, views, candidates),
                                 {"coverage": plot(result)})
    doc = {"seed": args.seed, "poses": poses, "views": views, "candidates": candidates,
           "fingertip_standoff": FINGERTIP_STANDOFF, "skipped": result["skipped"],
           "summary": by_set(result["scenes"]),
           "scenes": [{"object_id": s["object_id"], "set": s["set"],
                       "holding": {f"{a} × {b}": int(j.label.sum()) for (a, b), j in s["cells"].items()},
                       "candidates": {f"{a} × {b}": int(len(j.label)) for (a, b), j in s["cells"].items()}}
                      for s in result["scenes"]]}
    return common.printed([*paths, common.write_json(args.out, "coverage", doc)])
