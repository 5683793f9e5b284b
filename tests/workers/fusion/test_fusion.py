"""eq. 1 on hand-made representations: pooled candidates, every representation scores every one."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from workers.fusion.fusion import Candidates, fuse, normalised_weights
from workers.shared.geometry import compose


def poses(xs) -> np.ndarray:
    return compose(np.broadcast_to(np.eye(3), (len(xs), 3, 3)), np.column_stack([xs, np.zeros((len(xs), 2))]))


@dataclass
class Linear:
    """A representation whose C(s|g, r) is a known function of x; proposes given xs."""

    name: str
    key: str
    confidence: float
    xs: tuple
    slope: float

    def propose(self) -> Candidates:
        return Candidates(poses(np.asarray(self.xs, float)), np.zeros(len(self.xs)),
                          [{"object_id": f"{self.key}-{i}"} for i in range(len(self.xs))])

    def evaluate(self, p: np.ndarray) -> np.ndarray:
        return np.clip(0.5 + self.slope * p[:, 0, 3], 0, 1)


def test_eq_1_weighted_sum_over_representations_with_hand_made_confidences():
    a = Linear("cluster", "cluster", 0.25, (0.0, 0.1), slope=1.0)
    b = Linear("recognition", "recognition:x", 0.75, (0.2,), slope=-1.0)
    fused = fuse([a, b])
    x = np.array([0.0, 0.1, 0.2])
    expected = 0.25 * (0.5 + x) + 0.75 * (0.5 - x)
    np.testing.assert_allclose(fused.confidence, expected)
    np.testing.assert_allclose(fused.contributions["cluster"] + fused.contributions["recognition"], expected)
    assert [s["representation"] for s in fused.sources] == ["cluster", "cluster", "recognition"]
    assert fused.sources[2]["object_id"] == "recognition:x-0"
    assert fused.ranked().tolist() == [0, 1, 2]


def test_group_contribution_sums_its_hypotheses():
    reps = [Linear("recognition", f"recognition:{i}", 0.5, (0.0,), slope=0.0) for i in range(2)]
    fused = fuse(reps)
    assert fused.contributions["recognition"][0] == pytest.approx(0.5)
    assert fused.confidence[0] == pytest.approx(0.5)


def test_confidences_beyond_the_paper_are_normalised_with_the_rest():
    w = normalised_weights([Linear("cluster", "cluster", 0.2, (), 0), Linear("recognition", "r", 0.8, (), 0),
                            Linear("classify", "classify", 0.5, (), 0)])
    assert w == pytest.approx({"cluster": 0.2 / 1.5, "r": 0.8 / 1.5, "classify": 0.5 / 1.5})


def test_a_new_representation_joins_without_changes_e_g_prototypes():
    proto = Linear("prototypes", "prototypes", 1.0, (0.05,), slope=2.0)
    fused = fuse([Linear("cluster", "cluster", 1.0, (), 0.0), proto])
    assert set(fused.contributions) == {"cluster", "prototypes"}
    assert fused.sources == [{"representation": "prototypes", "object_id": "prototypes-0"}]
    assert fused.confidence[0] == pytest.approx(0.5 * 0.5 + 0.5 * 0.6)


def test_nothing_proposed_gives_an_empty_pool():
    fused = fuse([Linear("cluster", "cluster", 1.0, (), 0.0)])
    assert len(fused.confidence) == 0


@dataclass
class Abstaining(Linear):
    """Speaks only of grasps with x below ``reach`` (NaN beyond: it knows nothing there)."""

    reach: float = 0.05

    def evaluate(self, p: np.ndarray) -> np.ndarray:
        return np.where(p[:, 0, 3] < self.reach, super().evaluate(p), np.nan)


def test_a_representation_without_information_abstains_and_the_others_weights_are_renormalised():
    a = Linear("cluster", "cluster", 0.25, (0.0, 0.1), slope=1.0)
    b = Abstaining("classify", "classify", 0.75, (), slope=-1.0)
    fused = fuse([a, b])
    # x = 0: both speak, 0.25·0.5 + 0.75·0.5; x = 0.1: classify abstains, the cluster alone speaks
    np.testing.assert_allclose(fused.confidence, [0.5, 0.6])
    np.testing.assert_allclose(fused.shares["classify"], [0.75, 0.0])
    np.testing.assert_allclose(fused.shares["cluster"], [0.25, 1.0])
    assert np.isnan(fused.evaluations["classify"][1]) and fused.contributions["classify"][1] == 0.0
    np.testing.assert_allclose(fused.contributions["cluster"] + fused.contributions["classify"], fused.confidence)


def test_ranked_follows_the_score_once_there_is_one():
    from dataclasses import replace

    fused = fuse([Linear("cluster", "cluster", 1.0, (0.0, 0.1, 0.2), slope=1.0)])
    assert fused.ranked().tolist() == [2, 1, 0]
    assert replace(fused, score=np.array([0.9, 0.1, 0.5])).ranked().tolist() == [0, 2, 1]
