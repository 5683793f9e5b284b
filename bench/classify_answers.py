"""Same answers on the evaluation scenes? The top grasps of `graspdb eval topgrasp`'s scenes, before and after a change.

``record OUT.json`` runs ``graspdb eval topgrasp``'s evaluation (its scenes, seeds, train-split
forests and labeller; the small store) and keeps every scene's ten best grasps and its top-1
label; run it on the code before and after a change (e.g. from a copy of the parent commit with
``PYTHONPATH`` set). ``compare BEFORE.json AFTER.json`` writes
``docs/results/bench_classify_answers.json``: top-1 success of both, the scenes whose top grasp
is the same (within 2 mm and 5°), the top-10 overlap and McNemar's exact test on the top-1
outcomes; ``bench/classify.py`` reports it.

Usage: ``python bench/classify_answers.py record OUT.json [--store DIR]`` /
``python bench/classify_answers.py compare BEFORE.json AFTER.json``
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from _report import OUT  # bench/ is on sys.path when a script runs

#: Two top grasps are the same when their hand poses are this close (metres, degrees).
SAME_M, SAME_DEG = 0.002, 5.0


def record(out: Path, store: Path) -> None:
    """Run the topgrasp evaluation, keeping each scene's ten best poses and its top-1 label."""
    from graspdb.evals import _common as common
    from graspdb.evals import topgrasp

    kept, served = [], topgrasp.score_scene

    def score_scene(model, obs, **kw):
        scored = served(model, obs, **kw)
        order = scored.ranked()
        kept.append({"poses": scored.poses[order[:10]].tolist(), "p": scored.probability[order[:10]].tolist()})
        return scored

    topgrasp.score_scene = score_scene
    t0 = time.time()
    result = topgrasp.evaluate(common.load_data(common.open_store(store)), seed=0, progress=False)
    for rec, scene in zip(kept, result["scenes"]):
        rec.update(object_id=scene.object_id, top1=int(scene.label[0]), top5=float(scene.label[:5].mean()))
    out.write_text(json.dumps({"scenes": kept, "skipped": result["skipped"], "seconds": time.time() - t0}))


def pose_gap(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Distance (m) and rotation angle (degrees) between two ``(4, 4)`` poses."""
    cos = (np.trace(a[:3, :3].T @ b[:3, :3]) - 1) / 2
    return float(np.linalg.norm(a[:3, 3] - b[:3, 3])), float(np.degrees(np.arccos(np.clip(cos, -1, 1))))


def compare(before: dict, after: dict) -> dict:
    """Top-1 success, same-top-grasp count, top-10 overlap and McNemar's test of two records of the same scenes."""
    from scipy.stats import binomtest

    a, b = before["scenes"], after["scenes"]
    assert [s["object_id"] for s in a] == [s["object_id"] for s in b], "not the same scenes"
    gaps = np.array([pose_gap(np.asarray(x["poses"][0]), np.asarray(y["poses"][0])) for x, y in zip(a, b)])
    same = (gaps[:, 0] < SAME_M) & (gaps[:, 1] < SAME_DEG)
    overlap = [sum(any(pose_gap(np.asarray(p), np.asarray(q))[0] < 1e-3 for q in x["poses"][:10]) for p in y["poses"][:10])
               for x, y in zip(a, b)]
    gained = sum(1 for x, y in zip(a, b) if y["top1"] > x["top1"])
    lost = sum(1 for x, y in zip(a, b) if y["top1"] < x["top1"])
    return {"scenes": len(a), "top1_before": float(np.mean([s["top1"] for s in a])),
            "top1_after": float(np.mean([s["top1"] for s in b])),
            "top5_before": float(np.mean([s["top5"] for s in a])), "top5_after": float(np.mean([s["top5"] for s in b])),
            "same_top_grasp": int(same.sum()), "same_top_grasp_median_gap_mm": 1e3 * float(np.median(gaps[same, 0])),
            "top10_overlap_mean": float(np.mean(overlap)), "top1_gained": gained, "top1_lost": lost,
            "mcnemar_p": float(binomtest(gained, gained + lost, 0.5).pvalue) if gained + lost else 1.0}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    rec = sub.add_parser("record")
    rec.add_argument("out", type=Path)
    rec.add_argument("--store", type=Path, default=Path(__file__).resolve().parents[1] / "models_store/data/small")
    cmp = sub.add_parser("compare")
    cmp.add_argument("before", type=Path)
    cmp.add_argument("after", type=Path)
    args = ap.parse_args()
    if args.command == "record":
        record(args.out, args.store)
        return
    result = compare(json.loads(args.before.read_text()), json.loads(args.after.read_text()))
    (OUT / "bench_classify_answers.json").write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
