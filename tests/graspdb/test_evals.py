"""The [Bohg16] evaluations' core functions: metrics, grid, classify, shape retrieval, top grasp."""
from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from graspdb.evals import _common as common
from graspdb.evals import calibration, classify, coverage, grid, shape, topgrasp
from models_store.build.forests import fit_forest
from models_store.build.labeller import FAILURES
from models_store.build.pipeline import PAD_COMPLIANCE
from models_store.labels import LabelParams
from models_store.store import Store
from workers.classify.calibration import expected_calibration_error
from workers.classify.forest import positive_probability
from workers.classify.leaf_index import build_leaf_index
from workers.classify.service import score_scene
from workers.shared.geometry import frames_from_normals, grasp_poses
from workers.shared.observation import SceneObservation


@pytest.fixture(scope="module")
def data(tiny_store) -> common.Data:
    return common.load_data(Store.open(tiny_store))


def separable(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Labels by feature 0's sign, with a margin; 7 noise features."""
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n, 8))
    X[:, 0] += np.sign(X[:, 0]) * 0.5
    return X, (X[:, 0] > 0).astype(np.uint8)


# -- metrics ----------------------------------------------------------------------------

def test_mcc_of_a_known_confusion_matrix():
    y = np.array([1, 1, 1, 0, 0, 0, 0, 0])
    predicted = np.array([1, 1, 0, 1, 0, 0, 0, 0])  # tp 2, fn 1, fp 1, tn 4
    assert common.mcc(y, predicted) == pytest.approx((2 * 4 - 1 * 1) / np.sqrt(3 * 3 * 5 * 5))


def test_mcc_is_zero_for_no_predicted_positive_and_undefined_without_positives():
    assert common.mcc(np.array([1, 0, 0]), np.zeros(3)) == 0.0
    assert np.isnan(common.mcc(np.zeros(4), np.array([1, 0, 0, 0])))
    scores = common.binary_scores(np.zeros(4), np.array([0.9, 0.1, 0.2, 0.3]))
    assert scores["acc"] == 0.75 and np.isnan(scores["auc"]) and scores["positive_fraction"] == 0.0


# -- grid -------------------------------------------------------------------------------

def test_first_trees_of_a_forest_equal_a_forest_fitted_with_that_many_trees():
    X, y = separable(300, 0)
    big = fit_forest(X, y, random_state=4, n_estimators=6, min_samples_leaf=3)
    small = fit_forest(X, y, random_state=4, n_estimators=3, min_samples_leaf=3)
    Xq = np.random.default_rng(1).normal(size=(100, 8))
    np.testing.assert_array_equal(positive_probability(grid.first_trees(big, 3), Xq),
                                  positive_probability(small, Xq))


def test_grid_search_finds_a_perfect_setting_on_separable_features():
    X, y = separable(400, 0)
    Xv, yv = separable(200, 1)
    entries = grid.search_cell(X, y, Xv, yv, grid.QUICK_GRID, seed=0)
    assert len(entries) == 8
    assert min(entries, key=grid.rank_key)["mcc"] == 1.0


def test_grid_median_ignores_cells_without_a_defined_mcc():
    def entry(k, leaf, features, mcc):
        return {"n_estimators": k, "min_samples_leaf": leaf, "max_features": features, "mcc": mcc, "auc": 0.5}

    g = {"n_estimators": (2, 4), "min_samples_leaf": (2, 5), "max_features": (10, 60)}
    cells = {("a", 0): [entry(2, 2, 10, 0.1), entry(4, 5, 60, 0.8)],
             ("b", 0): [entry(2, 2, 10, 0.2), entry(4, 5, 60, 0.6)],
             ("c", 0): [entry(2, 2, 10, float("nan")), entry(4, 5, 60, float("nan"))]}
    summary = grid.summarise(cells, g)
    assert summary["median_of_best"] == {"n_estimators": 4, "min_samples_leaf": 5, "max_features": 60}
    assert summary["mean_mcc"][0]["mean_mcc"] == pytest.approx(0.7)


