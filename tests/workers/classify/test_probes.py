"""Probe-pair features: the eq. 5 differences, and rolls that agree with re-extraction."""
import numpy as np

from tests.scenes import box_on_table, observe
from workers.classify.probes import probe_cells, probe_features, sample_probe_pairs
from workers.classify.templates import TemplateSpec, extract_templates
from workers.shared.geometry import frames_from_normals, roll_matrices
from workers.shared.visibility import Visibility

SPEC = TemplateSpec()


def test_probes_lie_inside_the_disk_under_every_roll():
    pairs = sample_probe_pairs(300, 48, np.random.default_rng(1))
    assert pairs.shape == (300, 2, 2)
    cells = probe_cells(pairs, 48, 8)
    disk = SPEC.disk().ravel()
    assert disk[cells].all()


def test_feature_is_difference_of_probe_cells():
    rng = np.random.default_rng(2)
    templates = rng.normal(size=(3, 3, 48, 48)).astype(np.float32)
    pairs = sample_probe_pairs(300, 48, rng)
    phi = probe_features(templates, pairs, n_rolls=8)
    assert phi.shape == (3, 8, 900)
    idx = probe_cells(pairs, 48, 8)
    flat = templates.reshape(3, 3, -1)
    # roll 3, channel occlusion (1), pair 17 of template 2: C(u) − C(v) ([Bohg16] eq. 5)
    a, b = idx[3, 17]
    assert phi[2, 3, 300 + 17] == flat[2, 1, a] - flat[2, 1, b]


def test_quarter_turn_roll_equals_rotating_the_template_exactly():
    """With 4 rolls, roll 1 samples the base template turned by 90°: an exact grid symmetry."""
    rng = np.random.default_rng(3)
    base = rng.normal(size=(1, 3, 48, 48)).astype(np.float32)
    pairs = sample_probe_pairs(300, 48, rng)
    rolled = probe_features(base, pairs, n_rolls=4)[0, 1]
    # the rolled template's cell p shows the base at R(90°) p: rotate the image accordingly
    turned = np.rot90(base, k=1, axes=(2, 3)).copy()  # T'[i, j] = T[j, n − 1 − i]
    np.testing.assert_array_equal(rolled, probe_features(turned, pairs, n_rolls=4)[0, 0])


def test_rolled_features_match_re_extraction_in_the_rolled_frame():
    """Features of roll j ≈ features of a template re-extracted with x turned by j·45°."""
    eye = np.array([0.7, 0.2, 0.45])
    points = observe(box_on_table(0.07), eye, target=[0, 0, 0.035], pixels=500)
    vis = Visibility(points, eye)
    origin = np.array([[0.01, 0.0, 0.07]])
    base = frames_from_normals(np.array([[0.0, 0.0, 1.0]]))
    pairs = sample_probe_pairs(300, 48, np.random.default_rng(4))
    phi_rolls = probe_features(extract_templates(points, origin, base, vis, SPEC), pairs, 8)[0]
    for j in (1, 2, 3):
        frame_j = base @ roll_matrices(8)[j]
        phi_j = probe_features(extract_templates(points, origin, frame_j, vis, SPEC), pairs, 8)[0, 0]
        close = np.abs(phi_rolls[j] - phi_j) < SPEC.cell_size
        assert close.mean() > 0.9, (j, close.mean())
        assert np.corrcoef(phi_rolls[j], phi_j)[0, 1] > 0.9
