"""The z-buffer march finds the range surface's crossings where the exact ray casts do (known box scene)."""
import numpy as np
import pytest

from tests.scenes import box_on_table, observe
from workers.shared.geometry import frames_from_normals
from workers.shared.visibility import Visibility, range_surface, triangle_planes

EYE = np.array([0.8, 0.0, 0.5])
SIZE = 0.07
LENGTH = 0.12


@pytest.fixture(scope="module")
def vis():
    return Visibility(observe(box_on_table(SIZE), EYE, target=[0, 0, SIZE / 2], pixels=600), EYE)


def line_grids(n_frames: int, seed: int):
    """Grids of vertical and slanted lines 6 cm above random points of the box's neighbourhood, pointing down."""
    rng = np.random.default_rng(seed)
    origins = np.c_[rng.uniform(-0.06, 0.06, (n_frames, 2)), rng.uniform(0.0, SIZE, n_frames)]
    normals = np.c_[rng.normal(0, 0.5, (n_frames, 2)), np.ones(n_frames)]
    frames = frames_from_normals(normals / np.linalg.norm(normals, axis=1, keepdims=True))  # z = −normal
    c = np.linspace(-0.05, 0.05, 15)
    uv = np.stack(np.meshgrid(c, c), -1).reshape(-1, 2)
    starts = origins - 0.06 * frames[:, :, 2]
    return starts, frames, uv


def exact(vis, starts, frames, uv):
    s = starts[:, None, :] + uv[None, :, 0:1] * frames[:, None, :, 0] + uv[None, :, 1:2] * frames[:, None, :, 1]
    d = np.broadcast_to(frames[:, None, :, 2], s.shape)
    return vis.first_crossing(s.reshape(-1, 3), d.reshape(-1, 3), LENGTH), vis.hidden(s.reshape(-1, 3))


def test_planes_hold_the_inverse_depth_of_the_mesh_vertices(vis):
    planes = triangle_planes(vis.depth)
    seen = np.isfinite(vis.depth)
    block = seen[:-1, :-1] | seen[:-1, 1:] | seen[1:, :-1]
    # at the block's corners a (fx = fy = 0), b (fx = 1) and c (fy = 1) the lower plane gives 1/depth there
    both = seen[:-1, :-1] & seen[:-1, 1:] & seen[1:, :-1]
    a, b, g = planes[..., 0, 0], planes[..., 0, 1], planes[..., 0, 2]
    np.testing.assert_allclose(a[both], 1.0 / vis.depth[:-1, :-1][both])
    np.testing.assert_allclose((a + b)[both], 1.0 / vis.depth[:-1, 1:][both])
    np.testing.assert_allclose((a + g)[both], 1.0 / vis.depth[1:, :-1][both])
    vertices, triangles = range_surface(vis.depth, vis.camera)
    assert len(triangles) == int(block.sum() + (seen[:-1, 1:] | seen[1:, :-1] | seen[1:, 1:]).sum())
    assert np.all(planes[~block][:, 0] == 0.0)  # a left-out triangle hides nothing


def test_march_finds_the_ray_cast_crossings(vis):
    starts, frames, uv = line_grids(40, 0)
    t, start_hidden = vis.march_line_grids(starts, frames, uv, LENGTH, step=0.0025, n_bisect=5)
    t_exact, hidden_exact = exact(vis, starts, frames, uv)
    np.testing.assert_array_equal(start_hidden.reshape(-1), hidden_exact)
    t = t.reshape(-1)
    found = np.isfinite(t_exact)
    assert 0.3 < found.mean() < 0.95  # the grids cross the box, its shadow and the table, and miss some of it
    agree = np.abs(np.where(np.isfinite(t), t, 1.0) - np.where(found, t_exact, 1.0)) <= 0.00125
    assert agree.mean() > 0.99


def test_bisection_bounds_the_error_by_the_step(vis):
    starts, frames, uv = line_grids(20, 1)
    t_exact, _ = exact(vis, starts, frames, uv)
    for step, n_bisect in ((0.005, 3), (0.0025, 6)):
        t, _ = vis.march_line_grids(starts, frames, uv, LENGTH, step=step, n_bisect=n_bisect)
        both = np.isfinite(t.reshape(-1)) & np.isfinite(t_exact)
        err = np.abs(t.reshape(-1)[both] - t_exact[both])
        # float32 ray casts: a few micrometres on top of the bisection's half interval
        assert np.quantile(err, 0.98) <= step / 2 ** (n_bisect + 1) + 2e-5


def test_a_line_that_misses_everything_has_no_crossing(vis):
    starts = np.array([[0.0, 0.3, 0.3]])  # above the table far to the side, pointing up: never behind anything
    frames = frames_from_normals(np.array([[0.0, 0.0, -1.0]]))
    t, hidden = vis.march_line_grids(starts, frames, np.zeros((1, 2)), LENGTH, step=0.0025)
    assert np.isinf(t[0, 0]) and not hidden[0, 0]


def test_a_window_for_a_box_answers_there_as_the_whole_view():
    points = observe(box_on_table(SIZE), EYE, target=[0, 0, SIZE / 2], pixels=600)
    whole = Visibility(points, EYE)
    starts, frames, uv = line_grids(20, 3)
    reach = 0.06 + np.abs(uv).max() * np.sqrt(2)
    box = np.stack([starts.min(axis=0) - reach, starts.max(axis=0) + reach])
    box[0, 2] = max(box[0, 2], 0.02)  # a window smaller than the whole view
    part = Visibility(points, EYE, box)
    assert part.depth.size < whole.depth.size
    inside = np.all((starts > box[0] + reach) & (starts < box[1] - reach), axis=1)
    t_whole, hidden_whole = whole.march_line_grids(starts[inside], frames[inside], uv, LENGTH, 0.0025)
    t_part, hidden_part = part.march_line_grids(starts[inside], frames[inside], uv, LENGTH, 0.0025)
    np.testing.assert_allclose(t_part, t_whole, atol=1e-9)
    assert np.array_equal(hidden_part, hidden_whole)
