"""The store build pipeline: catalog -> per-object views, templates, labelled grasps -> store.

Per object (the resumable unit, :func:`build_object`), for each stable resting pose and view:
render the partial view (sensor model), estimate normals on the observed cloud, sample template
origins stratified over a voxel grid (as the service does), extract the base templates
([Bohg16] §IV-A), make every origin × roll × stand-off grasp as the guarded approach stops it,
and label it on the full mesh by the analytic labeller (a grasp whose stop leaves the origin
outside the pads is stored as ``unreachable``). Each object is written atomically with a
``done.json``; then the exemplars are consolidated, the model stages run, and ``manifest.json``
is written last.

Frames and units: table frame (z = 0 the table, +z up), metres. Steps and rationale:
docs/methods/store.md "Pipeline".
"""
from __future__ import annotations

import functools
import hashlib
import json
import multiprocessing
import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable

import numpy as np
from tqdm import tqdm

from models_store.build import catalog as catalog_mod
from models_store.build.catalog import CatalogObject
from models_store.build.labeller import UNREACHABLE, GraspLabeller
from models_store.build.mesh_import import import_directory
from models_store.build.profiles import Profile, get_profile
from models_store.build.sensor import NoiseModel, render_view, sample_viewpoints
from models_store.build.stages import DEPENDS, REVISIONS, STAGES
from models_store.build_status import read_status, write_status
from models_store.errors import StoreError
from models_store.labels import LabelParams
from models_store.store import (
    FORMAT_VERSION,
    MANIFEST,
    checksum_tree,
    files_intact,
    load_array,
    replace_dir,
    save_arrays,
    sha256_file,
    write_json_atomic,
)
from workers.classify.candidates import stratified_sample
from workers.classify.probes import sample_probe_pairs
from workers.classify.templates import TemplateSpec, extract_templates
from workers.shared.execution import guarded_stop
from workers.shared.geometry import frames_from_normals, grasp_poses, invert
from workers.shared.gripper import Gripper
from workers.shared.normals import estimate_normals
from workers.shared.resting import stable_poses
from workers.shared.visibility import Visibility

#: Revision of the code that computes a store's content (catalog, sensor, templates, labeller,
#: model stages).
#: Bump it with any change that alters what a build writes: resume and the test-store cache
#: compare it, so a store built by older code is rebuilt rather than silently mixed.
BUILD_REVISION = 8
#: Template depths of the TCP behind the template origin (metres), [Bohg16]'s two stand-offs.
DEFAULT_STANDOFFS = (0.008, 0.020)
N_ROLLS = 8
N_PROBE_PAIRS = 300
#: Voxel edge (m) of the stratified template-origin sampling: about a handle's thickness.
ORIGIN_VOXEL = 0.015
#: Depth (m) the finger pads conform to the surface (``LabelParams.pad_compliance``): a parallel
#: jaw's rubber pads. Rigid point contacts pinch a bowl's or jug's rim between opposite pad edges
#: and fail it; 1, 2 and 3 mm pads cover the same scenes (docs/results/coverage.md), 2 mm is a
#: typical pad's give.
PAD_COMPLIANCE = 0.002


@dataclass(frozen=True)
class BuildConfig:
    """Everything that determines a store's content (hashed for resume, saved in the manifest)."""

    profile: Profile
    gripper: Gripper = field(default_factory=Gripper)
    template: TemplateSpec = field(default_factory=TemplateSpec)
    labeller: LabelParams = field(default_factory=lambda: LabelParams(pad_compliance=PAD_COMPLIANCE))
    noise: NoiseModel = field(default_factory=NoiseModel)
    standoffs: tuple[float, ...] = DEFAULT_STANDOFFS
    n_rolls: int = N_ROLLS
    origin_voxel: float = ORIGIN_VOXEL

    @classmethod
    def of(cls, profile: Profile, gripper: Gripper | None = None) -> "BuildConfig":
        """The build of ``profile``: its labeller draws the profile's ``n_perturbations`` and
        models ``PAD_COMPLIANCE`` pads."""
        return cls(profile=profile, gripper=gripper or Gripper(),
                   labeller=LabelParams(n_perturbations=profile.n_perturbations,
                                        pad_compliance=PAD_COMPLIANCE))

    @property
    def seed(self) -> int:
        return self.profile.seed

    def to_dict(self) -> dict:
        return {
            "profile": self.profile.to_dict(),
            "gripper": self.gripper.to_dict(),
            "template": self.template.to_dict(),
            "labeller": self.labeller.to_dict(),
            "sensor": self.noise.to_dict(),
            "standoffs": list(self.standoffs),
            "n_rolls": self.n_rolls,
            "origin_voxel": self.origin_voxel,
        }

    def object_hash(self, obj: CatalogObject, mesh_sha: str) -> str:
        """Hash of what one object's output depends on (resume key)."""
        per_object = self.to_dict() | {"object": obj.object_id, "params": obj.params, "mesh": mesh_sha,
                                       "revision": BUILD_REVISION}
        # Catalog size and the dictionary's example count change no object's output.
        per_object["profile"] = {k: v for k, v in per_object["profile"].items()
                                 if k not in ("n_objects", "prototype_examples")}
        return hashlib.sha256(json.dumps(per_object, sort_keys=True, default=str).encode()).hexdigest()


