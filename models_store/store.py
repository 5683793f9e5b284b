"""The on-disk grasp-database store: format, checksums, atomic writes, and the loader.

A store directory holds ``manifest.json`` (written last: format version, build parameters,
gripper, template spec, probe pairs, objects, counts, SHA-256 of every file), ``objects/<id>/``
(mesh in the object frame, metres; per-object arrays; ``done.json``), ``exemplars/`` and the
fitted models (skops / npz + JSON, never pickle). Arrays are plain ``.npy`` loaded with
``allow_pickle=False``. A store without a complete manifest, of another format version, or with
a file that does not match its SHA-256 is refused with a
:class:`~models_store.errors.StoreError` naming the file. Layout: docs/methods/store.md
"Store format".
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from models_store.errors import StoreError

FORMAT_VERSION = 2  # 2: grasps where the guarded approach stops, exemplar depth, calibration maps
MANIFEST = "manifest.json"


def sha256_file(path: Path, chunk: int = 1 << 20) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk):
            h.update(block)
    return h.hexdigest()


def write_json_atomic(path: Path, data: Any) -> None:
    """Write JSON through a temporary file and ``os.replace`` so a crash never leaves half a file."""
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w") as fh:
        json.dump(data, fh, indent=1, sort_keys=True)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def save_arrays(directory: Path, arrays: dict[str, np.ndarray]) -> dict[str, str]:
    """Save each array as ``<name>.npy``; returns ``{file name: sha256}``."""
    directory.mkdir(parents=True, exist_ok=True)
    sums = {}
    for name, arr in arrays.items():
        arr = np.ascontiguousarray(arr)
        if arr.dtype == object:
            raise TypeError(f"{name}: object arrays would need pickle")
        path = directory / f"{name}.npy"
        np.save(path, arr, allow_pickle=False)
        sums[path.name] = sha256_file(path)
    return sums


def load_array(path: Path, mmap: bool = True) -> np.ndarray:
    """Load one ``.npy`` without pickle (memory-mapped by default)."""
    return np.load(path, mmap_mode="r" if mmap else None, allow_pickle=False)


def replace_dir(tmp: Path, final: Path) -> None:
    """Move a fully written temporary directory into place (the old one, if any, is removed)."""
    if final.exists():
        shutil.rmtree(final)
    os.replace(tmp, final)


def checksum_tree(root: Path, relative_dirs: list[str]) -> dict[str, str]:
    """``{relative path: sha256}`` of every file under the given sub-directories of ``root``."""
    sums = {}
    for rel in relative_dirs:
        base = root / rel
        if not base.exists():
            continue
        for path in sorted(p for p in base.rglob("*") if p.is_file() and not p.name.startswith(".")):
            sums[path.relative_to(root).as_posix()] = sha256_file(path)
    return sums


def files_intact(base: Path, files: dict[str, str]) -> bool:
    """Whether every ``{path relative to base: sha256}`` of a record is there with that checksum."""
    return all((base / f).is_file() and sha256_file(base / f) == digest for f, digest in files.items())


def verify_store(path: Path, partial: bool = False) -> list[str]:
    """Every problem that makes ``path`` unusable as a store (empty list: it is sound).

    Checks the manifest exists, parses, is complete (with ``partial``: of a build still running,
    whose manifest lists the stages done so far) and of this format version, and that every file
    it lists exists with the recorded SHA-256.
    """
    path = Path(path)
    manifest_path = path / MANIFEST
    if not path.is_dir():
        return [f"{path}: no store directory"]
    if not manifest_path.is_file():
        return [f"{manifest_path}: missing (store half-written or never built; run `graspdb store build`)"]
    try:
        manifest = json.loads(manifest_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        return [f"{manifest_path}: not valid JSON ({exc})"]
    problems = []
    if manifest.get("format_version") != FORMAT_VERSION:
        problems.append(
            f"{manifest_path}: format_version {manifest.get('format_version')!r}, this graspdb reads {FORMAT_VERSION}"
        )
    if manifest.get("complete") is not True and not partial:
        problems.append(f"{manifest_path}: build not complete (resume it with `graspdb store build`)")
    files = manifest.get("files")
    if not isinstance(files, dict) or not files:
        problems.append(f"{manifest_path}: no file checksums")
        return problems
    for rel, digest in sorted(files.items()):
        file = path / rel
        if not file.is_file():
            problems.append(f"{file}: missing")
        elif sha256_file(file) != digest:
            problems.append(f"{file}: checksum mismatch (tampered or half-written)")
    return problems


def manifest_version(path: Path) -> tuple[int, int, int] | None:
    """What changes each time a build rewrites the manifest of the store at ``path``: its inode,
    size and modification time in ns (None: no manifest). A partial store's reader reopens on a change."""
    try:
        st = (Path(path) / MANIFEST).stat()
    except OSError:
        return None
    return st.st_ino, st.st_size, st.st_mtime_ns


