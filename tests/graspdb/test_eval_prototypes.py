"""``graspdb eval prototypes``: the dictionary figures and the judged top-1 of each method."""
from __future__ import annotations

import numpy as np
import pytest

from graspdb.evals import _common as common
from graspdb.evals import prototypes as ev
from graspdb.evals import topgrasp
from models_store.store import Store
from workers.prototypes.artifacts import load_candidates, load_prototype_model


@pytest.fixture(scope="module")
def store(tiny_store):
    return Store.open(tiny_store)


def test_the_command_is_registered():
    from graspdb.cli import build_parser

    args = build_parser().parse_args(["eval", "prototypes", "--quick"])
    assert args.quick and args.func is ev.run


def test_summary_counts_successes_per_method():
    trials = [ev.Trial("a", "bottles", {"prototype": 1.0, "template": 1.0, "random": 0.2}, {"prototype": "top/0"},
                       "success", 0.9, 0.7),
              ev.Trial("b", "small", {"prototype": 0.0, "template": 1.0, "random": 0.4}, {"prototype": "top/0"},
                       "friction cone", 0.5, 0.1),
              ev.Trial("c", "small", {"prototype": 0.0, "template": 0.0, "random": 0.0}, {"prototype": None},
                       "no fit", 0.0, 0.0)]
    s = ev.by_set(trials)
    assert set(s) == {"bottles", "small", "every test object"}
    every = s["every test object"]
    assert every["prototype"] == pytest.approx(1 / 3) and every["prototype successes"] == 1
    assert every["template"] == pytest.approx(2 / 3) and every["random"] == pytest.approx(0.2)
    assert every["scenes"] == 3 and every["objects"] == 3
    assert every["prototype causes"] == {c: int(c in ("success", "friction cone", "no fit")) for c in ev.CAUSES}
    assert s["small"]["prototype causes"]["no fit"] == 1 and s["small"]["prototype causes"]["success"] == 0
    assert every["mean best score"] == pytest.approx(1.4 / 3) and every["mean best score, old budget"] == pytest.approx(0.8 / 3)


def test_the_best_fit_on_a_rendered_test_view_is_judged_by_the_labeller(store):
    model = load_prototype_model(store)
    data = common.load_data(store)
    classifier = topgrasp.train_classifier(data, seed=0)
    test = np.flatnonzero(data.table.object_split == "test")
    i = int(next(j for j in test if data.table.object_set[j] == "bottles"))
    rng = topgrasp.scene_object_rng(0, i)
    scene = next(topgrasp.rendered_scenes(store, data.table, classifier.spec, i, rng,
                                          poses=1, views=1))
    judged = ev.judge_fit(model, scene, topgrasp.judge_rng(0, i), seed=0)
    assert judged.label in (0.0, 1.0) and judged.prototype_id in model.dictionary.ids
    assert (judged.cause == "success") == (judged.label == 1.0) and judged.cause in ev.CAUSES
    assert 0.0 < judged.score <= 1.0
    # what a physics trial of it needs: the grasp (a rigid transform) and its stand-off
    assert judged.pose.shape == (4, 4) and np.allclose(judged.pose[:3, :3] @ judged.pose[:3, :3].T, np.eye(3))
    assert 0.0 < judged.depth < 0.1
    # the same scenes as eval topgrasp: the generator is the one it judges on
    again = next(topgrasp.rendered_scenes(store, data.table, classifier.spec, i,
                                          topgrasp.scene_object_rng(0, i), poses=1, views=1))
    assert np.array_equal(again.view.points, scene.view.points)


def test_figures_show_every_prototype_and_candidate(store):
    model = load_prototype_model(store)
    gallery = ev.plot_gallery(model)
    assert len(gallery.axes) == len(model.dictionary)
    embedding = ev.plot_embedding(model, load_candidates(store))
    assert len(embedding.axes) == len(model.dictionary.preshape_names)
    assert len(ev.box_edges(np.zeros(3), np.ones(3))) == 12
    rows = ev.dictionary_rows(model)
    assert sum(r[4] for r in rows) == len(model.dictionary)
    rec = ev.recurrence(model)
    assert set(rec["objects_per_cluster"]) == set(model.dictionary.ids) and 0.0 <= rec["share_multi_object"] <= 1.0
    trial = ev.Trial("a", "small", {"prototype": 1.0, "template": 1.0, "random": 0.0},
                     {"prototype": model.dictionary.ids[0]})
    won = ev.wins([trial, trial], model)
    assert won[model.dictionary.ids[0]] == {"wins": 2, "successes": 2} and sum(w["wins"] for w in won.values()) == 2


@pytest.mark.slow(seconds=35)
def test_the_template_column_is_eval_topgrasps_first_grasp_on_the_same_scenes(store):
    """The prototype's grasps are judged with perturbations of their own, so the classifier's candidates get
    the labels ``eval topgrasp`` gives them, scene by scene (one view of each test object: four scenes)."""
    data = common.load_data(store)
    kwargs = {"seed": 0, "poses": 1, "views": 1, "candidates": 12, "progress": False}
    trials = ev.evaluate(data, load_prototype_model(store), **kwargs)["trials"]
    scenes = topgrasp.evaluate(data, **kwargs)["scenes"]
    assert len(trials) == len(scenes) > 0
    assert [t.object_id for t in trials] == [s.object_id for s in scenes]
    assert [t.outcome["template"] for t in trials] == [float(s.label[0]) for s in scenes]
    assert [t.outcome["random"] for t in trials] == [s.random for s in scenes]  # every candidate's label
