"""Shared by the [Bohg16] evaluations (``grid``, ``classify``, ``shape``, ``topgrasp``).

The store's exemplars and their probe features (computed once per run), the train / test rows
of one object set and stand-off, binary-classification scores, and the output conventions:
a markdown file and PNG figures under ``docs/results/`` (matplotlib's Agg backend).

Seeds: an evaluation's ``--seed``/``--seeds`` are the forests' ``random_state`` and the
samplers' seeds; nothing draws from an unseeded generator.
"""
from __future__ import annotations

import argparse
import json
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np
from sklearn.metrics import roc_auc_score, roc_curve
from tqdm import tqdm

from graspdb.settings import REPO_ROOT, get_settings
from models_store.build.forests import CALIBRATION_FOLDS, Scorer, cross_fitted_calibration
from models_store.exemplars import ExemplarTable, exemplar_table
from models_store.store import Store
from workers.classify.calibration import Calibration
from workers.classify.forest import exemplar_features

RESULTS_DIR = REPO_ROOT / "docs" / "results"


def add_arguments(parser: argparse.ArgumentParser, *, seeds: Sequence[int] | None = None) -> None:
    """``--store``, ``--out``, ``--quick`` and either ``--seeds`` (when ``seeds`` is given) or ``--seed``."""
    parser.add_argument("--store", type=Path, default=None,
                        help="store directory (default: $GRASPDB_STORE or models_store/data/<profile>)")
    parser.add_argument("--out", type=Path, default=RESULTS_DIR, help="output directory (docs/results)")
    parser.add_argument("--quick", action="store_true", help="small settings for a smoke run")
    if seeds is None:
        parser.add_argument("--seed", type=int, default=0, help="seed of forests and samplers (0)")
    else:
        parser.add_argument("--seeds", type=int, nargs="+", default=list(seeds),
                            help=f"forest seeds, results averaged ({' '.join(map(str, seeds))})")


def add_judge_argument(parser: argparse.ArgumentParser, what: str) -> None:
    """``--judge labeller|physics``: with physics, ``what`` (the served first grasp of each scene …)
    also runs as a MuJoCo trial (``graspdb eval physics``) beside the labeller's judgement."""
    parser.add_argument("--judge", choices=("labeller", "physics"), default="labeller",
                        help=f"physics: also run {what} as a MuJoCo trial (graspdb eval physics) and report its "
                             "success beside the labeller's (<name>_physics.*)")


def add_scene_arguments(parser: argparse.ArgumentParser, poses: int, views: int) -> None:
    """``--poses`` and ``--views`` of the evaluations on :func:`rendered_scenes`."""
    parser.add_argument("--poses", type=int, default=poses, help=f"resting poses per object ({poses})")
    parser.add_argument("--views", type=int, default=views, help=f"viewpoints per pose ({views})")


def open_store(path: Path | None) -> Store:
    """The verified store at ``path`` (default: the settings' store)."""
    return Store.open(Path(path) if path is not None else get_settings().store_path())


@dataclass(frozen=True)
class Data:
    """A store's exemplars with the probe features of every row.

    Attributes
    ----------
    store : Store
    table : ExemplarTable
    X : (e, 900) float32
        :func:`workers.classify.forest.exemplar_features` of every exemplar row.
    """

    store: Store
    table: ExemplarTable
    X: np.ndarray

    def rows(self, eval_set: str, split: str) -> np.ndarray:
        """Exemplar rows of a set (``"all"`` = small ∪ medium ∪ large) and split, ``(k,)`` int64."""
        return self.table.rows(eval_set, split)

    def executable(self, rows: np.ndarray, standoff: int) -> np.ndarray:
        """The ``rows`` whose grasp at stand-off index ``standoff`` the guarded approach can execute."""
        rows = np.asarray(rows)
        return rows[np.isfinite(np.asarray(self.table.depth[rows, standoff]))]

    def labels(self, rows: np.ndarray, standoff: int) -> np.ndarray:
        """Binary labels ``(k,)`` uint8 of ``rows`` at stand-off index ``standoff``."""
        return np.asarray(self.table.label[rows, standoff])

    def held_out_calibration(self, standoff: int, seed: int, scorer: Scorer | None = None) -> Calibration:
        """The isotonic map of stand-off ``standoff`` as the evaluations serve it: cross-fitted as
        the store's is (:func:`models_store.build.forests.cross_fitted_calibration`, object folds of
        ``seed``), the model (``scorer``, default the store's fold forests) fitted on train-split rows, the map
        on the train and validation objects' executable grasps: the test objects stay unseen.
        """
        split = self.table.object_split[self.table.object]
        return cross_fitted_calibration(self.X, np.asarray(self.table.label[:, standoff]), np.asarray(self.table.object),
                                        np.flatnonzero(split == "train"), self.calibration_rows(standoff), seed,
                                        CALIBRATION_FOLDS, scorer=scorer)

    def calibration_rows(self, standoff: int) -> np.ndarray:
        """The rows :meth:`held_out_calibration` fits its map on: the train and validation objects'
        executable grasps at stand-off index ``standoff``, ``(k,)`` int64."""
        split = self.table.object_split[self.table.object]
        return self.executable(np.flatnonzero(split != "test"), standoff)


