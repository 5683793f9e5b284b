"""Store build pipeline: determinism, per-object resume, refusal of half-written stores."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import trimesh

from models_store.build.catalog import make_catalog
from models_store.build.labeller import FAILURES
from models_store.build.pipeline import PAD_COMPLIANCE, BuildConfig, build_object, build_store
from models_store.build.profiles import get_profile
from models_store.errors import GripperError, MeshImportError, StoreError
from models_store.store import MANIFEST, Store
from workers.shared.execution import box_corners


def test_one_object_builds_identically_twice_for_a_seed():
    config = BuildConfig(profile=get_profile("tiny"))
    obj = make_catalog(4, seed=0)[3]
    first, second = build_object(obj, 3, config), build_object(obj, 3, config)
    assert first.keys() == second.keys()
    for name in first:
        np.testing.assert_array_equal(first[name], second[name], err_msg=name)


def test_grasps_sit_on_the_template_axis_where_the_guarded_approach_stops():
    config = BuildConfig(profile=get_profile("tiny"))
    arrays = build_object(make_catalog(1, seed=0)[0], 0, config)
    pose = arrays["view_pose"][arrays["view_pose_index"][arrays["template_view"]]]  # (p, 4, 4) table<-object
    grasp_table = np.einsum("pij,prsjk->prsik", pose, arrays["grasp_matrix"].astype(np.float64))
    tcp_table = grasp_table[..., :3, 3]
    offset = tcp_table - arrays["template_origin"][:, None, None]
    depth = np.einsum("prsi,pi->prs", offset, arrays["template_frame"][..., 2])  # template z = approach = -normal
    reachable = np.isfinite(arrays["grasp_depth"])
    # on the template's z axis, at the stored depth: the stand-off, or less where the table stopped it
    np.testing.assert_allclose(depth[reachable], arrays["grasp_depth"][reachable], atol=1e-5)
    standoff = np.broadcast_to(np.asarray(config.standoffs), depth.shape)
    assert np.all(arrays["grasp_depth"][reachable] <= standoff[reachable] + 1e-6)
    lateral = offset - depth[..., None] * arrays["template_frame"][:, None, None, :, 2]
    assert np.abs(lateral[reachable]).max() < 1e-5
    # every executed hand clears the table by the clearance, and the stops were needed somewhere
    corners = box_corners(config.gripper.boxes())
    height = np.einsum("prsij,cj->prsci", grasp_table[..., :3, :3], corners)[..., 2] + tcp_table[..., None, 2]
    assert height[reachable].min() >= config.labeller.table_clearance - 1e-5
    assert set(np.unique(arrays["grasp_label"])) <= {0, 1}
    assert np.all(arrays["grasp_failure"][~reachable] == FAILURES.index("unreachable"))
    assert np.all(arrays["grasp_label"][~reachable] == 0)


def test_resume_rebuilds_only_the_missing_object_and_gives_the_same_store(tiny_store, tmp_path):
    copy = tmp_path / "store"
    shutil.copytree(tiny_store, copy)
    before = json.loads((copy / MANIFEST).read_text())["files"]
    victim = Store.open(copy).object_ids[2]
    shutil.rmtree(copy / "objects" / victim)
    (copy / MANIFEST).unlink()  # as if the build had been killed: the store is refused ...
    with pytest.raises(StoreError):
        Store.open(copy)
    untouched = (copy / "objects" / Store.open(tiny_store).object_ids[0] / "done.json").stat().st_mtime_ns
    build_store(copy, "tiny", progress=False)  # ... and the next build resumes it
    after = json.loads((copy / MANIFEST).read_text())["files"]
    assert after == before
    assert (copy / "objects" / Store.open(tiny_store).object_ids[0] / "done.json").stat().st_mtime_ns == untouched


def test_a_build_leaves_a_partial_store_after_each_stage_and_a_complete_one_at_the_end(tiny_store, tmp_path,
                                                                                      monkeypatch):
    # What a server opens while the build runs: the stages done so far, verified; the fusion
    # stage here restores its earlier files instead of refitting them (seconds, not half a minute).
    from models_store.build import pipeline
    copy, saved = tmp_path / "store", tmp_path / "fusion"
    shutil.copytree(tiny_store, copy)
    shutil.copytree(copy / "fusion", saved, ignore=shutil.ignore_patterns("stage.json"))
    before = json.loads((copy / MANIFEST).read_text())
    (copy / "fusion" / "stage.json").unlink()
    seen = []

    def fusion(root, config, manifest, progress):
        store = Store.open(root, partial=True)
        seen.append((store.complete, store.stages, sorted(store.manifest["files"]) == sorted(
            f for f in before["files"] if not f.startswith("fusion/"))))
        shutil.copytree(saved, root / "fusion", dirs_exist_ok=True)
        return {k: v for k, v in before["models"]["fusion"].items() if k != "seconds"}

    monkeypatch.setattr(pipeline, "STAGES", [*pipeline.STAGES[:-1], ("fusion", fusion)])
    build_store(copy, "tiny", progress=False)
    assert seen == [(False, ["affordance", "forests", "prototypes"], True)]
    store = Store.open(copy)
    assert store.complete and store.stages == ["affordance", "forests", "fusion", "prototypes"]
    assert {f: h for f, h in store.manifest["files"].items() if f != "fusion/stage.json"} == {
        f: h for f, h in before["files"].items() if f != "fusion/stage.json"}


def test_a_bad_gripper_file_stops_the_build_before_anything_is_written(tmp_path):
    hand = tmp_path / "hand.json"
    hand.write_text(json.dumps({"max_aperture": 0.085}))
    with pytest.raises(GripperError, match="missing gripper dimension"):
        build_store(tmp_path / "store", "tiny", gripper=hand, progress=False)
    assert not (tmp_path / "store" / "objects").exists()


def test_a_bad_user_mesh_is_refused_and_the_existing_store_stays_usable(tiny_store, tmp_path):
    copy = tmp_path / "store"
    shutil.copytree(tiny_store, copy)
    meshes = tmp_path / "meshes"
    meshes.mkdir()
    half_sphere = trimesh.creation.icosphere(2, radius=0.05)
    half_sphere.update_faces(np.arange(len(half_sphere.faces) // 2))  # a hole too big to repair
    half_sphere.export(meshes / "open.stl")
    with pytest.raises(MeshImportError, match="open.stl"):
        build_store(copy, "tiny", meshes_dir=meshes, progress=False)
    assert Store.open(copy).object_ids == Store.open(tiny_store).object_ids


def test_a_profiles_perturbation_count_and_the_stores_pads_reach_the_labeller():
    from dataclasses import replace

    config = BuildConfig.of(replace(get_profile("tiny"), n_perturbations=3))
    assert config.labeller.n_perturbations == 3 and config.to_dict()["labeller"]["n_perturbations"] == 3
    assert BuildConfig.of(get_profile("small")).labeller == BuildConfig(profile=get_profile("small")).labeller
    assert config.labeller.pad_compliance == PAD_COMPLIANCE  # the stores' compliant pads


def test_a_stage_reruns_when_a_stage_it_reads_reran_and_not_otherwise(tmp_path, monkeypatch):
    from models_store.build import pipeline
    (tmp_path / "objects" / "a").mkdir(parents=True)
    (tmp_path / "objects" / "a" / "done.json").write_text("{}")
    manifest = {"objects": [{"id": "a"}]}
    config = BuildConfig(profile=get_profile("tiny"))
    runs = []

    def stage(name, content):
        def run(root, config, manifest, progress):
            runs.append(name)
            (root / name).mkdir(exist_ok=True)
            (root / name / "out.txt").write_text(content)
            return {"content": content}
        return run

    monkeypatch.setattr(pipeline, "DEPENDS", {"reader": ("source",)})
    monkeypatch.setattr(pipeline, "REVISIONS", {"source": 0, "reader": 0, "other": 0})
    for name in ("source", "reader", "other"):
        pipeline.run_stage(tmp_path, name, stage(name, "1"), config, manifest, False)
    for name in ("source", "reader", "other"):
        pipeline.run_stage(tmp_path, name, stage(name, "1"), config, manifest, False)
    assert runs == ["source", "reader", "other"]  # nothing changed: every stage reused

    monkeypatch.setattr(pipeline, "REVISIONS", {"source": 1, "reader": 0, "other": 0})
    infos = [pipeline.run_stage(tmp_path, name, stage(name, "2"), config, manifest, False)
             for name in ("source", "reader", "other")]
    assert runs[3:] == ["source", "reader"]
    assert [i["content"] for i in infos] == ["2", "2", "1"]  # "other" reused with its earlier entry
    assert all(isinstance(i["seconds"], float) and i["seconds"] >= 0 for i in infos)  # the run's own time
    assert (tmp_path / "reader" / "out.txt").read_text() == "2"
    assert (tmp_path / "other" / "out.txt").read_text() == "1"
