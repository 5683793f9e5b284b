"""Tests of mesh import: units, repair, refusal of bad files, directory import."""
from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
import trimesh

from models_store.build.mesh_import import MESH_SUFFIXES, import_directory, import_mesh
from models_store.errors import InputError, MeshImportError


def _cube(size: float, centre=(0.0, 0.0, 0.0)) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=[size] * 3, transform=trimesh.transformations.translation_matrix(centre))


def test_a_50mm_cube_stl_becomes_a_5cm_cube_in_the_object_frame(tmp_path):
    path = tmp_path / "cube.stl"
    _cube(50.0, centre=(100.0, -200.0, 300.0)).export(path)
    mesh, params = import_mesh(path)
    np.testing.assert_allclose(mesh.extents, [0.05, 0.05, 0.05], rtol=1e-6)
    assert mesh.volume == pytest.approx(0.05**3, rel=1e-6)
    np.testing.assert_allclose(mesh.bounds, [[-0.025, -0.025, 0.0], [0.025, 0.025, 0.05]], atol=1e-9)
    assert params["units"] == "mm" and params["unit_scale"] == 0.001


def test_explicit_scale_overrides_the_unit_guess(tmp_path):
    path = tmp_path / "cube_cm.obj"
    _cube(5.0).export(path)
    mesh, params = import_mesh(path, scale=0.01)
    np.testing.assert_allclose(mesh.extents, [0.05] * 3, rtol=1e-6)
    assert params["units"] == "explicit"
    with pytest.raises(InputError, match="scale"):
        import_mesh(path, scale=-1.0)


@pytest.mark.parametrize("suffix", MESH_SUFFIXES)
def test_every_format_round_trips_a_torus(tmp_path, suffix):
    torus = trimesh.creation.torus(0.05, 0.02, major_sections=32, minor_sections=16)
    path = tmp_path / f"torus{suffix}"
    torus.export(path)
    mesh, params = import_mesh(path)
    assert mesh.is_watertight and mesh.volume == pytest.approx(torus.volume, rel=1e-5)
    np.testing.assert_allclose(mesh.extents, torus.extents, rtol=1e-5)
    assert params["units"] == "m" and params["file"] == path.name


def test_inverted_faces_are_turned_outward(tmp_path):
    cube = _cube(0.05)
    cube.invert()
    path = tmp_path / "inside_out.ply"
    cube.export(path)
    mesh, _ = import_mesh(path)
    assert mesh.volume == pytest.approx(0.05**3, rel=1e-6)


def test_a_single_missing_quad_is_filled(tmp_path):
    cube = _cube(0.05)
    cube.update_faces(np.arange(10))  # drop two triangles: one side of the box
    path = tmp_path / "open_box.stl"
    cube.export(path)
    mesh, params = import_mesh(path)
    assert params["filled_holes"] and mesh.is_watertight
    assert mesh.volume == pytest.approx(0.05**3, rel=1e-6)


def test_a_cylinder_with_a_large_ragged_hole_is_refused_naming_the_file(tmp_path):
    cylinder = trimesh.creation.cylinder(radius=0.03, height=0.1, sections=32)
    centres = cylinder.triangles_center
    cylinder.update_faces(~((centres[:, 0] > 0.01) & (np.abs(centres[:, 2]) < 0.04)))
    path = tmp_path / "cut_cylinder.obj"
    cylinder.export(path)
    with pytest.raises(MeshImportError, match="not watertight") as info:
        import_mesh(path)
    assert info.value.path == str(path) and "cut_cylinder.obj" in str(info.value)


def test_a_non_manifold_edge_is_refused(tmp_path):
    pair = trimesh.util.concatenate([_cube(0.05), _cube(0.05, centre=(0.05, 0.05, 0.0))])
    path = tmp_path / "edge_pair.ply"
    pair.export(path)
    with pytest.raises(MeshImportError, match="non-manifold"):
        import_mesh(path)


