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
    (directory / "calibration.json").write_text(json.dumps({"rows": [
        {"name": "stand-off 8 mm", "ece_vote": 0.1, "ece_score": 0.06, "ece_floor": 0.05, "mean_score": 0.1,
         "success_rate": 0.15, "fitted_success_rate": 0.1},
        {"name": "both stand-offs", "ece_vote": 0.1, "ece_score": top1 / 10, "ece_floor": 0.04, "mean_score": 0.11,
         "success_rate": 0.15, "fitted_success_rate": 0.1}]}))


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
    assert "| test ECE, both stand-offs: vote / score | 0.100 / 0.050 | 0.100 / 0.075 |" in text
    # the pooled row only gets the numbers that bound its ECE from below
    assert "| both stand-offs: test success rate / mean score / ECE floor / map's success rate " \
           "| 0.150 / 0.110 / 0.040 / 0.100 |" in text
    assert "stand-off 8 mm: test success rate" not in text
    assert "Shape retrieval" not in text  # neither directory has that report
