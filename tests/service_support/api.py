"""Client-side helpers: uploads both ways, job submission and bounded polling.

The waits poll until a condition holds and give up after a generous bound; they only keep a
broken build from hanging, they assert nothing about speed.
"""

from __future__ import annotations

import time

import httpx

from .timing import scaled, speed_factor

TERMINAL = ("succeeded", "failed", "cancelled")

#: Small, quick jobs: most tests need a finished job, not a good fixture.
FAST = {"target_candidates": 2000, "restarts": 1, "upper_bound": False}
#: A few seconds of solving: long enough to be caught running, short enough to rerun.
MEDIUM = {"target_candidates": 20_000, "restarts": 30, "upper_bound": False}
#: A job that keeps a worker busy for minutes, for cancel/kill/time-limit tests.
LONG = {"target_candidates": 100_000, "restarts": 100, "upper_bound": False}

JOB_WAIT_S = 300.0


def upload(client: httpx.Client, data: bytes, how: str = "raw", *, filename: str = "part.stl",
           units: str | None = None, content_type: str = "model/stl") -> httpx.Response:
    """POST /v1/meshes with the bytes as a raw body or as multipart field ``file``."""
    if how == "raw":
        params = {"units": units} if units else None
        return client.post("/v1/meshes", content=data, params=params,
                           headers={"Content-Type": content_type})
    if how == "multipart":
        form = {"units": units} if units else None
        return client.post("/v1/meshes", files={"file": (filename, data, "model/stl")},
                           data=form)
    raise ValueError(how)


def upload_id(client: httpx.Client, data: bytes) -> str:
    response = upload(client, data)
    assert response.status_code in (200, 201), response.text
    return response.json()["id"]


def submit(client: httpx.Client, mesh_id: str, headers: dict | None = None, **params) -> dict:
    response = client.post("/v1/jobs", json={"mesh_id": mesh_id, **params}, headers=headers)
    assert response.status_code == 202, response.text
    return response.json()


def wait_until(fetch, predicate, timeout: float = JOB_WAIT_S, interval: float = 0.05):
    """Call ``fetch()`` until ``predicate(value)``; return the value.

    Fails after ``timeout`` seconds stretched by the machine's measured speed factor
    (:func:`tests.service_support.timing.scaled`): the bound stops a hung test, it is no
    assertion about speed.
    """
    bound = scaled(timeout)
    deadline = time.monotonic() + bound
    while True:
        value = fetch()
        if predicate(value):
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"condition not reached within {bound:.0f} s ({timeout} s x "
                                 f"speed factor {speed_factor()}); last: {value!r}"[:2000])
        time.sleep(interval)


def get_job(client: httpx.Client, job_id: str) -> dict:
    response = client.get(f"/v1/jobs/{job_id}")
    assert response.status_code == 200, response.text
    return response.json()


def wait_job(client: httpx.Client, job_id: str, statuses=TERMINAL,
             timeout: float = JOB_WAIT_S) -> dict:
    return wait_until(lambda: get_job(client, job_id), lambda j: j["status"] in statuses,
                      timeout)


def wait_working(client: httpx.Client, job_id: str) -> dict:
    """Wait until the job runs and its worker reports solver progress (past loading)."""
    return wait_until(
        lambda: get_job(client, job_id),
        lambda j: j["status"] != "queued" and (
            j["status"] != "running"
            or (j["progress"] or {}).get("phase") in ("search", "optimize")),
    )
