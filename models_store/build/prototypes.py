"""Store stage ``prototypes``: learn the [Detry13] dictionary from the store's grasps.

Grasp examples (workers.prototypes.examples) → part candidates (.parts) → the dissimilarity
matrix per preshape (.similarity, eq. 1–4) → clustering (.dictionary, eq. 5) → prototypes
(.model). The files it writes and their loader: workers.prototypes.artifacts; steps and files:
docs/methods/prototypes.md. A seed gives identical arrays.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from models_store.errors import StoreError
from models_store.store import Store
from workers.prototypes.artifacts import CANDIDATES_FILE, STAGE
from workers.prototypes.dictionary import Clustering, cluster_parts
from workers.prototypes.examples import GraspExamples, select_examples
from workers.prototypes.model import PrototypeDictionary
from workers.prototypes.parts import ROI_NAMES, Part, PartParams, cut_parts, default_rois, sample_surface
from workers.prototypes.similarity import SimilarityParams, density, dissimilarity_matrix
from workers.shared.gripper import Gripper


def part_candidates(store: Store, examples: GraspExamples, rois: np.ndarray, params: PartParams,
                    rng: np.random.Generator) -> list[Part]:
    """Every example's parts (each object's surface sampled once), example order."""
    surfaces: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    parts = []
    for i, object_id in enumerate(examples.object_id):
        if object_id not in surfaces:
            surfaces[object_id] = sample_surface(store.load_mesh(str(object_id)), params.spacing, rng)
        parts += cut_parts(i, *surfaces[object_id], examples.T_object_hand[i], rois, params, rng)
    return parts


#: Fewest and most clusters per preshape the eigengap chooses among: with the two preshapes a
#: dictionary of 16–24 prototypes, the most the whole dictionary can be fitted to one snapshot in
#: under 2 s (bench_prototypes.md) and about 8 examples a prototype (docs/methods/prototypes.md).
MIN_CLUSTERS, MAX_CLUSTERS = 8, 12


def prototypes_of(parts: list[Part], clustering: Clustering, densities: list, gripper: Gripper,
                  rois: np.ndarray, examples: GraspExamples, standoffs: np.ndarray) -> list[dict]:
    """One prototype record per cluster centre (part frame = hand axes at the part centroid), with its example's stand-off."""
    out = []
    for c, centre in enumerate(clustering.centres):
        part = parts[centre]
        centroid = part.points.mean(axis=0)
        T_part_hand = np.eye(4)
        T_part_hand[:3, 3] = -centroid
        out.append({
            "cluster": c, "roi": part.roi, "points": part.points - centroid, "normals": part.normals,
            "T_part_hand": T_part_hand, "hand_boxes": gripper.boxes(), "roi_box": rois[part.roi],
            "self_overlap": densities[centre].self_overlap,
            "standoff_index": int(examples.standoff[part.example]),
            "standoff": float(standoffs[examples.standoff[part.example]]),
            "members": sorted({int(parts[j].example) for j in np.flatnonzero(clustering.labels == c)}),
            "size": int((clustering.labels == c).sum()),
        })
    return out


