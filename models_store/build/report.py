"""Store report: label statistics per set and category, and a picture of positive grasps.

``graspdb store report`` writes ``docs/results/store.md``, ``store.json`` and
``docs/results/store_grasps.png``; ``--compare OLD.json`` (an earlier report's ``store.json``)
adds before/after columns to the set and outcome tables.
"""
from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from models_store.build.labeller import FAILURES
from models_store.labels import (
    LabelParams,
    pads_name,  # noqa: E402
)
from models_store.store import Store  # noqa: E402


def label_table(store: Store) -> list[dict]:
    """Rows ``{group, objects, templates, grasps, positive, positive_fraction[, by stand-off]}``.

    Groups: every set, every category, and ``total``.
    """
    groups: dict[str, dict] = defaultdict(lambda: {"objects": 0, "templates": 0, "grasps": 0, "positive": 0, "pos_s": None})
    for oid in store.object_ids:
        rec = store.object(oid)
        label = np.asarray(store.object_array(oid, "grasp_label"))
        per_standoff = label.reshape(-1, label.shape[-1]).sum(axis=0)
        for key in (f"set: {rec['set']}", f"category: {rec['category']}", "total"):
            g = groups[key]
            g["objects"] += 1
            g["templates"] += label.shape[0] * label.shape[1]
            g["grasps"] += label.size
            g["positive"] += int(label.sum())
            g["pos_s"] = per_standoff if g["pos_s"] is None else g["pos_s"] + per_standoff
    rows = []
    for key in sorted(groups, key=lambda k: (k == "total", not k.startswith("set"), k)):
        g = groups[key]
        per_s = g["grasps"] / len(g["pos_s"])
        rows.append({"group": key, "objects": g["objects"], "templates": g["templates"], "grasps": g["grasps"],
                     "positive": g["positive"], "positive_fraction": g["positive"] / max(g["grasps"], 1),
                     "positive_fraction_by_standoff": [float(p / per_s) for p in g["pos_s"]]})
    return rows


def split_table(store: Store) -> list[dict]:
    """Positive grasps per stand-off of every set × split: ``{set, split, objects, positive_by_standoff}``."""
    groups: dict[tuple[str, str], dict] = {}
    for oid in store.object_ids:
        rec = store.object(oid)
        label = np.asarray(store.object_array(oid, "grasp_label"))
        per_standoff = label.reshape(-1, label.shape[-1]).sum(axis=0)
        g = groups.setdefault((rec["set"], rec["split"]), {"objects": 0, "positive": np.zeros_like(per_standoff)})
        g["objects"] += 1
        g["positive"] = g["positive"] + per_standoff
    return [{"set": k[0], "split": k[1], "objects": g["objects"], "positive_by_standoff": [int(x) for x in g["positive"]]}
            for k, g in sorted(groups.items())]


def failure_table(store: Store) -> dict[str, float]:
    """Fraction of grasps by nominal failure reason (``ok``, ``collision``, …) over the store."""

    counts = np.zeros(len(FAILURES))
    for oid in store.object_ids:
        counts += np.bincount(np.asarray(store.object_array(oid, "grasp_failure")).ravel(), minlength=len(FAILURES))
    return {name: float(c / counts.sum()) for name, c in zip(FAILURES, counts)}


def draw_grasps(ax, mesh, matrices: np.ndarray, gripper: dict) -> None:
    """Draw a mesh and parallel-jaw glyphs (fingers and palm bar) for hand poses ``(k, 4, 4)``."""
    v = mesh.vertices
    ax.plot_trisurf(v[:, 0], v[:, 1], v[:, 2], triangles=mesh.faces, color=(0.75, 0.78, 0.85, 0.35), linewidth=0)
    a, L = gripper["max_aperture"] / 2, gripper["finger_length"] / 2
    # glyph in the hand frame: two fingers along z at x = ±a, joined by the palm at z = −L, and the approach stem
    glyph = np.array([[-a, 0, L], [-a, 0, -L], [a, 0, -L], [a, 0, L], [np.nan] * 3, [0, 0, -L], [0, 0, -L - 0.03]])
    for T in matrices:
        p = glyph @ T[:3, :3].T + T[:3, 3]
        ax.plot(p[:, 0], p[:, 1], p[:, 2], color="tab:green", linewidth=0.8)
    lo, hi = v.min(axis=0) - 0.04, v.max(axis=0) + 0.04
    span = (hi - lo).max() / 2
    mid = (hi + lo) / 2
    ax.set_xlim(mid[0] - span, mid[0] + span)
    ax.set_ylim(mid[1] - span, mid[1] + span)
    ax.set_zlim(mid[2] - span, mid[2] + span)
    ax.set_axis_off()