def object_rng(seed: int, index: int) -> np.random.Generator:
    """The generator of catalog object ``index``: independent of build order and worker count."""
    return np.random.default_rng(np.random.SeedSequence([seed, 1, index]))


def build_object(obj: CatalogObject, index: int, config: BuildConfig) -> dict[str, np.ndarray]:
    """Views, templates and labelled grasps of one object (the steps of the module docstring).

    Returns
    -------
    dict of arrays
        ``templates (p, 3, c, c) float16``; ``template_view (p,) int16``;
        ``template_origin (p, 3)`` and ``template_frame (p, 3, 3)`` float32, table frame of the
        view; ``grasp_matrix (p, r, s, 4, 4) float32`` hand pose at closing where the guarded
        approach stops, **object frame**; ``grasp_depth (p, r, s) float32`` its TCP depth behind
        the template origin (metres; the stand-off where the table did not stop it);
        ``grasp_probability (p, r, s) float32``; ``grasp_label (p, r, s) uint8``;
        ``grasp_width (p, r, s) float32``; ``grasp_failure (p, r, s) int8``;
        ``view_points (N, 3) float32`` all views' clouds (table frame), ``view_offsets (v+1,)``,
        ``view_object_mask (N,) bool``, ``view_viewpoint (v, 3)``, ``view_pose (v, 4, 4)``
        ``T_table_object``, ``view_pose_index (v,)``.
    """
    rng = object_rng(config.seed, index)
    prof = config.profile
    out: dict[str, list] = {k: [] for k in (
        "templates", "template_view", "template_origin", "template_frame", "grasp_matrix", "grasp_depth",
        "grasp_probability", "grasp_label", "grasp_width", "grasp_failure", "view_points",
        "view_object_mask", "view_viewpoint", "view_pose", "view_pose_index")}
    n_views = 0
    for pose_index, (T_table_object, _prob) in enumerate(stable_poses(obj.mesh, prof.n_poses, rng)):
        mesh_t = obj.mesh.copy()
        mesh_t.apply_transform(T_table_object)
        labeller = GraspLabeller(mesh_t, config.gripper, config.labeller)
        target = mesh_t.bounds.mean(axis=0)
        # keep the table only as far out as a template at the object's rim can reach
        crop = float(np.linalg.norm(mesh_t.extents[:2]) / 2 + config.template.diameter / 2 + 0.02)
        T_object_table = invert(T_table_object)
        for viewpoint in sample_viewpoints(prof.views_per_pose, rng, target=target):
            view = render_view(mesh_t, viewpoint, target, rng, noise=config.noise, crop_radius=crop)
            candidates = np.flatnonzero(view.object_mask)
            if len(candidates) < 10:
                continue  # the object is (nearly) out of sight from here: no templates to learn from
            points = view.points.astype(np.float64)
            normals = estimate_normals(points, view.viewpoint)
            chosen = candidates[stratified_sample(points[candidates], prof.points_per_view, config.origin_voxel, rng)]
            origins = points[chosen]
            frames = frames_from_normals(normals[chosen])
            templates = extract_templates(points, origins, frames, Visibility(points, view.viewpoint), config.template)
            planned = grasp_poses(origins, frames, np.asarray(config.standoffs), config.n_rolls)
            shape = planned.shape[:3]
            standoff = np.broadcast_to(np.asarray(config.standoffs), shape).reshape(-1)
            stop = guarded_stop(planned.reshape(-1, 4, 4), standoff, config.gripper, np.array([0.0, 0.0, 1.0]), 0.0,
                                config.labeller.table_clearance)
            probability, label, width, failure = label_stops(labeller, stop.poses, stop.reachable, rng)
            out["templates"].append(templates.astype(np.float16))
            out["template_view"].append(np.full(len(chosen), n_views, dtype=np.int16))
            out["template_origin"].append(origins.astype(np.float32))
            out["template_frame"].append(frames.astype(np.float32))
            out["grasp_matrix"].append((T_object_table @ stop.poses).reshape(shape + (4, 4)).astype(np.float32))
            out["grasp_depth"].append(np.where(stop.reachable, stop.depth, np.nan).reshape(shape).astype(np.float32))
            out["grasp_probability"].append(probability.reshape(shape))
            out["grasp_label"].append(label.reshape(shape))
            out["grasp_width"].append(width.reshape(shape))
            out["grasp_failure"].append(failure.reshape(shape))
            out["view_points"].append(view.points.astype(np.float32))
            out["view_object_mask"].append(view.object_mask.astype(bool))
            out["view_viewpoint"].append(np.asarray(view.viewpoint, dtype=np.float64))
            out["view_pose"].append(T_table_object)
            out["view_pose_index"].append(pose_index)
            n_views += 1
    if not n_views:
        raise StoreError(f"{obj.object_id}: no view saw the object; cannot build templates")
    arrays = {k: np.concatenate(v) for k, v in out.items() if k not in ("view_viewpoint", "view_pose", "view_pose_index")}
    arrays["view_viewpoint"] = np.stack(out["view_viewpoint"])
    arrays["view_pose"] = np.stack(out["view_pose"])
    arrays["view_pose_index"] = np.asarray(out["view_pose_index"], dtype=np.int16)
    arrays["view_offsets"] = np.concatenate([[0], np.cumsum([len(p) for p in out["view_points"]])]).astype(np.int64)
    return arrays


