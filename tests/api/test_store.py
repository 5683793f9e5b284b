"""The store endpoints against the real tiny store."""
from __future__ import annotations

import base64

import numpy as np

from models_store.store import Store


def test_summary_matches_the_manifest(client, tiny_store):
    store = Store.open(tiny_store)
    body = client.get("/v1/store").json()
    assert body["objects"] == len(store.object_ids) >= 12
    assert body["object_ids"] == store.object_ids
    assert body["profile"] == "tiny"
    assert sum(body["categories"].values()) == body["objects"]


def test_objects_are_paged_and_filtered(client, tiny_store):
    store = Store.open(tiny_store)
    first = client.get("/v1/store/objects", params={"limit": 5}).json()
    rest = client.get("/v1/store/objects", params={"offset": 5, "limit": 500}).json()
    assert first["total"] == len(store.object_ids)
    assert [o["id"] for o in first["items"] + rest["items"]] == store.object_ids
    category = store.object(store.object_ids[0])["category"]
    only = client.get("/v1/store/objects", params={"category": category, "limit": 500}).json()
    assert only["items"] and all(o["category"] == category for o in only["items"])


def test_object_record_and_mesh(client, tiny_store):
    store = Store.open(tiny_store)
    object_id = store.object_ids[0]
    record = client.get(f"/v1/store/objects/{object_id}").json()
    assert record["mass"] == store.object(object_id)["mass"]
    mesh = client.get(record["mesh_url"])
    assert mesh.status_code == 200
    assert mesh.content == store.mesh_path(object_id).read_bytes()
    assert mesh.content.startswith(b"ply")


def test_unknown_object_is_404(client):
    assert client.get("/v1/store/objects/no-such-thing").status_code == 404
    assert client.get("/v1/store/objects/no-such-thing/mesh").status_code == 404


def test_missing_store_is_503_naming_it(make_client, tmp_path):
    client = make_client(store=tmp_path / "nowhere")
    response = client.get("/v1/store")
    assert response.status_code == 503
    assert "nowhere" in response.json()["detail"]


def test_views_are_listed_per_object_and_filtered_by_split(client, tiny_store):
    store = Store.open(tiny_store)
    test_ids = [i for i in store.object_ids if store.object(i)["split"] == "test"]
    page = client.get("/v1/store/views", params={"split": "test", "limit": 500}).json()
    assert page["total"] == sum(len(store.object_array(i, "view_viewpoint")) for i in test_ids)
    assert sorted({v["object_id"] for v in page["items"]}) == sorted(test_ids)
    first = page["items"][0]
    offsets = store.object_array(first["object_id"], "view_offsets")
    assert first["points"] == offsets[first["view"] + 1] - offsets[first["view"]]
    assert first["viewpoint"] == store.object_array(first["object_id"], "view_viewpoint")[first["view"]].tolist()


def test_view_cloud_is_the_stored_points(client, tiny_store):
    store = Store.open(tiny_store)
    object_id = store.object_ids[0]
    body = client.get(f"/v1/store/objects/{object_id}/views/1").json()
    offsets = store.object_array(object_id, "view_offsets")
    expected = store.object_array(object_id, "view_points")[offsets[1]: offsets[2]]
    points = np.frombuffer(base64.b64decode(body["points_b64"]), dtype="<f4").reshape(-1, 3)
    np.testing.assert_array_equal(points, expected)
    assert body["frame_id"] == "table" and body["points"] == len(expected)
    np.testing.assert_array_equal(body["object_transform"], store.object_array(object_id, "view_pose")[1])


def test_unknown_view_is_404_naming_the_views_there_are(client, tiny_store):
    store = Store.open(tiny_store)
    object_id = store.object_ids[0]
    n_views = len(store.object_array(object_id, "view_viewpoint"))
    response = client.get(f"/v1/store/objects/{object_id}/views/{n_views}")
    assert response.status_code == 404 and f"has {n_views} views" in response.json()["detail"]
    assert client.get("/v1/store/objects/nothing/views/0").status_code == 404