def relabelled(data: Data, params, rng: np.random.Generator, progress: bool = True) -> Data:
    """``data`` with every executable exemplar grasp labelled again under labeller ``params``.

    Each grasp keeps the store's pose (where its guarded approach stopped) and is judged on its
    object's mesh in its view's resting pose by :class:`models_store.build.labeller.GraspLabeller` with
    ``params`` (robust label, perturbations from ``rng``); unreachable grasps stay failures. The
    store is not changed: this is how an evaluation asks what other labels (another contact
    model) would give, seconds for the ``small`` store's 262,144 grasps.

    Parameters
    ----------
    data : Data
    params : LabelParams
    rng : np.random.Generator
    progress : bool
        A progress bar over the objects.

    Returns
    -------
    Data
        The same store, features and rows, with ``table.label`` replaced.
    """
    from models_store.build.labeller import GraspLabeller
    from workers.shared.gripper import Gripper

    table, store = data.table, data.store
    gripper = Gripper.from_dict(store.manifest["gripper"])
    label = np.zeros(np.shape(table.label), dtype=np.uint8)
    for o, object_id in enumerate(tqdm(table.object_ids, desc="relabel exemplars", unit="obj", disable=not progress)):
        rows = np.flatnonzero(np.asarray(table.object) == o)
        view_pose = store.object_array(str(object_id), "view_pose")
        pose_of_view = store.object_array(str(object_id), "view_pose_index")
        mesh = store.load_mesh(str(object_id))
        labellers: dict[int, GraspLabeller] = {}  # one per resting pose: its views share the placed mesh
        views = np.asarray(table.view[rows])
        for v in np.unique(views):
            T_table_object = np.asarray(view_pose[v], dtype=np.float64)
            pose = int(pose_of_view[v])
            if pose not in labellers:
                placed = mesh.copy()
                placed.apply_transform(T_table_object)
                labellers[pose] = GraspLabeller(placed, gripper, params)
            these = rows[views == v]
            poses = (T_table_object @ np.asarray(table.grasp_matrix[these], dtype=np.float64)).reshape(-1, 4, 4)
            go = np.isfinite(np.asarray(table.depth[these])).reshape(-1)
            judged = np.zeros(len(poses), dtype=np.uint8)
            if go.any():
                judged[go] = labellers[pose].label(poses[go], rng)[1]
            label[these] = judged.reshape(len(these), -1)
    return replace(data, table=replace(table, label=label))


def add_pad_compliance_argument(parser: argparse.ArgumentParser, name: str) -> None:
    """``--pad-compliance M``: evaluate on exemplars relabelled with compliant pads (:func:`with_pads`)."""
    parser.add_argument("--pad-compliance", type=float, default=None, metavar="M",
                        help="relabel the exemplars in memory with compliant pads this deep (metres; 0: rigid "
                             "pads) and evaluate on those labels; writes "
                             f"{name}_pads<mm>mm.* ({name}_rigid.* for 0; default: the store's labels)")


#: What ranks and scores the candidates: the served forest, or ``eval classify``'s gradient-boosted baseline.
RANKERS = ("forest", "booster")


def add_ranker_argument(parser: argparse.ArgumentParser, name: str) -> None:
    """``--ranker``: the served forest (default) or the booster in its place, a measurement for planning."""
    parser.add_argument("--ranker", choices=RANKERS, default="forest",
                        help="the model whose probabilities are judged: the served forest, or the gradient-boosted "
                             f"baseline of eval classify in its place (writes {name}_booster.*)")


def output_name(name: str, compliance: float | None, ranker: str = "forest") -> str:
    """``name`` on the store's labels, ``name_pads2mm`` on labels of 2 mm compliant pads,
    ``name_rigid`` on labels of rigid pads; ``_booster`` after it when the booster ranks."""
    if compliance is not None:
        name = f"{name}_pads{1e3 * compliance:g}mm" if compliance else f"{name}_rigid"
    return name if ranker == "forest" else f"{name}_{ranker}"


def eval_command(name: str, compliance: float | None, ranker: str = "forest") -> str:
    """The command line that writes ``output_name(name, compliance, ranker)``."""
    return (f"graspdb eval {name}" + ("" if compliance is None else f" --pad-compliance {compliance:g}")
            + ("" if ranker == "forest" else f" --ranker {ranker}"))


