"""Store stage ``prototypes`` on the real tiny store: the dictionary, its manifest entry, reload."""
from __future__ import annotations

import numpy as np

from models_store.build.prototypes import prototypes_stage
from models_store.build.stages import STAGES
from models_store.store import Store
from workers.prototypes.artifacts import STAGE, load_candidates, load_prototype_model


def test_the_store_build_runs_the_prototypes_stage():
    assert (STAGE, prototypes_stage) in STAGES


def test_the_manifest_records_rois_parameters_and_counts(tiny_store):
    store = Store.open(tiny_store)
    entry = store.manifest["models"][STAGE]
    assert set(entry["rois"]) == set(entry["preshapes"]) == {"top", "side"}
    for rois in entry["rois"].values():
        assert set(rois) == {"small", "medium", "long"} and rois["small"]["max"][1] < rois["long"]["max"][1]
    assert entry["similarity"]["exponent"] == 2.0 and entry["similarity"]["translation_sigma"] == 0.01
    for name, count in entry["examples_per_preshape"].items():  # 4 on each object, at most 8 objects (32)
        assert 0 < count == 4 * entry["objects_per_preshape"][name] <= 32
    assert entry["similarity"]["n_perturbations"] == 16 and entry["similarity"]["n_samples"] == 48
    assert all(f in store.manifest["files"] for f in entry["files"])
    for name, count in entry["prototypes_per_preshape"].items():
        assert 1 <= count <= entry["candidates_per_preshape"][name]


def test_each_prototype_is_its_cluster_centre_with_its_grasp(tiny_store):
    store = Store.open(tiny_store)
    model = load_prototype_model(store)
    d, c = model.dictionary, load_candidates(store)
    assert len(d) == len(d.ids) == len(set(d.ids))
    for s in np.unique(d.preshape):
        labels, centres, index = c[f"labels_{s}"], c[f"centres_{s}"], c[f"index_{s}"]
        mine = np.flatnonzero(d.preshape == s)
        assert len(mine) == len(centres) == len(np.unique(labels))
        assert sorted(d.cluster_size[mine]) == sorted(np.bincount(labels))
        for i, centre in zip(mine, centres):
            assert int(c["example"][index[centre]]) in d.members[i]
            points, normals = d.part(i)
            assert np.allclose(points.mean(axis=0), 0.0, atol=1e-9)  # part frame at the centroid
            assert np.allclose(np.linalg.norm(normals, axis=1), 1.0)
            assert np.allclose(d.T_part_hand[i][:3, :3], np.eye(3))
        assert c[f"D_{s}"].shape == (len(index), len(index))
    doc = d.describe(0)
    assert {"id", "preshape", "cluster_size", "members", "grasp", "points"} <= set(doc)