def label_stops(labeller: GraspLabeller, poses: np.ndarray, reachable: np.ndarray, rng: np.random.Generator
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Label the executable grasps; the unreachable ones fail without being executed.

    Parameters
    ----------
    poses : (G, 4, 4) float
        Stopped hand frames at closing, table frame.
    reachable : (G,) bool
    rng : np.random.Generator
        The perturbations' source (drawn for the reachable grasps only).

    Returns
    -------
    probability (G,) float32, label (G,) uint8, width (G,) float32 (NaN without contact),
    failure (G,) int8
    """
    G = len(poses)
    probability, label = np.zeros(G, dtype=np.float32), np.zeros(G, dtype=np.uint8)
    width, failure = np.full(G, np.nan, dtype=np.float32), np.full(G, UNREACHABLE, dtype=np.int8)
    go = np.flatnonzero(reachable)
    if len(go):
        p, lab, outcome = labeller.label(poses[go], rng)
        probability[go], label[go], width[go], failure[go] = p, lab, outcome.width, outcome.failure
    return probability, label, width, failure


# -- per-object files -------------------------------------------------------------------

def _object_dir(root: Path, object_id: str) -> Path:
    return root / "objects" / object_id


def _mesh_bytes_sha(obj: CatalogObject) -> tuple[bytes, str]:
    data = obj.mesh.export(file_type="ply")
    return data, hashlib.sha256(data).hexdigest()


def object_is_done(root: Path, obj: CatalogObject, config: BuildConfig) -> bool:
    """Whether ``objects/<id>/`` holds a finished build of this object with this configuration."""
    record_path = _object_dir(root, obj.object_id) / "done.json"
    if not record_path.is_file():
        return False
    try:
        record = json.loads(record_path.read_text())
    except json.JSONDecodeError:
        return False
    _, mesh_sha = _mesh_bytes_sha(obj)
    if record.get("config_hash") != config.object_hash(obj, mesh_sha):
        return False
    return files_intact(record_path.parent, record["files"])


def write_object(root: Path, obj: CatalogObject, arrays: dict[str, np.ndarray], config: BuildConfig) -> None:
    """Write one object's output atomically (temporary directory, then rename)."""
    final = _object_dir(root, obj.object_id)
    # one temporary directory per writer: a cluster build's workers share the store directory
    tmp = final.with_name(f".{obj.object_id}.{os.getpid()}.tmp")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    mesh_data, mesh_sha = _mesh_bytes_sha(obj)
    (tmp / "mesh.ply").write_bytes(mesh_data)
    files = save_arrays(tmp, arrays) | {"mesh.ply": mesh_sha}
    write_json_atomic(tmp / "done.json", {"config_hash": config.object_hash(obj, mesh_sha), "files": files})
    replace_dir(tmp, final)


def _build_and_write(job: tuple[Path, CatalogObject, int, BuildConfig]) -> str:
    root, obj, index, config = job
    write_object(root, obj, build_object(obj, index, config), config)
    return obj.object_id


# -- consolidation and manifest ---------------------------------------------------------

def object_record(root: Path, obj: CatalogObject, config: BuildConfig) -> dict:
    """The manifest entry of a built object (catalog facts, mass properties, grasp counts)."""
    base = _object_dir(root, obj.object_id)
    label = load_array(base / "grasp_label.npy")
    n_views = len(load_array(base / "view_viewpoint.npy"))
    mass = float(config.labeller.density * obj.mesh.volume)
    return {
        "id": obj.object_id,
        "category": obj.category,
        "set": obj.object_set,
        "split": obj.split,
        "source": obj.source,
        "params": obj.params,
        "mesh": f"objects/{obj.object_id}/mesh.ply",
        "extents": [float(x) for x in obj.mesh.extents],
        "volume": float(obj.mesh.volume),
        "mass": mass,
        "com": [float(x) for x in obj.mesh.center_mass],
        "views": n_views,
        "templates": int(label.shape[0] * label.shape[1]),
        "grasps": int(label.size),
        "positive_grasps": int(label.sum()),
    }


def consolidate(root: Path, records: list[dict]) -> dict[str, int]:
    """Concatenate every object's exemplars into ``exemplars/`` (one row per template × roll).

    Writes ``object (e,) int32`` (index into the manifest's objects), ``template (e,) int32``
    (global base-template index), ``roll (e,) int8``, ``view (e,) int16``, ``grasp_matrix
    (e, s, 4, 4)`` object frame (where the guarded approach stops), ``depth (e, s)`` its TCP
    depth behind the template origin (NaN: unreachable), ``probability (e, s)``, ``label (e, s)``,
    ``width (e, s)``,
    and ``template_offsets (n_objects + 1,)`` (base templates of object i are
    ``template_offsets[i]:template_offsets[i+1]``).
    """
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("object", "template", "roll", "view", "grasp_matrix", "depth", "probability", "label", "width")}
    offsets = [0]
    for i, rec in enumerate(records):
        base = root / "objects" / rec["id"]
        label = load_array(base / "grasp_label.npy")
        p, r, s = label.shape
        parts["object"].append(np.full(p * r, i, dtype=np.int32))
        parts["template"].append(np.repeat(np.arange(offsets[-1], offsets[-1] + p, dtype=np.int32), r))
        parts["roll"].append(np.tile(np.arange(r, dtype=np.int8), p))
        parts["view"].append(np.repeat(load_array(base / "template_view.npy"), r).astype(np.int16))
        parts["grasp_matrix"].append(np.asarray(load_array(base / "grasp_matrix.npy")).reshape(p * r, s, 4, 4))
        parts["depth"].append(np.asarray(load_array(base / "grasp_depth.npy")).reshape(p * r, s))
        parts["probability"].append(np.asarray(load_array(base / "grasp_probability.npy")).reshape(p * r, s))
        parts["label"].append(np.asarray(label).reshape(p * r, s))
        parts["width"].append(np.asarray(load_array(base / "grasp_width.npy")).reshape(p * r, s))
        offsets.append(offsets[-1] + p)
    arrays = {k: np.concatenate(v) for k, v in parts.items()}
    arrays["template_offsets"] = np.asarray(offsets, dtype=np.int64)
    tmp = root / ".exemplars.tmp"
    if tmp.exists():
        shutil.rmtree(tmp)
    save_arrays(tmp, arrays)
    replace_dir(tmp, root / "exemplars")
    return {"templates": int(len(arrays["roll"])), "base_templates": offsets[-1],
            "grasps": int(arrays["label"].size), "positive_grasps": int(arrays["label"].sum())}