def test_grid_on_the_tiny_store_scores_every_cell(data):
    result = grid.evaluate(data, seed=0, grid=grid.QUICK_GRID, sets=("bottles", "all"), progress=False)
    assert set(result["cells"]) == {("bottles", 0), ("bottles", 1), ("all", 0), ("all", 1)}
    n_val = len(data.rows("bottles", "validation"))
    assert all(e["n"] == n_val for e in result["cells"][("bottles", 0)])
    # the forest ranks unseen objects' grasps above chance: clearly on the bottles (one
    # category), barely on the tiny store's four validation objects of ten categories
    assert result["best"]["bottles/0"]["auc"] > 0.9
    assert max(result["best"]["all/0"]["auc"], result["best"]["all/1"]["auc"]) > 0.55


# -- classify ---------------------------------------------------------------------------

def test_classify_cell_separable_features_give_mcc_one_for_forest_and_booster():
    X, y = separable(500, 0)
    Xt, yt = separable(300, 1)
    cell = classify.evaluate_cell(X, y, Xt, yt, [0, 1, 2], classify.QUICK_BOOSTER_PARAMS)
    assert [s["mcc"] for s in cell["forest"]] == [1.0, 1.0, 1.0]
    assert cell["booster"]["mcc"] > 0.95 and cell["booster"]["auc"] > 0.99  # 20 quick boosting rounds
    fpr, tpr = cell["roc"]["forest"]
    assert tpr[fpr == 0].max() == 1.0
    assert cell["test_positives"] == int(yt.sum())


def test_classify_on_the_tiny_store_reports_the_test_split_statistics(data):
    cells = classify.evaluate(data, seeds=[0, 1], booster_params=classify.QUICK_BOOSTER_PARAMS,
                              sets=("bottles",), progress=False)
    test = data.rows("bottles", "test")
    for s in (0, 1):
        c = cells[("bottles", s)]
        scored = data.executable(test, s)  # the unreachable grasps are not scored, as in the service
        assert 0 < len(scored) < len(test)
        assert c["test_positives"] == int(data.labels(test, s).sum()) == int(data.labels(scored, s).sum())
        assert c["booster"]["n"] == len(scored)
        assert 0.5 < classify.seed_mean(c["forest"], "acc")[0] <= 1.0
    text = classify.render(cells, data, [0, 1], classify.QUICK_BOOSTER_PARAMS)
    assert "| Paper forest MCC | 0.895 | 0.748 |" in text


# -- shape ------------------------------------------------------------------------------

def test_error_bins_match_numpy_per_bin():
    rng = np.random.default_rng(0)
    radius, error = rng.uniform(0, 0.05, 500), rng.uniform(0, 0.02, 500)
    bins = shape.ErrorBins()
    bins.add(radius[:200], error[:200])
    bins.add(radius[200:], error[200:])
    inside = (radius >= 0.02) & (radius < 0.03)
    assert bins.at(0.025) == pytest.approx((error[inside].mean(), error[inside].std()))
    assert bins.overall() == pytest.approx((error.mean(), error.std()))


def test_surface_error_of_the_true_model_at_its_own_grasp_is_the_sampling_floor():
    mesh = trimesh.creation.box((0.1, 0.06, 0.2))
    truth = cKDTree(trimesh.sample.sample_surface(mesh, 4000, seed=1)[0])
    model = trimesh.sample.sample_surface(mesh, 300, seed=2)[0][None]
    pose = grasp_poses(np.array([[0.05, 0.0, 0.0]]), frames_from_normals(np.array([[1.0, 0, 0]])),
                       np.array([0.01]), 1)[0, 0, 0]
    radius, error = shape.surface_errors(pose, np.array([0.05, 0, 0]), truth, pose[None], model)
    # truth samples ~4.4 mm apart: Poisson nearest-neighbour mean 0.5 / sqrt(density) ≈ 2.2 mm
    assert error.max() < 0.008 and error.mean() < 0.003
    shifted = pose.copy()
    shifted[:3, 3] += [0.0, 0.0, 0.05]  # the model placed 5 cm higher than the truth
    _, error = shape.surface_errors(pose, np.array([0.05, 0, 0]), truth, shifted[None], model)
    assert error.mean() > 0.01
    assert radius.max() < np.linalg.norm([0.1, 0.06, 0.2]) + 1e-9


