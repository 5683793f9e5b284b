"""The prototype dictionary as served: each prototype's part, grasp, preshape and finger boxes.

A prototype ([Detry13] §III-D) is the centre part of one cluster with the grasp it came from.
Its *part frame* has the hand frame's axes and its origin at the part's centroid; the grasp is
the hand pose relative to the part, ``T_part_hand`` (a translation by minus the centroid), so a
fitted part pose ``T_cloud_part`` gives the grasp ``T_cloud_part · T_part_hand``.

On disk (:meth:`PrototypeDictionary.save`), no pickle: ``dictionary.npz`` (arrays) and
``dictionary.json`` (ids, preshape names, members, parameters). :class:`PrototypeModel` is
what the fit serves from: the dictionary with the store's hand and parameters, and each
prototype's kernel tabulated over the ROIs (:class:`KernelGrid`, what the fit's scene side reads).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from models_store.errors import StoreError
from workers.prototypes.similarity import SimilarityParams
from workers.shared.geometry import invert, matrix_to_pose, transform_points
from workers.shared.gripper import Gripper

ARRAYS = ("preshape", "roi", "standoff", "points", "normals", "offsets", "T_part_hand", "hand_boxes", "roi_box",
          "self_overlap", "cluster_size")


@dataclass(frozen=True)
class PrototypeDictionary:
    """k prototypes.

    Attributes
    ----------
    ids : list of str
        ``"<preshape name>/<cluster>"``.
    preshape_names : list of str
    preshape, roi : (k,) int
        Preshape index, ROI index (:data:`workers.prototypes.parts.ROI_NAMES`).
    standoff : (k,) float, metres
        TCP depth behind the surface of the preshape (the pre-grasp backs off by it).
    points, normals : (N, 3) float, metres, part frames
        All prototypes' points; prototype i's are ``offsets[i]:offsets[i+1]``.
    offsets : (k + 1,) int
    T_part_hand : (k, 4, 4) float
        The grasp relative to the part.
    hand_boxes : (k, 3, 2, 3) float, metres, hand frame
        Fingers and palm of the open hand (B of eq. 6), :meth:`workers.shared.gripper.Gripper.boxes`.
    roi_box : (k, 2, 3) float, metres, hand frame
        The ROI that cut the part.
    self_overlap : (k,) float
        E_{φ_P}[f_P] of each part (:mod:`workers.prototypes.similarity`), fit normaliser.
    cluster_size : (k,) int
    members : list of list of int
        Grasp-example indices of each cluster's parts.
    info : dict
        Examples (store rows, object ids), parameters, criterion curves: the JSON side.
    """

    ids: list[str]
    preshape_names: list[str]
    preshape: np.ndarray
    roi: np.ndarray
    standoff: np.ndarray
    points: np.ndarray
    normals: np.ndarray
    offsets: np.ndarray
    T_part_hand: np.ndarray
    hand_boxes: np.ndarray
    roi_box: np.ndarray
    self_overlap: np.ndarray
    cluster_size: np.ndarray
    members: list[list[int]]
    info: dict

    def __len__(self) -> int:
        return len(self.ids)

    def part(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Points and normals ``(n_i, 3)`` of prototype ``i``, part frame."""
        a, b = self.offsets[i], self.offsets[i + 1]
        return self.points[a:b], self.normals[a:b]

    def save(self, directory: Path) -> list[Path]:
        """Write ``dictionary.npz`` and ``dictionary.json`` into ``directory``; returns both paths."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        npz, doc = directory / "dictionary.npz", directory / "dictionary.json"
        np.savez(npz, **{k: np.asarray(getattr(self, k)) for k in ARRAYS})
        doc.write_text(json.dumps({"ids": self.ids, "preshape_names": self.preshape_names,
                                   "members": self.members, "info": self.info}, indent=1, sort_keys=True))
        return [npz, doc]

    @classmethod
    def load(cls, directory: Path) -> "PrototypeDictionary":
        """The dictionary written by :meth:`save` (StoreError when missing)."""
        directory = Path(directory)
        try:
            with np.load(directory / "dictionary.npz", allow_pickle=False) as data:
                arrays = {k: data[k] for k in ARRAYS}
            doc = json.loads((directory / "dictionary.json").read_text())
        except FileNotFoundError as exc:
            raise StoreError(f"{exc.filename}: missing (rebuild the store with `graspdb store build`)") from None
        return cls(ids=doc["ids"], preshape_names=doc["preshape_names"], members=doc["members"], info=doc["info"],
                   **arrays)

    def describe(self, i: int) -> dict:
        """The ``GET /v1/prototypes`` entry of prototype ``i`` (grasp as a pose in the part frame)."""

        position, orientation = matrix_to_pose(self.T_part_hand[i])
        points, _ = self.part(i)
        return {
            "id": self.ids[i],
            "preshape": self.preshape_names[int(self.preshape[i])],
            "roi": int(self.roi[i]),
            "cluster_size": int(self.cluster_size[i]),
            "members": [int(m) for m in self.members[i]],
            "member_examples": [self.info["examples"]["row"][m] for m in self.members[i]],
            "grasp": {"position": position.tolist(), "orientation": orientation.tolist()},
            "standoff": float(self.standoff[i]),
            "points": points.tolist(),
        }


#: Edge of the cells :class:`KernelGrid` tabulates the kernel on (metres): half the kernel's σ.
KERNEL_CELL = 0.0025


@dataclass(frozen=True)
class KernelGrid:
    """Each prototype's kernel ``exp(−d²/2σ²)`` to its nearest part point, tabulated in the hand frame.

    The grid spans the union of the dictionary's ROI boxes; a query reads the cell it falls in
    (cells are σ/2, so the distance is off by at most ``√3·cell/2`` ≈ 2.2 mm).

    Attributes
    ----------
    lo : (3,) float, metres, hand frame
        The grid's lowest corner.
    cell : float, metres
    values : (k, nx, ny, nz) float32
        Kernel values at the cell centres, 0 beyond the kernel's cutoff.
    """

    lo: np.ndarray
    cell: float
    values: np.ndarray

    def lookup(self, k: np.ndarray, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Kernel values ``(m,)`` of prototypes ``k (m,)`` at the points ``(x, y, z)`` (``(m,)`` each) of their hand frames.

        Points outside the grid read its nearest boundary cell.
        """
        flat = k.astype(np.int64)
        for axis, coordinate in enumerate((x, y, z)):  # ((k·nx + i)·ny + j)·nz + l
            n = self.values.shape[axis + 1]
            flat = flat * n + np.clip(((coordinate - self.lo[axis]) / self.cell).astype(np.int64), 0, n - 1)
        return self.values.ravel().take(flat)