#: A model stage: ``stage(root, config, manifest, progress) -> {name: info}``; it writes its files
#: under its own sub-directory of ``root`` (checksummed with the rest at the end).
Stage = Callable[[Path, BuildConfig, dict, bool], dict]


def run_stage(root: Path, name: str, stage: Stage, config: BuildConfig, manifest: dict, progress: bool) -> dict:
    """Run one model stage, or reuse its output when its inputs are unchanged (resume).

    The inputs are the build configuration and revision, every object's files (through
    its ``done.json``, which holds their checksums: templates, views and labels alike) and the
    input hashes of the stages it reads (:data:`models_store.build.stages.DEPENDS`, run before
    it); the stage's ``stage.json`` records their hash and the checksums of what the stage wrote.
    The returned entry carries the stage's ``seconds`` (of the run that wrote it).
    """
    objects = [(o["id"], sha256_file(_object_dir(root, o["id"]) / "done.json")) for o in manifest["objects"]]
    revision = [REVISIONS[name]] if REVISIONS[name] else []  # revision 0 hashes as before stages had one
    upstream = [json.loads((root / d / "stage.json").read_text())["input_hash"] for d in DEPENDS.get(name, ())]
    key = json.dumps([name, BUILD_REVISION, *revision, config.to_dict(), objects, *upstream], sort_keys=True,
                     default=str)
    input_hash = hashlib.sha256(key.encode()).hexdigest()
    record_path = root / name / "stage.json"
    if record_path.is_file():
        record = json.loads(record_path.read_text())
        if record.get("input_hash") == input_hash and files_intact(root, record["files"]):
            return record["info"]
    if (root / name).exists():
        shutil.rmtree(root / name)
    t0 = time.time()
    info = stage(root, config, manifest, progress)
    files = checksum_tree(root, [name])
    info = info | {"seconds": round(time.time() - t0, 1)}
    write_json_atomic(record_path, {"input_hash": input_hash, "info": info, "files": files})
    return info


