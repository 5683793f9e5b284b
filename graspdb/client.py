"""A small typed Python client for the graspdb service (httpx; imports nothing of the server).

Clouds go as base64 little-endian float32 (``graspdb.wire``, 12 bytes a point) in a job's JSON,
and as the binary body itself (``application/octet-stream``, ``api.binary``) to an endpoint, so a
full depth frame is 3.7 MB on the wire, not 4.9 MB of base64 in JSON; an endpoint call
that comes back ``202`` is followed to its job and waited on; batch jobs show a tqdm progress
bar; every failure is an exception saying what went wrong: :class:`ServiceError` (``status``,
``detail``), :class:`ServiceUnreachable`, :class:`JobTimeout`. Waiting rides out a short
outage (``503`` or no answer) until the wait's deadline. More: docs/methods/api.md.

Example::

    from graspdb.client import Client
    with Client("http://127.0.0.1:8000") as gdb:
        answer = gdb.affordance(points, history=[{"position": p, "force": f, "torque": t, "success": True}])
        job = gdb.submit([{"kind": "affordance", "request": gdb.affordance_request(points)}] * 100)
        results = gdb.wait(job)["results"]
"""
from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any, Iterable, Mapping

import httpx
import numpy as np
from tqdm import tqdm

from graspdb.wire import encode_b64_points

# The algorithm endpoints by job item kind (docs/service.md).
KIND_PATHS = {
    "classify": "/v1/grasps/classify",
    "retrieve": "/v1/shapes/retrieve",
    "prototypes": "/v1/prototypes/fit",
    "plan": "/v1/grasps/plan",
    "affordance": "/v1/affordance",
}

#: Longest ``request`` query parameter of a binary body (characters); longer requests go as JSON.
MAX_QUERY_REQUEST = 4096
#: The binary body's media type: little-endian float32 x, y, z (``api.binary``).
OCTET_STREAM = "application/octet-stream"

# What the endpoint answers for an item error of each type (api.kinds.item_response).
ITEM_ERROR_STATUS = {"input_error": 422, "store_error": 503}


class ServiceError(Exception):
    """An HTTP error answer: ``status`` and the server's ``detail`` (string or list of errors)."""

    def __init__(self, status: int, detail: Any, method: str = "", url: str = ""):
        self.status = status
        self.detail = detail
        super().__init__(" ".join(p for p in (str(status), method, url) if p) + f": {self.describe(detail)}")

    @staticmethod
    def describe(detail: Any) -> str:
        if isinstance(detail, list):
            parts = []
            for err in detail:
                loc = ".".join(str(p) for p in err.get("loc", []))
                parts.append(f"{loc}: {err.get('msg')}")
            return "; ".join(parts)
        return str(detail)


class ServiceUnreachable(ConnectionError):
    """Nothing answered at the service URL (not running, wrong address, network down)."""


class JobTimeout(TimeoutError):
    """A job did not finish within the client's timeout (it keeps running on the server)."""