def tabulate_kernels(dictionary: PrototypeDictionary, sigma: float, cutoff: float, cell: float = KERNEL_CELL) -> KernelGrid:
    """:class:`KernelGrid` of every prototype's points (σ, cutoff in σ, as the fit's kernel)."""
    lo, hi = dictionary.roi_box[:, 0].min(axis=0), dictionary.roi_box[:, 1].max(axis=0)
    shape = np.ceil((hi - lo) / cell).astype(np.int64)
    axes = [lo[i] + (np.arange(shape[i]) + 0.5) * cell for i in range(3)]
    centres = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    values = np.empty((len(dictionary), *shape), dtype=np.float32)
    for i in range(len(dictionary)):
        points, _ = dictionary.part(i)
        d, _ = cKDTree(transform_points(invert(dictionary.T_part_hand[i]), points)).query(
            centres, distance_upper_bound=cutoff * sigma)
        values[i] = np.exp(-0.5 * (d / sigma) ** 2).reshape(shape)  # exp(-inf) = 0 beyond the cutoff
    return KernelGrid(lo, cell, values)


@dataclass(frozen=True)
class PrototypeModel:
    """What the fit serves from: the dictionary and the parameters it was built with.

    Attributes
    ----------
    dictionary : PrototypeDictionary
    gripper : Gripper
    similarity : SimilarityParams
    min_points : int
        Fewest observed object points a fit accepts (the parts' ``min_points``).
    table_clearance : float, metres
        Where the guarded approach stops above the table (the store's labeller parameter).
    kernel_grid : KernelGrid
        Every prototype's kernel tabulated (:func:`tabulate_kernels`), what the fit's scene side reads.
    """

    dictionary: PrototypeDictionary
    gripper: Gripper
    similarity: SimilarityParams
    min_points: int
    table_clearance: float
    kernel_grid: KernelGrid = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        # tabulated when the model loads (~0.4 s for 18 prototypes), not in a request
        object.__setattr__(self, "kernel_grid", tabulate_kernels(self.dictionary, self.similarity.kernel_sigma,
                                                                 self.similarity.cutoff))