class Store:
    """A loaded, verified store (read-only).

    Use :meth:`open`; arrays are memory-mapped on first access.
    """

    def __init__(self, path: Path, manifest: dict):
        self.path = Path(path)
        self.manifest = manifest
        self._objects = {o["id"]: o for o in manifest["objects"]}
        self._arrays: dict[str, np.ndarray] = {}

    @classmethod
    def open(cls, path: str | Path, *, verify: bool = True, partial: bool = False) -> "Store":
        """Load the store at ``path``; with ``verify`` every checksum is checked first.

        With ``partial`` a store whose build is still running opens too: its objects and
        exemplars, and the model stages done so far (:attr:`stages`); a loader of a stage not
        yet built raises :class:`StoreError`.

        Raises
        ------
        StoreError
            Naming the first problems found (missing, incomplete, tampered, wrong version).
        """
        path = Path(path)
        problems = verify_store(path, partial) if verify else []
        if problems:
            more = f" (+{len(problems) - 3} more)" if len(problems) > 3 else ""
            raise StoreError("; ".join(problems[:3]) + more)
        try:
            manifest = json.loads((path / MANIFEST).read_text())
        except FileNotFoundError as exc:
            raise StoreError(f"{path / MANIFEST}: missing") from exc
        return cls(path, manifest)

    @property
    def complete(self) -> bool:
        """Whether its build finished (False: a partial store, :meth:`open` with ``partial``)."""
        return self.manifest.get("complete") is True

    @property
    def stages(self) -> list[str]:
        """The model stages it holds (sorted by name, as the manifest keeps them)."""
        return sorted(self.manifest.get("models", {}))

    # -- catalog -------------------------------------------------------------------------
    @property
    def object_ids(self) -> list[str]:
        return list(self._objects)

    def object(self, object_id: str) -> dict:
        """The catalog record of one object (KeyError if unknown)."""
        return self._objects[object_id]

    def mesh_path(self, object_id: str) -> Path:
        """Path of the object's mesh file (PLY, object frame, metres)."""
        return self.path / self._objects[object_id]["mesh"]

    def load_mesh(self, object_id: str):
        """The object's mesh as a ``trimesh.Trimesh`` (object frame)."""
        import trimesh

        return trimesh.load(self.mesh_path(object_id), force="mesh", process=False)

    # -- arrays --------------------------------------------------------------------------
    def array(self, name: str) -> np.ndarray:
        """A consolidated array, e.g. ``"exemplars/label"`` (memory-mapped, read-only)."""
        if name not in self._arrays:
            file = self.path / f"{name}.npy"
            if not file.is_file():
                raise StoreError(f"{file}: missing")
            self._arrays[name] = load_array(file)
        return self._arrays[name]

    def object_array(self, object_id: str, name: str) -> np.ndarray:
        """A per-object array, e.g. ``object_array("mug-0003", "grasp_matrix")``."""
        self.object(object_id)
        return load_array(self.path / "objects" / object_id / f"{name}.npy")

    # -- summary -------------------------------------------------------------------------
    def summary(self) -> dict:
        """The ``graspdb store info --json`` document."""
        m = self.manifest
        objs = m["objects"]
        counts = m["counts"]
        by_set: dict[str, list[int]] = {}
        for o in objs:
            total = by_set.setdefault(o["set"], [0, 0])
            total[0] += o["positive_grasps"]
            total[1] += o["grasps"]
        return {
            "path": str(self.path),
            "format_version": m["format_version"],
            "profile": m["profile"],
            "seed": m["seed"],
            "objects": len(objs),
            "object_ids": [o["id"] for o in objs],
            "categories": dict(sorted(Counter(o["category"] for o in objs).items())),
            "sets": dict(sorted(Counter(o["set"] for o in objs).items())),
            "splits": dict(sorted(Counter(o["split"] for o in objs).items())),
            "grasps": counts["grasps"],
            "positive_grasps": counts["positive_grasps"],
            "positive_fraction": counts["positive_grasps"] / max(counts["grasps"], 1),
            "set_positive_fraction": {k: pos / max(n, 1) for k, (pos, n) in sorted(by_set.items())},
            "templates": counts["templates"],
            "views": counts["views"],
            "feature_dim": counts["feature_dim"],
            "standoffs": m["standoffs"],
            "n_rolls": m["n_rolls"],
            "gripper": m["gripper"],
            "template": m["template"],
            "labeller": m["labeller"],
            "table_clearance": m["table_clearance"],
            "origin_voxel": m["origin_voxel"],
            "models": sorted(m.get("models", {})),
        }
