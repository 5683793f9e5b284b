"""The ``fusion`` stage's per-view work in parallel: stored views dealt to processes.

A :class:`ViewJob` carries the store in progress by value; each process loads the store's
models once (:func:`view_context`) and works through the views it is dealt (:func:`map_views`).
Every view's random stream derives from its index, so the results do not depend on the dealing.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, replace
from functools import cached_property, lru_cache
from pathlib import Path

import numpy as np
from joblib import Parallel, delayed
from tqdm import tqdm

from models_store.build.forests import BUILD_JOBS
from models_store.build.labeller import GraspLabeller
from models_store.errors import InputError
from models_store.labels import LabelParams
from models_store.store import Store
from workers.classify.artifacts import load_calibration
from workers.classify.forest import load_forest
from workers.classify.service import assemble_classifier
from workers.fusion.model import fusion_model, load_resting
from workers.fusion.observation import observe
from workers.fusion.recognition import load_models
from workers.prototypes.artifacts import load_prototype_model
from workers.shared.gripper import Gripper

NOVEL_FOREST = "novel_standoff_{}.skops"
"""File name (in :attr:`ViewJob.novel`) of the novel condition's forest of one stand-off."""


def stored_views(store: Store, object_ids: list[str], limit: int):
    """``(object_id, points (n, 3), viewpoint (3,), T_table_object (4, 4))`` of stored views, round-robin over objects."""
    per_object = []
    for object_id in object_ids:
        offsets = np.asarray(store.object_array(object_id, "view_offsets"))
        per_object.append([(object_id, v) for v in range(len(offsets) - 1)])
    order = [item for rank in range(max(map(len, per_object), default=0)) for views in per_object
             if rank < len(views) for item in [views[rank]]][:limit]
    for object_id, v in order:
        offsets = np.asarray(store.object_array(object_id, "view_offsets"))
        points = np.asarray(store.object_array(object_id, "view_points")[offsets[v]:offsets[v + 1]], dtype=np.float64)
        yield (object_id, points, np.asarray(store.object_array(object_id, "view_viewpoint")[v], dtype=np.float64),
               np.asarray(store.object_array(object_id, "view_pose")[v], dtype=np.float64))


@dataclass(frozen=True)
class ViewJob:
    """What a process needs to work on the store's views, by value (hashable: :func:`view_context` caches on it).

    Attributes
    ----------
    root : str
        The store being built.
    manifest : str
        Its manifest in progress, JSON.
    seed : int
    doc : str
        The stage's ``calibration.json`` document so far, JSON ("" before it exists): the planner's.
    novel : str
        Directory of the novel condition's forests (:data:`NOVEL_FOREST`; "" without them).
    """

    root: str
    manifest: str
    seed: int
    doc: str = ""
    novel: str = ""


@dataclass
class ViewContext:
    """The store and the models the stage's per-view work reads, loaded once per process."""

    job: ViewJob
    store: Store
    gripper: Gripper
    params: LabelParams

    @cached_property
    def recognition(self) -> list:
        """The recognition models over the stage's resting poses."""
        return load_models(self.store, load_resting(self.store), self.job.seed)

    @cached_property
    def prototypes(self):
        return load_prototype_model(self.store)

    @cached_property
    def planners(self) -> tuple:
        """The planner of the *database* condition and of the *novel* one (its forests from ``job.novel``)."""
        model = fusion_model(self.store, json.loads(self.job.doc), None)
        model.classifier(), model.prototypes()  # loaded once, shared by the copy below
        n = len(self.store.manifest["standoffs"])
        forests = [load_forest(Path(self.job.novel) / NOVEL_FOREST.format(s)) for s in range(n)]
        classifier = assemble_classifier(self.store, forests, [], [load_calibration(self.store.path, s) for s in range(n)])
        return model, replace(model, _classifier=classifier)

    def label(self, object_id: str, T_table_object: np.ndarray, poses: np.ndarray,
              rng: np.random.Generator) -> np.ndarray:
        """Robust success probability ``(m,)`` of hand poses ``(m, 4, 4)`` (view frame) on the full mesh in its resting pose."""
        mesh = self.store.load_mesh(object_id)
        mesh.apply_transform(T_table_object)
        probability, _, _ = GraspLabeller(mesh, self.gripper, self.params, nthreads=1).label(poses, rng)
        return probability


@lru_cache(maxsize=1)
def view_context(job: ViewJob) -> ViewContext:
    """The :class:`ViewContext` of ``job``, cached in the process (a worker keeps it between views)."""
    manifest = json.loads(job.manifest)
    return ViewContext(job, Store(Path(job.root), manifest), Gripper.from_dict(manifest["gripper"]),
                       LabelParams.from_dict(manifest["labeller"]))


def observed(job: ViewJob, view):
    """This process's :class:`ViewContext` and the observation of ``view`` — None where nothing in
    it is segmentable (a served request would be refused the same way)."""
    ctx = view_context(job)
    try:
        return ctx, observe(view[1], view[2], job.seed)
    except InputError:
        return ctx, None


def map_views(task, job: ViewJob, views: list, desc: str, progress: bool, n_jobs: int = BUILD_JOBS) -> list:
    """``task(job, i, view)`` for every view, in ``n_jobs`` processes (1: this one); results in view order."""
    runs = Parallel(n_jobs=n_jobs, return_as="generator")(delayed(task)(job, i, view)
                                                               for i, view in enumerate(views))
    return list(tqdm(runs, total=len(views), desc=desc, unit="view", disable=not progress))
