"""Leaf → exemplar index of a random forest: the sets L_{m,t} of [Bohg16] §IV-D (eq. 9).

For every tree ``t`` and every node ``m`` of it, the training exemplars that ``forest.apply``
routes to ``m``, stored CSR-style so that a query's ``T`` leaves give their exemplars with
``T`` slices and no search:

- ``rows (T, n) int32``: per tree, the training rows sorted by the node they reach;
- ``offsets (Σ_t (nodes_t + 1),) int64``: per tree, ``nodes_t + 1`` CSR offsets into its row
  of ``rows`` (node ``m`` holds ``rows[t, offsets[base_t + m] : offsets[base_t + m + 1]]``;
  split nodes hold nothing);
- ``tree_base (T + 1,) int64``: where tree ``t``'s offsets start in ``offsets``;
- ``exemplar (n,) int32``: the store exemplar row (``exemplars/*.npy``) of each training row.

Simplification, named: a leaf holds every training exemplar ``forest.apply`` puts there, in-bag
or out-of-bag, each once (docs/methods/classify.md § Leaf index).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from sklearn.ensemble import RandomForestClassifier

from models_store.store import load_array, save_arrays

FILES = ("rows", "offsets", "tree_base", "exemplar")


@dataclass(frozen=True)
class LeafIndex:
    """The training exemplars in every node of every tree (see the module docstring for shapes)."""

    rows: np.ndarray
    offsets: np.ndarray
    tree_base: np.ndarray
    exemplar: np.ndarray

    @property
    def n_trees(self) -> int:
        return int(self.rows.shape[0])

    def members(self, tree: int, node: int) -> np.ndarray:
        """Store exemplar rows in node ``node`` of tree ``tree``, ``(k,)`` int32, ascending training row."""
        base = int(self.tree_base[tree]) + int(node)
        return self.exemplar[self.rows[tree, int(self.offsets[base]) : int(self.offsets[base + 1])]]

    def retrieve(self, leaves: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The retrieved set S ([Bohg16] eq. 9) of one query, with how many trees share each exemplar.

        Parameters
        ----------
        leaves : (T,) int
            The node the query reaches in each tree (one row of ``forest.apply``).

        Returns
        -------
        exemplar : (k,) int64
            Distinct store exemplar rows of ``∪_t L_{m*_t, t}``, ascending.
        shared : (k,) int64
            Number of the ``T`` leaves that hold each one (``Σ shared = Σ_t |L_{m*_t, t}|``).
        """
        leaves = np.asarray(leaves).reshape(-1)
        if len(leaves) != self.n_trees:
            raise ValueError(f"need one leaf per tree ({self.n_trees}), got {len(leaves)}")
        parts = [self.members(t, m) for t, m in enumerate(leaves)]
        exemplar, shared = np.unique(np.concatenate(parts).astype(np.int64), return_counts=True)
        return exemplar, shared.astype(np.int64)


def build_leaf_index(forest: RandomForestClassifier, X: np.ndarray, exemplar: np.ndarray | None = None) -> LeafIndex:
    """Index the training rows of ``forest`` by the node each tree routes them to.

    Parameters
    ----------
    forest : RandomForestClassifier
        Fitted on ``X``.
    X : (n, f) float
        The training features.
    exemplar : (n,) int, optional
        Store exemplar row of each training row (default: ``0 … n−1``).

    Returns
    -------
    LeafIndex
    """
    leaves = forest.apply(np.asarray(X, dtype=np.float32))  # (n, T) node ids
    n, T = leaves.shape
    exemplar = np.arange(n) if exemplar is None else np.asarray(exemplar)
    if exemplar.shape != (n,):
        raise ValueError(f"exemplar must be ({n},), got {exemplar.shape}")
    rows = np.empty((T, n), dtype=np.int32)
    offsets, base = [], [0]
    for t, estimator in enumerate(forest.estimators_):
        nodes = estimator.tree_.node_count
        rows[t] = np.argsort(leaves[:, t], kind="stable")
        offsets.append(np.concatenate([[0], np.cumsum(np.bincount(leaves[:, t], minlength=nodes))]))
        base.append(base[-1] + nodes + 1)
    return LeafIndex(
        rows=rows,
        offsets=np.concatenate(offsets).astype(np.int64),
        tree_base=np.asarray(base, dtype=np.int64),
        exemplar=exemplar.astype(np.int32),
    )


def save_leaf_index(index: LeafIndex, directory: Path) -> dict[str, str]:
    """Write the index's arrays as ``.npy`` under ``directory``; returns ``{file: sha256}``."""
    return save_arrays(Path(directory), {name: getattr(index, name) for name in FILES})


def load_leaf_index(directory: Path) -> LeafIndex:
    """Read an index written by :func:`save_leaf_index` (memory-mapped, no pickle)."""
    return LeafIndex(**{name: load_array(Path(directory) / f"{name}.npy") for name in FILES})
