"""The web viewer end to end in headless Chromium (Debian's ``chromium`` + ``chromium-driver``,
driven by Selenium), against a real ``graspdb serve`` on the tiny store with the API key on.

The browser runs with every non-loopback host unreachable (a dead proxy with only loopback
bypassed, and a resolver that resolves nothing), so the viewer, ``/docs`` and ``/redoc`` are
shown to work on a lab network without internet. Screenshots ``viewer_*.png`` go to the directory
``VIEWER_SCREENSHOTS`` names (``VIEWER_SCREENSHOTS=docs/results`` refreshes the README's), else to
the test's temporary directory, so a test run leaves the working tree as it was. When no browser
is installed the test is skipped and says why.
"""
from __future__ import annotations

import io
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from urllib.parse import urlparse

import httpx
import numpy as np
import pytest
import redis as redis_lib

from graspdb.embedded_redis import free_port
from tests.integration.servers import REPO, wait_serving
from tests.scenes import BOX_EYE, box_view

pytestmark = pytest.mark.integration

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMEDRIVER = shutil.which("chromedriver") or "/usr/bin/chromedriver"
API_KEY = "viewer-test-key"
BOX = 0.06  # edge of the test cube, m (tests.scenes.box_view)
MASS = 0.2  # kg of the cube in the exploration history
G = 9.81


def browser_missing() -> str | None:
    """Why the browser test cannot run here, or None."""
    for path, package in ((CHROMIUM, "chromium"), (CHROMEDRIVER, "chromium-driver")):
        if not os.access(path, os.X_OK):
            return f"{path} not found: apt-get install -y chromium chromium-driver (.ci/run does)"
    try:
        import selenium  # noqa: F401
    except ImportError:
        return "selenium not installed (pip install selenium)"
    return None


@pytest.fixture(scope="module")
def server(redis_server, tiny_store, tmp_path_factory):
    """``graspdb serve`` (API + one worker) on the tiny store, the API key on; yields (url, redis)."""
    port = free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("GRASPDB_")}
    env.update(GRASPDB_STORE=str(tiny_store), GRASPDB_REDIS_URL=redis_server.url, GRASPDB_PORT=str(port),
               GRASPDB_API_KEY=API_KEY, PYTHONPATH=str(REPO))
    log = tmp_path_factory.mktemp("viewer") / "serve.log"
    serve = subprocess.Popen([sys.executable, "-m", "graspdb", "serve"], env=env, cwd=REPO,
                             stdout=open(log, "wb"), stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}"
    try:
        wait_serving(url, serve, log, timeout=300)  # the CLI imports open3d: slow on a loaded machine
        yield url, redis_lib.Redis.from_url(redis_server.url)
    finally:
        serve.send_signal(signal.SIGINT)
        serve.wait(60)


@pytest.fixture(scope="module")
def driver(tmp_path_factory):
    reason = browser_missing()
    if reason:
        print(f"\nSKIPPED browser test: {reason}", file=sys.stderr)
        pytest.skip(reason)
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for flag in ("--headless=new", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--disable-dev-shm-usage",
                 # WebGL without a GPU: SwiftShader, which Chromium only uses when told to
                 "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                 "--window-size=1500,900", f"--user-data-dir={tmp_path_factory.mktemp('chromium')}",
                 # No internet: every non-loopback request goes to a dead proxy; names resolve to nothing.
                 "--proxy-server=http://127.0.0.1:9", "--proxy-bypass-list=127.0.0.1",
                 "--host-resolver-rules=MAP * ~NOTFOUND , EXCLUDE 127.0.0.1"):
        options.add_argument(flag)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL", "performance": "ALL"})
    browser = webdriver.Chrome(options=options, service=Service(CHROMEDRIVER))
    browser.set_script_timeout(120)
    yield browser
    browser.quit()