def test_an_empty_file_is_refused(tmp_path):
    path = tmp_path / "empty.stl"
    path.write_bytes(b"")
    with pytest.raises(MeshImportError) as info:
        import_mesh(path)
    assert info.value.path == str(path)


def test_a_flat_zero_volume_shell_is_refused(tmp_path):
    flat = _cube(0.05)
    flat.vertices[:, 2] = 0.0
    path = tmp_path / "flat.stl"
    flat.export(path)
    with pytest.raises(MeshImportError, match="degenerate"):
        import_mesh(path)


def test_a_5m_object_is_refused_as_absurdly_scaled(tmp_path):
    path = tmp_path / "crate.obj"
    trimesh.creation.box(extents=[5.0, 1.0, 1.0]).export(path)
    with pytest.raises(MeshImportError, match="absurdly scaled"):
        import_mesh(path)
    with pytest.raises(MeshImportError, match="absurdly scaled"):
        import_mesh(path, scale=1.0)


def test_a_fine_mesh_is_decimated_and_stays_watertight(tmp_path):
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.05)
    path = tmp_path / "sphere.ply"
    sphere.export(path)
    mesh, params = import_mesh(path, max_faces=4000)
    assert params["decimated"] and params["faces_read"] == 20480
    assert len(mesh.faces) <= 4000 and mesh.is_watertight
    assert mesh.volume == pytest.approx(4 / 3 * np.pi * 0.05**3, rel=0.01)


def test_directory_categories_come_from_sub_folders(tmp_path):
    (tmp_path / "Tea Mugs").mkdir()
    (tmp_path / "planks").mkdir()
    _cube(60.0).export(tmp_path / "Tea Mugs" / "a.stl")
    _cube(0.08).export(tmp_path / "Tea Mugs" / "b.obj")
    trimesh.creation.box(extents=[0.3, 0.05, 0.02]).export(tmp_path / "planks" / "p.ply")
    _cube(0.15).export(tmp_path / "loose.stl")
    (tmp_path / "notes.txt").write_text("not a mesh")
    objects = import_directory(tmp_path, seed=0, start_index=40)
    by_source = {o.source: o for o in objects}
    assert set(by_source) == {"import:a.stl", "import:b.obj", "import:p.ply", "import:loose.stl"}
    assert by_source["import:a.stl"].category == "tea_mugs"
    assert by_source["import:a.stl"].object_set == "small"
    assert by_source["import:p.ply"].object_set == "large"
    assert by_source["import:loose.stl"].category == "imported"
    assert by_source["import:loose.stl"].object_set == "medium"
    # numbered in sorted path order: "Tea Mugs/a", "Tea Mugs/b", "loose", "planks/p"
    assert [o.object_id for o in objects] == ["tea_mugs-0040", "tea_mugs-0041", "imported-0042", "planks-0043"]
    # two small objects: one train, one test; the single medium and large ones: train
    assert Counter(o.split for o in objects) == {"train": 3, "test": 1}


def test_flat_directory_objects_are_imported_and_split(tmp_path):
    for i in range(5):
        _cube(0.03 + 0.01 * i).export(tmp_path / f"cube{i}.stl")
    objects = import_directory(tmp_path, seed=1)
    assert [o.category for o in objects] == ["imported"] * 5
    assert Counter(o.split for o in objects) == {"train": 3, "validation": 1, "test": 1}


def test_directory_import_names_the_bad_file(tmp_path):
    _cube(0.05).export(tmp_path / "good.stl")
    trimesh.creation.box(extents=[5.0, 1.0, 1.0]).export(tmp_path / "huge.stl")
    with pytest.raises(MeshImportError) as info:
        import_directory(tmp_path, seed=0)
    assert info.value.path.endswith("huge.stl")


def test_directory_without_meshes_is_refused(tmp_path):
    with pytest.raises(MeshImportError, match="no mesh files"):
        import_directory(tmp_path, seed=0)
    with pytest.raises(MeshImportError, match="not a directory"):
        import_directory(tmp_path / "missing", seed=0)
