"""``graspdb eval profiles``: the [Bohg16] results of several store profiles side by side.

Reads what ``graspdb store report``, ``eval classify``, ``eval shape``, ``eval topgrasp`` and
``eval calibration`` wrote (their JSON) into one results directory per profile — by default
``docs/results`` (the served ``small`` store) and ``docs/results/full`` (the ``full`` profile,
``--out docs/results/full``) — and writes ``docs/results/profiles.md``: per profile the store's
size and positive fraction, the Fig. 6 forest MCC and AUC per set and stand-off, the Fig. 8
surface error of forest-retrieved shapes against random leaves, the top-grasp success and the
test-split ECE. Nothing is recomputed: each number is the one its own report printed, so the
table is only as current as those reports (their dates and commands are in each file).
A directory lacking a report leaves its column empty (—).
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from graspdb.settings import REPO_ROOT
from models_store.labels import pads_name

SETS = ["bottles", "small", "medium", "large", "all"]
DEFAULT_RESULTS = [f"small={REPO_ROOT / 'docs' / 'results'}", f"full={REPO_ROOT / 'docs' / 'results' / 'full'}"]


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("profiles", help="[Bohg16] results of several store profiles side by side",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--results", nargs="+", default=DEFAULT_RESULTS, metavar="NAME=DIR",
                   help="a profile's name and the directory its reports were written to (small and full)")
    p.add_argument("--out", default=str(REPO_ROOT / "docs" / "results"), help="output directory (docs/results)")
    p.set_defaults(func=run)


def load(directory: Path) -> dict[str, dict]:
    """The reports' JSON documents found in ``directory``, by report name."""
    names = ("store", "classify", "shape", "topgrasp", "calibration")
    return {n: json.loads((directory / f"{n}.json").read_text()) for n in names if (directory / f"{n}.json").exists()}


def _fmt(value, digits: int = 3) -> str:
    return "—" if value is None else f"{value:.{digits}f}"


def store_rows(doc: dict) -> dict[str, str]:
    total = next((g for g in doc.get("labels", []) if g["group"] == "total"), None)
    if total is None:
        return {}
    pads = doc.get("pad_compliance", 0.0)
    rows = {"build revision": str(doc.get("build_revision", "—")),
            "labels": pads_name(pads),
            "objects": str(total["objects"]), "grasps": str(total["grasps"]),
            "positive fraction": _fmt(total["positive_fraction"])}
    for split in ("train", "test"):
        objects = sum(s["objects"] for s in doc.get("splits", []) if s["split"] == split)
        rows[f"{split} objects"] = str(objects)
    return rows


def _mean(values: list[float]) -> float | None:
    finite = [v for v in values if v is not None and v == v]
    return sum(finite) / len(finite) if finite else None


def classify_rows(doc: dict) -> dict[str, str]:
    rows = {"forest seeds averaged": str(len(doc.get("seeds", [])))}
    for key, cell in doc.get("cells", {}).items():
        name, standoff = key.split("/")
        label = f"{name} s-off {standoff}"
        mcc, auc = _mean([s["mcc"] for s in cell["forest"]]), _mean([s["auc"] for s in cell["forest"]])
        rows[f"{label}: forest MCC / AUC (test positives)"] = f"{_fmt(mcc)} / {_fmt(auc)} ({cell['test_positives']})"
    return rows


def shape_rows(doc: dict) -> dict[str, str]:
    rows = {}
    for name in SETS:
        entry = doc.get("sets", {}).get(name)
        if entry is None:
            continue
        forest, random = entry["forest"]["all"]["overall"][0], entry["random leafs"]["all"]["overall"][0]
        rows[f"surface error ≤ 30 cm, cm, {name}: forest / random leaves"] = f"{100 * forest:.2f} / {100 * random:.2f}"
    return rows


def topgrasp_rows(doc: dict) -> dict[str, str]:
    rows = {}
    for name, s in doc.get("summary", {}).items():
        rows[f"top-grasp success, {name}: top-1 / any / random"] = (
            f"{_fmt(s['top1'])} / {_fmt(s['any'])} / {_fmt(s['random'])} ({s['scenes']} scenes)")
    return rows


def calibration_rows(doc: dict) -> dict[str, str]:
    rows = {f"test ECE, {r['name']}: vote / score": f"{_fmt(r['ece_vote'])} / {_fmt(r['ece_score'])}"
            for r in doc.get("rows", [])}
    for r in doc.get("rows", [])[-1:]:  # the pooled row: what bounds the ECE from below
        rows[f"{r['name']}: test success rate / mean score / ECE floor / map's success rate"] = (
            f"{_fmt(r['success_rate'])} / {_fmt(r['mean_score'])} / {_fmt(r['ece_floor'])} / "
            f"{_fmt(r['fitted_success_rate'])}")
    return rows


SECTIONS = [("Store", "store", store_rows), ("Classification, Fig. 6 (test split, mean over the forest seeds)", "classify",
                                              classify_rows),
            ("Shape retrieval, Fig. 8 (all retrieved)", "shape", shape_rows),
            ("Top grasp on unseen objects", "topgrasp", topgrasp_rows), ("Calibration", "calibration", calibration_rows)]


def render(reports: dict[str, dict[str, dict]]) -> str:
    """The markdown table: one column per profile, one section per report."""
    names = list(reports)
    out = ["# Store profiles side by side ([Bohg16] results)", "",
           "`graspdb eval profiles`: each number is copied from the report named in its section "
           f"(in {', '.join(f'`{n}`' for n in names)}'s results directory); rerun those to update it.", ""]
    for title, report, rows_of in SECTIONS:
        rows = {n: rows_of(reports[n][report]) if report in reports[n] else {} for n in names}
        keys = list(dict.fromkeys(k for n in names for k in rows[n]))
        if not keys:
            continue
        out += [f"## {title}", "", "| | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
        out += [f"| {k} | " + " | ".join(rows[n].get(k, "—") for n in names) + " |" for k in keys]
        out.append("")
    return "\n".join(out)


def run(args: argparse.Namespace) -> int:
    reports = {}
    for item in args.results:
        name, _, directory = item.partition("=")
        reports[name] = load(Path(directory))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    text = render(reports)
    (out / "profiles.md").write_text(text)
    print(text)
    return 0
