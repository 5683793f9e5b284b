"""Tests of the procedural object catalog: solids, sizes, handles, shells, sets and splits."""
from __future__ import annotations

import json
import re
import time
from collections import Counter

import numpy as np
import pytest
import trimesh

from models_store.build import catalog as cat
from models_store.errors import InputError
from models_store.sets import SETS, SPLITS, in_eval_set


def _generate(category: str, seed: int, object_set: str | None = None):
    return cat.generate_object(category, np.random.default_rng(seed), object_set=object_set)


def _hits_along(mesh: trimesh.Trimesh, origin, direction) -> np.ndarray:
    """Distances along a unit ray at which it crosses the mesh surface, ascending."""
    origin, direction = np.asarray([origin], float), np.asarray([direction], float)
    locations, _, _ = mesh.ray.intersects_location(origin, direction, multiple_hits=True)
    return np.sort((locations.reshape(-1, 3) - origin) @ direction[0])


@pytest.mark.parametrize("category", cat.CATEGORIES)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_every_category_is_a_closed_solid_standing_on_z0(category, seed):
    mesh, params = _generate(category, seed)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    assert mesh.bounds[0, 2] == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(mesh.bounds[:, :2].sum(axis=0), 0.0, atol=1e-12)
    assert len(mesh.faces) <= cat.MAX_FACES
    lo, hi = cat.CATEGORY_EXTENT_RANGES[category]
    assert params["extent"] == pytest.approx(mesh.extents.max())
    assert lo - 1e-9 <= params["extent"] <= hi + 1e-9
    json.dumps(params)


def test_bottle_dimensions_are_realistic():
    for seed in range(10):
        mesh, params = _generate("bottle", seed)
        height, width = mesh.extents[2], mesh.extents[:2].max()
        assert 0.18 <= height <= 0.30 and 0.05 <= width <= 0.09
        assert height == pytest.approx(params["height"])


def test_same_seed_gives_identical_vertices_and_other_seed_differs():
    first, again, other = cat.make_catalog(16, 7), cat.make_catalog(16, 7), cat.make_catalog(16, 8)
    assert [o.object_id for o in first] == [o.object_id for o in again]
    assert [o.split for o in first] == [o.split for o in again]
    for a, b, c in zip(first, again, other):
        np.testing.assert_array_equal(a.mesh.vertices, b.mesh.vertices)
        np.testing.assert_array_equal(a.mesh.faces, b.mesh.faces)
        assert a.category == c.category
        assert a.mesh.vertices.shape != c.mesh.vertices.shape or not np.allclose(a.mesh.vertices, c.mesh.vertices)


@pytest.mark.parametrize("category,seed", [("mug", 0), ("mug", 3), ("jug", 0), ("jug", 3)])
def test_loop_handle_leaves_a_through_hole_beside_the_body(category, seed):
    mesh, p = _generate(category, seed)
    assert mesh.extents[0] > p["diameter"] + 2 * p["handle_minor_radius"]
    assert mesh.extents[0] > mesh.extents[1] + 0.02
    hole = np.array([p["handle_hole_x"], p["handle_hole_y"], p["handle_hole_z"]])
    tube = hole + [p["handle_major_radius"], 0.0, 0.0]  # on the handle's centreline
    assert hole[0] > mesh.bounds[0, 0] + p["diameter"]  # the hole centre is beside the body
    inside = mesh.contains(np.array([hole, tube]))
    assert not inside[0] and inside[1]
    # a ray along y through the hole's centre passes the mug without touching it
    assert len(_hits_along(mesh, hole - [0.0, 0.5, 0.0], [0.0, 1.0, 0.0])) == 0


