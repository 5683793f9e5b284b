"""Collaborative fusion of grasp evaluations over object representations ([Brook11] §II-B, eq. 1).

    C(s|g, o) = Σ_{r ∈ R} C(r|o) · C(s|g, r)                                (eq. 1)

Every representation proposes candidates (at least one must, §II-B), the candidates are pooled,
and every representation scores every pooled candidate. A representation is anything with the
:class:`Representation` attributes, so a new one joins by being built
(:mod:`workers.fusion.representations`), without a change here. Poses are in the table frame.

Beyond the paper (docs/methods/fusion.md § Fusion): all C(r|o) are divided by their sum, so eq. 1
stays a convex combination; a representation with no information near a grasp abstains (its
``evaluate`` gives NaN), as does one of negligible weight (``MIN_WEIGHT``), and the weights of
that grasp's sum are renormalised over those that speak.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class Candidates:
    """Grasps one representation proposes.

    Attributes
    ----------
    poses : (m, 4, 4) float — hand frames at closing, table frame
    depth : (m,) float, metres — TCP depth behind the surface the hand approaches (pre-grasp)
    sources : list of dict, (m,) — the store ids each came from (``{"object_id", "grasp"}`` …)
    """

    poses: np.ndarray
    depth: np.ndarray
    sources: list

    @classmethod
    def empty(cls) -> "Candidates":
        return cls(np.zeros((0, 4, 4)), np.zeros(0), [])


class Representation(Protocol):
    """One interpretation r of the observation.

    Attributes
    ----------
    name : str — the group it reports under in ``contributions`` ("cluster", "recognition", …)
    key : str — unique among the representations of one plan ("recognition:mug-0007")
    confidence : float — C(r|o) before the normalisation of the module text
    """

    name: str
    key: str
    confidence: float

    def propose(self) -> Candidates:
        """Its candidate grasps (may be empty)."""

    def evaluate(self, poses: np.ndarray) -> np.ndarray:
        """C(s|g, r) of table-frame ``poses (m, 4, 4)``, ``(m,)`` in [0, 1]; NaN where it abstains."""


@dataclass(frozen=True)
class Fused:
    """Pooled candidates with their fused confidence.

    Attributes
    ----------
    poses : (m, 4, 4) float, table frame
    depth : (m,) float
    sources : list of dict, (m,) — with ``"representation"``: which one proposed it
    confidence : (m,) float — C(s|g, o), eq. 1 over the representations that speak (0: none does)
    contributions : dict name -> (m,) float — Σ over that group's r of v_r C(s|g, r); they sum to ``confidence``
    evaluations : dict key -> (m,) float — every representation's own C(s|g, r), NaN where it abstains
    weights : dict key -> float — normalised confidence w_r of each representation
    shares : dict key -> (m,) float — v_r = w_r / Σ_{r' speaks} w_r' where r speaks, else 0
    score : (m,) float or None — the calibrated success probability (set by the planner)
    """

    poses: np.ndarray
    depth: np.ndarray
    sources: list
    confidence: np.ndarray
    contributions: dict = field(default_factory=dict)
    evaluations: dict = field(default_factory=dict)
    weights: dict = field(default_factory=dict)
    shares: dict = field(default_factory=dict)
    score: np.ndarray | None = None

    def ranked(self) -> np.ndarray:
        """Candidate indices by ``score`` (by ``confidence`` while there is none), best first (ties: pool order)."""
        key = self.confidence if self.score is None else self.score
        return np.lexsort((np.arange(len(key)), -key))


#: A representation whose normalised C(r|o) is below this is not evaluated (it abstains): its
#: terms would move eq. 1 by less than 0.1 % (the 4th and 5th recognition hypotheses, mostly).
MIN_WEIGHT = 1e-3


def normalised_weights(representations: list[Representation]) -> dict[str, float]:
    """``{key: C(r|o) / Σ C}`` (module text); all zero when every confidence is zero."""
    raw = {r.key: max(float(r.confidence), 0.0) for r in representations}
    total = sum(raw.values())
    return {k: (v / total if total > 0 else 0.0) for k, v in raw.items()}


def pool(representations: list[Representation]) -> tuple[Candidates, list[str]]:
    """Every representation's proposals concatenated, and the proposer key of each."""
    parts = [(r, r.propose()) for r in representations]
    parts = [(r, c) for r, c in parts if len(c.poses)]
    if not parts:
        return Candidates.empty(), []
    poses = np.concatenate([c.poses for _, c in parts])
    depth = np.concatenate([c.depth for _, c in parts])
    sources = [{"representation": r.name, **s} for r, c in parts for s in c.sources]
    return Candidates(poses, depth, sources), [r.key for r, c in parts for _ in c.sources]


def fuse(representations: list[Representation]) -> Fused:
    """Pool the candidates and score each by every representation that speaks of it (eq. 1, module text)."""
    candidates, _ = pool(representations)
    weights = normalised_weights(representations)
    m = len(candidates.poses)
    evaluations = {r.key: (np.asarray(r.evaluate(candidates.poses), dtype=np.float64)
                           if m and weights[r.key] >= MIN_WEIGHT else np.full(m, np.nan))
                   for r in representations}
    speaking = sum((np.isfinite(v) * weights[k] for k, v in evaluations.items()), np.zeros(m))
    shares = {k: np.where(np.isfinite(v) & (speaking > 0), weights[k] / np.where(speaking > 0, speaking, 1.0), 0.0)
              for k, v in evaluations.items()}
    confidence = np.zeros(m)
    contributions: dict[str, np.ndarray] = {}
    for r in representations:
        part = shares[r.key] * np.nan_to_num(evaluations[r.key], nan=0.0)
        contributions[r.name] = contributions.get(r.name, np.zeros(m)) + part
        confidence += part
    return Fused(candidates.poses, candidates.depth, candidates.sources, confidence, contributions,
                 evaluations, weights, shares)
