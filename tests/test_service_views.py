"""Shareable view links end to end: a signed, expiring ``view_url`` opens one job without a key.

A live server with API keys configured and a known view secret: a job's ``view_url`` opens
its view page, its JSON, its events and every download with no key; the same token opens no
other job (403), no other route (401), nothing after its expiry or once altered (401), and
nothing after the secret is rotated away (401), while ``view_secret_previous`` keeps old
links working during a rotation.
"""

from __future__ import annotations

import time
from urllib.parse import parse_qs, urlsplit

import httpx
import pytest

from service.core.viewlinks import TokenRefused, ViewSigner
from tests.service_support.api import FAST, wait_job
from tests.service_support.hostile import BOX_STL, PROBLEM_JSON
from tests.service_support.server import ServiceProcess

pytestmark = pytest.mark.server

ALPHA, BETA = "alpha-views-key-1", "beta-views-key-2"
A = {"Authorization": f"Bearer {ALPHA}"}
B = {"X-API-Key": BETA}
SECRET, NEW_SECRET = "view-secret-one", "view-secret-two"
DOWNLOADS = ["result", "result.glb", "result.ply", "regions.csv", "source-faces.csv",
             "contact-mesh.stl", "contact-mesh.ply"]


class _Authed:
    def __init__(self, client, headers):
        self.client, self.headers = client, headers

    def get(self, url, **kw):
        return self.client.get(url, headers={**self.headers, **kw.pop("headers", {})}, **kw)


def _server(data_dir, **extra) -> ServiceProcess:
    settings = {"workers": 1, "api_keys": f"{ALPHA},{BETA}", "auth_failure_burst": 1000,
                "view_secret": SECRET, **extra}
    return ServiceProcess(data_dir, **settings).start()


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("views") / "data"


@pytest.fixture(scope="module")
def jobs(data_dir):
    """Two finished jobs of tenant alpha and one of beta, on a server with keys."""
    proc = _server(data_dir)
    try:
        with proc.client() as c:
            mesh = c.post("/v1/meshes?units=mm", content=BOX_STL,
                          headers={**A, "Content-Type": "model/stl"}).json()["id"]
            ids = []
            for headers, seed in ((A, 0), (A, 1), (B, 0)):
                if headers is B:
                    mesh = c.post("/v1/meshes?units=mm", content=BOX_STL,
                                  headers={**B, "Content-Type": "model/stl"}).json()["id"]
                r = c.post("/v1/jobs", json={"mesh_id": mesh, **FAST, "seed": seed},
                           headers=headers)
                assert r.status_code == 202, r.text
                ids.append(r.json()["id"])
            done = [wait_job(_Authed(c, h), i)
                    for h, i in zip((A, A, B), ids, strict=True)]
            assert [d["status"] for d in done] == ["succeeded"] * 3, done
        yield proc, done
    finally:
        proc.stop()


def _token(view_url: str) -> str:
    return parse_qs(urlsplit(view_url).query)["token"][0]


def _problem(response: httpx.Response, status: int, code: str) -> dict:
    assert response.status_code == status, response.text
    assert response.headers["content-type"].startswith(PROBLEM_JSON)
    body = response.json()
    assert body["type"].endswith("/" + code) and body["status"] == status, body
    return body


def test_view_url_opens_the_job_and_its_downloads_without_a_key(jobs):
    proc, (job, _, _) = jobs
    with proc.client() as c:
        assert c.get(f"/v1/jobs/{job['id']}/view").status_code == 401  # the link needs its token
        url = job["view_url"]
        assert url.startswith(f"/v1/jobs/{job['id']}/view?token=")
        page = c.get(url)
        assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
        assert page.headers["referrer-policy"] == "same-origin"  # the token stays here
        token = {"token": _token(url)}
        body = c.get(f"/v1/jobs/{job['id']}", params=token)
        assert body.status_code == 200 and body.json()["status"] == "succeeded"
        # The link's own token comes back, not a fresh one: no renewal past its expiry.
        assert _token(body.json()["view_url"]) == token["token"]
        assert body.json()["result"]["fixture"] == job["result"]["fixture"]
        for name in DOWNLOADS:
            r = c.get(f"/v1/jobs/{job['id']}/{name}", params=token)
            assert r.status_code == 200, (name, r.text[:300])
            with_key = c.get(f"/v1/jobs/{job['id']}/{name}", headers=A)
            assert r.content == with_key.content, name
        events = c.get(f"/v1/jobs/{job['id']}/events", params=token)
        assert events.status_code == 200 and "event: end" in events.text


def test_a_token_opens_no_other_job_and_no_other_route(jobs):
    proc, (job, other, beta_job) = jobs
    token = {"token": _token(job["view_url"])}
    with proc.client() as c:
        for target in (other["id"], beta_job["id"]):
            for path in ("view", "result", "regions.csv"):
                _problem(c.get(f"/v1/jobs/{target}/{path}", params=token), 403,
                         "token-wrong-job")
            _problem(c.get(f"/v1/jobs/{target}", params=token), 403, "token-wrong-job")
        # Not a read-only route of one job: the token is no key there.
        _problem(c.post(f"/v1/jobs/{job['id']}:cancel", params=token), 401, "unauthorized")
        _problem(c.delete(f"/v1/jobs/{job['id']}", params=token), 401, "unauthorized")
        _problem(c.get("/v1/jobs", params=token), 401, "unauthorized")
        _problem(c.get(f"/v1/meshes/{job['mesh_id']}/stl", params=token), 401, "unauthorized")
        # Still there: the refusals deleted and cancelled nothing.
        assert c.get(f"/v1/jobs/{job['id']}", headers=A).json()["status"] == "succeeded"


