"""Import user mesh files (OBJ/STL/PLY/GLB/GLTF) as watertight, metre-scale catalog objects.

Each file is loaded, cleaned, closed where its holes are small (at most :data:`MAX_FILL_EDGES`
edges; larger holes are refused), re-oriented outward, scaled to metres (explicit ``scale``, or
0.01–1 units as metres and 10–1000 as millimetres), re-centred into the catalog's object frame
(origin at the bounding box's bottom-face centre) and decimated to ``max_faces`` if still valid.
Anything that stays invalid raises :class:`~models_store.errors.MeshImportError` naming the file.
Each step and why: docs/methods/store.md "Mesh import".
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import open3d as o3d
import trimesh
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from models_store.build.catalog import CatalogObject, object_set_for, solid_problem, split_instances, to_object_frame
from models_store.errors import InputError, MeshImportError

MESH_SUFFIXES: tuple[str, ...] = (".obj", ".stl", ".ply", ".glb", ".gltf")

MIN_EXTENT = 0.01
"""Smallest accepted largest bounding-box extent (m) of an imported object."""
MAX_EXTENT = 1.0
"""Largest accepted largest bounding-box extent (m): a household object a hand can grasp."""
MILLIMETRE_RANGE = (10.0, 1000.0)
"""Largest extents (file units) read as millimetres: they map onto [MIN_EXTENT, MAX_EXTENT]."""
MAX_FILL_EDGES = 8
"""Open boundary loops of at most this many edges count as small holes and are filled."""
_MIN_RELATIVE_VOLUME = 1e-6  # volume / extent^3 below this is a flat (zero-volume) shell


def _load(path: Path) -> trimesh.Trimesh:
    """Read a mesh file into one triangle mesh (scene geometries concatenated)."""
    try:
        loaded = trimesh.load(str(path), force="mesh", process=True)
    except Exception as exc:  # trimesh raises many types for unreadable or empty files
        raise MeshImportError(str(path), f"cannot be read as a mesh ({type(exc).__name__}: {exc})") from exc
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise MeshImportError(str(path), "contains no triangles")
    return loaded


def _clean(mesh: trimesh.Trimesh) -> None:
    """Merge vertices, drop degenerate and duplicate faces and unreferenced vertices (in place)."""
    mesh.merge_vertices()
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.update_faces(mesh.unique_faces())
    mesh.remove_unreferenced_vertices()


def _open_loops(mesh: trimesh.Trimesh) -> np.ndarray:
    """Edge count of every connected open boundary (edges used by one face only).

    Returns
    -------
    (k,) int
        One entry per boundary component; empty for a closed mesh.
    """
    edges, counts = np.unique(mesh.edges_sorted, axis=0, return_counts=True)
    boundary = edges[counts == 1]
    if len(boundary) == 0:
        return np.zeros(0, dtype=int)
    n = len(mesh.vertices)
    graph = coo_matrix((np.ones(len(boundary)), (boundary[:, 0], boundary[:, 1])), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    return np.unique(labels[boundary[:, 0]], return_counts=True)[1]


def _close(mesh: trimesh.Trimesh, path: Path) -> bool:
    """Fill small holes and orient the mesh (in place); refuse what cannot be closed.

    Returns
    -------
    bool
        Whether holes were filled.
    """
    n_non_manifold = int(np.sum(np.unique(mesh.edges_sorted, axis=0, return_counts=True)[1] > 2))
    if n_non_manifold:
        raise MeshImportError(str(path), f"non-manifold: {n_non_manifold} edge(s) shared by more than two faces")
    loops = _open_loops(mesh)
    if len(loops) and loops.max() > MAX_FILL_EDGES:
        raise MeshImportError(
            str(path),
            f"not watertight: {len(loops)} open boundary loop(s), the largest with {loops.max()} edges "
            f"(holes of at most {MAX_FILL_EDGES} edges are filled)",
        )
    filled = bool(len(loops))
    if filled:
        trimesh.repair.fill_holes(mesh)
    trimesh.repair.fix_normals(mesh, multibody=True)
    if not mesh.is_watertight:
        raise MeshImportError(str(path), f"not watertight after filling {len(loops)} small hole(s)")
    if not mesh.is_winding_consistent:
        raise MeshImportError(str(path), "faces cannot be oriented consistently (non-orientable surface)")
    return filled


def _unit_scale(extent: float, scale: float | None, path: Path) -> tuple[float, str]:
    """Factor from file units to metres and the unit it stands for (``m``, ``mm``, ``explicit``)."""
    if scale is not None:
        if not (np.isfinite(scale) and scale > 0):
            raise InputError("scale", f"must be a positive finite number, got {scale!r}")
        factor, unit = float(scale), "explicit"
    elif MIN_EXTENT <= extent <= MAX_EXTENT:
        factor, unit = 1.0, "m"
    elif MILLIMETRE_RANGE[0] <= extent <= MILLIMETRE_RANGE[1]:
        factor, unit = 0.001, "mm"
    else:
        raise MeshImportError(
            str(path),
            f"absurdly scaled: largest extent {extent:.4g} units is neither metres "
            f"({MIN_EXTENT}-{MAX_EXTENT}) nor millimetres ({MILLIMETRE_RANGE[0]:g}-{MILLIMETRE_RANGE[1]:g}); "
            "pass an explicit scale",
        )
    metres = extent * factor
    if not MIN_EXTENT <= metres <= MAX_EXTENT:
        raise MeshImportError(
            str(path),
            f"absurdly scaled: largest extent {metres:.4g} m after scale {factor:g} is outside "
            f"[{MIN_EXTENT}, {MAX_EXTENT}] m",
        )
    return factor, unit


def _decimate(mesh: trimesh.Trimesh, max_faces: int) -> trimesh.Trimesh | None:
    """Quadric decimation to at most ``max_faces`` faces, or ``None`` if not a valid solid."""
    o3d_mesh = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(mesh.vertices), o3d.utility.Vector3iVector(mesh.faces)
    )
    simplified = o3d_mesh.simplify_quadric_decimation(target_number_of_triangles=max_faces)
    result = trimesh.Trimesh(np.asarray(simplified.vertices), np.asarray(simplified.triangles), process=True)
    _clean(result)
    if len(result.faces) > max_faces or solid_problem(result) is not None:
        return None
    return result


def import_mesh(path: Path, *, scale: float | None = None, max_faces: int = 20000) -> tuple[trimesh.Trimesh, dict]:
    """Load, repair, scale and re-centre one mesh file.

    Parameters
    ----------
    path : Path
        A file with a suffix in :data:`MESH_SUFFIXES`.
    scale : float, optional
        File units to metres (e.g. 0.01 for centimetres). Default: guessed from the extent
        (module docstring, step 5).
    max_faces : int
        Decimate above this many faces (kept only if the result stays a valid solid).

    Returns
    -------
    mesh : trimesh.Trimesh
        Watertight, winding-consistent, positive volume, metres, object frame.
    params : dict
        ``file``, ``units`` (``m``/``mm``/``explicit``), ``unit_scale``, ``faces_read``,
        ``faces``, ``filled_holes``, ``decimated``, ``extent`` (m), ``volume`` (m^3).

    Raises
    ------
    MeshImportError
        Unreadable, empty, degenerate (< 4 faces or zero volume), non-manifold, not
        watertight after filling small holes, or absurdly scaled.
    """
    path = Path(path)
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise MeshImportError(str(path), f"unsupported suffix {path.suffix!r}; use one of {', '.join(MESH_SUFFIXES)}")
    mesh = _load(path)
    faces_read = len(mesh.faces)
    _clean(mesh)
    if len(mesh.faces) < 4:
        raise MeshImportError(str(path), f"degenerate: {len(mesh.faces)} non-degenerate faces (a solid needs >= 4)")
    with np.errstate(divide="ignore", invalid="ignore"):
        # trimesh divides by the volume for the centre of mass; a flat shell, refused here, has none
        filled = _close(mesh, path)
        volume = float(mesh.volume)
    extent = float(np.max(mesh.extents))
    if not volume > _MIN_RELATIVE_VOLUME * extent**3:
        raise MeshImportError(str(path), f"degenerate: zero volume ({volume:.3g} for extent {extent:.3g})")
    factor, unit = _unit_scale(extent, scale, path)
    mesh.apply_scale(factor)
    decimated = None
    if len(mesh.faces) > max_faces:
        decimated = _decimate(mesh, max_faces)
        mesh = decimated if decimated is not None else mesh
    to_object_frame(mesh)
    problem = solid_problem(mesh)
    if problem is not None:
        raise MeshImportError(str(path), problem)
    return mesh, {
        "file": path.name, "units": unit, "unit_scale": factor, "faces_read": faces_read,
        "faces": len(mesh.faces), "filled_holes": filled, "decimated": decimated is not None,
        "extent": float(np.max(mesh.extents)), "volume": float(mesh.volume),
    }


def _category_name(folder: str) -> str:
    """A folder name as a category: lower case, runs of other characters as ``_``."""
    name = re.sub(r"[^a-z0-9]+", "_", folder.lower()).strip("_")
    return name or "imported"


def import_directory(directory: Path, *, seed: int, start_index: int = 0) -> list[CatalogObject]:
    """Import every mesh file under a directory as catalog objects.

    Parameters
    ----------
    directory : Path
        Searched recursively for :data:`MESH_SUFFIXES` files (sorted by path). When it has
        sub-folders, a file's category is its parent folder's name (``mugs/a.obj`` ->
        ``mugs``); files directly in ``directory``, or all files when there are no
        sub-folders, get ``"imported"``.
    seed : int
        Seed of the train / validation / test split.
    start_index : int
        Index of the first object id (``"<category>-<start_index:04d>"``), so imported ids
        follow the procedural ones without clashing.

    Returns
    -------
    list of CatalogObject
        Sets by size as for procedural objects (a ``bottle`` folder goes to ``bottles``),
        source ``"import:<file name>"``. The split is over the imported objects alone; call
        :func:`~models_store.build.catalog.split_instances` on a combined list to split jointly.

    Raises
    ------
    MeshImportError
        The directory is missing or holds no mesh file, or any file fails :func:`import_mesh`
        (fail fast: a partial import would silently change the catalog).
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise MeshImportError(str(directory), "is not a directory")
    files = sorted(p for p in directory.rglob("*") if p.is_file() and p.suffix.lower() in MESH_SUFFIXES)
    if not files:
        raise MeshImportError(str(directory), f"holds no mesh files ({', '.join(MESH_SUFFIXES)})")
    has_subfolders = any(p.is_dir() for p in directory.iterdir())
    objects = []
    for i, path in enumerate(files):
        mesh, params = import_mesh(path)
        category = _category_name(path.parent.name) if has_subfolders and path.parent != directory else "imported"
        objects.append(CatalogObject(
            object_id=f"{category}-{start_index + i:04d}", category=category,
            object_set=object_set_for(category, mesh), split="train", mesh=mesh, params=params,
            source=f"import:{path.name}",
        ))
    return split_instances(objects, seed)