def load_gripper(gripper: Gripper | str | Path | None) -> Gripper:
    """A Gripper from an instance, a YAML/JSON file path, or the defaults."""
    if gripper is None or isinstance(gripper, Gripper):
        return gripper or Gripper()
    return Gripper.from_file(Path(gripper))


def make_catalog(profile: Profile, meshes_dir: Path | None) -> list[CatalogObject]:
    """Procedural objects of the profile, plus every mesh file under ``meshes_dir``.

    Imported objects are split into train/validation/test among themselves, so adding a
    user's meshes never reshuffles the procedural objects' splits (and the evaluations on them).
    """
    objects = catalog_mod.make_catalog(profile.n_objects, seed=profile.seed)
    if meshes_dir is not None:

        objects += import_directory(Path(meshes_dir), seed=profile.seed, start_index=len(objects))
    return objects


def build_store(
    out: Path,
    profile: str | Profile,
    *,
    gripper: Gripper | str | Path | None = None,
    meshes_dir: Path | None = None,
    workers: int = 1,
    progress: bool = True,
    run_objects: Callable[[list], Iterable[str]] | None = None,
) -> Path:
    """Build (or resume) a store.

    Parameters
    ----------
    out : Path
        Store directory (created; an existing partial build there is resumed).
    profile : str or Profile
        ``tiny``, ``small``, ``full`` or a custom :class:`Profile`.
    gripper : Gripper, path or None
        Hand model; a YAML/JSON file path is validated (GripperError names the problem).
    meshes_dir : Path, optional
        Extra user meshes (OBJ/STL/PLY/GLB) added to the catalog.
    workers : int
        Processes building objects in parallel.
    progress : bool
        Show progress bars on the terminal.
    run_objects : callable, optional
        Runs the objects still to build (``[(root, obj, index, config), …]``), yielding each
        object id once its files are written; default ``workers`` local processes
        (:func:`models_store.build.cluster_build.cluster_runner` fans them out over Celery workers).

    Returns
    -------
    Path
        ``out``, now a complete verified-loadable store.
    """
    t0 = time.time()
    prof = get_profile(profile) if isinstance(profile, str) else profile
    config = BuildConfig.of(prof, load_gripper(gripper))
    objects = make_catalog(prof, meshes_dir)  # refuses bad user meshes before anything is touched
    root = Path(out)
    root.mkdir(parents=True, exist_ok=True)
    manifest_path = root / MANIFEST
    if manifest_path.exists():
        manifest_path.unlink()  # a partial store again once the exemplars are in, complete when this build finishes
    try:
        _build(root, prof, config, objects, workers, progress, run_objects, t0)
    except BaseException as exc:
        status = read_status(root) or {"stage": "objects", "done": 0, "total": len(objects)}
        write_status(root, "failed", status["stage"], status["done"], status["total"], f"{type(exc).__name__}: {exc}")
        raise
    return root