def requested_urls(driver) -> list[str]:
    """Every URL the browser asked for since the last call (Chrome's performance log)."""
    urls = []
    for entry in driver.get_log("performance"):
        message = json.loads(entry["message"])["message"]
        if message["method"] == "Network.requestWillBeSent":
            urls.append(message["params"]["request"]["url"])
    return urls


def wait_for(driver, script: str, timeout: float = 120.0, what: str = ""):
    """Poll ``return <script>`` in the page until truthy; the page's message and console on timeout."""
    deadline = time.monotonic() + timeout
    while True:
        value = driver.execute_script(f"return {script}")
        if value:
            return value
        if time.monotonic() > deadline:
            message = driver.execute_script("return window.viewer && window.viewer.state.message")
            console = [e["message"] for e in driver.get_log("browser")]
            raise AssertionError(f"timed out waiting for {what or script}; page message: {message!r}; console: {console}")
        time.sleep(0.2)


def message(driver) -> str:
    return driver.execute_script("return window.viewer.state.message")


def settle(driver) -> None:
    """Wait until no job runs and every exemplar mesh requested has been placed."""
    wait_for(driver, "!window.viewer.busy", what="the job to finish")
    driver.execute_async_script(
        "const done = arguments[0]; Promise.all(window.viewer.state.results?.pending || []).then(() => done(true))")


def shown(driver) -> dict:
    return driver.execute_script(
        "const s = window.viewer.state.shown; return s && {kind: s.kind, jobId: s.jobId, answer: s.answer}")


def run_kind(driver, kind: str, **params) -> dict:
    """Fill the kind's form, press its button, wait for its new answer to be drawn; the answer."""
    before = (shown(driver) or {}).get("jobId")
    for name, value in params.items():
        set_value(driver, f"param-{kind}-{name}", value)
    driver.find_element("id", f"run-{kind}").click()
    wait_for(driver, f"window.viewer.state.shown?.kind === '{kind}' && window.viewer.state.shown.jobId !== '{before}'",
             what=f"the {kind} answer")
    settle(driver)
    return shown(driver)["answer"]


def set_value(driver, element_id: str, value) -> None:
    driver.execute_script(
        "const e = document.getElementById(arguments[0]); e.value = arguments[1];"
        "e.dispatchEvent(new Event('change'))", element_id, str(value))


def upload(driver, path: Path) -> None:
    driver.find_element("id", "file").send_keys(str(path))


def npy_bytes(points: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, points.astype(np.float32), allow_pickle=False)
    return buf.getvalue()


def history(points: np.ndarray) -> list[dict]:
    """Lifts of the cube at three top-face points: F = m·g down, τ = r × F (r: grasp → centre of mass)."""
    com = np.array([0.0, 0.0, BOX / 2])
    top = points[points[:, 2] > BOX - 0.003]
    force = np.array([0.0, 0.0, -MASS * G])
    attempts = []
    for target, success in (([0.0, 0.0], True), ([0.025, 0.025], False), ([-0.02, 0.0], True)):
        p = top[np.argmin(np.linalg.norm(top[:, :2] - target, axis=1))].astype(float)
        attempts.append({"position": p.tolist(), "force": force.tolist(), "torque": np.cross(com - p, force).tolist(),
                         "success": success})
    return attempts


def stem_point(grasp: dict, gripper: dict) -> list[float]:
    """The middle of a drawn grasp's approach stem, world frame (api/static/viewer/gripper.js: 6 cm behind the palm)."""
    x, y, z, w = grasp["pose"]["orientation"]
    approach = np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])  # the hand's +z
    behind = -gripper["finger_length"] / 2 - gripper["palm_depth"] - 0.03
    return (np.array(grasp["pose"]["position"]) + behind * approach).tolist()


