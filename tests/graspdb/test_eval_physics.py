"""``graspdb eval physics``: store labels against the MuJoCo trial, on the tiny store."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from graspdb.cli import main
from graspdb.evals import physics as ev
from models_store.build.physics import (
    FAST_DECOMPOSITION,
    OUTCOMES,
    PARTS_RECORD,
    GraspTrial,
    TrialParams,
    cached_parts,
    decompose,
)
from models_store.labels import LabelParams
from models_store.store import Store


@pytest.fixture(scope="module")
def store(tiny_store):
    return Store.open(tiny_store)


def test_agreement_counts_held_positives_and_dropped_negatives():
    rows = [{"label": 1, "outcome": "held"}, {"label": 1, "outcome": "slipped"}, {"label": 1, "outcome": "held"},
            {"label": 0, "outcome": "collision"}, {"label": 0, "outcome": "held"}]
    a = ev.agreement(rows)
    assert a["positive_agreement"] == pytest.approx(2 / 3) and a["negative_agreement"] == 0.5
    assert a["matrix"]["1"] == {"held": 2, "collision": 0, "no_contact": 0, "slipped": 1}
    assert [r["outcome"] for r in ev.disagreements(rows)] == ["slipped", "held"]


def test_samples_are_executable_store_grasps_half_of_each_label(store):
    samples = ev.sample_grasps(store, 10, np.random.default_rng(0))
    assert set(samples) == {"bottles", "small", "medium", "large"}
    for name, group in samples.items():
        assert len(group) == 10 and sum(s.label for s in group) == 5
        for s in group:
            assert store.object(s.object_id)["set"] == name
            assert store.object_array(s.object_id, "grasp_label")[s.index] == s.label
            assert np.isfinite(store.object_array(s.object_id, "grasp_depth")[s.index])


def test_the_judge_places_the_grasp_in_its_views_resting_pose(store):
    params = TrialParams.of(LabelParams.from_dict(store.manifest["labeller"]))
    judge = ev.Judge(store, params, FAST_DECOMPOSITION)
    s = next(s for s in ev.sample_grasps(store, 4, np.random.default_rng(1))["small"] if s.label == 1)
    rest = judge.rest_pose(s.object_id, s.index[0])
    view = int(store.object_array(s.object_id, "template_view")[s.index[0]])
    assert np.array_equal(rest, store.object_array(s.object_id, "view_pose")[view])
    mesh = store.load_mesh(s.object_id)
    mesh.apply_transform(rest)
    assert mesh.bounds[0, 2] == pytest.approx(0.0, abs=1e-6)  # resting on the table plane
    assert judge(s) == judge(s)


def test_eval_physics_quick_writes_the_report_and_its_numbers(tiny_store, tmp_path, capsys):
    assert main(["eval", "physics", "--quick", "--store", str(tiny_store), "--out", str(tmp_path)]) == 0
    doc = json.loads((tmp_path / "physics.json").read_text())
    assert (tmp_path / "physics.png").stat().st_size > 0
    trials = doc["trials"]
    assert len(trials) == 4 * ev.QUICK_PER_SET and {t["outcome"] for t in trials} <= set(OUTCOMES)
    every = doc["summary"]["every set"]
    positives = [t for t in trials if t["label"] == 1]
    assert every["positives"] == len(positives) == 2 * ev.QUICK_PER_SET
    assert every["positive_agreement"] == pytest.approx(np.mean([t["outcome"] == "held" for t in positives]))
    assert all(t["wall_time"] < 2.0 for t in trials)
    assert set(doc["sensitivity"]) == set(ev.VARIANTS)
    markdown = (tmp_path / "physics.md").read_text()
    assert "## Agreement per set" in markdown and "| every set | 12 |" in markdown


def test_store_grasps_json_gives_each_grasp_its_rest_pose_and_depth_to_rejudge_it(store, capsys):
    object_id = next(o for o in store.object_ids if store.object(o)["category"] == "box")
    assert main(["store", "grasps", object_id, "--store", str(store.path), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["frame"] == "object"
    depth = store.object_array(object_id, "grasp_depth").ravel()
    assert [g["depth"] is None for g in doc["grasps"]] == (~np.isfinite(depth)).tolist()
    positive = next(g for g in doc["grasps"] if g["label"] == 1)
    rest, matrix = np.array(positive["rest_pose"]), np.array(positive["matrix"])
    mesh = store.load_mesh(object_id)
    mesh.apply_transform(rest)
    assert mesh.bounds[0, 2] == pytest.approx(0.0, abs=1e-5)  # T_table_object: resting on z = 0
    assert (rest @ matrix)[2, 3] > 0.0  # the TCP above the table in the table frame
    params = TrialParams.of(LabelParams.from_dict(store.manifest["labeller"]))
    judge = ev.Judge(store, params, FAST_DECOMPOSITION)
    trial = GraspTrial(store.load_mesh(object_id), judge.parts(object_id), rest, judge.gripper, params)
    assert trial(matrix, positive["depth"]).outcome == "held"


def test_a_served_grasp_in_the_table_frame_is_judged_as_its_store_twin(store):
    judge = ev.scene_judge(store, quick=True)
    s = next(s for s in ev.sample_grasps(store, 4, np.random.default_rng(2))["medium"] if s.label == 1)
    rest = judge.rest_pose(s.object_id, s.index[0])
    matrix = np.asarray(store.object_array(s.object_id, "grasp_matrix")[s.index], dtype=np.float64)
    depth = float(store.object_array(s.object_id, "grasp_depth")[s.index])
    assert judge.scene(s.object_id, rest, rest @ matrix, depth).outcome == judge(s).outcome


def test_first_grasp_lines_put_the_physics_success_beside_the_labellers():
    from graspdb.evals.topgrasp import SceneResult

    def scene(object_set: str, label: int, outcome: str) -> SceneResult:
        one = np.ones(1)
        return SceneResult("x", object_set, one, one, np.array([label], dtype=np.uint8), one, label, outcome)

    lines = ev.first_grasp_lines([scene("small", 1, "held"), scene("small", 1, "slipped"), scene("large", 0, "held")],
                                 ("small", "large"))
    table = "\n".join(lines)
    assert "| small | 2 | 1.000 | 0.500 | 1 | 1 | 0 |" in table
    assert "| every test object | 3 | 0.667 | 0.667 | 1 | 1 | 1 |" in table


def test_the_first_grasp_table_reads_the_planner_and_the_prototype_results_alike():
    from graspdb.evals.fusion import Returned
    from graspdb.evals.prototypes import Trial

    held, slipped = OUTCOMES[0], OUTCOMES[3]
    planned = [Returned("a", "novel", "collaborative", np.array([0.9, 0.2]), np.array([0.5, 0.1]),
                        np.array([0.8, 0.0]), "small", held),
               Returned("b", "novel", "collaborative", np.array([0.7]), np.array([0.4]), np.array([0.3]), "small",
                        slipped)]
    fitted = [Trial("a", "small", {"prototype": 1.0}, {"prototype": "p"}, physics_top1=slipped),
              Trial("b", "small", {"prototype": 0.0}, {"prototype": "q"}, physics_top1=held)]
    for results, both, labeller_only, physics_only in ((planned, 1, 0, 0), (fitted, 0, 1, 1)):
        row = next(line for block in ev.first_grasp_lines(results, ["small"]) for line in block.splitlines()
                   if line.startswith("| small"))
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert cells[1] == "2" and cells[4:7] == [str(both), str(labeller_only), str(physics_only)]


def test_the_report_gathers_the_served_first_grasps_the_judged_evaluations_wrote_for_both_stores(tmp_path):
    assert "--judge physics" in ev.served_lines(tmp_path, "small")[2]  # nothing written yet: how to make it
    (tmp_path / "topgrasp_physics.json").write_text(json.dumps(
        {"scenes": [{"top1": 1, "physics_top1": "held"}, {"top1": 0, "physics_top1": "held"},
                    {"top1": 1, "physics_top1": "slipped"}, {"top1": 0, "physics_top1": "collision"}]}))
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "topgrasp_physics.json").write_text(json.dumps(
        {"scenes": [{"top1": 1, "physics_top1": "held"}, {"top1": 1, "physics_top1": "slipped"}]}))
    rows = [line for block in ev.served_lines(tmp_path, "small") for line in block.splitlines()
            if "| template classifier" in line]
    assert rows[0].startswith("| small |") and rows[0].endswith("| 4 | 0.500 | 0.500 |")
    assert rows[1].startswith("| full |") and rows[1].endswith("| 2 | 1.000 | 0.500 |")


def test_parts_prefetched_in_two_processes_are_the_ones_decomposed_here(tiny_store, tmp_path):
    copy = Store.open(shutil.copytree(tiny_store, tmp_path / "store", ignore=shutil.ignore_patterns("physics")))
    ids = copy.object_ids[:2]
    judge = ev.Judge(copy, TrialParams(), FAST_DECOMPOSITION)
    judge.prefetch([*ids, ids[0]], progress=False, n_jobs=2)
    for object_id in ids:
        directory = copy.path / "physics" / object_id
        stamp = (directory / PARTS_RECORD).stat().st_mtime_ns
        here = decompose(copy.load_mesh(object_id), FAST_DECOMPOSITION)
        assert np.array_equal(judge.parts(object_id).vertices, here.vertices)
        assert np.array_equal(cached_parts(copy.load_mesh(object_id), directory, FAST_DECOMPOSITION).vertices,
                              here.vertices)
        assert (directory / PARTS_RECORD).stat().st_mtime_ns == stamp  # read back, not decomposed again
