"""eq. 5–6: the cluster takes 1 − max P, the hypotheses share max P by their relative P."""
from __future__ import annotations

import numpy as np
import pytest

from workers.fusion.hypotheses import confidences


def test_eq_5_and_6_on_hand_made_probabilities():
    c_cluster, c = confidences(np.array([0.8, 0.2, 0.0]))
    assert c_cluster == pytest.approx(0.2)
    np.testing.assert_allclose(c, [0.64, 0.16, 0.0])
    assert c_cluster + c.sum() == pytest.approx(1.0)


def test_number_of_results_does_not_change_the_total():
    assert confidences([0.6])[1].sum() == pytest.approx(confidences([0.6, 0.3, 0.3, 0.3])[1].sum())


def test_without_hypotheses_the_cluster_holds_everything():
    c_cluster, c = confidences([])
    assert c_cluster == 1.0 and len(c) == 0
