"""``graspdb eval coverage``: which candidate grasps would hold on unseen objects, by approach and stand-off.

No forest involved: on the scenes ``graspdb eval topgrasp`` renders, origins are sampled and
guarded-stopped as the service does, and every reachable candidate of four sets — approach
along the surface normal or straight down, the store's stand-offs or a fingertip stand-off — is
judged on the full mesh by the store's labeller under each contact model of ``PAD_MODELS``.
Reported per object set: the fraction of scenes where some candidate holds (the ceiling of
top-1 success) and the fraction of candidates that hold, per set and for their unions.

Writes ``docs/results/coverage.md``, ``coverage.json`` and ``coverage.png``. Why, and how its
random draws relate to topgrasp's: docs/methods/evaluations.md "eval coverage".
"""
from __future__ import annotations

import argparse
from dataclasses import replace
from typing import NamedTuple

import numpy as np
from tqdm import tqdm

from graspdb.defaults import DEFAULT_CANDIDATES
from graspdb.evals import _common as common
from graspdb.evals.topgrasp import (
    DEFAULT_POSES,
    DEFAULT_VIEWS,
    RenderedScene,
    judge_rng,
    rendered_scenes,
    scene_object_rng,
)
from models_store.build.labeller import FAILURES
from models_store.errors import InputError
from models_store.labels import LabelParams, pads_name
from models_store.sets import SETS
from workers.classify.candidates import sample_origins
from workers.classify.service import TemplateClassifier, assemble_classifier, normals_at
from workers.shared.execution import guarded_stop
from workers.shared.geometry import frames_from_normals, grasp_poses
from workers.shared.scene import check_cloud, segment_scene