@pytest.mark.slow(seconds=23)
def test_viewer_draws_every_kind_and_the_docs_work_offline(server, driver, tmp_path):
    from selenium.webdriver.common.actions.action_builder import ActionBuilder
    from selenium.webdriver.support import expected_conditions
    from selenium.webdriver.support.ui import WebDriverWait

    url, redis = server
    points, eye = box_view(size=BOX)
    cloud = tmp_path / "box.npy"
    cloud.write_bytes(npy_bytes(points))
    shots = Path(os.environ.get("VIEWER_SCREENSHOTS") or tmp_path)
    shots.mkdir(parents=True, exist_ok=True)

    driver.get(url + "/viewer")
    alert = WebDriverWait(driver, 30).until(expected_conditions.alert_is_present())  # the page asks for the key
    alert.send_keys(API_KEY)
    alert.accept()
    wait_for(driver, "document.getElementById('views').options.length > 1", what="the store's test views")

    # Bad input: the API's message is shown, the page keeps working.
    not_a_cloud = tmp_path / "notes.ply"
    not_a_cloud.write_bytes(b"hello, not a cloud")
    upload(driver, not_a_cloud)
    wait_for(driver, "window.viewer.state.message", what="the bad-file message")
    assert message(driver) == "file: neither a PLY, a PCD nor a .npy file"
    empty = tmp_path / "empty.npy"
    empty.write_bytes(npy_bytes(np.zeros((0, 3))))
    driver.execute_script("document.getElementById('file').value = ''")
    upload(driver, empty)
    wait_for(driver, "window.viewer.state.message.includes('empty')", what="the empty-cloud message")
    set_value(driver, "job-id", "0" * 32)
    driver.find_element("id", "open-job").click()
    wait_for(driver, "window.viewer.state.message.includes('unknown or expired')", what="the unknown-job message")
    assert driver.execute_script("return window.viewer.state.cloud") is None

    # A cloud: the viewpoint typed in, the file uploaded, the scene segmented.
    for axis, value in zip("xyz", BOX_EYE):
        set_value(driver, f"vp-{axis}", value)
    driver.execute_script("document.getElementById('file').value = ''")
    upload(driver, cloud)
    wait_for(driver, "document.getElementById('status').textContent.startsWith('segmented')", what="segmentation")
    assert driver.execute_script("return window.viewer.state.segmentation.clusters.length") == 1
    set_value(driver, "colour-by", "height")
    assert "height above the table" in driver.find_element("id", "legend").text
    set_value(driver, "colour-by", "segment")
    assert "object 1" in driver.find_element("id", "legend").text

    # The upload expires: running on it says so in words, the cloud stays on screen.
    cloud_id = driver.execute_script("return window.viewer.state.cloud.source.cloud_id")
    saved = redis.dump(f"graspdb:array:{cloud_id}")
    redis.delete(f"graspdb:array:{cloud_id}")
    driver.find_element("id", "run-classify").click()
    wait_for(driver, "window.viewer.state.message.includes('expired')", what="the expired-upload message")
    assert driver.execute_script("return window.viewer.state.cloud.points.length") == 3 * len(points)
    redis.restore(f"graspdb:array:{cloud_id}", 0, saved)

    # Classify: every grasp drawn, one clicked, its JSON shown.
    answer = run_kind(driver, "classify", top_k=6, max_candidates=40)
    assert len(answer["grasps"]) == 6
    progress = driver.execute_script("return window.viewer.state.progress")
    assert progress["state"] == "done" and progress["progress"] == {"done": 1, "total": 1}
    assert driver.execute_script("return window.viewer.count('grasp')") == 6
    assert len(driver.find_elements("css selector", "#results li")) == 6
    driver.find_elements("css selector", "#results li")[2].click()
    assert driver.find_elements("css selector", "#results li")[2].get_attribute("class") == "selected"
    assert json.loads(driver.find_element("id", "selected-json").text) == answer["grasps"][2]
    gripper = driver.execute_script("return window.viewer.state.gripper")
    stems = [driver.execute_script("return window.viewer.project(arguments[0])", stem_point(g, gripper))
             for g in answer["grasps"]]
    # grasps at one surface point (two stand-offs, or two the table stopped alike) share a stem:
    # click the grasp whose stem is farthest on screen from every other one
    xy = np.array([[p["x"], p["y"]] for p in stems])
    gap = np.linalg.norm(xy[:, None] - xy[None], axis=-1) + np.diag([np.inf] * len(xy))
    pick = int(np.argmax(gap.min(axis=1)))
    click = ActionBuilder(driver)  # a click in the scene, on the stem of that grasp
    click.pointer_action.move_to_location(int(stems[pick]["x"]), int(stems[pick]["y"]))
    click.pointer_action.click()
    click.perform()
    assert driver.execute_script("return window.viewer.state.results.selectedIndex") == pick
    driver.find_element("id", "copy-json").click()
    wait_for(driver, "window.viewer.state.message === 'selected JSON copied'", 10, "the copy confirmation")
    driver.find_elements("css selector", "#results li")[0].click()  # the best grasp, for the picture
    driver.save_screenshot(str(shots / "viewer_classify.png"))
    classify_job = shown(driver)["jobId"]

    # Retrieve for the top 3 classified grasps: exemplar meshes placed, categories charted.
    answer = run_kind(driver, "retrieve", top_k=3, max_candidates=40)
    assert len(answer["results"]) == 3
    assert driver.execute_script("return window.viewer.count('grasp')") == 3
    first = answer["results"][0]
    assert driver.execute_script("return window.viewer.count('exemplar')") == min(len(first["exemplars"]), 12) > 0
    assert len(driver.find_elements("css selector", "#chart .bar-row")) == len(first["categories"])
    driver.save_screenshot(str(shots / "viewer_retrieve.png"))

    # Affordance on the cube (segment 1) with three lifts: the map, the centre of mass, the attempts.
    attempts = history(points)
    answer = run_kind(driver, "affordance", history=json.dumps(attempts))
    cube = driver.execute_script("return window.viewer.state.segmentation.clusters[0].points")
    assert len(answer["probabilities"]) == cube
    assert driver.execute_script("return window.viewer.count('attempt')") == 3
    assert driver.execute_script("return window.viewer.count('next-best')") == 1
    assert driver.execute_script("return window.viewer.count('com')") == 2  # the point and its ellipsoid
    assert np.linalg.norm(np.array(answer["com"]["position"][:2])) < 0.02  # near the cube's axis
    driver.save_screenshot(str(shots / "viewer_affordance.png"))

    # Prototype fits: each fit's hand and its fitted part, listed by id.
    answer = run_kind(driver, "prototypes", top_k=3, workspace="null")
    fits = answer["fits"]
    assert 0 < len(fits) <= 3
    assert driver.execute_script("return window.viewer.count('grasp')") == len(fits)
    assert driver.execute_script("return window.viewer.count('part')") == len(fits)
    rows = driver.find_elements("css selector", "#results li")
    assert [f["prototype_id"] in row.text and f["preshape"] in row.text for f, row in zip(fits, rows)] == [True] * len(fits)
    assert json.loads(driver.find_element("id", "selected-json").text) == fits[0]
    driver.save_screenshot(str(shots / "viewer_prototypes.png"))
    set_value(driver, "param-prototypes-workspace", json.dumps({"min": [5.0, 5.0, 5.0], "max": [5.1, 5.1, 5.1]}))
    driver.find_element("id", "run-prototypes").click()  # a box holding no object point: refused in words
    wait_for(driver, "window.viewer.state.message.startsWith('workspace: none of')", what="the workspace message")
    assert driver.execute_script("return window.viewer.count('part')") == len(fits)  # the drawing stays
    set_value(driver, "param-prototypes-workspace", "null")

    # The collaborative plan: fused hands with their contributions, the hypotheses' meshes placed.
    answer = run_kind(driver, "plan", top_k=5)
    grasps, hypotheses = answer["grasps"], answer["hypotheses"]
    assert len(grasps) == 5
    assert driver.execute_script("return window.viewer.count('grasp')") == 5
    assert driver.execute_script("return window.viewer.count('hypothesis')") == min(len(hypotheses), 3) > 0
    assert len(driver.find_elements("css selector", "#results li")) == 5 + min(len(hypotheses), 3)
    bars = driver.find_elements("css selector", "#results .contributions")
    assert [len(b.find_elements("css selector", "span")) for b in bars] == [
        sum(v > 0 for v in g["contributions"].values()) for g in grasps]
    best = max(grasps[0]["contributions"], key=grasps[0]["contributions"].get)
    assert best in driver.find_elements("css selector", "#results .contribution-values")[0].text
    assert len(driver.find_elements("css selector", "#chart .bar-row")) == len(answer["confidences"])
    driver.save_screenshot(str(shots / "viewer_plan.png"))
    driver.find_element("id", "param-plan-naive").click()
    answer = run_kind(driver, "plan", top_k=5)
    assert driver.execute_script("return window.viewer.state.shown.inputs.naive") is True
    assert driver.execute_script("return window.viewer.count('grasp')") == len(answer["grasps"])
    # the naive planner serves the top hypothesis's store grasps of quality > 0.9, or says in words
    # why there are none (which of the two depends on the tiny store's labels)
    top = answer["hypotheses"][0]["object_id"]
    if answer["grasps"]:
        assert answer["reason"] is None
        assert all(g["source"] == {**g["source"], "representation": "recognition", "object_id": top}
                   and g["score"] > 0.9 for g in answer["grasps"])
    else:
        assert top in answer["reason"]
        assert driver.find_element("css selector", "#results li.note").text == answer["reason"]

    # An existing job by URL: its cloud and answer come back.
    driver.get(f"{url}/viewer?job={classify_job}")
    wait_for(driver, "window.viewer.state.shown?.kind === 'classify'", what="the opened job")
    assert driver.execute_script("return window.viewer.count('grasp')") == 6
    assert driver.execute_script("return window.viewer.state.cloud.points.length") == 3 * len(points)

    # A store test view: its cloud and viewpoint come with it, and it is segmented.
    view = httpx.get(url + "/v1/store/views", params={"split": "test", "limit": 1},
                     headers={"X-API-Key": API_KEY}).json()["items"][0]
    set_value(driver, "views", view["url"])
    driver.find_element("id", "open-view").click()
    wait_for(driver, "document.getElementById('status').textContent.startsWith('segmented')", what="the view segmented")
    assert driver.execute_script("return window.viewer.state.cloud.points.length") == 3 * view["points"]
    assert [float(driver.find_element("id", f"vp-{a}").get_attribute("value")) for a in "xyz"] == pytest.approx(
        view["viewpoint"], abs=1e-4)
    uncaught = [e["message"] for e in driver.get_log("browser") if "Uncaught" in e["message"]]
    assert not uncaught, uncaught
    viewer_urls = requested_urls(driver)

    # The API docs render with no internet; nothing but loopback was ever asked for.
    operations = sum(len(ops) for ops in httpx.get(url + "/openapi.json").json()["paths"].values())
    driver.get(url + "/docs")
    wait_for(driver, f"document.querySelectorAll('.opblock').length === {operations}", 60, "Swagger UI's operations")
    driver.get(url + "/redoc")
    wait_for(driver, "document.querySelectorAll('[role=menuitem], li[data-item-id]').length >= "
                     f"{operations}", 60, "ReDoc's operation menu")
    urls = viewer_urls + requested_urls(driver)
    assert any(u.endswith("/static/vendor/swagger-ui/swagger-ui-bundle.js") for u in urls)
    outside = [u for u in urls if urlparse(u).scheme in ("http", "https") and urlparse(u).hostname != "127.0.0.1"]
    assert not outside, outside