def constructed_case(n: int, seed: int) -> tuple[shape.Geometry, np.ndarray, np.ndarray]:
    """A 3 cm sphere (grasps positive) and a 30 cm bar (grasps negative); feature 0 tells them apart."""
    rng = np.random.default_rng(seed)
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.03)
    bar = trimesh.creation.box((0.30, 0.04, 0.04))
    kind = np.repeat([0, 1], n)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    origins = np.concatenate([0.03 * d, np.c_[rng.uniform(-0.12, 0.12, n), np.zeros(n), np.full(n, 0.02)]])
    normals = np.concatenate([d, np.tile([0.0, 0.0, 1.0], (n, 1))])
    grasps = grasp_poses(origins, frames_from_normals(normals), np.array([0.01]), 1)[:, 0, 0]
    X = np.c_[kind + rng.normal(0, 0.05, 2 * n), rng.normal(size=(2 * n, 5))]
    geometry = shape.Geometry(
        grasps=grasps, centres=origins, labels=(kind == 0).astype(np.uint8), objects=kind,
        model_points=shape.sample_surfaces([sphere, bar], 100, seed),
        truth=[cKDTree(p) for p in shape.sample_surfaces([sphere, bar], 3000, seed + 1)])
    return geometry, X, kind


def test_random_leafs_retrieve_worse_shapes_than_the_query_s_own_leaves():
    geometry, X, kind = constructed_case(60, 0)
    train = np.r_[0:40, 60:100]
    forest = fit_forest(X[train], geometry.labels[train], random_state=0)
    index = build_leaf_index(forest, X[train], exemplar=train)
    rng = np.random.default_rng(0)
    queries = np.arange(40, 60)  # held-out sphere exemplars, classified positive
    assert (positive_probability(forest, X[queries]) > 0.5).all()
    others = np.r_[100:120][rng.permutation(20)]  # held-out bar exemplars: another test point's leaves
    own = shape.method_errors(geometry, index, queries, forest.apply(X[queries]), rng)
    random = shape.method_errors(geometry, index, queries, forest.apply(X[others]), rng)
    assert own[False].overall()[0] < 0.003  # spheres on a sphere: the sampling floor
    assert random[False].overall()[0] > 5 * own[False].overall()[0]
    assert random[True].queries == 0  # bar leaves hold no positive exemplar (Fig. 9 filter)
    assert shape.curve_means({"forest": own[False], "random leafs": random[False]})["forest"] < 0.003


def test_shape_on_the_tiny_store_measures_all_three_methods(data):
    meshes = [data.store.load_mesh(str(o)) for o in data.table.object_ids]
    geometry = shape.geometry_at(data, 0, meshes, shape.sample_surfaces(meshes, 30, 0), 0)
    result = shape.evaluate_set(data, geometry, "bottles", 0, seed=0, n_queries=4)
    assert result["candidates"]["forest"] > 0
    for m in shape.METHODS:
        bins = result[m][False]
        assert 0 < bins.queries <= 4
        assert 0.0 < bins.at(0.02)[0] < 0.03  # near the template centre the models nearly agree


# -- top grasp --------------------------------------------------------------------------

def test_top_grasp_pipeline_ranks_labeller_successes_first_on_a_test_object(data):
    model = topgrasp.train_classifier(data, seed=0)
    test = np.flatnonzero(data.table.object_split == "test")
    bottle = next(i for i in test if data.table.object_set[i] == "bottles")
    scenes, skipped = topgrasp.object_scenes(model, int(bottle), seed=0, poses=1, views=1, candidates=30)
    assert skipped == 0 and len(scenes) == 1
    scene = scenes[0]
    assert 0 < len(scene.label) <= 30 * 8 * 2  # unreachable candidates are dropped
    assert np.all(np.diff(scene.probability) <= 0)  # ranked by calibrated score, best first
    summary = topgrasp.summarise(scenes)
    assert summary["auc"] > 0.8
    assert summary["top5"] > summary["random"]


