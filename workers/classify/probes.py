"""Probe-pair depth features of templates, with rolls by rotated probes ([Bohg16] §IV-B, eq. 5–7).

``n`` pairs of probes ``(u_i, v_i)`` are drawn once, uniformly inside the template disk, and
shared by all channels and all data: ``φ_ij = C_j(u_i) − C_j(v_i)`` (eq. 5), stacked per channel
(eq. 6) and over the channels surface, occlusion, free (eq. 7), a ``3n``-vector.

A roll of the hand by ``θ`` rotates the template: the rolled template's cell ``p`` shows the
base template at ``R(θ) p``. So the features of every roll come from the one extracted
template by sampling it at rotated probe positions (nearest cell) — no re-extraction.
Probes are drawn within ``cells/2 − 1`` cells of the centre so that every rotated probe still
rounds to a cell inside the disk.
"""
from __future__ import annotations

import numba
import numpy as np

from workers.jit import parallel_kernel
from workers.shared.geometry import roll_matrices


def sample_probe_pairs(n_pairs: int, cells: int, rng: np.random.Generator) -> np.ndarray:
    """Probe pairs uniform in the disk.

    Returns
    -------
    (n_pairs, 2, 2) float
        ``[pair, probe (u or v), (x, y)]`` in cell units relative to the template centre.
    """
    radius = cells / 2.0 - 1.0
    r = radius * np.sqrt(rng.uniform(size=(n_pairs, 2)))
    a = rng.uniform(0.0, 2.0 * np.pi, size=(n_pairs, 2))
    return np.stack([r * np.cos(a), r * np.sin(a)], axis=-1)


def probe_cells(pairs: np.ndarray, cells: int, n_rolls: int) -> np.ndarray:
    """Flat cell indices (``row * cells + col``) of every probe under every roll.

    Parameters
    ----------
    pairs : (n, 2, 2) float
        From :func:`sample_probe_pairs`.
    cells : int
    n_rolls : int

    Returns
    -------
    (n_rolls, n, 2) int64
    """
    R = roll_matrices(n_rolls)[:, :2, :2]
    xy = np.einsum("rij,npj->rnpi", R, pairs)
    col = np.floor(xy[..., 0] + cells / 2.0).astype(np.int64)
    row = np.floor(xy[..., 1] + cells / 2.0).astype(np.int64)
    return np.clip(row, 0, cells - 1) * cells + np.clip(col, 0, cells - 1)


def probe_features(templates: np.ndarray, pairs: np.ndarray, n_rolls: int = 8) -> np.ndarray:
    """Feature vectors Φ ([Bohg16] eq. 5–7) for every template and roll.

    Parameters
    ----------
    templates : (g, 3, cells, cells) float
        Base templates (roll 0) from :func:`workers.classify.templates.extract_templates` (differences
        taken in float32).
    pairs : (n, 2, 2) float
        Probe pairs (manifest).
    n_rolls : int

    Returns
    -------
    (g, n_rolls, 3 * n) float32
        ``[φ_sur, φ_occ, φ_free]`` per roll.
    """
    g, k, c, _ = templates.shape
    flat = np.ascontiguousarray(templates, dtype=np.float32).reshape(g, k, c * c)
    idx = probe_cells(pairs, c, n_rolls)  # (r, n, 2)
    out = np.empty((g, n_rolls, k * len(pairs)), dtype=np.float32)
    _probe_differences(flat, idx, out)
    return out


@parallel_kernel
def _probe_differences(flat: np.ndarray, idx: np.ndarray, out: np.ndarray) -> None:
    """``out[g, r, j·n + i] = flat[g, j, idx[r, i, 0]] − flat[g, j, idx[r, i, 1]]`` (eq. 5–7), one gather, no temporaries."""
    n = idx.shape[1]
    for g in numba.prange(flat.shape[0]):
        for r in range(idx.shape[0]):
            for j in range(flat.shape[1]):
                for i in range(n):
                    out[g, r, j * n + i] = flat[g, j, idx[r, i, 0]] - flat[g, j, idx[r, i, 1]]
