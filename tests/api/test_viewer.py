"""The viewer page, its static modules and the offline API docs are served from the package."""
from __future__ import annotations

import re

import pytest


def test_viewer_page_and_its_modules_are_served(client):
    page = client.get("/viewer")
    assert page.status_code == 200 and "text/html" in page.headers["content-type"]
    for src in re.findall(r'(?:src|href)="(/static/[^"]+)"', page.text) + re.findall(r'"(/static/[^"]+\.js)"', page.text):
        assert client.get(src).status_code == 200, src


def test_viewer_is_open_with_the_api_key_on_and_v1_is_not(make_client):
    client = make_client(api_key="s3cret")
    assert client.get("/viewer").status_code == 200
    assert client.get("/static/vendor/three/three.module.js").status_code == 200
    assert client.get("/v1/store").status_code == 401


@pytest.mark.parametrize("page, asset", [("/docs", "swagger-ui-bundle.js"), ("/redoc", "redoc.standalone.js")])
def test_docs_load_only_vendored_assets(client, page, asset):
    html = client.get(page).text
    urls = re.findall(r'(?:src|href)="([^"]+)"', html)
    assert any(u.endswith(asset) for u in urls)
    assert not [u for u in urls if u.startswith("http")], urls
    assert "fonts.googleapis" not in html
    for url in urls:
        assert client.get(url).status_code == 200, url


@pytest.mark.parametrize("lib, licence", [("three", "MIT"), ("swagger-ui", "Apache License"), ("redoc", "MIT")])
def test_vendored_libraries_carry_their_licences(client, lib, licence):
    assert licence in client.get(f"/static/vendor/{lib}/LICENSE").text