def test_a_booster_ranks_the_same_judged_candidates_as_the_served_score(data):
    model = topgrasp.train_classifier(data, seed=0)
    ranker = topgrasp.BoosterRanker.fit(data, classify.QUICK_BOOSTER_PARAMS)
    test = np.flatnonzero(data.table.object_split == "test")
    bottle = int(next(i for i in test if data.table.object_set[i] == "bottles"))
    (served,), _ = topgrasp.object_scenes(model, bottle, seed=0, poses=1, views=1, candidates=30)
    (boosted,), _ = topgrasp.object_scenes(model, bottle, seed=0, poses=1, views=1, candidates=30, ranker=ranker)
    # judged before ranking: the same candidates keep the same verdicts, only their order differs
    assert sorted(zip(served.forest_probability, served.label, served.robust)) == \
        sorted(zip(boosted.forest_probability, boosted.label, boosted.robust))
    assert np.all(np.diff(boosted.probability) <= 0)  # ranked by the booster's probability, best first
    assert boosted.served_top1 == served.served_top1 == served.label[0]
    assert not np.array_equal(np.sort(served.probability), np.sort(boosted.probability))
    assert common.output_name("topgrasp", None, "booster") == "topgrasp_booster"
    assert common.output_name("topgrasp", 0.0, "booster") == "topgrasp_rigid_booster"
    assert common.eval_command("topgrasp", 0.0, "booster") == "graspdb eval topgrasp --pad-compliance 0 --ranker booster"


def test_an_object_s_views_do_not_depend_on_how_many_candidates_its_scenes_judge(data, monkeypatch):
    model = topgrasp.train_classifier(data, seed=0)
    test = np.flatnonzero(data.table.object_split == "test")
    bottle = int(next(i for i in test if data.table.object_set[i] == "bottles"))
    seen, classify_scene = [], topgrasp.classify_scene

    def recording(model, scene, *args):
        seen.append(scene.view.points)
        return classify_scene(model, scene, *args)

    monkeypatch.setattr(topgrasp, "classify_scene", recording)
    for candidates in (5, 20):
        topgrasp.object_scenes(model, bottle, seed=0, poses=1, views=2, candidates=candidates)
    assert len(seen) == 4
    assert np.array_equal(seen[0], seen[2]) and np.array_equal(seen[1], seen[3])  # the second view too
    assert not np.array_equal(seen[0], seen[1])


def test_paired_lines_count_the_scenes_where_only_one_ranker_s_first_grasp_holds():
    def scene(first: int, served: int) -> topgrasp.SceneResult:
        one = np.ones(1)
        return topgrasp.SceneResult("o", "small", one, one, np.array([first], np.uint8), one, served)

    scenes = [scene(1, 0), scene(1, 0), scene(0, 1), scene(1, 1), scene(0, 0)]
    (line,) = topgrasp.paired_lines(scenes)
    assert "served one fails in 2 scenes and fails where it holds in 1" in line
    assert "holds in 0.400 of the scenes, this ranker's in 0.600" in line
    assert "p = 1.000" in line  # 2 against 1 is no evidence


def test_relabelling_with_the_store_s_own_parameters_reproduces_its_nominal_verdicts(data):
    # no perturbations: a label is the nominal execution's success, which the build stored per object
    params = replace(LabelParams.from_dict(data.store.manifest["labeller"]), n_perturbations=0)
    again = common.relabelled(data, params, np.random.default_rng(0), progress=False)
    table = again.table
    for o, object_id in enumerate(table.object_ids):
        failure = np.asarray(data.store.object_array(str(object_id), "grasp_failure"))
        nominal_ok = (failure.reshape(-1, failure.shape[-1]) == FAILURES.index("ok")).astype(np.uint8)
        np.testing.assert_array_equal(np.asarray(table.label)[np.asarray(table.object) == o], nominal_ok)
    assert again.X is data.X and again.store is data.store


def test_evaluations_on_relabelled_data_are_named_by_the_pads_and_say_so(data):
    assert common.output_name("topgrasp", None) == "topgrasp"
    assert common.output_name("calibration", 0.002) == "calibration_pads2mm"
    assert common.output_name("calibration", 0.0) == "calibration_rigid"
    assert common.with_pads(data, None, 0) == (data, None)
    assert common.pads_note(data, None, "calibration") == []
    assert "relabelled in memory with 2 mm pads" in common.pads_note(data, 0.002, "calibration")[0]
    assert "relabelled in memory with rigid pads" in common.pads_note(data, 0.0, "calibration")[0]