def _listify(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Mapping):
        return {k: _listify(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_listify(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


class WirePoints(str):
    """``points_b64`` text that also keeps its points' little-endian float32 bytes (``raw``), for a binary body."""

    raw: bytes

    @classmethod
    def of(cls, points: np.ndarray) -> "WirePoints":
        points = np.asarray(points, dtype=np.float64)
        text = cls(encode_b64_points(points))
        text.raw = np.ascontiguousarray(points, dtype="<f4").tobytes()
        return text


def cloud(points: np.ndarray | str, frame_id: str = "", **extra: Any) -> dict:
    """A request cloud: an (n, 3) array as ``points_b64``, or an uploaded cloud's id."""
    if isinstance(points, str):
        return {"cloud_id": points, "frame_id": frame_id, **_listify(extra)}
    return {"points_b64": WirePoints.of(points), "frame_id": frame_id, **_listify(extra)}


def binary_form(body: dict) -> tuple[bytes, dict] | None:
    """A request with one array cloud as a binary body (``api.binary``): ``(body bytes, query parameters)``, else None."""
    fields = [k for k, v in body.items() if isinstance(v, dict) and isinstance(v.get("points_b64"), WirePoints)]
    if len(fields) != 1:
        return None
    given = body[fields[0]]
    if set(given) - {"points_b64", "viewpoint", "frame_id"}:
        return None
    params = {"request": json.dumps(_listify({k: v for k, v in body.items() if k != fields[0]}))}
    if len(params["request"]) > MAX_QUERY_REQUEST:  # many client poses: the JSON body, not a long URL
        return None
    if given.get("viewpoint") is not None:
        params["viewpoint"] = ",".join(repr(float(v)) for v in given["viewpoint"])
    if given.get("frame_id"):
        params["frame_id"] = given["frame_id"]
    return given["points_b64"].raw, params


def item_error(result: dict, method: str = "", url: str = "") -> ServiceError:
    """The exception for a job item's ``{"error": …}`` result, with the endpoint's status."""
    err = result["error"]
    status = ITEM_ERROR_STATUS.get(err.get("type"), 500)
    if status == 422:
        detail: Any = [{"loc": ["body", err.get("field", "")], "msg": err.get("message")}]
    else:
        detail = err.get("message", "internal error")
    return ServiceError(status, detail, method, url)


class Client:
    """Client of one graspdb service.

    Parameters
    ----------
    base_url : str
        e.g. ``http://127.0.0.1:8000``.
    api_key : str, optional
        Sent as ``X-API-Key``.
    timeout : float
        Seconds per HTTP request (waiting on a job has its own timeout).
    transport : httpx transport, optional
        For tests (e.g. ``httpx.ASGITransport(app)``).
    binary : bool
        Send an endpoint request's one array cloud as the binary body (default); False: as
        ``points_b64`` inside the JSON (servers before the binary body).
    """

    def __init__(self, base_url: str = "http://127.0.0.1:8000", api_key: str | None = None,
                 timeout: float = 60.0, transport: httpx.BaseTransport | None = None, binary: bool = True):
        headers = {"X-API-Key": api_key} if api_key else {}
        self.base_url = base_url
        self.binary = binary
        self.http = httpx.Client(base_url=base_url, headers=headers, timeout=timeout, transport=transport)

    def close(self) -> None:
        self.http.close()

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- plumbing ------------------------------------------------------------------------
    def _request(self, method: str, url: str, **kwargs) -> httpx.Response:
        try:
            response = self.http.request(method, url, **kwargs)
        except httpx.TransportError as exc:
            raise ServiceUnreachable(f"{method} {self.base_url}{url}: {type(exc).__name__}: {exc}") from exc
        if response.status_code >= 400:
            try:
                detail = response.json().get("detail", response.text)
            except (ValueError, AttributeError):
                detail = response.text
            raise ServiceError(response.status_code, detail, method, url)
        return response

    def _json(self, method: str, url: str, **kwargs) -> Any:
        return self._request(method, url, **kwargs).json()

    def _poll(self, url: str, deadline: float | None) -> dict:
        """GET ``url``, retrying through 503s and connection failures until ``deadline``."""
        while True:
            try:
                return self._json("GET", url)
            except (ServiceUnreachable, ServiceError) as exc:
                transient = isinstance(exc, ServiceUnreachable) or exc.status == 503
                if not transient or (deadline is not None and time.monotonic() > deadline):
                    raise
                time.sleep(1.0)

    # -- health and store ----------------------------------------------------------------
    def health(self) -> dict:
        return self._json("GET", "/healthz")

    def ready(self) -> dict:
        """The readiness document; raises ServiceError(503) while the service is not ready."""
        return self._json("GET", "/readyz")

    def store(self) -> dict:
        return self._json("GET", "/v1/store")

    def objects(self, offset: int = 0, limit: int = 50, **filters: str) -> dict:
        return self._json("GET", "/v1/store/objects", params={"offset": offset, "limit": limit, **filters})

    def object(self, object_id: str) -> dict:
        return self._json("GET", f"/v1/store/objects/{object_id}")

    def mesh(self, object_id: str, out: str | Path | None = None) -> bytes:
        """The object's PLY mesh bytes (also written to ``out`` when given)."""
        data = self._request("GET", f"/v1/store/objects/{object_id}/mesh").content
        if out is not None:
            Path(out).write_bytes(data)
        return data

    def upload_cloud(self, path: str | Path) -> str:
        """Upload a PLY or PCD file; returns the ``cloud_id`` to use in requests."""
        path = Path(path)
        with open(path, "rb") as fh:
            return self._json("POST", "/v1/clouds", files={"file": (path.name, fh)})["cloud_id"]

    def upload_points(self, points: np.ndarray) -> str:
        """Upload an (n, 3) array as a binary body (little-endian float32); returns its ``cloud_id``."""
        data = np.ascontiguousarray(points, dtype="<f4").tobytes()
        return self._json("POST", "/v1/clouds", content=data, headers={"content-type": OCTET_STREAM})["cloud_id"]

    # -- algorithm endpoints -------------------------------------------------------------
    def run(self, kind: str, request: dict, wait: float | None = None, timeout: float = 300.0) -> dict:
        """Run one request of ``kind`` (see :data:`KIND_PATHS`) at its endpoint; the answer."""
        return self.call(KIND_PATHS[kind], request, wait=wait, timeout=timeout)

    def call(self, path: str, body: dict, wait: float | None = None, timeout: float = 300.0) -> dict:
        """POST an algorithm request; follow a 202 to its job; return the answer."""
        params = {} if wait is None else {"wait": wait}
        binary = binary_form(body) if self.binary else None
        if binary is None:
            response = self._request("POST", path, json=_listify(body), params=params)
        else:
            response = self._request("POST", path, content=binary[0], params=params | binary[1],
                                     headers={"content-type": OCTET_STREAM})
        if response.status_code != 202:
            return response.json()
        job = self.wait(response.json()["id"], timeout=timeout, progress=False)
        result = job["results"][0]
        if result is None:
            raise ServiceError(409, "the job was cancelled before this item ran", "POST", path)
        if "error" in result:
            raise item_error(result, "POST", path)
        return result

    @staticmethod
    def classify_request(points: np.ndarray | str, viewpoint, grasps: Iterable[Mapping] | None = None,
                         frame_id: str = "", **options: Any) -> dict:
        """The ``POST /v1/grasps/classify`` body: a scene cloud (``points`` (n, 3) in the cloud's
        frame, or an uploaded cloud's id), the sensor ``viewpoint`` [x, y, z], optional hand
        ``grasps`` to score (``{"position", "orientation"}``, quaternion xyzw), and ``options``
        (``top_k``, ``max_candidates``); unset options take the server's defaults."""
        body = {"cloud": cloud(points, frame_id, viewpoint=np.asarray(viewpoint, dtype=float)), **_listify(options)}
        if grasps is not None:
            body["grasps"] = _listify(list(grasps))
        return body

    def classify(self, points: np.ndarray | str, viewpoint, grasps: Iterable[Mapping] | None = None,
                 frame_id: str = "", wait: float | None = None, **options: Any) -> dict:
        """Ranked parallel-jaw grasps by template classification ([Bohg16]): ``{"grasps", "frame_id"}``."""
        return self.run("classify", self.classify_request(points, viewpoint, grasps, frame_id, **options), wait)

    def retrieve(self, points: np.ndarray | str, viewpoint, grasps: Iterable[Mapping] | None = None,
                 frame_id: str = "", wait: float | None = None, **options: Any) -> dict:
        """Shape retrieval ([Bohg16] §IV-D) for ``grasps`` (default: the top classified one);
        ``options``: ``positive_only``, ``sample_points``, ``max_exemplars``, ``max_candidates``."""
        return self.run("retrieve", self.classify_request(points, viewpoint, grasps, frame_id, **options), wait)

    @staticmethod
    def affordance_request(object_points: np.ndarray | str, history: Iterable[Mapping] = (),
                           query_points: np.ndarray | None = None, frame_id: str = "") -> dict:
        """The ``POST /v1/affordance`` body (also a job item's ``request``)."""
        body = {"object": cloud(object_points, frame_id), "history": _listify(list(history))}
        if query_points is not None:
            body["query_points"] = _listify(np.asarray(query_points, dtype=float))
        return body

    def affordance(self, object_points: np.ndarray | str, history: Iterable[Mapping] = (),
                   query_points: np.ndarray | None = None, frame_id: str = "", wait: float | None = None) -> dict:
        """Suction-grasp affordance ([Veres20]): probabilities, centre of mass, mass, next point."""
        return self.run("affordance", self.affordance_request(object_points, history, query_points, frame_id), wait)

    # -- jobs ----------------------------------------------------------------------------
    def submit(self, items: list[dict], idempotency_key: str | None = None) -> str:
        """Queue a batch ``[{"kind", "request"}, …]``; returns the job id."""
        headers = {"Idempotency-Key": idempotency_key} if idempotency_key else {}
        return self._json("POST", "/v1/jobs", json={"items": _listify(items)}, headers=headers)["id"]

    def job(self, job_id: str) -> dict:
        return self._json("GET", f"/v1/jobs/{job_id}")

    def jobs(self, offset: int = 0, limit: int = 50) -> dict:
        return self._json("GET", "/v1/jobs", params={"offset": offset, "limit": limit})

    def cancel(self, job_id: str) -> dict:
        return self._json("DELETE", f"/v1/jobs/{job_id}")

    def wait(self, job_id: str, timeout: float | None = None, poll: float = 0.25, progress: bool = True) -> dict:
        """Poll until the job is done or cancelled (progress bar of items); returns the job.

        Raises :class:`JobTimeout` after ``timeout`` seconds (None: no limit).
        """
        deadline = None if timeout is None else time.monotonic() + timeout
        url = f"/v1/jobs/{job_id}"
        job = self._poll(url, deadline)
        with tqdm(total=job["progress"]["total"], desc=f"job {job_id[:8]}", unit="item",
                  disable=not progress) as bar:
            while True:
                bar.update(job["progress"]["done"] - bar.n)
                if job["state"] in ("done", "cancelled"):
                    return job
                if deadline is not None and time.monotonic() > deadline:
                    raise JobTimeout(f"job {job_id} not done after {timeout:.0f}s ({job['progress']})")
                time.sleep(poll)
                job = self._poll(url, deadline)

    def results(self, items: list[dict], timeout: float | None = None, progress: bool = True,
                idempotency_key: str | None = None) -> list[dict]:
        """Submit a batch, wait for it and return its results in item order; a failed item
        raises its :class:`ServiceError` (``.index`` says which)."""
        job = self.wait(self.submit(items, idempotency_key), timeout=timeout, progress=progress)
        out = []
        for i, result in enumerate(job["results"]):
            if result is None:
                raise ServiceError(409, f"job {job['id']} was cancelled before item {i} ran")
            if "error" in result:
                error = item_error(result, "item", str(i))
                error.index = i
                raise error
            out.append(result)
        return out