def grasp_figure(store: Store, n_objects: int = 6, n_grasps: int = 12, seed: int = 0):
    """Figure of a few objects (different categories) with some of their positive grasps."""
    rng = np.random.default_rng(seed)
    seen, chosen = set(), []
    for oid in store.object_ids:
        cat = store.object(oid)["category"]
        if cat not in seen and store.object(oid)["positive_grasps"] > 0:
            seen.add(cat)
            chosen.append(oid)
        if len(chosen) == n_objects:
            break
    cols = 3
    fig = plt.figure(figsize=(4 * cols, 4 * ((len(chosen) + cols - 1) // cols)))
    for k, oid in enumerate(chosen):
        ax = fig.add_subplot((len(chosen) + cols - 1) // cols, cols, k + 1, projection="3d")
        matrix = np.asarray(store.object_array(oid, "grasp_matrix")).reshape(-1, 4, 4)
        label = np.asarray(store.object_array(oid, "grasp_label")).reshape(-1)
        pos = np.flatnonzero(label)
        pick = rng.choice(pos, size=min(n_grasps, len(pos)), replace=False)
        draw_grasps(ax, store.load_mesh(oid), matrix[pick], store.manifest["gripper"])
        rec = store.object(oid)
        ax.set_title(f"{oid} ({rec['set']})\n{rec['positive_grasps']}/{rec['grasps']} positive", fontsize=9)
    fig.tight_layout()
    return fig


def write_report(store: Store, out_dir: Path, compare: Path | None = None) -> Path:
    """Write ``store.md``, ``store.json`` and ``store_grasps.png`` into ``out_dir``; returns the markdown path.

    ``compare``: an earlier report's ``store.json``, shown as *before* beside each set's positive
    fraction and each outcome.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = label_table(store)
    failures = failure_table(store)
    splits = split_table(store)
    before = json.loads(Path(compare).read_text()) if compare is not None else None
    old_rows = {r["group"]: r for r in before["labels"]} if before else {}
    old_failures = before["outcomes"] if before else {}
    s = store.summary()
    pads = LabelParams.from_dict(s["labeller"]).pad_compliance  # a store older than the field: rigid
    standoffs = ", ".join(f"{x * 1000:.0f} mm" for x in s["standoffs"])
    lines = [
        f"# Store `{s['profile']}`: label statistics",
        "",
        f"Made by `graspdb store report` from a store built with `graspdb store build --profile {s['profile']}` "
        f"(seed {s['seed']}): {s['objects']} objects, {s['views']} rendered views, {s['templates']} templates "
        f"(base templates × {s['n_rolls']} rolls), {s['grasps']} grasps (× stand-offs {standoffs}). "
        "Labels come from the analytic labeller on the full mesh resting on the table "
        f"(μ = {s['labeller']['friction']}, density {s['labeller']['density']} kg/m³, "
        f"{s['labeller']['n_perturbations']} pose perturbations of σ = {s['labeller']['sigma_translation'] * 1000:.0f} mm, "
        f"{s['labeller']['sigma_rotation_deg']}°; {pads_name(pads)}; "
        f"label = robust success probability ≥ {s['labeller']['success_threshold']}).",
        "",
        f"Grasps are executed as the guarded approach stops them {s['table_clearance'] * 1000:.0f} mm above the table "
        "(`workers/shared/execution.py`).",
        "",
    ]
    if before:
        lines += [f"*Before*: {before['note']}.", ""]
    lines += ["| group | objects | templates | grasps | positive | positive fraction | by stand-off |"
              + (" before |" if before else ""),
              "|---|---|---|---|---|---|---|" + ("---|" if before else "")]
    for r in rows:
        by_s = " / ".join(f"{p:.3f}" for p in r["positive_fraction_by_standoff"])
        old = old_rows.get(r["group"])
        was = (f" {old['positive_fraction']:.3f} |" if old else " — |") if before else ""
        lines.append(f"| {r['group']} | {r['objects']} | {r['templates']} | {r['grasps']} | {r['positive']} | "
                     f"{r['positive_fraction']:.3f} | {by_s} |{was}")
    lines += ["", "Positive grasps per stand-off in each set and split (the evaluations' test rows):", "",
              "| set | split | objects | positive grasps by stand-off |", "|---|---|---|---|"]
    lines += [f"| {r['set']} | {r['split']} | {r['objects']} | {' / '.join(map(str, r['positive_by_standoff']))} |"
              for r in splits]
    lines += ["", "Nominal outcome of all grasps (first failing test of the unperturbed grasp; `unreachable`: "
              "the guarded stop leaves the template origin outside the finger pads, not executed):", "",
              "| outcome | fraction |" + (" before |" if before else ""), "|---|---|" + ("---|" if before else "")]
    lines += [f"| {k} | {v:.3f} |" + ((f" {old_failures[k]:.3f} |" if k in old_failures else " — |") if before else "")
              for k, v in failures.items()]
    lines += ["", "[Bohg16]'s database is similarly biased towards failures (its Fig. 6 caption calls it "
              "\"extremely biased\"), which is why MCC is reported beside accuracy.", "",
              "![positive grasps](store_grasps.png)", "",
              "Green glyphs: positive grasps (fingers open at full aperture, palm bar, approach stem) "
              "drawn on the object mesh in its object frame."]
    fig = grasp_figure(store)
    fig.savefig(out_dir / "store_grasps.png", dpi=110)
    plt.close(fig)
    md = out_dir / "store.md"
    md.write_text("\n".join(lines) + "\n")
    doc = {"note": f"store.md of build revision {store.manifest['build_revision']} ({pads_name(pads)})",
           "build_revision": store.manifest["build_revision"], "pad_compliance": pads,
           "labels": rows, "splits": splits, "outcomes": failures}
    (out_dir / "store.json").write_text(json.dumps(doc, indent=1) + "\n")
    return md