def learn_dictionary(store: Store, n_per_preshape: int, seed: int, *, sim: SimilarityParams = SimilarityParams(),
                     part_params: PartParams = PartParams(), n_jobs: int = 2,
                     progress: bool = False) -> tuple[PrototypeDictionary, dict[str, np.ndarray]]:
    """The dictionary of a store and the candidate arrays (module docstring).

    Returns
    -------
    dictionary : PrototypeDictionary
    candidates : dict of arrays
        ``example``, ``roi``, ``preshape`` (c,) int; per preshape s: ``D_<s>`` (c_s, c_s),
        ``labels_<s>``, ``embedding_<s>`` (c_s, 2), ``centres_<s>``, ``index_<s>`` (rows of the
        candidate arrays), ``k_<s>``, ``eigengap_<s>``, ``silhouette_<s>``.
    """
    gripper = Gripper.from_dict(store.manifest["gripper"])
    rois = default_rois(gripper)
    examples = select_examples(store, n_per_preshape, seed)
    if not len(examples):
        raise StoreError(f"{store.path}: no positive grasp of probability ≥ 0.9 on a train object: no examples")
    rng = np.random.default_rng(np.random.SeedSequence([seed, 9, 2]))
    parts = part_candidates(store, examples, rois, part_params, rng)
    densities = [density(p.points, sim, rng) for p in parts]
    preshape = np.array([examples.preshape[p.example] for p in parts], dtype=np.int64)
    candidates = {"example": np.array([p.example for p in parts], dtype=np.int64),
                  "roi": np.array([p.roi for p in parts], dtype=np.int64), "preshape": preshape}
    records, curves = [], {}
    standoffs = np.asarray(store.manifest["standoffs"], dtype=np.float64)
    t_similarity = 0.0
    for s in tqdm(np.unique(preshape), desc="store: prototypes", unit="preshape", disable=not progress):
        index = np.flatnonzero(preshape == s)
        mine = [parts[j] for j in index]
        t0 = time.perf_counter()
        D = dissimilarity_matrix([densities[j] for j in index], sim, seed=seed + int(s), n_jobs=n_jobs)
        t_similarity += time.perf_counter() - t0
        clustering = cluster_parts(D, seed, max_clusters=MAX_CLUSTERS, min_clusters=MIN_CLUSTERS)
        for r in prototypes_of(mine, clustering, [densities[j] for j in index], gripper, rois, examples, standoffs):
            records.append(r | {"preshape": int(s)})
        candidates |= {f"D_{s}": D, f"labels_{s}": clustering.labels, f"embedding_{s}": clustering.embedding[:, :2],
                       f"centres_{s}": clustering.centres, f"index_{s}": index, f"k_{s}": clustering.candidates_k,
                       f"eigengap_{s}": clustering.eigengap, f"silhouette_{s}": clustering.silhouette,
                       f"eigenvalues_{s}": clustering.eigenvalues}
        curves[examples.preshape_names[s]] = {"k": clustering.candidates_k.tolist(),
                                              "eigengap": clustering.eigengap.tolist(),
                                              "chosen": clustering.n_clusters}
    sizes = [len(r["points"]) for r in records]
    dictionary = PrototypeDictionary(
        ids=[f"{examples.preshape_names[r['preshape']]}/{r['cluster']}" for r in records],
        preshape_names=list(examples.preshape_names),
        preshape=np.array([r["preshape"] for r in records], dtype=np.int64),
        roi=np.array([r["roi"] for r in records], dtype=np.int64),
        standoff=np.array([r["standoff"] for r in records]),
        points=np.concatenate([r["points"] for r in records]),
        normals=np.concatenate([r["normals"] for r in records]),
        offsets=np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64),
        T_part_hand=np.stack([r["T_part_hand"] for r in records]),
        hand_boxes=np.stack([r["hand_boxes"] for r in records]),
        roi_box=np.stack([r["roi_box"] for r in records]),
        self_overlap=np.array([r["self_overlap"] for r in records]),
        cluster_size=np.array([r["size"] for r in records], dtype=np.int64),
        members=[r["members"] for r in records],
        info={"examples": {"row": examples.row.tolist(), "object_id": examples.object_id.tolist(),
                           "category": examples.category.tolist(), "preshape": examples.preshape.tolist(),
                           "standoff": examples.standoff.tolist()},
              "standoff_index": [r["standoff_index"] for r in records],
              "criterion": f"eigengap of the normalised Laplacian, {MIN_CLUSTERS} ≤ k ≤ {MAX_CLUSTERS} per preshape",
              "curves": curves,
              "similarity_seconds": round(t_similarity, 1),
              "similarity": sim.to_dict(), "parts": part_params.to_dict(),
              "rois": {name: {"min": rois[k, 0].tolist(), "max": rois[k, 1].tolist()} for k, name in enumerate(ROI_NAMES)}},
    )
    return dictionary, candidates


def prototypes_stage(root: Path, config, manifest: dict, progress: bool) -> dict:
    """The store-build stage (``models_store.build.pipeline.Stage``): learn and write the dictionary.

    Returns
    -------
    dict
        The manifest's ``models.prototypes`` entry: examples, candidates and prototypes per
        preshape, ROIs per preshape, part / similarity parameters, criterion, similarity seconds,
        files (:func:`models_store.build.pipeline.run_stage` adds the stage's seconds).
    """
    store = Store(root, manifest)
    dictionary, candidates = learn_dictionary(store, config.profile.prototype_examples, config.seed,
                                              progress=progress)
    out = Path(root) / STAGE
    written = dictionary.save(out)
    np.savez(out / CANDIDATES_FILE, **candidates)
    names = dictionary.preshape_names
    info = dictionary.info
    return {
        "examples_per_preshape": {n: int(np.sum(np.asarray(info["examples"]["preshape"]) == s)) for s, n in enumerate(names)},
        "candidates_per_preshape": {n: int(np.sum(candidates["preshape"] == s)) for s, n in enumerate(names)},
        "prototypes_per_preshape": {n: int(np.sum(dictionary.preshape == s)) for s, n in enumerate(names)},
        "preshapes": names,
        "rois": {n: info["rois"] for n in names},
        "parts": info["parts"],
        "similarity": info["similarity"],
        "criterion": info["criterion"],
        "objects_per_preshape": {n: len({o for o, q in zip(info["examples"]["object_id"], info["examples"]["preshape"])
                                         if q == s}) for s, n in enumerate(names)},
        "similarity_seconds": info["similarity_seconds"],
        "files": sorted(p.relative_to(root).as_posix() for p in [*written, out / CANDIDATES_FILE]),
    }