def test_a_token_moves_the_alpha_slider_of_its_job_only(jobs):
    proc, (job, other, beta_job) = jobs
    token = {"token": _token(job["view_url"])}
    with proc.client() as c:
        made = c.post(f"/v1/jobs/{job['id']}/regions", params=token, json={"alpha": 0.4})
        assert made.status_code in (200, 201), made.text[:300]
        assert made.json()["alpha"] == 0.4
        got = c.get(f"/v1/jobs/{job['id']}/regions/0.4", params=token)
        assert got.status_code == 200 and got.json()["icr"] == made.json()["icr"]
        assert c.get(f"/v1/jobs/{job['id']}/regions/0.4/regions.csv",
                     params=token).status_code == 200
        assert c.get(f"/v1/jobs/{job['id']}/regions", params=token).status_code == 200
        _problem(c.post(f"/v1/jobs/{other['id']}/regions", params=token, json={"alpha": 0.4}),
                 403, "token-wrong-job")


def test_tampered_expired_and_foreign_tokens_are_refused(jobs):
    proc, (job, other, beta_job) = jobs
    token = _token(job["view_url"])
    head, sig = token.split(".")
    signer = ViewSigner(SECRET.encode(), 3600)
    with proc.client() as c:
        def view(t, job_id=job["id"]):
            return c.get(f"/v1/jobs/{job_id}/view", params={"token": t})

        # The payload of another job under this token's signature.
        forged = signer.token(other["id"], "x").split(".")[0] + "." + sig
        _problem(view(forged, other["id"]), 401, "invalid-token")
        flipped = sig[:-2] + ("AA" if sig[-2:] != "AA" else "BB")
        _problem(view(f"{head}.{flipped}"), 401, "invalid-token")
        _problem(view("not-a-token"), 401, "invalid-token")
        _problem(view(""), 401, "invalid-token")
        # Signed with a secret the server never had.
        stranger = ViewSigner(b"some other secret", 3600).token(job["id"], "")
        _problem(view(stranger), 401, "invalid-token")
        # A genuine token past its expiry.
        expired = signer.token(job["id"], job_owner(c, job), now=time.time() - 7200)
        _problem(view(expired), 401, "token-expired")
        # A genuine token naming another tenant opens nothing of alpha's (404, as a key would).
        wrong_owner = signer.token(job["id"], "0123456789abcdef")
        _problem(view(wrong_owner), 404, "job-not-found")
        # The genuine one still works.
        assert view(token).status_code == 200


def job_owner(client, job) -> str:
    """The owner id a token of ``job`` carries (read back from a genuine token)."""
    import base64

    head = _token(job["view_url"]).split(".")[0]
    payload = base64.urlsafe_b64decode(head + "=" * (-len(head) % 4)).decode()
    version, job_id, _, owner = payload.split(":")
    assert (version, job_id) == ("v1", job["id"]) and len(owner) == 16
    return owner


def test_rotating_the_secret_revokes_links(jobs, data_dir):
    proc, (job, _, _) = jobs
    old_url = job["view_url"]
    proc.stop()
    try:
        # A rotation in progress: the old secret still accepted, new links signed anew.
        proc = _server(data_dir, view_secret=NEW_SECRET, view_secret_previous=SECRET)
        with proc.client() as c:
            assert c.get(old_url).status_code == 200
            new_url = c.get(f"/v1/jobs/{job['id']}", headers=A).json()["view_url"]
            assert _token(new_url) != _token(old_url)
            ViewSigner(NEW_SECRET.encode(), 60).check(_token(new_url), job["id"])
        proc.stop()
        # The old secret removed: its links are revoked, the new ones work.
        proc = _server(data_dir, view_secret=NEW_SECRET)
        with proc.client() as c:
            _problem(c.get(old_url), 401, "invalid-token")
            assert c.get(new_url).status_code == 200
    finally:
        proc.stop()
        jobs[0].start()  # later tests (none today) get the module's server back


def test_signer_binds_job_expiry_and_owner():
    signer = ViewSigner(b"k", 100)
    t = signer.token("job1", "owner1", now=1000.0)
    assert signer.check(t, "job1", now=1099.0) == "owner1"
    with pytest.raises(TokenRefused) as expired:
        signer.check(t, "job1", now=1100.0)
    assert (expired.value.status, expired.value.code) == (401, "token-expired")
    with pytest.raises(TokenRefused) as other:
        signer.check(t, "job2", now=1000.0)
    assert (other.value.status, other.value.code) == (403, "token-wrong-job")
    rotated = ViewSigner(b"k2", 100, previous=b"k")
    assert rotated.check(t, "job1", now=1000.0) == "owner1"
    with pytest.raises(TokenRefused) as revoked:
        ViewSigner(b"k2", 100).check(t, "job1", now=1000.0)
    assert revoked.value.code == "invalid-token"


def test_generated_secret_is_kept_in_the_data_folder(tmp_path):
    from service.core.viewlinks import load_secret

    first = load_secret("", tmp_path)
    assert len(first) == 64 and load_secret("", tmp_path) == first
    assert (tmp_path / "view-secret").stat().st_mode & 0o077 == 0
    assert load_secret("configured", tmp_path) == b"configured"