def _build(root: Path, prof: Profile, config: BuildConfig, objects: list, workers: int, progress: bool,
           run_objects: Callable[[list], Iterable[str]] | None, t0: float) -> None:
    """The objects, their consolidation, the model stages and the manifest (progress in the status file)."""
    manifest_path = root / MANIFEST
    todo = [(root, o, i, config) for i, o in enumerate(objects) if not object_is_done(root, o, config)]
    done = len(objects) - len(todo)
    write_status(root, "building", "objects", done, len(objects))
    bar = tqdm(total=len(objects), initial=done, desc=f"store {prof.name}: objects",
               unit="obj", disable=not progress)
    for object_id in (run_objects or functools.partial(_run, workers=workers))(todo):
        bar.set_postfix_str(object_id)
        bar.update()
        done += 1
        write_status(root, "building", "objects", done, len(objects))
    bar.close()
    phases = {"objects": round(time.time() - t0, 1)}
    _remove_stale_objects(root, {o.object_id for o in objects})
    records = [object_record(root, o, config) for o in objects]
    counts = consolidate(root, records)
    phases["consolidate"] = round(time.time() - t0 - phases["objects"], 1)
    rng = np.random.default_rng(np.random.SeedSequence([prof.seed, 2]))
    pairs = sample_probe_pairs(N_PROBE_PAIRS, config.template.cells, rng)
    manifest = {
        "format_version": FORMAT_VERSION,
        "build_revision": BUILD_REVISION,
        "stage_revisions": dict(REVISIONS),
        "complete": False,
        "profile": prof.name,
        "seed": prof.seed,
        "build": config.to_dict(),
        "gripper": config.gripper.to_dict(),
        "template": config.template.to_dict(),
        "labeller": config.labeller.to_dict(),
        "sensor": config.noise.to_dict(),
        "standoffs": list(config.standoffs),
        "n_rolls": config.n_rolls,
        "origin_voxel": config.origin_voxel,
        "table_clearance": config.labeller.table_clearance,
        "probe_pairs": pairs.tolist(),
        "objects": records,
        "counts": counts | {"views": sum(r["views"] for r in records), "feature_dim": 3 * N_PROBE_PAIRS},
        "models": {},
    }
    # A partial manifest after the exemplars and after each stage: a server opens it and serves
    # each kind once the stages it reads are in (classify after `forests`, while `fusion` runs).
    manifest["files"] = checksum_tree(root, ["objects", "exemplars"])
    write_json_atomic(manifest_path, manifest)
    for i, (name, stage) in enumerate(STAGES):
        write_status(root, "building", name, i, len(STAGES))
        manifest["models"][name] = run_stage(root, name, stage, config, manifest, progress)
        manifest["files"] |= checksum_tree(root, [name])
        if i + 1 < len(STAGES):
            write_json_atomic(manifest_path, manifest)
    manifest["complete"] = True
    manifest["build_seconds"] = round(time.time() - t0, 1)
    manifest["phase_seconds"] = phases  # this run's: objects already built (resume) cost nothing
    write_json_atomic(manifest_path, manifest)
    write_status(root, "done", "manifest", len(STAGES), len(STAGES))


def _run(todo: list, workers: int) -> Iterable[str]:
    if workers <= 1 or len(todo) <= 1:
        for job in todo:
            yield _build_and_write(job)
        return
    # spawn, not fork: open3d's thread pools do not survive a fork.
    with multiprocessing.get_context("spawn").Pool(workers) as pool:
        yield from pool.imap_unordered(_build_and_write, todo)


def _remove_stale_objects(root: Path, keep: set[str]) -> None:
    for path in (root / "objects").iterdir():
        if path.is_dir() and (path.name not in keep or path.name.startswith(".")):
            shutil.rmtree(path)
