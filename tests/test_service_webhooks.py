"""End to end: webhooks to a real receiver on loopback, across a killed and restarted server.

The receiver (tests/service_support/webhooks.py) is a small HTTP server thread of this test.
Every delivery's signature is checked with the tests' own code, written from the Standard
Webhooks specification (hmac and base64, nothing imported from the service); it answers as the test tells it: 500,
not at all (its port closed), then 200. The assertion of issue 14: each job's end reaches
the receiver with exactly one successful (2xx) delivery, correctly signed, whatever
happened to the server and the receiver in between.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import json
import secrets

import pytest

from tests.service_support.api import (
    FAST,
    LONG,
    get_job,
    submit,
    upload_id,
    wait_job,
    wait_until,
)
from tests.service_support.cluster import PostgresServer, postgres_unavailable
from tests.service_support.fixtures import server_factory_fixture, service_fixture
from tests.service_support.server import ServiceProcess
from tests.service_support.stl import binary_stl, box_triangles
from tests.service_support.webhooks import Receiver, verified

pytestmark = pytest.mark.server

BOX = binary_stl(box_triangles((3.0, 2.0, 1.0), 1))
#: Fast retries: the back-off's shape is the same, its scale is a setting.
QUICK = {"webhook_backoff_s": 0.2, "webhook_backoff_max_s": 0.5, "webhook_max_attempts": 100,
         "webhook_timeout_s": 5, "webhook_poll_s": 0.5}

server = server_factory_fixture()
#: One server for the refusal cases: they only need it to answer.
service = service_fixture(workers=1)


@pytest.fixture
def receiver():
    r = Receiver()
    yield r
    r.down()


def check_deliveries(receiver: Receiver, job: dict, secret: str) -> None:
    """Every request for ``job``: one webhook-id, signed with ``secret``, its payload the
    job as GET shows it (without result, webhook and view_url); exactly one answered 2xx."""
    got = receiver.of_job(job["id"])
    assert got, f"no delivery for job {job['id']}"
    assert {r["headers"]["webhook-id"] for r in got} == {job["webhook"]["id"]}
    assert all(verified(secret, r["headers"], r["body"]) for r in got)
    assert all(r["path"] == "/hooks/fixture?tenant=plant-7" for r in got)
    assert [r["answered"] for r in got].count(200) == 1
    payload = json.loads(got[0]["body"])
    assert all(json.loads(r["body"]) == payload for r in got)  # retries send the same body
    assert payload["type"] == f"job.{job['status']}" == job["webhook"]["event"]
    assert payload["timestamp"] == job["finished_at"]
    # view_url is a signed link made per request (its expiry counts from then): not frozen
    # into the payload; GET the job for one.
    assert payload["data"] == {k: v for k, v in job.items()
                               if k not in ("result", "webhook", "view_url")}


def test_one_signed_delivery_per_job_across_a_killed_server(server, receiver, tmp_path):
    secret = "whsec_" + base64.b64encode(secrets.token_bytes(32)).decode()
    settings = {"workers": 1, "webhook_secret": secret, **QUICK}
    data_dir = tmp_path / "persistent"
    svc = server(data_dir, **settings)
    with svc.client() as c:
        assert c.get("/v1/webhooks/secret").json()["secret"] == secret
        mesh_id = upload_id(c, BOX)
        done = [submit(c, mesh_id, **FAST, seed=s, callback_url=receiver.url)
                for s in range(2)]
        timed_out = submit(c, mesh_id, **LONG, time_limit_s=1, callback_url=receiver.url)
        cancelled = submit(c, mesh_id, **LONG, callback_url=receiver.url)
        plain = submit(c, mesh_id, **FAST, seed=9)  # no callback_url: nothing is sent
        assert cancelled["webhook"]["status"] == "waiting"
        assert c.post(f"/v1/jobs/{cancelled['id']}:cancel").status_code == 200
        jobs = [*done, timed_out, cancelled]
        ended = [wait_job(c, j["id"]) for j in jobs]
        assert [j["status"] for j in ended] == ["succeeded", "succeeded", "failed", "cancelled"]
        assert wait_job(c, plain["id"])["webhook"] is None
        # The receiver answers 500: each delivery is retried and stays pending.
        for job in jobs:
            seen = wait_until(lambda j=job: get_job(c, j["id"]),
                              lambda j: j["webhook"]["attempts"] >= 2)
            assert seen["webhook"]["status"] == "pending"
            assert seen["webhook"]["last_status_code"] == 500
            assert seen["webhook"]["next_attempt_at"] is not None
        # Then the receiver goes away: connections are refused.
        receiver.down()
        for job in jobs:
            wait_until(lambda j=job: get_job(c, j["id"]),
                       lambda j: "refused" in (j["webhook"]["last_error"] or "").lower())
    svc.kill9()  # mid-way: every delivery pending, some perhaps being sent

    receiver.status = 200
    receiver.up()
    svc = server(data_dir, **settings)
    with svc.client() as c:
        final = [wait_until(lambda j=job: get_job(c, j["id"]),
                            lambda j: j["webhook"]["status"] != "pending") for job in jobs]
        for job in final:
            assert job["webhook"]["status"] == "delivered", job["webhook"]
            assert job["webhook"]["last_status_code"] == 200
            assert job["webhook"]["last_error"] is None
            assert job["webhook"]["delivered_at"] is not None
            assert job["webhook"]["attempts"] >= len(receiver.of_job(job["id"]))
            check_deliveries(receiver, job, secret)
        assert not receiver.of_job(plain["id"])
        # Nothing more is sent once delivered: a restart resends nothing either.
        count = len(receiver.requests)
    svc.stop()
    svc = server(data_dir, **settings)
    with svc.client() as c:
        assert get_job(c, final[0]["id"])["webhook"]["status"] == "delivered"
        # A new job's delivery, after a restart with nothing pending, proves the sender runs
        # (so the count below is not quiet only because nothing sends at all).
        late = submit(c, final[0]["mesh_id"], **FAST, seed=5, callback_url=receiver.url)
        wait_until(lambda: get_job(c, late["id"]), lambda j: (j["webhook"] or {}).get(
            "status") == "delivered")
    assert len(receiver.requests) == count + 1
    for job in final:
        assert [r["answered"] for r in receiver.of_job(job["id"])].count(200) == 1


KEYS = ["key-of-plant-a", "key-of-plant-b"]


def owner(key: str) -> str:
    return hashlib.sha256(key.encode()).hexdigest()[:16]


def test_each_api_key_signs_with_its_own_secret(server, receiver, tmp_path):
    server_secret = "whsec_" + base64.b64encode(secrets.token_bytes(32)).decode()
    svc = server(workers=1, api_keys=",".join(KEYS), webhook_secret=server_secret, **QUICK)
    receiver.status = 200
    tenants = {}
    for key in KEYS:
        with svc.client(headers={"Authorization": f"Bearer {key}"}) as c:
            got = c.get("/v1/webhooks/secret")
            assert got.status_code == 200 and got.headers["cache-control"] == "no-store"
            # The documented derivation, computed here independently.
            derived = hmac.new(base64.b64decode(server_secret[6:]),
                               b"fixture-service webhook secret v1:" + owner(key).encode(),
                               hashlib.sha256).digest()
            assert got.json()["secret"] == "whsec_" + base64.b64encode(derived).decode()
            job = submit(c, upload_id(c, BOX), **FAST, callback_url=receiver.url)
            tenants[key] = (got.json()["secret"], job["id"], c.headers)
    with svc.client() as anonymous:
        assert anonymous.get("/v1/webhooks/secret").status_code == 401
    secret_a, secret_b = tenants[KEYS[0]][0], tenants[KEYS[1]][0]
    assert secret_a != secret_b != server_secret
    for secret, job_id, headers in tenants.values():
        with svc.client(headers=headers) as c:
            job = wait_until(lambda j=job_id, cl=c: get_job(cl, j),
                             lambda j: (j["webhook"] or {}).get("status") == "delivered")
        check_deliveries(receiver, job, secret)
        other = secret_b if secret == secret_a else secret_a
        assert not any(verified(other, r["headers"], r["body"])
                       for r in receiver.of_job(job_id))


@pytest.mark.parametrize(("url", "rule"), [
    ("http://10.1.2.3/hook", "webhook_allow"),
    ("http://169.254.169.254/latest/meta-data/", "webhook_allow"),
    ("http://0.0.0.0:8080/", "webhook_allow"),
    ("http://[::ffff:10.0.0.1]/", "webhook_allow"),
    ("ftp://127.0.0.1/hook", "scheme"),
    ("http://user:pw@127.0.0.1/hook", "credentials"),
    ("http://no-such-host.invalid/hook", "resolve"),
    ("not a url", "scheme"),
])
def test_a_callback_url_outside_the_allow_list_is_a_422(service, url, rule):
    with service.client() as c:
        mesh_id = upload_id(c, BOX)
        response = c.post("/v1/jobs", json={"mesh_id": mesh_id, **FAST, "callback_url": url})
        assert response.status_code == 422, response.text
        assert response.headers["content-type"].startswith("application/problem+json")
        (error,) = response.json()["errors"]
        assert error["field"] == "callback_url" and f"the {rule} rule" in error["detail"]
        # /v1/solve takes it in its params field, and refuses it the same way.
        solved = c.post("/v1/solve", files={"file": ("p.stl", BOX, "model/stl")},
                        data={"params": json.dumps({**FAST, "callback_url": url})})
        assert solved.status_code == 422
        assert solved.json()["errors"][0]["field"].endswith("callback_url")
        assert c.get("/v1/jobs").json()["items"] == []  # nothing was accepted



@pytest.mark.postgres
def test_two_replicas_on_postgres_deliver_each_job_once(receiver, tmp_path):
    """Both replicas' senders scan one outbox: each delivery is claimed by one at a time, so
    the receiver still gets exactly one 2xx per job, signed with the shared secret."""
    reason = postgres_unavailable()
    if reason:
        pytest.skip(reason)
    pg = PostgresServer().start()
    procs = []
    try:
        url = pg.create_database("webhooks")
        shared = tmp_path / "shared"
        for name in ("a", "b"):
            proc = ServiceProcess(shared, database_url=url, workers=1, **QUICK)
            proc.log_path = tmp_path / f"replica-{name}.log"
            procs.append(proc.start())
        a, b = procs
        with a.client() as ca, b.client() as cb:
            secret = ca.get("/v1/webhooks/secret").json()["secret"]
            assert cb.get("/v1/webhooks/secret").json()["secret"] == secret  # one file
            mesh_id = upload_id(ca, BOX)
            jobs = [submit(c, mesh_id, **FAST, seed=s, callback_url=receiver.url)
                    for s, c in enumerate((ca, cb, ca, cb))]
            for job in jobs:
                wait_until(lambda j=job: get_job(cb, j["id"]),
                           lambda j: (j["webhook"] or {}).get("attempts", 0) >= 3)
            receiver.status = 200
            final = [wait_until(lambda j=job: get_job(ca, j["id"]),
                                lambda j: j["webhook"]["status"] == "delivered")
                     for job in jobs]
            for job in final:
                check_deliveries(receiver, job, secret)
            assert 'fixture_webhook_deliveries{status="delivered"} 4.0' in ca.get(
                "/metrics").text
            assert ca.get("/readyz").json()["checks"]["webhooks"] == "ok"
    finally:
        for proc in procs:
            proc.stop()
        pg.stop()


def test_redirects_are_not_followed_and_attempts_are_bounded(server, receiver):
    elsewhere = Receiver()
    elsewhere.status = 200
    try:
        receiver.status = 307
        receiver.answer_headers = {"Location": elsewhere.url}
        svc = server(workers=1, **{**QUICK, "webhook_max_attempts": 3})
        with svc.client() as c:
            job = submit(c, upload_id(c, BOX), **FAST, callback_url=receiver.url)
            final = wait_until(lambda: get_job(c, job["id"]),
                               lambda j: (j["webhook"] or {}).get("status") == "failed")
            assert final["webhook"]["attempts"] == 3
            assert final["webhook"]["last_status_code"] == 307
            assert "redirects are not followed" in final["webhook"]["last_error"]
            assert final["webhook"]["next_attempt_at"] is None
            assert 'fixture_webhook_deliveries{status="failed"} 1.0' in c.get("/metrics").text
            assert len(receiver.of_job(job["id"])) == 3
            assert elsewhere.requests == []
            # Once the receiver is fixed, the integrator sends the failed delivery again.
            receiver.status, receiver.answer_headers = 200, {}
            retried = c.post(f"/v1/jobs/{job['id']}/webhook:retry")
            assert retried.status_code == 202, retried.text
            assert retried.json()["webhook"]["status"] == "pending"
            assert retried.json()["webhook"]["attempts"] == 0
            delivered = wait_until(lambda: get_job(c, job["id"]),
                                   lambda j: j["webhook"]["status"] == "delivered")
            assert delivered["webhook"]["id"] == final["webhook"]["id"]
            check_deliveries(receiver, delivered, c.get("/v1/webhooks/secret").json()["secret"])
            again = c.post(f"/v1/jobs/{job['id']}/webhook:retry")
            assert again.status_code == 409
            assert again.json()["type"].endswith("/webhook-not-failed")
            assert again.json()["webhook_status"] == "delivered"
            plain = submit(c, delivered["mesh_id"], **FAST, seed=3)
            none = c.post(f"/v1/jobs/{plain['id']}/webhook:retry")
            assert none.status_code == 409 and none.json()["webhook_status"] is None
            assert c.post("/v1/jobs/nope/webhook:retry").status_code == 404
    finally:
        elsewhere.down()


def test_a_receiver_that_drips_its_answer_is_cut_off(server, receiver):
    """Each byte comes well within the socket timeout, the whole answer does not: the send's
    deadline (webhook_timeout_s) ends it, so a tarpit cannot hold a sender."""
    receiver.status, receiver.drip_s = 200, 0.3  # about 12 s for the 40-byte answer
    svc = server(workers=1, **{**QUICK, "webhook_timeout_s": 1.5, "webhook_max_attempts": 1})
    with svc.client() as c:
        job = submit(c, upload_id(c, BOX), **FAST, callback_url=receiver.url)
        final = wait_until(lambda: get_job(c, job["id"]),
                           lambda j: (j["webhook"] or {}).get("status") == "failed")
    assert "TimeoutError: no complete answer within 1.5 s" in final["webhook"]["last_error"]
    assert final["webhook"]["last_status_code"] is None
    assert len(receiver.of_job(job["id"])) == 1