def with_pads(data: Data, compliance: float | None, seed: int):
    """``(data, None)`` without ``compliance``; else ``data`` :func:`relabelled` with the store's
    labeller parameters but pads ``compliance`` metres deep, and those parameters."""
    if compliance is None:
        return data, None
    from models_store.labels import LabelParams

    params = replace(LabelParams.from_dict(data.store.manifest["labeller"]), pad_compliance=compliance)
    return relabelled(data, params, np.random.default_rng([seed, 13])), params


def pads_note(data: Data, compliance: float | None, name: str) -> list[str]:
    """The report lines saying that ``data``'s labels are those of compliant pads (none without)."""
    if compliance is None:
        return []
    from models_store.labels import pads_name

    return [f"**Labels: the exemplars relabelled in memory with {pads_name(compliance)}** "
            f"(`--pad-compliance {compliance:g}`, `LabelParams.pad_compliance`; positive fraction "
            f"{float(np.mean(data.table.label)):.3f} against the store's own labels above): the forests and "
            "calibrations learn from them, and whatever is judged below is judged with the same pads. "
            f"`{name}.md` is the same evaluation on the store's labels.", ""]


def load_data(store: Store) -> Data:
    """The exemplar table and every row's features (one pass over the stored templates)."""
    return Data(store=store, table=exemplar_table(store), X=exemplar_features(store))


@dataclass(frozen=True)
class Scene:
    """One rendered view of a store object resting on the table, and the judge of grasps on it.

    Attributes
    ----------
    T_table_object : (4, 4) float — the resting pose it was rendered in
    labeller : GraspLabeller — the store's labeller on the full mesh in that pose
    view : models_store.build.sensor.View — the rendered cloud (table frame) and its viewpoint
    pose : int — rank of that resting pose (0: the object's most probable)
    """

    T_table_object: np.ndarray
    labeller: object
    view: object
    pose: int


def rendered_scenes(store: Store, object_id: str, rng: np.random.Generator, poses: int, views: int,
                    margin: float) -> Iterator[Scene]:
    """New views of a store object with the store's sensor model, most probable resting poses first.

    The object is dropped in its ``poses`` most probable resting poses
    (:func:`models_store.build.sensor.stable_poses`) and seen from ``views`` new viewpoints each; the
    table is cropped ``margin`` beyond the object's footprint (at least 0.3 m). Lazy: the
    caller may draw from ``rng`` between scenes and the sequence stays reproducible.
    """
    from models_store.build.labeller import GraspLabeller
    from models_store.build.sensor import NoiseModel, render_view, sample_viewpoints
    from models_store.labels import LabelParams
    from workers.shared.gripper import Gripper
    from workers.shared.resting import stable_poses

    mesh = store.load_mesh(object_id)
    noise = NoiseModel(**store.manifest["sensor"])
    params = LabelParams.from_dict(store.manifest["labeller"])
    gripper = Gripper.from_dict(store.manifest["gripper"])
    for pose, (T_table_object, _) in enumerate(stable_poses(mesh, poses, rng)):
        placed = mesh.copy()
        placed.apply_transform(T_table_object)
        labeller = GraspLabeller(placed, gripper, params, nthreads=1)
        target = placed.bounds.mean(axis=0)
        crop = max(0.3, float(np.linalg.norm(placed.extents[:2]) / 2 + margin))
        for viewpoint in sample_viewpoints(views, rng, target=target):
            yield Scene(T_table_object, labeller, render_view(placed, viewpoint, target, rng, noise=noise,
                                                              crop_radius=crop), pose)


def mean_or_nan(values) -> float:
    """The mean of ``values`` (an array or a list), NaN for none: an empty split, set or stand-off
    is reported as missing rather than with numpy's empty-mean warning."""
    return float(np.mean(values)) if len(values) else float("nan")


def mcc(y: np.ndarray, predicted: np.ndarray) -> float:
    """Matthews correlation coefficient; NaN when ``y`` holds one class only.

    A classifier that predicts a single class on labels of both classes scores 0 (the limit
    of the formula, sklearn's convention). On a test split without positives (or without
    negatives) MCC measures nothing; sklearn returns 0 there too, here it is NaN (undefined).
    """
    y, predicted = np.asarray(y, dtype=bool), np.asarray(predicted, dtype=bool)
    tp = float(np.sum(y & predicted))
    tn = float(np.sum(~y & ~predicted))
    fp = float(np.sum(~y & predicted))
    fn = float(np.sum(y & ~predicted))
    denominator = math.sqrt((tp + fp) * (tp + fn) * (tn + fp) * (tn + fn))
    if denominator > 0:
        return (tp * tn - fp * fn) / denominator
    return 0.0 if 0 < y.sum() < len(y) else float("nan")