PAD_MODELS = (0.0, 0.001, 0.002, 0.003)  # pad compliance, m: rigid, and a rubber pad layer's few millimetres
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
COMPLIANT_UNIONS = ("today: normal × store", "all four")  # reported per pad model


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("coverage", help="which candidate sets hold on test objects (approach × stand-off)",
                                   description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    common.add_arguments(parser)
    common.add_scene_arguments(parser, DEFAULT_POSES, DEFAULT_VIEWS)
    common.add_candidates_argument(parser, DEFAULT_CANDIDATES)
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
        :data:`models_store.build.labeller.FAILURES`; 0 = ok).
    """

    label: np.ndarray
    failure: np.ndarray


def cell_labels(model: TemplateClassifier, scene: RenderedScene, rng: np.random.Generator, candidates: int,
                seed: int) -> dict[tuple[str, str, float], Judged]:
    """The labeller's verdicts (:class:`Judged`) on the reachable candidates of each cell of one
    scene, keyed ``(approach, stand-offs, pad compliance)``.

    The origins are the service's (segmentation, stratified sample, normals); each cell gives
    ``origins × n_rolls × its stand-offs`` planned grasps, stopped above the RANSAC table as the
    service stops them; unreachable ones (the stop leaves the origin outside the pads) are no
    candidates. Each cell's candidates are judged with the store's pads and with each other
    model of ``PAD_MODELS``, under the same perturbations. InputError when nothing segments.
    """
    points, viewpoint = check_cloud(scene.view.points, scene.view.viewpoint)
    segmentation = segment_scene(points, viewpoint, seed)
    table = segmentation.table
    index = sample_origins(segmentation, points, candidates, model.origin_voxel, np.random.default_rng([seed, 1]))
    frames = {"normal": frames_from_normals(normals_at(points, index, viewpoint), up=table.normal),
              "vertical": vertical_frames(len(index), table.normal)}
    standoffs = {"store": model.standoffs, "fingertip": np.array([FINGERTIP_STANDOFF])}
    params = scene.labeller.params
    labellers = {c: scene.labeller if c == params.pad_compliance
                 else scene.labeller.with_params(replace(params, pad_compliance=c))
                 for c in pad_models(params.pad_compliance)}
    out = {}
    for approach, which in CELLS:
        planned = standoffs[which]
        poses = grasp_poses(points[index], frames[approach], planned, model.n_rolls).reshape(-1, 4, 4)
        stop = guarded_stop(poses, np.tile(planned, len(poses) // len(planned)), model.gripper, table.normal,
                            table.offset, model.table_clearance)
        reachable = stop.poses[stop.reachable]
        draws = int(rng.integers(2**31))
        for compliance, labeller in labellers.items():
            if len(reachable):
                _, label, nominal = labeller.label(reachable, np.random.default_rng(draws))
                out[(approach, which, compliance)] = Judged(label, nominal.failure)
            else:
                out[(approach, which, compliance)] = Judged(np.zeros(0, dtype=np.uint8), np.zeros(0, dtype=np.int8))
    return out


def evaluate(data: common.Data, *, seed: int, poses: int = DEFAULT_POSES, views: int = DEFAULT_VIEWS,
             candidates: int = DEFAULT_CANDIDATES, progress: bool = True) -> dict:
    """Every test object's scenes: ``{"scenes": [{"object_id", "set", "pose", "cells"}], "skipped", "objects",
    "pads"}`` (``pads``: the store's pad compliance)."""
    model = assemble_classifier(data.store, [], [])  # the store's parameters; no forest is consulted
    test = np.flatnonzero(data.table.object_split == "test")
    scenes, skipped = [], 0
    for i in tqdm(test, desc="eval coverage: test objects", unit="obj", disable=not progress):
        rng = scene_object_rng(seed, int(i))
        label_rng = judge_rng(seed, int(i))
        for scene in rendered_scenes(data.store, data.table, model.spec, int(i), rng, poses=poses, views=views):
            try:
                cells = cell_labels(model, scene, label_rng, candidates, int(rng.integers(2**31)))
            except InputError:
                skipped += 1
                continue
            scenes.append({"object_id": scene.object_id, "set": scene.object_set, "pose": scene.pose, "cells": cells})
    return {"scenes": scenes, "skipped": skipped, "objects": len(test),
            "pads": LabelParams.from_dict(data.store.manifest["labeller"]).pad_compliance}


def pad_models(pads: float) -> list[float]:
    """The pad compliances judged when the store's is ``pads``: :data:`PAD_MODELS` and the store's."""
    return sorted({pads, *PAD_MODELS})


def other_pad_models(pads: float) -> list[float]:
    """:func:`pad_models` but the store's ``pads``: the contact models reported beside it."""
    return [c for c in pad_models(pads) if c != pads]


def compliant_name(union: str, compliance: float) -> str:
    return f"{union}, {pads_name(compliance)}"


def cell_name(approach: str, standoffs: str, compliance: float, pads: float) -> str:
    """``"normal × store"`` with the store's pads (compliance ``pads``), ``"normal × store, rigid pads"``
    or ``"normal × store, 3 mm pads"`` with others."""
    name = f"{approach} × {standoffs}"
    return name if compliance == pads else compliant_name(name, compliance)


def summarise(scenes: list[dict], pads: float) -> dict:
    """Per cell and union with the store's pads (compliance ``pads``), and per
    :data:`COMPLIANT_UNIONS` union with each other pad model: scenes where some candidate holds,
    the fraction of candidates that hold, candidates per scene."""
    out = {"scenes": len(scenes), "objects": len({s["object_id"] for s in scenes})}
    if not scenes:
        return out
    groups = {**{cell_name(a, s, pads, pads): [(a, s, pads)] for a, s in CELLS},
              **{name: [(*cell, pads) for cell in cells] for name, cells in UNIONS.items()},
              **{compliant_name(name, c): [(*cell, c) for cell in UNIONS[name]]
                 for c in other_pad_models(pads) for name in COMPLIANT_UNIONS}}
    for name, cells in groups.items():
        labels = [np.concatenate([s["cells"][c].label for c in cells]) for s in scenes]
        out[name] = {"any": float(np.mean([lab.any() for lab in labels])),
                     "holding": float(np.concatenate(labels).mean()) if sum(map(len, labels)) else 0.0,
                     "candidates": float(np.mean([len(lab) for lab in labels]))}
    return out


def by_set(scenes: list[dict], pads: float) -> dict[str, dict]:
    out = {name: summarise([s for s in scenes if s["set"] == name], pads) for name in SETS}
    out = {k: v for k, v in out.items() if v["scenes"]}
    out["every test object"] = summarise(scenes, pads)
    return out


def covered(scene: dict, compliance: float) -> bool:
    """Whether some candidate of some cell of ``scene`` holds, with pads of ``compliance``."""
    return any(j.label.any() for (_, _, c), j in scene["cells"].items() if c == compliance)


def uncovered(scenes: list[dict], compliance: float) -> list[tuple[str, int, int, list[int]]]:
    """``(object id, scenes where no candidate of any cell holds, its scenes, their resting-pose
    ranks)`` of each object with such a scene, with pads of ``compliance``."""
    out: dict[str, list] = {}
    for s in scenes:
        tally = out.setdefault(s["object_id"], [0, 0, set()])
        if not covered(s, compliance):
            tally[0] += 1
            tally[2].add(s["pose"] + 1)
        tally[1] += 1
    return [(object_id, none, n, sorted(ranks)) for object_id, (none, n, ranks) in out.items() if none]


def listed(bare: list[tuple[str, int, int, list[int]]]) -> str:
    """``"bowl-0021 (2 of 4; resting pose 2)"`` for each :func:`uncovered` object, or ``"none"``."""
    return ", ".join(f"{o} ({none} of {n}; resting pose {', '.join(map(str, ranks))})"
                     for o, none, n, ranks in bare) or "none"


def failure_shares(scenes: list[dict], compliance: float) -> dict[str, float]:
    """Share of each first failed step (:data:`FAILURES`) over every candidate of ``scenes``, all
    four cells, with pads of ``compliance``."""
    failure = np.concatenate([j.failure for s in scenes for (_, _, c), j in s["cells"].items() if c == compliance])
    counts = np.bincount(failure, minlength=len(FAILURES)) if len(failure) else np.zeros(len(FAILURES))
    return dict(zip(FAILURES, counts / max(len(failure), 1)))


def render(result: dict, data: common.Data, seed: int, poses: int, views: int, candidates: int) -> str:
    pads = result["pads"]
    summary = by_set(result["scenes"], pads)
    bare_objects = uncovered(result["scenes"], pads)
    missing = listed(bare_objects)
    bare = [s for s in result["scenes"] if not covered(s, pads)]
    why = [[o, *(common.fmt(v) for v in failure_shares([s for s in bare if s["object_id"] == o], pads).values())]
           for o, *_ in bare_objects]
    why.append(["every covered scene", *(common.fmt(v) for v in failure_shares(
        [s for s in result["scenes"] if covered(s, pads)], pads).values())])
    names = [cell_name(a, s, pads, pads) for a, s in CELLS] + list(UNIONS)
    rows = [[set_name, s["objects"], s["scenes"], *(common.fmt(s[n]["any"]) for n in names)]
            for set_name, s in summary.items()]
    holding = [[set_name, *(f"{common.fmt(s[n]['holding'])} ({s[n]['candidates']:.0f})" for n in names[:4])]
               for set_name, s in summary.items()]
    every = summary["every test object"]
    others = other_pad_models(pads)
    compliant = [compliant_name(n, c) for c in others for n in COMPLIANT_UNIONS]
    compliant_rows = [[set_name, s["scenes"], *(common.fmt(s[n]["any"]) for n in (*COMPLIANT_UNIONS, *compliant))]
                      for set_name, s in summary.items()]
    still_bare = {c: listed(uncovered(result["scenes"], c)) for c in others}
    # the contrast that motivated compliant pads: what fails where rigid pads cover nothing
    contrast = 0.0 if pads else 0.002
    bare_contrast = [s for s in result["scenes"] if not covered(s, contrast)]
    contrast_why = [[f"{o}, {pads_name(c)}", *(common.fmt(v) for v in failure_shares(
        [s for s in bare_contrast if s["object_id"] == o], c).values())]
        for o, *_ in uncovered(result["scenes"], contrast) for c in (contrast, pads)]
    return "\n".join([
        "# Which candidates hold on unseen objects: approach × stand-off × pads (issue 8)",
        "",
        common.store_line(data.store),
        "",
        f"{result['objects']} test objects × {poses} resting poses × {views} new viewpoints (topgrasp's scenes); "
        f"{candidates} template origins per scene sampled as the service samples them; each origin × "
        f"{int(data.store.manifest['n_rolls'])} rolls × the cell's stand-offs, stopped above the RANSAC table, "
        "unreachable ones dropped, every other one judged on the full mesh by `GraspLabeller` (robust label, "
        f"store parameters: {pads_name(pads)}). Stand-offs: *store* "
        f"{', '.join(f'{1e3 * s:g}' for s in data.table.standoffs)} mm, "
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
        f"Objects with scenes where no candidate of any set holds (scenes; resting poses by rank, 1 the most "
        f"probable): {missing}.",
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
        "## Pad models: the labeller's contact model",
        "",
        f"The same candidates under the same perturbations, judged with {pads_name(pads)} (the store's, the first "
        f"two columns) and with {', '.join(pads_name(c) for c in others)} (`LabelParams.pad_compliance`). "
        "Rigid point contacts pinch a thin flared wall (a bowl's or a jug's rim) between opposite pad edges; "
        "compliant pads seat it where their contact patches face each other, and the closing line is the pads' "
        "normal (`models_store.build.labeller`, Step 2).",
        "",
        common.markdown_table(["set", "scenes", *(f"{n}, {pads_name(pads)} (store)" for n in COMPLIANT_UNIONS),
                               *compliant], compliant_rows),
        "",
        *(f"Objects with scenes where no candidate holds with {pads_name(c)}: {still_bare[c]}." for c in others),
        "",
        f"First failed step on the scenes no candidate covers with {pads_name(contrast)}, with those pads and with "
        f"{pads_name(pads)}:",
        "",
        common.markdown_table([f"object (scenes uncovered with {pads_name(contrast)}), pads", *FAILURES],
                              contrast_why),
        "",
        "Figure: `coverage.png`.",
        "",
    ])


def plot(result: dict):
    plt = common.pyplot()
    pads = result["pads"]
    summary = by_set(result["scenes"], pads)
    fig, ax = plt.subplots(figsize=(7, 4))
    names = [*UNIONS, *(compliant_name("all four", c) for c in other_pad_models(pads))]
    labels = [f"{n}, {pads_name(pads)}" if n in UNIONS else n for n in names]
    width = 0.8 / len(names)
    for k, (name, label) in enumerate(zip(names, labels)):
        ax.bar(np.arange(len(summary)) + k * width, [s[name]["any"] for s in summary.values()], width, label=label)
    ax.set_xticks(np.arange(len(summary)) + 0.4 - width / 2, list(summary), fontsize=8)
    ax.axhline(0.9, color="k", ls=":", lw=1)
    ax.set_ylabel("scenes with a candidate that holds")
    ax.set_ylim(0, 1)
    ax.set_title("Candidate coverage on test objects (dotted: issue 8's 0.9)")
    ax.legend(fontsize=6, loc="lower left")
    ax.grid(alpha=0.3, axis="y")
    return fig


def run(args: argparse.Namespace) -> int:
    poses, views = common.scene_counts(args)
    candidates = common.candidate_count(args)
    data = common.load_data(common.open_store(args.store))
    result = evaluate(data, seed=args.seed, poses=poses, views=views, candidates=candidates)
    pads = result["pads"]
    paths = common.write_outputs(args.out, "coverage", render(result, data, args.seed, poses, views, candidates),
                                 {"coverage": plot(result)})
    doc = {"seed": args.seed, "poses": poses, "views": views, "candidates": candidates,
           "fingertip_standoff": FINGERTIP_STANDOFF, "pads": pads, "pad_models": pad_models(pads),
           "skipped": result["skipped"],
           "summary": by_set(result["scenes"], pads),
           "scenes": [{"object_id": s["object_id"], "set": s["set"], "pose": s["pose"],
                       "holding": {cell_name(*key, pads): int(j.label.sum()) for key, j in s["cells"].items()},
                       "candidates": {cell_name(*key, pads): int(len(j.label)) for key, j in s["cells"].items()}}
                      for s in result["scenes"]]}
    return common.printed([*paths, common.write_json(args.out, "coverage", doc)])
