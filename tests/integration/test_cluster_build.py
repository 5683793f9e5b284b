"""``graspdb store build --cluster``: the objects built by a real Celery worker over a real Redis equal a local build's."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys

import pytest

from tests.integration.servers import REPO

pytestmark = pytest.mark.integration


def build(out, env, *extra) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "graspdb", "store", "build", "--profile", "tiny", "--cluster",
                           "--out", str(out), "--quiet", *extra], env=env, cwd=REPO, capture_output=True,
                          text=True, timeout=900)


def data_files(store) -> dict[str, str]:
    """``{path: sha256}`` of the per-object and exemplar files (the arrays, meshes and records)."""
    files = json.loads((store / "manifest.json").read_text())["files"]
    return {k: v for k, v in files.items() if k.startswith(("objects/", "exemplars/"))}


@pytest.mark.slow(seconds=20)
def test_cluster_build_equals_the_local_build_byte_for_byte_and_resumes(env, worker, tiny_store, tmp_path):
    # The model stages run in the building process whichever way the objects were built, so the
    # local build's are laid in beforehand: the build reuses them only if every object the cluster
    # built hashes as the local one did (a stage's key holds each object's done.json), so the
    # whole store, stages included, must come out byte for byte the local one.
    out = tmp_path / "cluster-tiny"
    local_manifest = json.loads((tiny_store / "manifest.json").read_text())
    for stage in local_manifest["models"]:
        shutil.copytree(tiny_store / stage, out / stage)
    done = build(out, env)
    assert done.returncode == 0, done.stderr[-3000:]
    local, cluster = data_files(tiny_store), data_files(out)
    assert len(local) > 16 * 10
    assert cluster == local
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["files"] == local_manifest["files"] and manifest["models"] == local_manifest["models"]

    # resume: an object lost from the store directory is rebuilt on the cluster, the rest are kept
    victim = manifest["objects"][3]["id"]
    kept = (out / "objects" / manifest["objects"][0]["id"] / "done.json").stat().st_mtime_ns
    shutil.rmtree(out / "objects" / victim)
    done = build(out, env)
    assert done.returncode == 0, done.stderr[-3000:]
    assert data_files(out) == local
    assert (out / "objects" / manifest["objects"][0]["id"] / "done.json").stat().st_mtime_ns == kept