@pytest.mark.parametrize("category", ["mug", "cup", "bowl", "jug"])
def test_open_vessel_is_hollow_down_to_its_base(category):
    mesh, p = _generate(category, 4)
    top = mesh.bounds[1, 2]
    # a vertical ray just off the axis first meets the inner bottom, then the outer bottom
    hits = _hits_along(mesh, [0.003, 0.0, top + 0.1], [0.0, 0.0, -1.0])
    assert top + 0.1 - hits[0] == pytest.approx(p["base"], abs=1e-6)
    assert not mesh.contains([[0.003, 0.0, p["base"] + 0.01]])[0]
    assert mesh.volume < 0.5 * mesh.convex_hull.volume


def test_bowl_wall_is_crossed_twice_on_each_side():
    mesh, p = _generate("bowl", 5)
    z = p["height"] - 0.01
    hits = _hits_along(mesh, [-1.0, 0.0013, z], [1.0, 0.0, 0.0])
    assert len(hits) == 4
    near_rim_wall = hits[1] - hits[0]
    # the 64-gon chords and the steep-but-not-vertical wall near the rim bound it loosely
    assert 0.9 * p["wall"] <= near_rim_wall <= 2.5 * p["wall"]


@pytest.mark.parametrize("seed", [0, 2])
def test_pan_handle_stands_off_the_table_where_a_jaw_closes_around_it(seed):
    mesh, p = _generate("pan", seed)
    assert mesh.extents[0] == pytest.approx(p["length"], rel=0.02)
    # halfway along the handle a vertical ray meets the bar: 18-24 mm thick, well above the table
    x = mesh.bounds[1, 0] - p["handle_length"] / 2
    hits = _hits_along(mesh, [x, 0.0, 1.0], [0.0, 0.0, -1.0])
    assert len(hits) == 2
    top, bottom = 1.0 - hits[0], 1.0 - hits[1]
    assert top - bottom == pytest.approx(2 * p["handle_radius"], rel=0.1)
    assert bottom > 0.02 and top - bottom < 0.085  # inside the aperture, above the finger tips' reach


def test_cup_tapers_towards_its_foot():
    mesh, p = _generate("cup", 6)
    assert p["bottom_diameter"] < p["top_diameter"]
    section_low = mesh.section([0, 0, 1], [0, 0, 0.2 * p["height"]]).bounds
    section_high = mesh.section([0, 0, 1], [0, 0, 0.9 * p["height"]]).bounds
    assert np.ptp(section_low[:, 0]) < np.ptp(section_high[:, 0])


@pytest.mark.parametrize("seed", range(4))
def test_spatula_blade_is_at_least_3mm_thick(seed):
    mesh, p = _generate("spatula", seed)
    x_blade = mesh.bounds[1, 0] - 0.5 * p["blade_length"]
    hits = _hits_along(mesh, [x_blade, 0.0013, 1.0], [0.0, 0.0, -1.0])
    assert len(hits) == 2
    assert hits[1] - hits[0] == pytest.approx(p["blade_thickness"], abs=1e-9)
    assert p["blade_thickness"] >= 0.003


def test_hammer_head_lies_across_the_handle():
    mesh, p = _generate("hammer", 1)
    assert mesh.extents[0] == pytest.approx(p["length"])
    assert mesh.extents[1] == pytest.approx(p["head_length"], rel=1e-3)
    # the head, not the thinner handle, reaches down to the table
    assert mesh.extents[2] == pytest.approx(2 * p["face_radius"], rel=1e-2)


@pytest.mark.parametrize(
    ("category", "size", "expected"),
    [("box", 0.10, "small"), ("box", 0.1199, "small"), ("box", 0.12, "medium"),
     ("can", 0.21, "medium"), ("box", 0.22, "large"), ("box", 0.30, "large"),
     ("bottle", 0.05, "bottles"), ("bottle", 0.25, "bottles")],
)
def test_object_set_follows_the_largest_extent(category, size, expected):
    mesh = trimesh.creation.box(extents=[size, 0.03, 0.02])
    assert cat.object_set_for(category, mesh) == expected