# -- coverage ---------------------------------------------------------------------------

def test_vertical_frames_approach_straight_down_with_a_horizontal_closing_axis():
    tilted = np.array([0.0, np.sin(0.1), np.cos(0.1)])  # a RANSAC table normal 0.1 rad off +z
    frames = coverage.vertical_frames(3, tilted)
    assert np.allclose(frames[:, :, 2], -tilted)  # approach
    assert np.allclose(frames[:, :, 0] @ tilted, 0.0)  # closing axis parallel to the table
    assert np.allclose(frames @ frames.transpose(0, 2, 1), np.eye(3))


def test_coverage_cells_stop_every_candidate_and_today_s_cell_is_topgrasp_s_candidate_set(data):
    model = topgrasp.train_classifier(data, seed=0)
    bottle = next(i for i in np.flatnonzero(data.table.object_split == "test") if data.table.object_set[i] == "bottles")
    rng = topgrasp.scene_object_rng(0, int(bottle))
    scene = next(topgrasp.rendered_scenes(data.store, data.table, model.spec, int(bottle), rng, poses=1, views=1))
    seed = int(np.random.default_rng(5).integers(2**31))
    cells = coverage.cell_labels(model, scene, np.random.default_rng(0), 30, seed)
    pads = scene.labeller.params.pad_compliance
    assert pads == PAD_COMPLIANCE  # the store's pads
    assert coverage.pad_models(pads) == [0.0, 0.001, 0.002, 0.003]
    assert coverage.other_pad_models(pads) == [0.0, 0.001, 0.003]
    assert set(cells) == {(*cell, c) for cell in coverage.CELLS for c in coverage.PAD_MODELS}
    stop_free = 30 * model.n_rolls
    assert len(cells[("vertical", "fingertip", pads)].label) <= stop_free
    assert len(cells[("normal", "store", pads)].label) <= 2 * stop_free
    served = score_scene(model, SceneObservation.checked(scene.view.points, scene.view.viewpoint, seed), max_candidates=30)
    assert len(cells[("normal", "store", pads)].label) == len(served.poses)  # the same origins, stop and reachability
    today = cells[("normal", "store", pads)]
    assert today.label.any()  # a bottle standing upright is graspable from its side
    assert today.failure.shape == today.label.shape and 0 <= today.failure.min() <= today.failure.max() <= 5
    # every contact model judges the same candidates
    assert all(len(cells[("normal", "store", c)].label) == len(today.label) for c in coverage.PAD_MODELS)
    text = coverage.render({"scenes": [{"object_id": scene.object_id, "set": "bottles", "pose": scene.pose,
                                        "cells": cells}], "skipped": 0, "objects": 1, "pads": pads},
                           data, 0, 1, 1, 30)
    assert "| every test object | 1 | 1 |" in text and "| every covered scene |" in text
    assert "all four, rigid pads" in text and "all four, 3 mm pads" in text
    assert "all four, 2 mm pads (store)" in text


def test_uncovered_scenes_are_listed_per_contact_model_with_their_resting_pose_rank():
    def scene(pose: int, rigid: int, compliant: int) -> dict:
        cells = {(*cell, c): coverage.Judged(np.array([compliant if c else rigid], np.uint8), np.zeros(1, np.int8))
                 for cell in coverage.CELLS for c in coverage.PAD_MODELS}
        return {"object_id": "bowl-x", "set": "large", "pose": pose, "cells": cells}

    scenes = [scene(0, 1, 1), scene(1, 0, 1), scene(1, 0, 0)]
    assert coverage.uncovered(scenes, 0.0) == [("bowl-x", 2, 3, [2])]
    assert coverage.uncovered(scenes, 0.002) == [("bowl-x", 1, 3, [2])]
    assert coverage.listed(coverage.uncovered(scenes, 0.0)) == "bowl-x (2 of 3; resting pose 2)"
    assert coverage.listed(coverage.uncovered(scenes[:1], 0.0)) == "none"
    # the store's pad model has the plain names, every other one is named by its pads
    assert coverage.cell_name("normal", "store", 0.002, 0.002) == "normal × store"
    assert coverage.cell_name("normal", "store", 0.0, 0.002) == "normal × store, rigid pads"
    assert set(coverage.summarise(scenes, 0.002)) >= {"all four", "all four, rigid pads", "all four, 1 mm pads"}
    assert coverage.summarise(scenes, 0.002)["all four"]["any"] == pytest.approx(2 / 3)


