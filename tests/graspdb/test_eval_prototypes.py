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
    trials = [ev.Trial("a", "bottles", {"prototype": 1.0, "prototype + visibility": 0.0, "template": 1.0,
                                        "random": 0.2}, {}),
              ev.Trial("b", "small", {"prototype": 0.0, "prototype + visibility": 0.0, "template": 1.0,
                                      "random": 0.4}, {})]
    s = ev.by_set(trials)
    assert set(s) == {"bottles", "small", "every test object"}
    every = s["every test object"]
    assert every["prototype"] == 0.5 and every["prototype successes"] == 1 and every["template"] == 1.0
    assert every["random"] == pytest.approx(0.3) and every["scenes"] == 2 and every["objects"] == 2


def test_the_best_fit_on_a_rendered_test_view_is_judged_by_the_labeller(store):
    model = load_prototype_model(store)
    data = common.load_data(store)
    classifier = topgrasp.train_classifier(data, seed=0)
    test = np.flatnonzero(data.table.object_split == "test")
    i = int(next(j for j in test if data.table.object_set[j] == "bottles"))
    rng = topgrasp.scene_object_rng(0, i)
    scene = next(topgrasp.rendered_scenes(store, data.table, classifier.spec, i, rng,
                                          poses=1, views=1))
    label, prototype_id = ev.judge_fit(model, scene, topgrasp.judge_rng(0, i), visibility=False, seed=0)
    assert label in (0.0, 1.0) and prototype_id in model.dictionary.ids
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
    assert sum(r[3] for r in rows) == len(model.dictionary)