@pytest.mark.parametrize("category", cat.CATEGORIES)
def test_forced_set_draws_land_in_that_set(category):
    for object_set in SETS:
        reachable = cat._extent_range(category, object_set) is not None
        if not reachable:
            with pytest.raises(InputError):
                _generate(category, 0, object_set)
            continue
        mesh, params = _generate(category, 11, object_set)
        assert cat.object_set_for(category, mesh) == object_set
        assert params["extent_draw"] == object_set


@pytest.mark.parametrize("seed", [0, 1])
def test_catalog_of_16_fills_every_set_and_split(seed):
    objects = cat.make_catalog(16, seed)
    assert len({o.object_id for o in objects}) == 16
    assert all(re.fullmatch(rf"{o.category}-\d{{4}}", o.object_id) for o in objects)
    assert len({o.category for o in objects}) >= 6
    for object_set in SETS:
        members = [o for o in objects if o.object_set == object_set]
        assert len(members) >= 3
        assert {o.split for o in members} == set(SPLITS)
    assert {o.category for o in objects if o.object_set == "bottles"} == {"bottle"}
    assert all(o.object_set == cat.object_set_for(o.category, o.mesh) for o in objects)
    assert all(o.source == "procedural" for o in objects)


def test_catalog_is_balanced_over_categories():
    counts = Counter(o.category for o in cat.make_catalog(44, 0))
    assert set(counts) == set(cat.CATEGORIES)
    assert max(counts.values()) - min(counts.values()) <= 1


def test_catalog_of_16_generates_fast():
    start = time.perf_counter()
    cat.make_catalog(16, 3)
    assert time.perf_counter() - start < 10.0


def _stub_objects(sets: dict[str, int]) -> list[cat.CatalogObject]:
    mesh = trimesh.creation.box(extents=[0.05, 0.05, 0.05])
    objects = []
    for object_set, n in sets.items():
        for i in range(n):
            objects.append(cat.CatalogObject(
                object_id=f"box-{len(objects):04d}", category="box", object_set=object_set,
                split="train", mesh=mesh, params={}, source="procedural",
            ))
    return objects


def test_split_instances_uses_the_fractions_disjointly_per_set():
    objects = cat.split_instances(_stub_objects({"small": 10, "large": 5}), seed=0)
    small = Counter(o.split for o in objects if o.object_set == "small")
    large = Counter(o.split for o in objects if o.object_set == "large")
    assert small == {"train": 6, "validation": 2, "test": 2}
    assert large == {"train": 3, "validation": 1, "test": 1}
    assert len(objects) == 15 and len({o.object_id for o in objects}) == 15


def test_split_instances_is_deterministic_and_independent_of_input_order():
    objects = _stub_objects({"medium": 12})
    forward = {o.object_id: o.split for o in cat.split_instances(objects, seed=5)}
    backward = {o.object_id: o.split for o in cat.split_instances(objects[::-1], seed=5)}
    other = {o.object_id: o.split for o in cat.split_instances(objects, seed=6)}
    assert forward == backward
    assert forward != other


@pytest.mark.parametrize(
    ("n", "expected"),
    [(1, {"train": 1}), (2, {"train": 1, "test": 1}), (3, {"train": 1, "validation": 1, "test": 1}),
     (4, {"train": 2, "validation": 1, "test": 1})],
)
def test_small_sets_still_get_each_split_they_can(n, expected):
    objects = cat.split_instances(_stub_objects({"small": n}), seed=0)
    assert Counter(o.split for o in objects) == expected


def test_split_instances_refuses_bad_fractions():
    with pytest.raises(InputError, match="fractions"):
        cat.split_instances(_stub_objects({"small": 3}), seed=0, fractions=(0.5, 0.2, 0.2))


def test_all_is_the_union_of_the_size_sets_without_bottles():
    assert [s for s in SETS if in_eval_set(s, "all")] == ["small", "medium", "large"]
    assert in_eval_set("bottles", "bottles") and not in_eval_set("small", "medium")
    with pytest.raises(InputError, match="eval_set"):
        in_eval_set("small", "tiny")


def test_unknown_category_is_refused():
    with pytest.raises(InputError, match="category"):
        _generate("teapot", 0)