# -- calibration ------------------------------------------------------------------------

def test_calibration_on_the_tiny_store_maps_test_votes_monotonically_and_reports_both_eces(data):
    result = calibration.evaluate(data, seed=0)
    assert set(result) == {0, 1}
    test = np.flatnonzero(data.table.object_split[data.table.object] == "test")
    for s, v in result.items():
        # every executable grasp of the test objects, nothing else
        assert len(v["vote"]) == len(v["score"]) == len(v["label"]) == len(data.executable(test, s)) > 0
        order = np.argsort(v["vote"], kind="stable")
        assert np.all(np.diff(v["score"][order]) >= -1e-12)  # isotonic: monotone in the vote share
        # the map's grasps: the train and validation objects' executable ones
        fitted = data.calibration_rows(s)
        assert set(data.table.object_split[data.table.object[fitted]]) <= {"train", "validation"}
        np.testing.assert_array_equal(v["fitted_label"], data.labels(fitted, s))
    rows = calibration.summary_rows(result, data.table.standoffs)
    pooled = rows[-1]
    assert pooled["grasps"] == sum(len(v["label"]) for v in result.values())
    assert 0.0 <= pooled["ece_score"] <= 1.0 and 0.0 <= pooled["ece_vote"] <= 1.0
    for row in rows:
        assert row["ece_floor"] == pytest.approx(abs(row["mean_score"] - row["success_rate"]))
        assert row["ece_floor"] <= row["ece_score"] + 1e-12
    assert pooled["fitted_success_rate"] == pytest.approx(
        np.mean(np.concatenate([v["fitted_label"] for v in result.values()])))


def test_ece_floor_is_the_gap_of_the_means_and_bounds_every_binning():
    # scores of 0.1 on grasps that succeed 30 % of the time: one bin, ECE = floor = 0.2
    score, success = np.full(10, 0.1), np.array([1, 1, 1, 0, 0, 0, 0, 0, 0, 0], float)
    assert calibration.ece_floor(score, success) == pytest.approx(0.2)
    assert expected_calibration_error(score, success, 10) == pytest.approx(0.2)
    # spread over bins with gaps of both signs, ECE exceeds the gap of the means
    score = np.array([0.05, 0.05, 0.95, 0.95])
    success = np.array([1.0, 0.0, 1.0, 0.0])
    assert calibration.ece_floor(score, success) == pytest.approx(0.0)
    assert expected_calibration_error(score, success, 10) == pytest.approx(0.45)


@pytest.mark.slow(seconds=16)
def test_calibration_of_the_booster_in_the_forest_s_place_on_the_tiny_store(data):
    result = calibration.evaluate(data, seed=0, scorer=classify.booster_scorer(classify.QUICK_BOOSTER_PARAMS))
    forest = calibration.evaluate(data, seed=0)
    for s, v in result.items():
        np.testing.assert_array_equal(v["label"], forest[s]["label"])  # the same test grasps
        assert not np.allclose(v["vote"], forest[s]["vote"])  # the booster's probabilities, not votes
        order = np.argsort(v["vote"], kind="stable")
        assert np.all(np.diff(v["score"][order]) >= -1e-12)
    assert calibration.raw_name("booster") == "booster p" and calibration.raw_name("forest") == "vote share"


def test_eval_commands_are_registered():
    from graspdb.cli import build_parser

    parser = build_parser()
    for name in ("grid", "classify", "shape", "topgrasp", "calibration", "coverage"):
        args = parser.parse_args(["eval", name, "--quick"])
        assert isinstance(args, argparse.Namespace) and args.quick and callable(args.func)
