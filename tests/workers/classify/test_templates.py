"""Templates of known scenes: where surface, occlusion and free cells must be."""
import dataclasses

import numpy as np
import pytest

from tests.scenes import box_on_table, observe
from workers.classify.templates import FREE, OCCLUSION, SURFACE, TemplateSpec, extract_templates
from workers.shared.geometry import frames_from_normals
from workers.shared.visibility import Visibility

SPEC = TemplateSpec()
EYE = np.array([0.8, 0.0, 0.5])  # seen from the +x side, 32° elevation
SIZE = 0.07  # cube edge: the template reaches 2.5 cm past the top face; the table (7 cm down) is beyond h
HALF = SIZE / 2


@pytest.fixture(scope="module")
def box_view():
    points = observe(box_on_table(SIZE), EYE, target=[0, 0, HALF], pixels=600)
    return points, Visibility(points, EYE)


def top_template(points, vis):
    """Template on the centre of the cube's top face, normal +z."""
    origin = np.array([[0.0, 0.0, SIZE]])
    frames = frames_from_normals(np.array([[0.0, 0.0, 1.0]]))
    return extract_templates(points, origin, frames, vis, SPEC)[0], frames[0]


def world_xy(frame):
    """World (x, y) of every cell centre of a template on the top face."""
    uv = SPEC.cell_centres()
    return uv[..., 0:1] * frame[:2, 0] + uv[..., 1:2] * frame[:2, 1]


def test_surface_channel_reads_the_top_face_at_zero_height(box_view):
    template, frame = top_template(*box_view)
    xy = world_xy(frame)
    on_face = (np.abs(xy) < HALF - 0.006).all(axis=-1)
    np.testing.assert_allclose(template[SURFACE][on_face], 0.0, atol=1e-4)
    beyond_far_edge = (xy[..., 0] < -HALF - 0.005) & SPEC.disk()
    # behind the cube the table is hidden: no observed point there
    assert np.all(template[SURFACE][beyond_far_edge] == -SPEC.height)


def test_occlusion_behind_the_box_follows_the_shadow_line(box_view):
    """Behind the far top edge the hidden space starts on the line from the eye over that edge."""
    template, frame = top_template(*box_view)
    xy = world_xy(frame)
    d = -HALF - xy[..., 0]  # distance behind the far edge
    rows = (d > 0.004) & (np.abs(xy[..., 1]) < HALF - 0.01) & SPEC.disk()
    expected = -d * (EYE[2] - SIZE) / (EYE[0] + HALF)  # height of the shadow line above the top face
    got = template[OCCLUSION][rows]
    np.testing.assert_allclose(got, np.clip(expected[rows], -SPEC.height, SPEC.height), atol=0.003)
    assert got.min() < -0.01  # the shadow really drops with distance, not a constant


def test_occlusion_is_at_the_surface_where_the_box_is_seen(box_view):
    template, frame = top_template(*box_view)
    on_face = (np.abs(world_xy(frame)) < HALF - 0.006).all(axis=-1)
    np.testing.assert_allclose(template[OCCLUSION][on_face], 0.0, atol=0.0035)
    assert np.all(template[FREE][on_face] == 0.0)


def test_free_cells_beside_the_box_where_the_line_meets_nothing(box_view):
    """Beside the cube the vertical lines above the table (7 cm below) meet neither surface nor shadow."""
    template, frame = top_template(*box_view)
    xy = world_xy(frame)
    side = (np.abs(xy[..., 1]) > HALF + 0.008) & (xy[..., 0] > 0.0) & SPEC.disk()
    assert side.sum() > 20
    assert np.all(template[FREE][side] == SPEC.free_value)
    assert np.all(template[SURFACE][side] == -SPEC.height)


def test_outside_the_disk_holds_empty_values(box_view):
    template, _ = top_template(*box_view)
    outside = ~SPEC.disk()
    assert np.all(template[SURFACE][outside] == -SPEC.height)
    assert np.all(template[OCCLUSION][outside] == -SPEC.height)
    assert np.all(template[FREE][outside] == 0.0)


def test_vectorised_batch_equals_one_by_one(box_view):
    points, vis = box_view
    rng = np.random.default_rng(0)
    idx = rng.choice(len(points), 12, replace=False)
    normals = np.tile([0.0, 0.0, 1.0], (12, 1))
    frames = frames_from_normals(normals)
    batch = extract_templates(points, points[idx], frames, vis, SPEC)
    single = np.stack([extract_templates(points, points[i : i + 1], frames[k : k + 1], vis, SPEC)[0] for k, i in enumerate(idx)])
    np.testing.assert_array_equal(batch, single)


def test_marched_occlusion_matches_the_exact_ray_casts(box_view):
    """The default z-buffer march and the exact reference give the same templates on the box scene."""
    points, vis = box_view
    rng = np.random.default_rng(3)
    idx = rng.choice(len(points), 30, replace=False)
    normals = rng.normal(0.0, 0.4, (30, 3)) + [0.0, 0.0, 1.0]
    frames = frames_from_normals(normals / np.linalg.norm(normals, axis=1, keepdims=True))
    marched = extract_templates(points, points[idx], frames, vis, SPEC)
    exact = extract_templates(points, points[idx], frames, vis, dataclasses.replace(SPEC, occlusion="exact"))
    np.testing.assert_array_equal(marched[:, SURFACE], exact[:, SURFACE])
    occ = marched[:, OCCLUSION]
    assert (occ > -SPEC.height).mean() > 0.3  # the lines do meet hidden space
    assert np.mean(np.abs(occ - exact[:, OCCLUSION]) <= SPEC.cell_size / 2) > 0.99
    assert np.mean(marched[:, FREE] == exact[:, FREE]) > 0.99


def test_an_unknown_occlusion_method_is_refused():
    with pytest.raises(ValueError, match="occlusion"):
        TemplateSpec(occlusion="guess")