def binary_scores(y: np.ndarray, probability: np.ndarray, threshold: float = 0.5) -> dict[str, float]:
    """Accuracy, MCC and ROC AUC of probabilities against labels ([Bohg16] Fig. 4–6).

    Parameters
    ----------
    y : (n,) int
        Ground-truth labels.
    probability : (n,) float
        Predicted ``p(l = 1)``; positive when ``> threshold`` (a forest's majority vote at 0.5).

    Returns
    -------
    dict
        ``acc``, ``mcc`` (NaN if ``y`` has one class), ``auc`` (NaN if ``y`` has one class),
        ``positive_fraction`` of ``y``, ``predicted_positive_fraction``, ``n``.
    """
    y = np.asarray(y).astype(bool)
    predicted = np.asarray(probability) > threshold
    both = 0 < y.sum() < len(y)
    return {
        "acc": mean_or_nan(predicted == y),
        "mcc": mcc(y, predicted),
        "auc": float(roc_auc_score(y, probability)) if both else float("nan"),
        "positive_fraction": mean_or_nan(y),
        "predicted_positive_fraction": mean_or_nan(predicted),
        "n": int(len(y)),
    }


def roc(y: np.ndarray, probability: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """ROC curve ``(fpr, tpr)``, or None when ``y`` has one class only."""
    y = np.asarray(y).astype(bool)
    if not 0 < y.sum() < len(y):
        return None
    fpr, tpr, _ = roc_curve(y, probability)
    return fpr, tpr


def fmt(value: float, digits: int = 3) -> str:
    """A number for a markdown cell; ``—`` for NaN (undefined)."""
    return "—" if value is None or not np.isfinite(value) else f"{value:.{digits}f}"


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """A GitHub markdown table."""
    lines = ["| " + " | ".join(map(str, header)) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(map(str, row)) + " |" for row in rows]
    return "\n".join(lines)


def store_line(store: Store) -> str:
    """One markdown line naming the store an evaluation ran on."""
    from models_store.labels import LabelParams, pads_name

    s = store.summary()
    return (f"Store `{s['path']}` (profile `{s['profile']}`, seed {s['seed']}, build revision "
            f"{store.manifest.get('build_revision', '?')}): {s['objects']} objects "
            f"(sets {s['sets']}; splits {s['splits']}), {s['templates']} exemplars, "
            f"positive fraction {s['positive_fraction']:.3f} (labelled with "
            f"{pads_name(LabelParams.from_dict(s['labeller']).pad_compliance)}).")


def pyplot():
    """matplotlib's pyplot on the Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def write_outputs(out: Path, name: str, markdown: str, figures: dict[str, object]) -> list[Path]:
    """Write ``<out>/<name>.md`` and each figure as ``<out>/<figure name>.png``; returns the paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / f"{name}.md"]
    paths[0].write_text(markdown.rstrip() + "\n")
    plt = pyplot()
    for figure_name, fig in figures.items():
        path = out / f"{figure_name}.png"
        fig.savefig(path, dpi=110, bbox_inches="tight")
        plt.close(fig)
        paths.append(path)
    return paths


def write_json(out: Path, name: str, doc: dict, indent: int | None = 1) -> Path:
    """Write ``doc`` as strict JSON to ``<out>/<name>.json`` (:func:`jsonable` first); returns the path."""
    path = Path(out) / f"{name}.json"
    path.write_text(json.dumps(jsonable(doc), indent=indent, allow_nan=False) + "\n")
    return path


def printed(paths: Sequence[Path]) -> int:
    """Print the paths an evaluation wrote, one a line; its command's exit status (0)."""
    for path in paths:
        print(path)
    return 0


def scene_counts(args: argparse.Namespace) -> tuple[int, int]:
    """``(poses, views)`` of an evaluation on rendered scenes: one of each with ``--quick``."""
    return (1, 1) if args.quick else (args.poses, args.views)


def add_candidates_argument(parser: argparse.ArgumentParser, default: int,
                            what: str = "template origins sampled per scene") -> None:
    """``--candidates`` of the evaluations that sample grasp candidates (:func:`candidate_count` reads it)."""
    parser.add_argument("--candidates", type=int, default=default, help=f"{what} ({default})")


def candidate_count(args: argparse.Namespace, quick: int = 30) -> int:
    """``--candidates``, at most ``quick`` with ``--quick``."""
    return min(args.candidates, quick) if args.quick else args.candidates


def jsonable(value):
    """``value`` with NaN/inf floats as None and numpy scalars as Python numbers (strict JSON)."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return float(value) if np.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value
