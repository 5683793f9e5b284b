"""``graspdb eval profiles``: each profile's reported numbers side by side, a gap where a report is missing."""
from __future__ import annotations

import argparse
import json

from graspdb.evals import profiles


def write_reports(directory, mcc: list[float], top1: float) -> None:
    directory.mkdir()
    (directory / "store.json").write_text(json.dumps({
        "build_revision": 8, "pad_compliance": 0.002,
        "labels": [{"group": "set: small", "objects": 3, "grasps": 30, "positive_fraction": 0.5},
                   {"group": "total", "objects": 4, "grasps": 40, "positive_fraction": 0.25}],
        "splits": [{"set": "small", "split": "train", "objects": 3}, {"set": "small", "split": "test", "objects": 1}]}))
    (directory / "classify.json").write_text(json.dumps({"seeds": list(range(len(mcc))), "cells": {"small/0": {
        "forest": [{"mcc": m, "auc": 0.9} for m in mcc], "test_positives": 7}}}))
    (directory / "topgrasp.json").write_text(json.dumps({"summary": {"every test object": {
        "top1": top1, "any": 1.0, "random": 0.125, "scenes": 8}}}))


def test_profiles_puts_each_profiles_numbers_in_its_column(tmp_path):
    write_reports(tmp_path / "a", [0.2, 0.4], 0.5)
    write_reports(tmp_path / "b", [0.6], 0.75)
    (tmp_path / "b" / "store.json").unlink()  # b has no store report
    args = argparse.Namespace(results=[f"a={tmp_path / 'a'}", f"b={tmp_path / 'b'}"], out=str(tmp_path / "out"))
    assert profiles.run(args) == 0
    text = (tmp_path / "out" / "profiles.md").read_text()
    assert "| objects | 4 | — |" in text and "| train objects | 3 | — |" in text
    assert "| build revision | 8 | — |" in text and "| labels | 2 mm pads | — |" in text
    assert "| forest seeds averaged | 2 | 1 |" in text
    assert "| small s-off 0: forest MCC / AUC (test positives) | 0.300 / 0.900 (7) | 0.600 / 0.900 (7) |" in text
    assert "| top-grasp success, every test object: top-1 / any / random | 0.500 / 1.000 / 0.125 (8 scenes) " \
           "| 0.750 / 1.000 / 0.125 (8 scenes) |" in text
    assert "Shape retrieval" not in text  # neither directory has that report
